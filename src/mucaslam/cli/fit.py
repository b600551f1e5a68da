"""``mucaslam fit``: parses its options and calls :mod:`mucaslam.fit.stage`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.fit.stage import FitConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="the recording: a folder dataset, EuRoC folder or bag")
    parser.add_argument("-o", "--out", type=Path, required=True, help="model folder to write")
    add_arguments(parser, FitConfig)


def cli(args: argparse.Namespace) -> int:
    out = run(from_namespace(FitConfig, args, data=args.data, out=args.out))
    print(out / "report.md")
    return 0
