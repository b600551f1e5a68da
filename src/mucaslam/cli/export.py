"""``mucaslam export``: parses its options and calls :mod:`mucaslam.nets.export`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.nets.export import ExportConfig, default_output, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="checkpoint (.pt), .safetensors (+ .json) or training run folder")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="ONNX file to write (default: beside the weights, RUN/model.onnx for a run folder)")
    add_arguments(parser, ExportConfig, skip=("checkpoint", "output"))


def cli(args: argparse.Namespace) -> int:
    # An OSError (unwritable output, full disk) names its path; cli.main prints it as one line.
    output = args.output if args.output is not None else default_output(args.checkpoint)
    print(run(from_namespace(ExportConfig, args, checkpoint=args.checkpoint, output=output)))
    return 0
