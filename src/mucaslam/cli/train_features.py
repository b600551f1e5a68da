"""``mucaslam train-features``: parses its options and calls :mod:`mucaslam.train.features`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.train.features import FeatureTrainConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="dataset folder with labels.parquet")
    add_arguments(parser, FeatureTrainConfig)


def cli(args: argparse.Namespace) -> int:
    out = run(from_namespace(FeatureTrainConfig, args, data=args.data))
    print(out / "model.onnx")
    return 0
