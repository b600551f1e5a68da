"""``mucaslam fit``: parses its options and calls :mod:`mucaslam.fit.stage`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.fit.stage import FitConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="the recording: a folder dataset, EuRoC folder or bag")
    add_out_argument(parser, None, "model folder to write", required=True)
    add_arguments(parser, FitConfig)
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source, _ = source_from_args(args)
    out = run(from_namespace(FitConfig, args, dataset=args.dataset, out=args.out, source=source))
    print(out / "report.md")
    return 0
