"""Odometry + SLAM fusion benchmark: every stream fused with the wheel odometry, repeated, mean and spread.

Usage::

    python experiments/fusion_table.py run DATA --vocab DATA/voc.txt --choices DATA/choices.parquet \\
        --odometry DATA/seq1/odometry.txt --out runs/fusion --repeats 3
    python experiments/fusion_table.py table runs/fusion --json docs/results/fusion.json \\
        --plot docs/img/fusion_top_view.png

``refuse`` fuses every finished stream again from its saved SLAM rows with the current fusion defaults
(no ORB-SLAM3 rerun). ``run`` runs the rows one after another into ``OUT/rep<r>/`` (repeats outermost,
so an interrupted run still has whole repeats; a finished stream is skipped on a rerun). ``table`` reads every
``OUT/rep*/<label>/summary.json`` and writes the table (mean ± standard deviation, and min–max, over the
repeats) into the results JSON, replacing the table of the same title, and copies the top-view plot of
the selected stream's best repeat.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mucaslam.fusion import FusionConfig
from mucaslam.select.policy import PolicyConfig, PolicyKind
from mucaslam.slam.config import SlamConfig
from mucaslam.slam.runs import run_stream

HYSTERESIS = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=0.5, confirm_frames=10, min_dwell=40)
TITLE = "Odometry + ORB-SLAM3 fusion, one SE(3) alignment of the whole run"


def rows(base: SlamConfig, choices: Path | None) -> list[tuple[str, SlamConfig, PolicyConfig]]:
    """``(row name, config, policy)`` of every benchmark row, the switched streams first."""
    out = []
    if choices is not None:
        sel = dataclasses.replace(base, stream="selected", choices=choices, rescore=True)
        out.append(("selected hysteresis, 1 standby + odometry", dataclasses.replace(sel, standby=1), HYSTERESIS))
        out.append(("selected hysteresis + odometry", sel, HYSTERESIS))
    out.append(("oracle hysteresis + odometry", dataclasses.replace(base, stream="oracle", oracle_log=True),
                HYSTERESIS))
    out += [(f"cam{i} + odometry", dataclasses.replace(base, stream=f"cam{i}"), PolicyConfig()) for i in range(6)]
    out.append(("6xSLAM (all) + odometry", dataclasses.replace(base, stream="all"), PolicyConfig()))
    return out


def cmd_run(args: argparse.Namespace) -> int:
    from mucaslam.sources.folder import open_folder

    dataset = open_folder(args.data)
    if args.odometry is not None:
        from mucaslam.sources.odometry import attach_odometry

        attach_odometry(dataset, args.odometry)
    base = SlamConfig(sequence=args.sequence, vocab=args.vocab, pace_ms=args.pace_ms, max_frames=args.max_frames)
    for r in range(args.repeats):
        for name, config, policy in rows(base, args.choices):
            if args.only and not any(o in name for o in args.only):
                continue
            print(f"repeat {r}: {name}", flush=True)
            run_stream(config, dataset, args.out / f"rep{r}", policy, FusionConfig())
    return 0


def refuse_stream(stream_dir: Path, force: bool = False) -> str:
    """Fuse one finished stream again with the current FusionConfig defaults (its SLAM rows are kept); ``force``:
    even when it was fused with the same config (the fusion's code changed)."""
    from mucaslam.core.config import to_jsonable
    from mucaslam.slam.fusion_run import refuse
    from mucaslam.slam.summary import read_summary, summary_path, write_summary

    config = FusionConfig()
    summary = read_summary(summary_path(stream_dir))
    fused_before = summary.get("fusion", {})
    if not force and fused_before.get("config") == to_jsonable(config) and "revisits" in fused_before \
            and summary["config"]["slam"].get("revisits", False):
        # the SLAM rows of a finished stream never change: the same fusion config gives the same fusion
        return f"{stream_dir}: up to date (fused with the current FusionConfig)"
    summary["fusion"] = refuse(stream_dir, config)
    summary["config"]["fusion"]["config"] = to_jsonable(config)
    summary["config"]["slam"]["revisits"] = True  # refuse() closes the loops at the revisits
    write_summary(summary_path(stream_dir), summary)
    return f"{stream_dir}: fused ATE {summary['fusion']['fused']['ate_rmse_m']:.3f} m"


def cmd_refuse(args: argparse.Namespace) -> int:
    """Fuse every finished stream again with the current FusionConfig defaults (the SLAM rows are kept)."""
    from mucaslam.slam.summary import SUMMARY_NAME, read_summary

    for path in sorted(args.out.glob(f"rep*/*/{SUMMARY_NAME}")):
        if "fusion" in read_summary(path) and (path.parent / "slam_rows.csv").exists():
            print(refuse_stream(path.parent), flush=True)
    return 0


def mean_spread(values: list[float], spec: str) -> str:
    """``mean ± sd (min–max)`` of repeated runs in ``spec`` format; one value as it is; none as a dash."""
    if not values:
        return "—"
    if len(values) == 1:
        return format(values[0], spec)
    mean, sd = statistics.fmean(values), statistics.stdev(values)
    return f"{mean:{spec}} ± {sd:{spec}} ({min(values):{spec}}–{max(values):{spec}})"


def _collect(out: Path) -> dict[str, list[dict[str, Any]]]:
    """Stream summaries by label, one per repeat."""
    found: dict[str, list[dict[str, Any]]] = {}
    from mucaslam.slam.summary import SUMMARY_NAME, read_summary

    for path in sorted(out.glob(f"rep*/*/{SUMMARY_NAME}")):
        summary = read_summary(path)
        if "fusion" in summary:
            summary["_dir"] = str(path.parent)
            found.setdefault(summary["label"], []).append(summary)
    return found


LABELS = {f"cam{i}": f"cam{i} + odometry" for i in range(6)} | {
    "all": "6xSLAM (all) + odometry",
    "oracle-hysteresis-log": "oracle hysteresis + odometry",
    "selected-hysteresis": "selected hysteresis + odometry",
    "selected-hysteresis-standby1": "selected hysteresis, 1 standby + odometry",
}
COLUMNS = ["row", "runs", "ATE [m] (SE(3))", "RPE 1 m [m]", "RPE 5 s [m]", "constrained by SLAM", "SLAM coverage",
           "scale breaks", "diagnostic: per-segment Sim(3) ATE [m]"]


def table_rows(found: dict[str, list[dict[str, Any]]]) -> tuple[list[list[str]], dict[str, float]]:
    """Rendered rows and the mean fused ATE per row name."""
    def pick(runs: list[dict[str, Any]], get: Callable[[dict[str, Any]], Any]) -> list[float]:
        return [float(v) for v in (get(r) for r in runs) if v is not None]

    any_runs = next(iter(found.values()))
    odo = any_runs[0]["fusion"]["odometry_alone"]
    table = [["odometry alone", "deterministic", f"{odo['ate_rmse_m']:.3f}", f"{odo['rpe_1m_rmse_m']:.3f}",
              f"{odo['rpe_5s_rmse_m']:.3f}", "0 %", "—", "—", "—"]]
    means = {"odometry alone": float(odo["ate_rmse_m"])}
    for label, name in LABELS.items():
        runs = found.get(label)
        if not runs:
            continue
        ate = pick(runs, lambda r: r["fusion"]["fused"]["ate_rmse_m"])
        means[name] = statistics.fmean(ate)
        streams = [s for r in runs for s in r["streams"].values()]
        per_segment = [float(s["ate_rmse_m"]) for s in streams if s["ate_rmse_m"] is not None]
        if label == "all":
            coverage = pick(runs, lambda r: r.get("any_camera_coverage"))
        else:
            coverage = pick(runs, lambda r: r["streams"]["stream"]["coverage"])
        table.append([
            name,
            str(len(runs)),
            mean_spread(ate, ".3f"),
            mean_spread(pick(runs, lambda r: r["fusion"]["fused"]["rpe_1m_rmse_m"]), ".3f"),
            mean_spread(pick(runs, lambda r: r["fusion"]["fused"]["rpe_5s_rmse_m"]), ".3f"),
            mean_spread([100 * v for v in pick(runs, lambda r: r["fusion"]["slam_constrained"])], ".1f") + " %",
            mean_spread([100 * v for v in coverage], ".1f") + " %" + (" (any camera)" if label == "all" else ""),
            mean_spread(pick(runs, lambda r: r["fusion"]["scale_breaks"]), ".1f"),
            mean_spread(per_segment, ".3f"),
        ])
    return table, means


def cmd_table(args: argparse.Namespace) -> int:
    from render_results import copy_image, put_table  # experiments/render_results.py, next to this script

    found = _collect(args.out)
    if not found:
        raise SystemExit(f"no fused stream summaries under {args.out}/rep*/")
    table, means = table_rows(found)
    for r in table:
        print(" | ".join(r))
    entry: dict[str, Any] = {"title": args.title or TITLE, "command": args.command, "date": args.date,
                             "machine": args.machine, "columns": COLUMNS, "rows": table, "notes": args.note or []}
    if args.plot is not None:
        label = "selected-hysteresis-standby1" if "selected-hysteresis-standby1" in found else next(iter(found))
        runs = sorted(found[label], key=lambda r: r["fusion"]["fused"]["ate_rmse_m"])
        src = Path(runs[len(runs) // 2]["_dir"]) / "trajectory_fused.png"  # the median repeat
        images = copy_image(src, args.plot, f"{LABELS.get(label, label)}, median repeat: fused, odometry alone and "
                                            "ground truth, top view, one SE(3) alignment each")
        if images:
            entry["images"] = images
    put_table(args.json, entry, "Odometry + SLAM fusion")
    print(json.dumps({k: round(v, 3) for k, v in means.items()}, indent=1))
    return 0


def main() -> int:
    from render_results import add_table_arguments  # experiments/render_results.py, next to this script

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command_name", required=True)
    p = sub.add_parser("run", help="run every row, repeated")
    p.add_argument("data", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--vocab", type=Path, required=True)
    p.add_argument("--odometry", type=Path, default=None, help="TUM odometry (default: the sequence's own)")
    p.add_argument("--choices", type=Path, default=None)
    p.add_argument("--sequence", default="seq1")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--pace-ms", type=float, default=40.0)
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--only", nargs="*", default=[], help="run only rows whose name contains one of these")
    p.set_defaults(func=cmd_run)
    f = sub.add_parser("refuse", help="fuse the finished streams again with the current FusionConfig defaults")
    f.add_argument("out", type=Path)
    f.set_defaults(func=cmd_refuse)
    t = sub.add_parser("table", help="write the table into the results JSON")
    t.add_argument("out", type=Path)
    t.add_argument("--json", type=Path, required=True)
    t.add_argument("--plot", type=Path, default=None)
    t.add_argument("--title", default=None)
    add_table_arguments(t, "python experiments/fusion_table.py run ...", date="2026-01-01")
    t.set_defaults(func=cmd_table)
    args = parser.parse_args()
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
