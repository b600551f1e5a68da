"""``mucaslam slam DATASET --stream {camN,selected,oracle,all} ... --out DIR``: ORB-SLAM3 on camera streams.

Several ``--stream`` values run one after another into ``DIR/<label>/``; ``DIR/summary.json`` collects
every run made into ``DIR`` and ``DIR/comparison.md`` / ``DIR/tracking.png`` compare them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mucaslam._io import write_text_atomic
from mucaslam.config import add_arguments, from_namespace
from mucaslam.policy import PolicyConfig
from mucaslam.slam.runs import SlamConfig, run
from mucaslam.sources.options import add_source_arguments, source_from_args

log = logging.getLogger(__name__)


def _fmt(value: Any, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def comparison_rows(runs: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    """One table row per stream (per camera for ``all``, plus the any-camera coverage)."""
    rows = []
    for label, run_result in runs.items():
        for key, m in run_result["streams"].items():
            name = label if key == "stream" else f"{label}:{key}"
            rows.append(
                [
                    name,
                    f"{m['coverage'] * 100:.1f}%",
                    str(m["lost_events"]),
                    str(m["new_maps"]),
                    str(m["relocalisations"]),
                    str(m["switches"]),
                    _fmt(m["ate_rmse_m"], ".3f"),
                    _fmt(m["rpe_rmse_m"], ".3f"),
                    f"{m['ate_frames']}",
                    _fmt(m["median_ms"], ".1f"),
                ]
            )
        if "any_camera_coverage" in run_result:
            rows.append([f"{label}:any", f"{run_result['any_camera_coverage'] * 100:.1f}%"] + ["—"] * 8)
    return rows


HEADER = ["stream", "coverage", "lost", "maps", "reloc.", "switches", "ATE [m]", "RPE [m]", "ATE frames", "ms/frame"]


def markdown_table(rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset (folder with rig.yaml, EuRoC, bag)")
    parser.add_argument(
        "--stream",
        nargs="+",
        default=["cam0"],
        help="camN, selected, oracle and/or all (several run one after another)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    add_arguments(parser, SlamConfig, skip=("stream",))
    add_arguments(parser, PolicyConfig)
    add_source_arguments(parser, sync=False)


def cli(args: argparse.Namespace) -> int:
    source, _ = source_from_args(args)
    dataset = source.open(args.dataset)
    base = from_namespace(SlamConfig, args)
    policy = from_namespace(PolicyConfig, args)
    summary_path = None
    for stream in args.stream:
        config = dataclasses.replace(base, stream=stream)
        summary_path = run(config, dataset, args.out, policy)
    if summary_path is None:
        return 0
    runs = json.loads(summary_path.read_text())["runs"]
    table = markdown_table(comparison_rows(runs))
    write_text_atomic(Path(args.out) / "comparison.md", table)
    try:
        from mucaslam.slam.plots import plot_comparison

        plot_comparison(runs, Path(args.out) / "tracking.png", Path(args.out))
    except ImportError as err:
        log.warning("no comparison plot: %s", err)
    print(table, end="")
    for label, r in runs.items():
        for crash in r.get("crashes", []):
            print(f"{label}: {crash}")
    print(f"summary written to {summary_path}")
    return 0
