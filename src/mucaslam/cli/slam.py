"""``mucaslam slam DATASET --stream {camN,selected,oracle,all} ... --out DIR``: ORB-SLAM3 on camera streams.

Several ``--stream`` values run one after another into ``DIR/<label>/``; ``DIR/summary.json`` collects
every run made into ``DIR`` and ``DIR/comparison.md`` / ``DIR/tracking.png`` compare them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mucaslam.core.config import add_arguments, add_out_argument, from_namespace
from mucaslam.fusion import FusionConfig
from mucaslam.select.policy import PolicyConfig
from mucaslam.slam.config import SlamConfig
from mucaslam.slam.stage import SlamRun, run
from mucaslam.sources.options import add_source_arguments, source_from_args


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset (folder with rig.yaml, EuRoC, bag)")
    parser.add_argument(
        "--stream",
        nargs="+",
        default=["cam0"],
        help="camN, selected, oracle and/or all (several run one after another)",
    )
    add_out_argument(parser, None, "output folder", required=True)
    add_arguments(parser, SlamConfig, skip=("stream",))
    add_arguments(parser, PolicyConfig)
    add_arguments(parser, FusionConfig)
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source, sync = source_from_args(args)
    config = SlamRun(dataset=args.dataset, out=args.out, streams=tuple(args.stream),
                     slam=from_namespace(SlamConfig, args), policy=from_namespace(PolicyConfig, args),
                     fusion=from_namespace(FusionConfig, args), source=source, sync=sync)
    summary_path = run(config)
    table = (Path(args.out) / "comparison.md").read_text()
    print(table, end="")
    from mucaslam.slam.summary import read_runs

    for label, r in read_runs(summary_path).items():
        for crash in r.get("crashes", []):
            print(f"{label}: {crash}")
    print(f"summary written to {summary_path}")
    return 0
