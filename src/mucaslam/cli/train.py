"""``mucaslam train``: parses its options and calls :mod:`mucaslam.train.cnn`."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.train.cnn import TrainConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="dataset folder (with labels.parquet from `mucaslam label`)")
    add_arguments(parser, TrainConfig)


def cli(args: argparse.Namespace) -> int:
    out = run(from_namespace(TrainConfig, args, data=args.data))
    if int(os.environ.get("RANK", "0")) == 0:
        print(out / "model.safetensors")
    return 0
