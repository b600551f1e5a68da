"""``mucaslam bench``: parses its options and calls :mod:`mucaslam.evaluation.bench`."""

from __future__ import annotations

import argparse

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.evaluation.bench import BenchConfig, run, table


def add_cli(parser: argparse.ArgumentParser) -> None:
    add_arguments(parser, BenchConfig)


def cli(args: argparse.Namespace) -> int:
    config = from_namespace(BenchConfig, args)
    rows = run(config)
    print(table(rows))
    if config.json_path is not None:
        print(f"wrote {config.json_path}")
    return 0
