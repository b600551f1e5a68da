"""``mucaslam synth OUT --preset {paper,demo,test} [--seed N] [--rig rig.yaml] [--frames N] [--turn-style arc]
[--odometry-...]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, from_namespace
from mucaslam.synth.odometry import OdometryNoise
from mucaslam.synth.presets import SynthConfig


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="output dataset folder (<out>/seqN/camK/<timestamp_ns>.png)")
    add_arguments(parser, SynthConfig)
    add_arguments(parser, OdometryNoise)


def cli(args: argparse.Namespace) -> int:
    from mucaslam.synth.runner import run

    out = run(from_namespace(SynthConfig, args, out=args.out, odometry=from_namespace(OdometryNoise, args)))
    print(out)
    return 0
