"""``mucaslam convert``: parses its options and calls :mod:`mucaslam.sources.convert`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.sources.convert import ConvertConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="bag, bag folder, .mcap, EuRoC, video folder or folder dataset")
    parser.add_argument("out", type=Path, help="output folder (<out>/<sequence>/<camera>/<timestamp_ns>.png)")
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source_cfg, _ = source_from_args(args)
    out = run(ConvertConfig(source=args.source, out=args.out, options=source_cfg))
    print(f"folder dataset: {out}")
    return 0
