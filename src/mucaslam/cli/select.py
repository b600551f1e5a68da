"""``mucaslam select``: parses its options and calls :mod:`mucaslam.select.stage`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.core.errors import MucaslamError, SelectorError
from mucaslam.select.stage import SelectConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder, bag or videos")
    parser.add_argument("-o", "--output", type=Path, default=Path("choices.parquet"), help="Parquet file to write")
    add_arguments(parser, SelectConfig, skip=("dataset", "output"))
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source, sync = source_from_args(args)
    config = from_namespace(SelectConfig, args, dataset=args.dataset, output=args.output, source=source, sync=sync)
    try:
        out = run(config)
    except MucaslamError:
        raise
    except OSError as err:
        raise SelectorError(f"select failed on {config.dataset}: {err}") from err
    print(out)
    if config.stream:
        print(config.stream_root)
    return 0
