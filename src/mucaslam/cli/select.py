"""``mucaslam select``: parses its options and calls :mod:`mucaslam.select.stage`."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.core.errors import MucaslamError, SelectorError
from mucaslam.select.policy import PolicyConfig
from mucaslam.select.stage import SelectConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder, bag or videos")
    add_out_argument(parser, Path("choices.parquet"), "Parquet file of scores and choices to write",
                     aliases=("--output",))
    add_arguments(parser, SelectConfig, skip=("dataset", "out"))
    add_arguments(parser, PolicyConfig)
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source, sync = source_from_args(args)
    policy = from_namespace(PolicyConfig, args)
    config = from_namespace(SelectConfig, args, dataset=args.dataset, out=args.out, policy=policy, source=source,
                            sync=sync)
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
