"""``mucaslam evaluate``: parses its options and calls :mod:`mucaslam.evaluation.evaluate`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.evaluation.evaluate import EvaluateConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", type=Path, help="run folder of `mucaslam train[-features]`, a .safetensors / .pt / "
                                                 ".onnx file, or 'default' (the shipped model)")
    add_arguments(parser, EvaluateConfig)
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source, _ = source_from_args(args)
    out = run(from_namespace(EvaluateConfig, args, model=args.model, source=source))
    print(out / "report.html")
    return 0
