"""``mucaslam augment``: parses its options and calls :func:`mucaslam.train.degrade.run`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.train.degrade import DegradeConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="labelled source dataset")
    add_arguments(parser, DegradeConfig, skip=("dataset",))


def cli(args: argparse.Namespace) -> int:
    print(run(from_namespace(DegradeConfig, args, dataset=args.dataset)))
    return 0
