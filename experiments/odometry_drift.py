"""Drift of synth's wheel odometry against ground truth, per turn style, over several seeds (no rendering).

For each seed and turn style the script builds the preset's scenes exactly as ``mucaslam synth`` does and
writes what synth writes for them (``seqN/groundtruth_body.txt`` and ``seqN/odometry.txt``, the same
functions), without rendering images: the odometry does not depend on the pixels. It then measures the
odometry's drift with :func:`mucaslam.core.odometry.drift` (final position error, ATE after one SE(3)
alignment, heading error, path-length ratio) and, with ``--evo``, checks the ATE against evo's.

Usage::

    python experiments/odometry_drift.py OUT --preset paper --frames 3000 --seeds 0 1 2 3 4 [--evo]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mucaslam.core.odometry import drift, read_odometry_file
from mucaslam.core.poses import read_tum
from mucaslam.core.rig import default_rig
from mucaslam.core.types import Rig
from mucaslam.synth.presets import Preset, SynthConfig, resolve
from mucaslam.synth.scene import build_scene, rig_rate
from mucaslam.synth.stage import write_groundtruth, write_odometry
from mucaslam.synth.trajectory import TurnStyle


def _evo_ate(odometry_path: Path, gt_path: Path) -> float:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(odometry_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.001)
    est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


def measure(out: Path, config: SynthConfig, rig: Rig, evo: bool) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for spec in resolve(config).sequences:
        scene = build_scene(spec, rig_rate(rig))
        (out / spec.name).mkdir(parents=True, exist_ok=True)
        write_groundtruth(out, scene, rig)
        odometry_path = write_odometry(out, scene, config.odometry)
        gt_path = out / spec.name / "groundtruth_body.txt"
        d = drift(read_odometry_file(odometry_path), *read_tum(gt_path))
        row: dict[str, object] = {"seed": config.seed, "turn_style": spec.turn_style.value, "sequence": spec.name,
                                  **d.__dict__, "duration_s": spec.frames / rig_rate(rig)}
        if evo:
            row["evo_ate_rmse_m"] = _evo_ate(odometry_path, gt_path)
        rows.append(row)
        print(json.dumps(row))
    return rows


def summary(rows: list[dict[str, object]]) -> None:
    for style in TurnStyle:
        sel = [r for r in rows if r["turn_style"] == style.value]
        if not sel:
            continue
        for key in ("path_length_m", "final_error_m", "final_error_pct", "ate_rmse_m", "heading_error_deg"):
            v = np.array([float(r[key]) for r in sel])  # type: ignore[arg-type]
            print(f"{style.value:5s} {key:18s} mean {v.mean():8.3f} std {v.std(ddof=1) if len(v) > 1 else 0:7.3f} "
                  f"min {v.min():8.3f} max {v.max():8.3f} (n={len(v)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="folder for the ground truth and odometry files")
    parser.add_argument("--preset", default="paper", choices=[p.value for p in Preset])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--evo", action="store_true", help="also compute the ATE with evo (slam extra)")
    parser.add_argument("--json", type=Path, help="write every row here")
    args = parser.parse_args()
    rig = default_rig()
    rows = []
    for style in TurnStyle:
        for seed in args.seeds:
            config = SynthConfig(out=args.out, preset=Preset(args.preset), frames=args.frames, seed=seed,
                                 turn_style=style)
            rows += measure(args.out / f"{style.value}_seed{seed}", config, rig, args.evo)
    summary(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
