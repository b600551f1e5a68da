#!/usr/bin/env python
"""Coverage table (and one tracking plot) over the streams of ``mucaslam slam`` output folders.

    python experiments/slam_table.py runs/slam2/seq1 [more dirs] --dataset data/paper2 --sequence seq1 \
        [--plot docs/img/x.png] [--streams oracle all:cam0 ...]

Columns as in ``comparison.md`` plus **cov@0.3m**: the share of frame sets whose stream pose is tracked
*and* within 0.3 m of the ground truth after the per-map-segment Sim(3) alignment of ``frames_*.csv``
(a monocular map on a blank wall can report ``OK`` while its pose drifts: coverage alone flatters it).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from mucaslam.core.poses import read_tum


def _gt_xyz(dataset: Path, sequence: str) -> dict[int, np.ndarray]:
    stamps, poses = read_tum(dataset / sequence / "groundtruth_body.txt")
    return {int(t): p[:3, 3] for t, p in zip(stamps, poses, strict=True)}


def _rows(dirs: list[Path], gt: dict[int, np.ndarray], tol: float) -> list[tuple[str, dict[str, object], np.ndarray]]:
    out = []
    for d in dirs:
        summary = json.loads((d / "summary.json").read_text())
        for label, run in summary["runs"].items():
            accurate = []
            for key, m in run["streams"].items():
                name = label if key == "stream" else f"{label}:{key}"
                csv = d / label / f"frames_{'stream' if key == 'stream' else key}.csv"
                df = pd.read_csv(csv)
                ok = df["state"].isin(["OK", "OK_KLT"]).to_numpy()
                err = np.full(len(df), np.inf)
                for k, (t, x, y, z) in enumerate(zip(df["timestamp_ns"], df["x"], df["y"], df["z"], strict=True)):
                    if int(t) in gt and np.isfinite(x):
                        err[k] = float(np.linalg.norm(np.array([x, y, z]) - gt[int(t)]))
                accurate.append(ok & (err < tol))
                out.append((name, {**m, "cov_tol": float(np.mean(accurate[-1]))}, ok))
            if "any_camera_coverage" in run:
                any_ok = np.any(accurate, axis=0)
                out.append((f"{label}:any", {"coverage": run["any_camera_coverage"], "cov_tol": float(any_ok.mean())},
                            np.array([])))
    return out


def _fmt(v: object, pct: bool = False, digits: int = 3) -> str:
    if v is None:
        return "—"
    if pct:
        return f"{100 * float(v):.1f}%"  # type: ignore[arg-type]
    return f"{float(v):.{digits}f}" if isinstance(v, float) else str(v)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", type=Path, nargs="+")
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--sequence", default="seq1")
    ap.add_argument("--tol", type=float, default=0.3)
    ap.add_argument("--streams", nargs="*", default=None, help="rows to keep, in this order")
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = _rows(args.dirs, _gt_xyz(args.dataset, args.sequence), args.tol)
    if args.streams:
        by = {n: (n, m, ok) for n, m, ok in rows}
        rows = [by[s] for s in args.streams if s in by]
    head = ["stream", "coverage", f"cov@{args.tol:g}m", "lost", "maps", "switches", "ATE [m]", "ATE frames",
            "ms/frame"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, m, _ in rows:
        if "frames" not in m:
            cells = f"| {name} | {_fmt(m['coverage'], True)} | {_fmt(m.get('cov_tol'), True)} |"
            print(cells + " — |" * (len(head) - 3))
            continue
        print(f"| {name} | {_fmt(m['coverage'], True)} | {_fmt(m['cov_tol'], True)} | {m['lost_events']} | "
              f"{m['new_maps']} | {m['switches']} | {_fmt(m['ate_rmse_m'])} | {m['ate_frames']} | "
              f"{_fmt(m['median_ms'], digits=1)} |")
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        shown = [(n, ok) for n, _, ok in rows if len(ok)]
        fig, ax = plt.subplots(figsize=(9, 0.32 * len(shown) + 1.2))
        for y, (_name, ok) in enumerate(shown):
            ax.fill_between(np.arange(len(ok)) / 20.0, y - 0.4, y + 0.4, where=ok, step="mid", color="tab:green",
                            linewidth=0)
        ax.set_yticks(range(len(shown)), [n for n, _ in shown], fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel("time [s] (green: tracking OK)")
        ax.set_title(f"{args.dataset.name} {args.sequence}: tracking per stream")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=90)
        print(f"plot -> {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
