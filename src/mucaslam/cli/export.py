"""``mucaslam export``: parses its options and calls :mod:`mucaslam.nets.export`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.nets.export import ExportConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="checkpoint (.pt), .safetensors (+ .json) or training run folder")
    parser.add_argument("-o", "--output", type=Path, default=Path("model.onnx"), help="ONNX file to write")
    add_arguments(parser, ExportConfig, skip=("checkpoint", "output"))


def cli(args: argparse.Namespace) -> int:
    # An OSError (unwritable output, full disk) names its path; cli.main prints it as one line.
    print(run(from_namespace(ExportConfig, args, checkpoint=args.checkpoint, output=args.output)))
    return 0
