"""``python -m mucaslam.cli VERB ...``: the same command as ``mucaslam VERB ...`` (e.g. under ``torchrun -m``)."""

from mucaslam.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main())
