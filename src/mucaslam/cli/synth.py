"""``mucaslam synth OUT (or -o OUT) --preset {paper,demo,test} [--seed N] [--rig rig.yaml] [--frames N]
[--turn-style arc] [--odometry-...]``."""

from __future__ import annotations

import argparse

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace, out_from_args
from mucaslam.synth.odometry import OdometryNoise
from mucaslam.synth.presets import SynthConfig


def add_cli(parser: argparse.ArgumentParser) -> None:
    add_out_argument(parser, None, "output dataset folder (<out>/seqN/camK/<timestamp_ns>.png)", positional=True)
    add_arguments(parser, SynthConfig)
    add_arguments(parser, OdometryNoise)


def cli(args: argparse.Namespace) -> int:
    from mucaslam.synth.stage import run

    out = run(from_namespace(SynthConfig, args, out=out_from_args(args), odometry=from_namespace(OdometryNoise, args)))
    print(out)
    return 0
