"""``mucaslam inspect``: parses its options and calls :mod:`mucaslam.sources.inspect`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.sources.inspect import InspectConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="bag, bag folder, .mcap, EuRoC, video folder or folder dataset")
    parser.add_argument("--sheet", type=Path, default=Path("contact_sheet.png"),
                        help="contact-sheet PNG (or a folder for several sequences); 'none' to skip")
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source_cfg, sync_cfg = source_from_args(args)
    sheet = None if str(args.sheet).lower() == "none" else args.sheet
    run(InspectConfig(source=args.source, sheet=sheet, options=source_cfg, sync=sync_cfg))
    return 0
