"""``mucaslam convert``: parses its options and calls :mod:`mucaslam.sources.convert`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_out_argument, out_from_args
from mucaslam.sources.convert import ConvertConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="bag, bag folder, .mcap, EuRoC, video folder or folder dataset")
    add_out_argument(parser, None, "output folder (<out>/<sequence>/<camera>/<timestamp_ns>.png)", positional=True)
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source_cfg, _ = source_from_args(args)
    out = run(ConvertConfig(dataset=args.dataset, out=out_from_args(args), source=source_cfg))
    print(f"folder dataset: {out}")
    return 0
