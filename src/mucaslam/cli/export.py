"""``mucaslam export``: parses its options and calls :mod:`mucaslam.nets.export`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.core.errors import ExportError, MucaslamError
from mucaslam.nets.export import ExportConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="checkpoint (.pt), .safetensors (+ .json) or training run folder")
    parser.add_argument("-o", "--output", type=Path, default=Path("model.onnx"), help="ONNX file to write")
    add_arguments(parser, ExportConfig, skip=("checkpoint", "output"))


def cli(args: argparse.Namespace) -> int:
    config = from_namespace(ExportConfig, args, checkpoint=args.checkpoint, output=args.output)
    try:
        out = run(config)
    except MucaslamError:
        raise
    except OSError as err:
        raise ExportError(f"cannot export {config.checkpoint} to {config.output}: {err}") from err
    print(out)
    return 0
