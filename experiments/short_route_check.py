"""The short-route check of the fusion: fused vs synth's own odometry, before and after the gate.

Each RUN is a ``mucaslam slam --stream selected --odometry seq1/odometry.txt --out RUN`` folder of a fresh ``paper``
render. Its ``selected`` stream is fused again (``mucaslam.slam.fusion_run.refuse``) five ways: ``before`` (the
fusion before the gate: odometry sigmas of ``tests/odometry_sim.py``'s noisier model, SLAM rotation sigma 0.002, no
gate), ``no gate`` (the drift-model odometry sigmas, SLAM 0.002, no gate), ``SLAM translation 0.01`` (the gate,
SLAM rotation sigma 0.01, a SLAM translation floor of 0.01 m per step), ``one-step gap sigma`` (the default
floor, 0.05 m, but a factor across a tracking gap with one step's sigma) and ``defaults``. Each column pins what
it was measured with (the floor, the gap sigma), so it keeps its meaning when a default changes. ATE of
``trajectory_body.txt`` and of the odometry, one SE(3) alignment each to the ground truth; the ratio is fused /
odometry::

    python experiments/short_route_check.py runs/s23_n240 runs/s31_n240 ... --json docs/results/fusion.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mucaslam.fusion import FusionConfig

TITLE = "Short-route check: fused vs synth's own odometry (the fusion gate)"
COLUMNS = ["run", "odometry ATE [m]", "before: ATE [m] (x odometry)", "no gate: ATE [m] (x odometry)",
           "SLAM translation 0.01: ATE [m] (x odometry)", "one-step gap sigma: ATE [m] (x odometry)",
           "defaults: ATE [m] (x odometry)",
           "constrained by SLAM (defaults)", "segments dropped / down-weighted (defaults)"]
BEFORE = FusionConfig(odom_trans_per_m=0.03, odom_rot_per_rad=0.03, odom_rot_per_m=0.02, gate=False, slam_rot_rad=0.002,
                      slam_trans_m=0.01, slam_span_sqrt=False)
VARIANTS = {"before": BEFORE,
            "no gate": FusionConfig(gate=False, slam_rot_rad=0.002, slam_trans_m=0.01, slam_span_sqrt=False),
            "SLAM translation 0.01": FusionConfig(slam_trans_m=0.01, slam_span_sqrt=False),
            "one-step gap sigma": FusionConfig(slam_trans_m=0.05, slam_span_sqrt=False), "defaults": FusionConfig()}


def row(name: str, blocks: dict[str, dict[str, Any]]) -> list[str]:
    """One table row from the ``fusion`` blocks of each variant (every block has the same odometry)."""
    odom = float(blocks["defaults"]["odometry_alone"]["ate_rmse_m"])
    cells = [name, f"{odom:.4f}"]
    for variant in VARIANTS:
        ate = float(blocks[variant]["fused"]["ate_rmse_m"])
        cells.append(f"{ate:.4f} ({ate / odom:.2f})")
    gate = blocks["defaults"]["gate"]
    cells += [f"{100 * float(blocks['defaults']['slam_constrained']):.0f} %",
              f"{gate['dropped']} / {gate['down_weighted']} of {len(gate['segments'])}"]
    return cells


def main() -> int:
    from render_results import add_table_arguments  # experiments/render_results.py, next to this script

    from mucaslam.slam.fusion_run import refuse

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--json", type=Path, required=True)
    add_table_arguments(parser, "python experiments/short_route_check.py RUN ...")
    args = parser.parse_args()
    rows = []
    for run in args.runs:
        stream = run / "selected"
        blocks = {v: refuse(stream, cfg, out_dir=run / "refused" / v.replace(" ", "_")) for v, cfg in VARIANTS.items()}
        rows.append(row(run.name, blocks))
        print(" | ".join(rows[-1]), flush=True)
    from render_results import put_table  # experiments/render_results.py, next to this script

    page: dict[str, Any] = json.loads(args.json.read_text()) if args.json.exists() else {}
    old: dict[str, Any] = next((t for t in page.get("tables", []) if t.get("title") == TITLE), {})
    done = {r[0] for r in rows}  # rows of runs not given this time stay
    rows = sorted([*(r for r in old.get("rows", []) if r[0] not in done), *rows])
    entry = {"title": TITLE, "command": args.command, "date": args.date, "machine": args.machine,
             "columns": COLUMNS, "rows": rows, "notes": args.note or old.get("notes", [])}
    put_table(args.json, entry, "Odometry + SLAM fusion")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
