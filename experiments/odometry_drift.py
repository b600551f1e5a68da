"""Drift of synth's wheel odometry against ground truth, per turn style, over several seeds (no rendering).

For each seed and turn style the script builds the preset's scenes exactly as ``mucaslam synth`` does and
writes what synth writes for them (``seqN/groundtruth_body.txt`` and ``seqN/odometry.txt``, the same
functions), without rendering images: the odometry does not depend on the pixels. It then measures the
odometry's drift with :func:`mucaslam.core.odometry.drift` (final position error, ATE after one SE(3)
alignment, heading error, path-length ratio) and, with ``--evo``, checks the ATE against evo's.

With ``--budget`` it measures, per drive of the default turn style, the ATE again with groups of error terms
switched off: what a fusion that calibrated the odometry's fixed errors perfectly would be left with (the
random terms), and what each fixed error costs on its own. A monocular SLAM cannot see the distance scale, so
"calibrated yaw" (every fixed yaw error off, the wheel-radius scale kept) is the floor for calibrating from it.

Usage::

    python experiments/odometry_drift.py OUT --preset paper --frames 3000 --seeds 0 1 2 3 4 [--evo]
    python experiments/odometry_drift.py OUT --preset route --seeds 11 7 23 31 --sequences seq1 --budget --json F
"""

from __future__ import annotations

import argparse
import dataclasses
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


_YAW_FIXED = {"wheel_scale_differential": 0.0, "track_width_error": 0.0, "turn_slip": 0.0}
_DISTANCE_FIXED = {"wheel_scale_min": 0.0, "wheel_scale_max": 0.0}
_RANDOM = {"turn_slip_noise": 0.0, "heading_drift": 0.0, "speed_noise": 0.0, "encoder_resolution_m": 0.0}
# error terms switched off per budget variant (OdometryNoise fields); "default" is synth's own odometry
BUDGET: dict[str, dict[str, float]] = {
    "default": {},
    "no straight-leg yaw bias": {"wheel_scale_differential": 0.0},
    "no turn yaw scale": {"track_width_error": 0.0, "turn_slip": 0.0},
    "calibrated yaw": _YAW_FIXED,
    "calibrated yaw and distance": {**_YAW_FIXED, **_DISTANCE_FIXED},
    "fixed errors only": _RANDOM,
}


def budget(out: Path, config: SynthConfig, rig: Rig) -> list[dict[str, object]]:
    """One row per drive: its ATE with synth's odometry and with each :data:`BUDGET` variant's terms off."""
    rows: dict[str, dict[str, object]] = {}
    for variant, off in BUDGET.items():
        noise = dataclasses.replace(config.odometry, **off) if off else config.odometry
        for row in measure(out / variant.replace(" ", "_"), dataclasses.replace(config, odometry=noise), rig,
                           evo=False, echo=False):
            key = f"{row['seed']}/{row['sequence']}"
            rows.setdefault(key, {k: row[k] for k in ("seed", "sequence", "path_length_m")})
            rows[key][f"ate_m[{variant}]"] = row["ate_rmse_m"]
    for row in rows.values():
        print(json.dumps(row))
    return list(rows.values())


def budget_table(rows: list[dict[str, object]]) -> dict[str, list[object]]:
    """Columns and rows for docs/results: each drive's ATE per variant and its ratio to synth's odometry,
    then the median ratio and the drives at or under half of it."""
    variants = list(BUDGET)
    table_rows: list[object] = []
    ratios: dict[str, list[float]] = {v: [] for v in variants[1:]}
    for row in rows:
        default = float(row["ate_m[default]"])  # type: ignore[arg-type]
        cells = [f"{row['seed']} {row['sequence']}", f"{float(row['path_length_m']):.1f}", f"{default:.3f}"]  # type: ignore[arg-type]
        for v in variants[1:]:
            ate = float(row[f"ate_m[{v}]"])  # type: ignore[arg-type]
            ratios[v].append(ate / default)
            cells.append(f"{ate:.3f} ({ate / default:.2f} x)")
        table_rows.append(cells)
    table_rows.append(["median ratio", "", "1.00 x"] + [f"{float(np.median(r)):.2f} x" for r in ratios.values()])
    table_rows.append(["drives at <= 0.5 x", "", f"0 of {len(rows)}"]
                      + [f"{sum(x <= 0.5 for x in r)} of {len(r)}" for r in ratios.values()])
    columns: list[object] = ["drive (seed, sequence)", "path (m)", "ATE synth's odometry (m)",
                             *(f"ATE {v} (m)" for v in variants[1:])]
    return {"columns": columns, "rows": table_rows}


def measure(out: Path, config: SynthConfig, rig: Rig, evo: bool, echo: bool = True) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    wanted = set(config.sequences)
    for spec in resolve(config).sequences:
        if wanted and spec.name not in wanted:
            continue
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
        if echo:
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
    parser.add_argument("--sequences", nargs="+", default=[], help="only these sequences (default: all three)")
    parser.add_argument("--evo", action="store_true", help="also compute the ATE with evo (slam extra)")
    parser.add_argument("--budget", action="store_true",
                        help="the ATE with groups of odometry error terms off, default turn style only")
    parser.add_argument("--json", type=Path, help="write every row here")
    parser.add_argument("--table", type=Path, help="with --budget: write the results table (columns, rows) here")
    args = parser.parse_args()
    if args.table and not args.budget:
        parser.error("--table writes the --budget table: add --budget, or drop --table")
    if args.evo and args.budget:
        parser.error("--evo applies to the drift rows, not --budget: drop one of them")
    rig = default_rig()
    rows = []
    sequences = tuple(args.sequences)
    if args.budget:
        for seed in args.seeds:
            config = SynthConfig(out=args.out, preset=Preset(args.preset), frames=args.frames, seed=seed,
                                 sequences=sequences)
            rows += budget(args.out / f"budget_seed{seed}", config, rig)
        if args.table:
            args.table.write_text(json.dumps(budget_table(rows), indent=1))
    else:
        for style in TurnStyle:
            for seed in args.seeds:
                config = SynthConfig(out=args.out, preset=Preset(args.preset), frames=args.frames, seed=seed,
                                     turn_style=style, sequences=sequences)
                rows += measure(args.out / f"{style.value}_seed{seed}", config, rig, args.evo)
        summary(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
