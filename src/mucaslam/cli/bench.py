"""``mucaslam bench``: parses its options and calls :mod:`mucaslam.evaluation.bench`."""

from __future__ import annotations

import argparse

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.evaluation.bench import BenchConfig, read_timings, run, table
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    add_arguments(parser, BenchConfig)
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source, sync = source_from_args(args)
    out = run(from_namespace(BenchConfig, args, source=source, sync=sync))
    print(table(read_timings(out)))
    print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0
