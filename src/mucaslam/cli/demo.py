"""``mucaslam demo``: parses its options and calls :mod:`mucaslam.demo`."""

from __future__ import annotations

import argparse

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.demo import DemoConfig, run


def add_cli(parser: argparse.ArgumentParser) -> None:
    add_arguments(parser, DemoConfig)


def cli(args: argparse.Namespace) -> int:
    report = run(from_namespace(DemoConfig, args))
    print(f"report: {report}")
    print(f"        {report.with_suffix('.md')}")
    return 0
