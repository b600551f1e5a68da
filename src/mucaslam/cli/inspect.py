"""``mucaslam inspect``: parses its options and calls :mod:`mucaslam.sources.inspect`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_out_argument
from mucaslam.sources.inspect import InspectConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="bag, bag folder, .mcap, EuRoC, video folder or folder dataset")
    add_out_argument(parser, None, "write the contact sheet here: a PNG file, or a folder for several sequences "
                     "(default: no sheet)", aliases=("--sheet",))
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source_cfg, sync_cfg = source_from_args(args)
    sheet = None if args.out is None or str(args.out).lower() == "none" else args.out
    run(InspectConfig(dataset=args.dataset, out=sheet, source=source_cfg, sync=sync_cfg))
    return 0
