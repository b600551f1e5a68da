"""``mucaslam train-features``: parses its options and calls :mod:`mucaslam.train.features`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.sources.options import add_source_arguments, source_from_args
from mucaslam.train.features import FeatureTrainConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="labelled dataset (its labels from `mucaslam label`)")
    add_arguments(parser, FeatureTrainConfig)
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source, _ = source_from_args(args)
    out = run(from_namespace(FeatureTrainConfig, args, dataset=args.dataset, source=source))
    print(out / "model.onnx")
    return 0
