"""``mucaslam evaluate``: parses its options and calls :mod:`mucaslam.evaluation.evaluate`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.evaluation.evaluate import EvaluateConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", type=Path, help="run folder of `mucaslam train[-features]`, a .safetensors / .pt / "
                                                 ".onnx file, or 'default' (the shipped model)")
    add_arguments(parser, EvaluateConfig)


def cli(args: argparse.Namespace) -> int:
    out = run(from_namespace(EvaluateConfig, args, model=args.model))
    print(out / "report.html")
    return 0
