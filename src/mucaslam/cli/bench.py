"""``mucaslam bench``: parses its options and calls :mod:`mucaslam.evaluation.bench`."""

from __future__ import annotations

import argparse

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.evaluation.bench import BenchConfig, read_timings, run, table


def add_cli(parser: argparse.ArgumentParser) -> None:
    add_arguments(parser, BenchConfig)


def cli(args: argparse.Namespace) -> int:
    out = run(from_namespace(BenchConfig, args))
    print(table(read_timings(out)))
    print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0
