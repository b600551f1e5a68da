"""``mucaslam train``: parses its options and calls :mod:`mucaslam.train.cnn`."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.sources.options import add_source_arguments, source_from_args
from mucaslam.train.cnn import TrainConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="labelled dataset (its labels from `mucaslam label`)")
    add_arguments(parser, TrainConfig)
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source, _ = source_from_args(args)
    out = run(from_namespace(TrainConfig, args, dataset=args.dataset, source=source))
    if int(os.environ.get("RANK", "0")) == 0:
        print(out / "model.safetensors")
    return 0
