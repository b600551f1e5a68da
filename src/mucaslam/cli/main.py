"""The ``mucaslam`` command: one subcommand per stage, each imported only when it runs.

Each verb module in :mod:`mucaslam.cli` offers ``add_cli(parser)`` (its options, mostly built from the
stage's config dataclass) and ``cli(args) -> int | None``, which builds the config and calls the stage's
``run(config)``. Package errors become one line on stderr and exit code 1; ``--debug``
shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from mucaslam import __version__
from mucaslam.core.errors import MucaslamError
from mucaslam.core.logs import configure_logging
from mucaslam.core.outputs import describe_command

COMMANDS: dict[str, tuple[str, str]] = {
    "inspect": ("mucaslam.cli.inspect", "summarise a source: cameras, frame sets, rates, sync report, contact sheet"),
    "convert": ("mucaslam.cli.convert", "convert any source (bag, EuRoC, video) to the folder layout + rig.yaml"),
    "synth": ("mucaslam.cli.synth", "render a synthetic multi-camera dataset with ground truth"),
    "label": ("mucaslam.cli.label", "count good ORB features per frame (the training labels)"),
    "train": ("mucaslam.cli.train", "train a frame-quality network"),
    "train-features": ("mucaslam.cli.train_features", "fit the fast features-mlp selector (the shipped default)"),
    "fit": ("mucaslam.cli.fit", "label, train and evaluate a selector on your own recording (resumable)"),
    "evaluate": ("mucaslam.cli.evaluate", "Table I metrics and switch-to-best on a validation sequence"),
    "export": ("mucaslam.cli.export", "export a model to ONNX and check it against PyTorch"),
    "select": ("mucaslam.cli.select", "score every camera and choose the best per frame set"),
    "bench": ("mucaslam.cli.bench", "time ORB matching against the selector backends"),
    "vocab": ("mucaslam.cli.vocab", "build an ORB vocabulary (DBoW2 text) for ORB-SLAM3"),
    "slam": ("mucaslam.cli.slam", "run ORB-SLAM3 on a fixed, selected, oracle or every camera stream"),
    "view": ("mucaslam.cli.view", "Rerun recording of cameras, scores, choices and trajectories (or a live viewer)"),
    "ros1": ("mucaslam.cli.ros1", "live ROS 1 node: camera topics in, best camera out"),
    "ros2": ("mucaslam.cli.ros2", "live ROS 2 node (rclpy): camera topics in, best camera out"),
    "augment": ("mucaslam.cli.augment", "write degraded, relabelled copies of labelled sequences (augmentation)"),
    "demo": ("mucaslam.cli.demo", "the product on a short synthetic drive: select, SLAM + odometry fusion, report"),
}

log = logging.getLogger("mucaslam")


def _verb(argv: Sequence[str]) -> str | None:
    for arg in argv:
        if not arg.startswith("-"):
            return arg
    return None


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mucaslam",
        description="Choose the camera a visual SLAM will track best on.",
    )
    parser.add_argument("--version", action="version", version=f"mucaslam {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    parser.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _verb(argv)
    for name, (module, summary) in COMMANDS.items():
        p = sub.add_parser(name, help=summary, description=summary)
        if name == chosen:
            try:
                mod = importlib.import_module(module)
            except ModuleNotFoundError as err:
                if err.name and err.name.startswith("mucaslam"):
                    msg = f"'mucaslam {name}' is not available in this build ({err.name} missing)"
                    raise MucaslamError(msg) from err
                raise
            mod.add_cli(p)
            p.set_defaults(_run=mod.cli)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args_list
    try:
        parser = build_parser(args_list)
        args = parser.parse_args(args_list)
        configure_logging(args.debug, args.quiet)
        describe_command(["mucaslam", *args_list])
        if not getattr(args, "_run", None):
            parser.print_help()
            return 0 if args.command is None else 2
        code = args._run(args)
        return int(code or 0)
    except MucaslamError as err:
        if debug:
            raise
        print(f"mucaslam: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:  # a path that cannot be read or written, a full disk: no traceback for those either
        if debug:
            raise
        print(f"mucaslam: error: {err} (check the path, its permissions and the free disk space)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("mucaslam: interrupted (finished work is kept; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
