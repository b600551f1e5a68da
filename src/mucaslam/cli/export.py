"""``mucaslam export``: parses its options and calls :mod:`mucaslam.nets.export`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.nets.export import ExportConfig, default_output, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="checkpoint (.pt), .safetensors (+ .json) or training run folder")
    add_out_argument(parser, None, "ONNX file to write (default: beside the weights, RUN/model.onnx for a run folder)",
                     aliases=("--output",))
    add_arguments(parser, ExportConfig, skip=("checkpoint", "out"))


def cli(args: argparse.Namespace) -> int:
    # An OSError (unwritable output, full disk) names its path; cli.main prints it as one line.
    out = args.out if args.out is not None else default_output(args.checkpoint)
    print(run(from_namespace(ExportConfig, args, checkpoint=args.checkpoint, out=out)))
    return 0
