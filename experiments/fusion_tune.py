"""Fusion tuning on renders that are NOT the benchmark's: FusionConfig variants fused from saved SLAM rows.

Each STREAM is a finished ``slam`` stream folder (``summary.json`` + ``slam_rows.csv``) of a tuning render. Every
variant fuses it again in memory (no ORB-SLAM3 rerun, nothing written next to the stream) and is judged like the
benchmark: ATE after one SE(3) alignment, as a ratio to odometry alone, and the share constrained by SLAM::

    python experiments/fusion_tune.py runs/route_s11/rep0/fixed/cam* runs/route_s11/rep0/v7/* \\
        --json docs/results/fusion-tuning.json

A variant is ``name:field=value,field=value`` over FusionConfig fields (``--variant``, repeatable); ``defaults``
is always run. ``--json`` puts every (stream, variant) cell into a results page as one table, so the choice of
the defaults can be read back.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.fusion import FusionConfig


def parse_variant(text: str) -> tuple[str, FusionConfig]:
    """``name:field=value,...`` -> (name, FusionConfig with those fields replaced)."""
    name, _, body = text.partition(":")
    fields = {f.name: f for f in dataclasses.fields(FusionConfig)}
    changes: dict[str, Any] = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        if key not in fields:
            raise SystemExit(f"--variant {text!r}: {key!r} is not a FusionConfig field ({', '.join(fields)})")
        default = getattr(FusionConfig(), key)
        changes[key] = (value.lower() in ("1", "true", "yes")) if isinstance(default, bool) else type(default)(value)
    return name, dataclasses.replace(FusionConfig(), **changes)


def load_stream(stream: Path, revisits: bool = True) -> dict[str, Any]:
    """Everything one fusion of a saved stream needs, read once (``revisits``: find the drive's loop closures in
    its dataset's frames, as ``mucaslam slam`` does)."""
    from mucaslam.slam.evaluation import ground_truth_at
    from mucaslam.slam.fusion_run import dataset_revisits, fusion_inputs, observations_from_rows, odometry_at_frames
    from mucaslam.slam.summary import read_summary, summary_path

    summary = read_summary(summary_path(stream))
    run_config = None
    if "config" not in summary:  # 6xSLAM, composed from the fixed-camera runs: their dataset and sequence
        run_config = read_summary(summary_path(Path(summary["composed_from"][0])))["config"]
    inputs = fusion_inputs(stream, run_config=run_config)
    if inputs.ground_truth is None:
        raise SystemExit(f"{stream}: its sequence has no groundtruth_body.txt; tuning needs ground truth")
    rows = next(iter(inputs.streams.values()))
    stamps = np.array([r.result.timestamp_ns for r in rows], dtype=np.int64)
    gt, ok = ground_truth_at(*inputs.ground_truth, stamps)
    return {"stamps": stamps, "odometry": odometry_at_frames(inputs.odometry, stamps),
            "observations": observations_from_rows(inputs.streams), "gt": gt, "ok": ok,
            "T_body_cam": inputs.T_body_cam,
            "revisits": dataset_revisits(stream, inputs, run_config or summary["config"]) if revisits else []}


def fuse_and_judge(data: dict[str, Any], config: FusionConfig, live: bool = False, revisits: bool = True
                   ) -> dict[str, Any]:
    """Fuse one stream (batch, or ``live``: the iSAM2 path, judged on the poses it publishes frame set by frame
    set; its ``dropped`` / ``segments`` then count the live gate's windows) and judge it against ground truth.
    ``revisits``: with the drive's loop closures (the batch path only: the live path has none)."""
    from mucaslam.fusion import fuse, trajectory_metrics
    from mucaslam.fusion.core import IncrementalFusion

    start = time.process_time()
    ok, stamps = data["ok"], data["stamps"][data["ok"]]
    if live:
        inc = IncrementalFusion(data["T_body_cam"], config)
        poses = np.stack([inc.step(int(t), T, obs) for t, T, obs in
                          zip(data["stamps"], data["odometry"], data["observations"], strict=True)])
        windows = (inc.gate.rejected, inc.gate.admitted + inc.gate.rejected) if inc.gate else (0, 0)
        ate = trajectory_metrics(poses[ok], data["gt"][ok], stamps).ate_rmse_m
        return {"ate_m": round(ate, 4), "constrained": round(inc.trajectory().slam_share, 4), "dropped": windows[0],
                "segments": windows[1], "fallback": False, "cpu_s": round(time.process_time() - start, 1)}
    fused = fuse(data["stamps"], data["odometry"], data["observations"], data["T_body_cam"], config,
                 data.get("revisits", ()) if revisits else ())
    ate = trajectory_metrics(fused.poses[ok], data["gt"][ok], stamps).ate_rmse_m
    gate = fused.gate
    return {"ate_m": round(ate, 4), "constrained": round(fused.slam_share, 4),
            "dropped": gate.dropped if gate else 0, "segments": len(gate.segments) if gate else fused.segments,
            "fallback": bool(gate.fallback) if gate else False, "cpu_s": round(time.process_time() - start, 1)}


TITLE = "Fusion tuning render: FusionConfig variants fused from the same SLAM rows"
COLUMNS = ["stream", "variant", "odometry ATE [m]", "fused ATE [m]", "x odometry", "constrained by SLAM",
           "segments dropped"]


def write_table(args: argparse.Namespace, variants: dict[str, FusionConfig], cells: list[dict[str, Any]]) -> Path:
    """The cells as one table of a results page (docs/results/*.json, rendered by render_results.py)."""
    from render_results import put_table  # experiments/render_results.py, next to this script

    defaults = FusionConfig()
    changed = {name: {f.name: getattr(c, f.name) for f in dataclasses.fields(c)
                      if getattr(c, f.name) != getattr(defaults, f.name)} for name, c in variants.items()}
    rows = [[c["stream"], c["variant"], f"{c['odometry_ate_m']:.3f}", f"{c['ate_m']:.3f}", f"{c['ratio']:.2f}",
             f"{100 * c['constrained']:.0f} %", f"{c['dropped']} of {c['segments']}"] for c in cells]
    summary = []
    for name in variants:
        mine = [c["ratio"] for c in cells if c["variant"] == name]
        summary.append(f"{name} ({', '.join(f'{k}={v}' for k, v in changed[name].items()) or 'the defaults'}): "
                       f"worst {max(mine):.2f} x odometry, mean {float(np.mean(mine)):.2f} x over {len(mine)} streams.")
    entry = {"title": args.title or TITLE, "command": args.command, "date": args.date, "machine": args.machine,
             "columns": [*COLUMNS[:-1], "live gate: windows kept out"] if getattr(args, "live", False) else COLUMNS,
             "rows": rows, "notes": [*(args.note or []), *summary]}
    return put_table(args.json, entry, "Fusion tuning")


def main() -> int:
    from render_results import add_table_arguments  # experiments/render_results.py, next to this script

    from mucaslam.fusion import trajectory_metrics

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("streams", nargs="+", type=Path)
    parser.add_argument("--variant", action="append", default=[], help="name:field=value,... (repeatable)")
    parser.add_argument("--json", type=Path, help="a results page (docs/results/*.json): the cells as one table")
    parser.add_argument("--title", default=None, help="the table's title (default: %(prog)s's)")
    parser.add_argument("--no-revisits", action="store_true", help="fuse without the drive's loop closures")
    parser.add_argument("--live", action="store_true",
                        help="fuse through the live (iSAM2) path and judge the poses it publishes; the table's "
                             "'segments dropped' column then counts the live gate's windows")
    add_table_arguments(parser, "python experiments/fusion_tune.py STREAM ... --variant ...")
    args = parser.parse_args()
    variants = dict([("defaults", FusionConfig()), *(parse_variant(v) for v in args.variant)])
    cells: list[dict[str, Any]] = []
    for stream in args.streams:
        data = load_stream(stream, revisits=not args.no_revisits and not args.live)
        ok = data["ok"]
        odo = trajectory_metrics(data["odometry"][ok], data["gt"][ok], data["stamps"][ok]).ate_rmse_m
        for name, config in variants.items():
            cell = {"stream": str(stream), "variant": name, "odometry_ate_m": round(odo, 4),
                    **fuse_and_judge(data, config, args.live)}
            cell["ratio"] = round(cell["ate_m"] / odo, 3)
            cells.append(cell)
            print(f"{stream}  {name:>14}: x{cell['ratio']:.2f} ({cell['ate_m']:.3f} / {odo:.3f} m), "
                  f"constrained {100 * cell['constrained']:.0f} %, dropped {cell['dropped']}/{cell['segments']}"
                  f"{', FALLBACK' if cell['fallback'] else ''}, {cell['cpu_s']} s", flush=True)
    print("\nworst ratio / mean constrained per variant:")
    for name in variants:
        mine = [c for c in cells if c["variant"] == name]
        constrained = 100 * np.mean([c["constrained"] for c in mine])
        print(f"  {name:>14}: worst x{max(c['ratio'] for c in mine):.2f}, mean x"
              f"{np.mean([c['ratio'] for c in mine]):.2f}, constrained {constrained:.0f} %")
    if args.json:
        write_table(args, variants, cells)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
