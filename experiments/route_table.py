"""The route benchmark: camera selection + ORB-SLAM3 + wheel-odometry fusion on long ``route`` drives.

One table per render (a 150 s ``mucaslam synth --preset route`` drive, seq1), every row fused with the render's own
wheel odometry and judged after ONE SE(3) alignment to ground truth::

    python experiments/route_table.py prepare data/route_s23 --out runs/route_s23
    python experiments/route_table.py run data/route_s23 --vocab data/route_s7/voc.txt --out runs/route_s23
    python experiments/route_table.py table runs/route_s23 runs/route_s31 --json docs/results/route.json \\
        --plot docs/img/route_top_view.png

``prepare`` writes two choices files into OUT: ``choices_default.parquet`` (``mucaslam select`` with the shipped
default selector) and ``choices_fast320.parquet`` (a FAST corner count at 320 px, the cheap baseline, argmax).
``run`` runs the rows into ``OUT/rep<r>/`` (repeats outermost, so an interrupted run keeps whole repeats, and a
finished stream is skipped on a rerun by its content stamp): the switched rows of the default selector
``--selected-repeats`` times, every other row ``--other-repeats`` times. The 6xSLAM row is composed from the six
fixed-camera runs of the same repeat: it is the same six independent ORB-SLAM3 instances, each fed its own camera's
every frame, fused together (and its SLAM CPU is their sum). ``table`` writes one table per OUT into the results
JSON. ``refuse OUT...`` fuses every finished stream again with the current FusionConfig defaults from its saved SLAM
rows (no ORB-SLAM3 rerun) and composes each 6xSLAM row again.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fusion_table import mean_spread, refuse_stream  # experiments/fusion_table.py, next to this script

from mucaslam.fusion import FusionConfig
from mucaslam.select.policy import PolicyConfig, PolicyKind
from mucaslam.slam.config import SlamConfig

# smooth switching: a camera must beat the current one by 0.5 score units for 10 frame sets; stay 2 s after a switch
HYSTERESIS = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=0.5, confirm_frames=10, min_dwell=40)
CAMERAS = tuple(f"cam{i}" for i in range(6))
TITLE = "Route benchmark: {name}, one SE(3) alignment of the whole fused trajectory"
COLUMNS = ["row", "runs", "ATE [m] (SE(3))", "x odometry", "RPE 1 m [m]", "RPE 10 s [m]", "constrained by SLAM",
           "SLAM tracked", "scale segments", "SLAM CPU [s]"]


@dataclasses.dataclass(frozen=True)
class Row:
    """One benchmark row: its name, folder under ``rep<r>/``, SLAM config, policy and repeats."""

    name: str
    folder: str
    config: SlamConfig
    policy: PolicyConfig
    repeats: int


def rows(base: SlamConfig, out: Path, selected_repeats: int, other_repeats: int, selector: str = "default"
         ) -> list[Row]:
    """The rows that run ORB-SLAM3 (6xSLAM is composed from the fixed cameras), the switched ones first.

    ``selector`` names the choices file ``choices_<selector>.parquet`` (``prepare --selector``) and the folder of
    the selector's rows; every other row is the same whatever the selector."""
    sel = dataclasses.replace(base, stream="selected", choices=out / f"choices_{selector}.parquet", rescore=True)
    fast = dataclasses.replace(base, stream="selected", choices=out / "choices_fast320.parquet")
    oracle = dataclasses.replace(base, stream="oracle", oracle_log=True)
    return [
        Row("default selector, hysteresis + odometry", selector, sel, HYSTERESIS, selected_repeats),
        Row("default selector, hysteresis, 1 standby + odometry", selector, dataclasses.replace(sel, standby=1),
            HYSTERESIS, selected_repeats),
        Row("FAST-320 argmax + odometry", "fast320", fast, PolicyConfig(), other_repeats),
        Row("label oracle, hysteresis + odometry", "oracle", oracle, HYSTERESIS, other_repeats),
        *(Row(f"{cam} + odometry", "fixed", dataclasses.replace(base, stream=cam), PolicyConfig(), other_repeats)
          for cam in CAMERAS),
    ]


def cmd_prepare(args: argparse.Namespace) -> int:
    """The default selector's and FAST-320's choices files for the render."""
    from mucaslam.select.stage import SelectConfig
    from mucaslam.select.stage import run as select

    args.out.mkdir(parents=True, exist_ok=True)
    select(SelectConfig(dataset=args.data, out=args.out / f"choices_{args.selector}.parquet", stream=False,
                        sequences=(args.sequence,)))
    write_fast_choices(args.data, args.sequence, args.out / "choices_fast320.parquet")
    return 0


def selector_name(out: Path, selector: str) -> str:
    """How the table names a selector: the shipped model's measurement version, from its choices file."""
    from mucaslam.core.choices import read_metadata

    path = out / f"choices_{selector}.parquet"
    if not path.is_file():
        return f"selector {selector!r}"
    model = read_metadata(path).get("model", {})
    sidecar = model.get("sidecar", {})
    version = sidecar.get("input", {}).get("version")
    temporal = "temporal" if sidecar.get("input", {}).get("temporal") else "single-frame"
    return f"{model.get('preset', 'selector')} v{version} ({temporal})" if version else str(model.get("path", selector))


def write_fast_choices(data: Path, sequence: str, path: Path) -> Path:
    """A choices file whose score is the FAST corner count at 320 px (the cheap baseline) and whose choice is argmax."""
    import numpy as np

    from mucaslam.core.choices import write_choices
    from mucaslam.core.progress import progress_bar
    from mucaslam.nets.cheap_scores import fast_count
    from mucaslam.sources.folder import open_folder

    if path.is_file():
        return path
    seq = open_folder(data).sequences[sequence]
    cameras = list(seq.rig.names)
    cols: dict[str, list[Any]] = {c: [] for c in ("sequence", "timestamp_ns", "index", "camera", "present", "score",
                                                  "probability", "chosen", "rank")}
    for fs in progress_bar(list(seq.framesets()), desc="FAST-320", unit="set"):
        scores = np.array([fast_count(fs.frames[c].load(), 320, border=16) if fs.frames.get(c) is not None
                           else np.nan for c in cameras])
        order = np.argsort(-np.nan_to_num(scores, nan=-1.0))
        rank = np.empty(len(cameras), dtype=int)
        rank[order] = np.arange(1, len(cameras) + 1)
        for j, cam in enumerate(cameras):
            present = bool(np.isfinite(scores[j]))
            cols["sequence"].append(sequence)
            cols["timestamp_ns"].append(fs.timestamp_ns)
            cols["index"].append(fs.index)
            cols["camera"].append(cam)
            cols["present"].append(present)
            cols["score"].append(float(scores[j]))
            cols["probability"].append(None)
            cols["chosen"].append(present and j == int(order[0]))
            cols["rank"].append(int(rank[j]) if present else 0)
    meta = {"config": {"dataset": str(data), "sequences": [sequence]}, "policy": {"name": "argmax"},
            "model": {"name": "fast-320", "what": "FAST corner count at 320 px width, threshold 20, border 16"}}
    return write_choices(cols, meta, path)


def cmd_run(args: argparse.Namespace) -> int:
    from mucaslam.slam.runs import run_stream
    from mucaslam.sources.folder import open_folder

    dataset = open_folder(args.data)
    base = SlamConfig(sequence=args.sequence, vocab=args.vocab, pace_ms=args.pace_ms, max_frames=args.max_frames)
    plan = [row for row in rows(base, args.out, args.selected_repeats, args.other_repeats, args.selector)
            if not args.only or any(o in row.name for o in args.only)]
    # 6xSLAM is composed by the run that ran the fixed cameras (two runs side by side never write it both)
    compose = any(row.folder == "fixed" for row in plan)
    for r in range(max((row.repeats for row in plan), default=0)):
        for row in plan:
            if r < row.repeats:
                print(f"repeat {r}: {row.name}", flush=True)
                run_stream(row.config, dataset, args.out / f"rep{r}" / row.folder, row.policy, FusionConfig())
        if compose:
            compose_all(args.out / f"rep{r}")
    return 0


def cmd_refuse(args: argparse.Namespace) -> int:
    """Every finished stream of every OUT fused again (``--jobs`` at once), then each repeat's 6xSLAM composed."""
    from concurrent.futures import ProcessPoolExecutor

    from mucaslam.slam.summary import SUMMARY_NAME

    streams = [p.parent for out in args.outs for p in sorted(out.glob(f"rep*/*/*/{SUMMARY_NAME}"))
               if (p.parent / "slam_rows.csv").is_file() and p.parent.parent.name != "all"]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for line in pool.map(refuse_stream, streams, [args.force] * len(streams)):
            print(line, flush=True)
    for rep in sorted(r for out in args.outs for r in out.glob("rep*")):
        if compose_all(rep) is not None:
            print(f"{rep}/all: composed again", flush=True)
    return 0


def compose_all(rep: Path) -> Path | None:
    """``rep/all/summary.json``: the six fixed-camera runs of this repeat fused together (6xSLAM + odometry)."""
    from mucaslam.core.odometry import read_odometry_file
    from mucaslam.core.poses import read_tum
    from mucaslam.core.rig import load_rig
    from mucaslam.slam.fusion_run import fuse_stream, read_rows, revisits_from_json
    from mucaslam.slam.summary import read_summary, summary_path, write_summary

    runs = {cam: rep / "fixed" / cam for cam in CAMERAS}
    if not all(summary_path(d).is_file() and (d / "slam_rows.csv").is_file() for d in runs.values()):
        return None
    summaries = {cam: read_summary(summary_path(d)) for cam, d in runs.items()}
    first = summaries[CAMERAS[0]]
    dataset = Path(first["config"]["dataset"])
    sequence = first["config"]["sequence"]
    streams = {cam: read_rows(d / "slam_rows.csv")["stream"] for cam, d in runs.items()}
    odometry = read_odometry_file(Path(first["fusion"]["odometry"]))
    rig = load_rig(dataset / "rig.yaml")
    gt = read_tum(dataset / sequence / "groundtruth_body.txt")
    out = rep / "all"
    out.mkdir(parents=True, exist_ok=True)
    T_body_cam = {c.name: c.pose for c in rig.cameras}
    # the revisits depend on the drive, not on the stream: those the fixed runs found (none where they predate them)
    revisits = revisits_from_json(first["fusion"])
    fusion = fuse_stream(streams, odometry, T_body_cam, gt, FusionConfig(), out, "all", revisits=revisits)
    tracked = [[r.result.tracked for r in rows] for rows in streams.values()]
    any_tracked = [any(col) for col in zip(*tracked, strict=True)]
    summary = {
        "label": "all", "composed_from": [str(d) for d in runs.values()], "frames": len(any_tracked),
        "streams": {cam: s["streams"]["stream"] for cam, s in summaries.items()},
        "slam_cpu_s": round(sum(float(s.get("slam_cpu_s", 0.0)) for s in summaries.values()), 2),
        "any_camera_coverage": sum(any_tracked) / len(any_tracked), "fusion": fusion,
    }
    return write_summary(summary_path(out), summary)


# row name -> (folder, stream label) under rep<r>/
LABELS = {
    "default selector, hysteresis + odometry": ("default", "selected-hysteresis"),
    "default selector, hysteresis, 1 standby + odometry": ("default", "selected-hysteresis-standby1"),
    "FAST-320 argmax + odometry": ("fast320", "selected"),
    "label oracle, hysteresis + odometry": ("oracle", "oracle-hysteresis-log"),
    **{f"{cam} + odometry": ("fixed", cam) for cam in CAMERAS},
    "6xSLAM (all six cameras) + odometry": (".", "all"),
}


def collect(out: Path, selectors: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Stream summaries by row name, one per repeat that finished; each selector's rows (default: every
    ``choices_<selector>.parquet`` in OUT but FAST-320's) are named by its model (:func:`selector_name`)."""
    from mucaslam.slam.summary import SUMMARY_NAME, read_summary

    if selectors is None:
        selectors = sorted(p.stem.removeprefix("choices_") for p in out.glob("choices_*.parquet")
                           if p.stem != "choices_fast320")
    found: dict[str, list[dict[str, Any]]] = {}
    for name, (folder, label) in LABELS.items():
        variants = [(name, folder)]
        if folder == "default":
            variants = [(name.replace("default selector", selector_name(out, sel)), sel) for sel in selectors]
        for row_name, row_folder in variants:
            for path in sorted(out.glob(f"rep*/{row_folder}/{label}/{SUMMARY_NAME}")):
                summary = read_summary(path)
                if summary.get("fusion", {}).get("fused"):
                    summary["_dir"] = str(path.parent)
                    found.setdefault(row_name, []).append(summary)
    return found


REVISITS_ROW = "odometry + revisits (no SLAM)"


def odometry_with_revisits(run: dict[str, Any]) -> dict[str, Any] | None:
    """Metrics of odometry fused with the drive's revisits alone (no SLAM factor), from one run's summary: its
    revisits, odometry and ground truth. None when the run has no revisits (fused before they existed)."""
    from mucaslam.core.config import to_jsonable
    from mucaslam.core.odometry import read_odometry_file
    from mucaslam.core.poses import read_tum
    from mucaslam.core.rig import load_rig
    from mucaslam.fusion import fuse, trajectory_metrics
    from mucaslam.slam.evaluation import ground_truth_at
    from mucaslam.slam.fusion_run import odometry_at_frames, revisits_from_json

    fusion = run["fusion"]
    if "revisits" not in fusion:
        return None
    config = run.get("config") or {}
    dataset, sequence = Path(config["dataset"]), config["sequence"]
    stamps, _ = read_tum(Path(run["_dir"]) / "trajectory_body.txt")
    odom = odometry_at_frames(read_odometry_file(Path(fusion["odometry"])), stamps)
    revisits = revisits_from_json(fusion)
    rig = load_rig(dataset / "rig.yaml")
    fused = fuse(stamps, odom, [[] for _ in stamps], {c.name: c.pose for c in rig.cameras}, FusionConfig(), revisits)
    gt, ok = ground_truth_at(*read_tum(dataset / sequence / "groundtruth_body.txt"), stamps)
    return dict(to_jsonable(trajectory_metrics(fused.poses[ok], gt[ok], stamps[ok])), revisits=fused.revisits)


def table_rows(found: dict[str, list[dict[str, Any]]]) -> tuple[list[list[str]], dict[str, list[float]]]:
    """Rendered rows and the fused ATE of every repeat per row name (``odometry alone`` too)."""
    def pick(runs: list[dict[str, Any]], get: Callable[[dict[str, Any]], Any]) -> list[float]:
        return [float(v) for v in (get(r) for r in runs) if v is not None]

    odo = next(iter(found.values()))[0]["fusion"]["odometry_alone"]
    table = [["odometry alone", "deterministic", f"{odo['ate_rmse_m']:.3f}", "1.00", f"{odo['rpe_1m_rmse_m']:.3f}",
              mean_spread(pick([odo], lambda m: m.get("rpe_10s_rmse_m")), ".3f"), "0 %", "—", "—", "0"]]
    ates = {"odometry alone": [float(odo["ate_rmse_m"])]}
    first = next((r for runs in found.values() for r in runs if r.get("config")), None)
    with_revisits = odometry_with_revisits(first) if first is not None else None
    if with_revisits is not None:
        alone = float(with_revisits["ate_rmse_m"])
        table.append([f"{REVISITS_ROW}, {with_revisits['revisits']} revisits", "deterministic", f"{alone:.3f}",
                      f"{alone / float(odo['ate_rmse_m']):.2f}", f"{with_revisits['rpe_1m_rmse_m']:.3f}",
                      mean_spread(pick([with_revisits], lambda m: m.get("rpe_10s_rmse_m")), ".3f"), "0 %", "—", "—",
                      "0"])
        ates[REVISITS_ROW] = [alone]
    for name in found:
        runs = found[name]
        ate = pick(runs, lambda r: r["fusion"]["fused"]["ate_rmse_m"])
        ates[name] = ate
        if name.startswith("6xSLAM"):
            tracked = pick(runs, lambda r: r.get("any_camera_coverage"))
        else:
            tracked = pick(runs, lambda r: r["streams"]["stream"]["coverage"])
        table.append([
            name, str(len(runs)), mean_spread(ate, ".3f"), f"{statistics.fmean(ate) / float(odo['ate_rmse_m']):.2f}",
            mean_spread(pick(runs, lambda r: r["fusion"]["fused"]["rpe_1m_rmse_m"]), ".3f"),
            mean_spread(pick(runs, lambda r: r["fusion"]["fused"].get("rpe_10s_rmse_m")), ".3f"),
            mean_spread([100 * v for v in pick(runs, lambda r: r["fusion"]["slam_constrained"])], ".1f") + " %",
            mean_spread([100 * v for v in tracked], ".1f") + " %" + (" (any camera)" if name.startswith("6x") else ""),
            mean_spread(pick(runs, lambda r: r["fusion"]["segments"]), ".1f"),
            mean_spread(pick(runs, lambda r: r.get("slam_cpu_s")), ".0f"),
        ])
    return table, ates


def is_selected(name: str) -> bool:
    """A row of a selector (the shipped default or another model), not of the oracle or a baseline."""
    return "hysteresis" in name and not name.startswith("label oracle")


def goal_notes(found: dict[str, list[dict[str, Any]]], ates: dict[str, list[float]]) -> list[str]:
    """The issue's goals checked on one render's rows (means over repeats; 'every repeat' where it says so)."""
    def mean(name: str) -> float | None:
        return statistics.fmean(ates[name]) if ates.get(name) else None

    def cpu(name: str) -> float | None:
        values = [float(r["slam_cpu_s"]) for r in found.get(name, []) if r.get("slam_cpu_s") is not None]
        return statistics.fmean(values) if values else None

    def verdict(ok: bool) -> str:
        return "**met**" if ok else "**not met**"

    odo = ates["odometry alone"][0]
    revisits_only = ates.get(REVISITS_ROW, [None])[0]
    fixed = {n: float(statistics.fmean(ates[n])) for n in LABELS if n.startswith("cam") and ates.get(n)}
    best_fixed = min(fixed, key=lambda n: fixed[n]) if fixed else None
    six = mean("6xSLAM (all six cameras) + odometry")
    notes = []
    for name in [n for n in found if is_selected(n)]:
        m = mean(name)
        if m is None:
            continue
        parts = [f"{name}: ATE {m:.3f} m = {m / odo:.2f} x odometry alone (goal <= 0.5: {verdict(m <= 0.5 * odo)})"]
        if best_fixed is not None:
            bf = fixed[best_fixed]
            parts.append(f"{m / bf:.2f} x the best fixed camera, {best_fixed.split()[0]} {bf:.3f} m "
                         f"(goal <= 0.8: {verdict(m <= 0.8 * bf)})")
        if six is not None:
            c_sel, c_six = cpu(name), cpu("6xSLAM (all six cameras) + odometry")
            share = f", at {c_sel / c_six:.2f} of its SLAM CPU" if c_sel and c_six else ""
            parts.append(f"{m / six:.2f} x 6xSLAM{share} (goal <= 1.1 at <= 1/3: "
                         f"{verdict(m <= 1.1 * six and bool(c_sel and c_six and c_sel <= c_six / 3))})")
        if revisits_only is not None:
            parts.append(f"{m / revisits_only:.2f} x odometry + revisits without SLAM ({revisits_only:.3f} m)")
        constrained = [float(r["fusion"]["slam_constrained"]) for r in found[name]]
        parts.append(f"constrained by SLAM {100 * statistics.fmean(constrained):.1f} % "
                     f"(goal >= 90 %: {verdict(min(constrained) >= 0.9)})")
        notes.append("; ".join(parts) + ".")
    worst = max((a / odo, n) for n, values in ates.items() if n not in ("odometry alone", REVISITS_ROW)
                for a in values)
    notes.append(f"Never worse than odometry (every repeat of every row <= 1.05 x odometry alone): "
                 f"{verdict(worst[0] <= 1.05)}; the worst repeat is {worst[1]} at {worst[0]:.2f} x.")
    tracked = {n.split()[0]: 100 * statistics.fmean(float(r["streams"]["stream"]["coverage"]) for r in found[n])
               for n in LABELS if n.startswith("cam") and n in found}
    if tracked:
        notes.append("Fixed cameras, share of frame sets ORB-SLAM3 tracks: " + ", ".join(
            f"{c} {v:.0f} %" for c, v in tracked.items()) + f" (design: every one < 60 %: "
            f"{verdict(max(tracked.values()) < 60)}).")
    return notes


def cmd_table(args: argparse.Namespace) -> int:
    from render_results import copy_image, put_table  # experiments/render_results.py, next to this script

    for out in args.outs:
        found = collect(out, args.selectors or None)
        if not found:
            raise SystemExit(f"no fused stream summaries under {out}/rep*/")
        table, ates = table_rows(found)
        for r in table:
            print(" | ".join(r))
        entry: dict[str, Any] = {"title": TITLE.format(name=out.name), "command": args.command, "date": args.date,
                                 "machine": args.machine, "columns": COLUMNS, "rows": table,
                                 "notes": [*(args.note or []), *goal_notes(found, ates)]}
        standby = [n for n in found if is_selected(n) and "standby" in n]
        if args.plot is not None and standby:
            runs = sorted(found[standby[0]], key=lambda r: r["fusion"]["fused"]["ate_rmse_m"])
            src = Path(runs[len(runs) // 2]["_dir"]) / "trajectory_fused.png"  # the median repeat
            plot = args.plot.with_name(f"{args.plot.stem}_{out.name}{args.plot.suffix}")
            images = copy_image(src, plot, f"{out.name}: {standby[0]}, median repeat: fused, odometry alone and "
                                           "ground truth, top view")
            if images:
                entry["images"] = images
        put_table(args.json, entry, "Route benchmark")
    return 0


def main() -> int:
    from render_results import add_table_arguments  # experiments/render_results.py, next to this script

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command_name", required=True)
    p = sub.add_parser("prepare", help="choices of the default selector and of FAST-320")
    p.add_argument("data", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--sequence", default="seq1")
    p.add_argument("--selector", default="default", help="name of the shipped selector's choices file and rows")
    p.set_defaults(func=cmd_prepare)
    r = sub.add_parser("run", help="run every row, repeated")
    r.add_argument("data", type=Path)
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--vocab", type=Path, required=True)
    r.add_argument("--sequence", default="seq1")
    r.add_argument("--selected-repeats", type=int, default=3)
    r.add_argument("--other-repeats", type=int, default=1)
    r.add_argument("--pace-ms", type=float, default=40.0)
    r.add_argument("--max-frames", type=int, default=None)
    r.add_argument("--only", nargs="*", default=[], help="run only rows whose name contains one of these")
    r.add_argument("--selector", default="default", help="the selector's rows read choices_<SELECTOR>.parquet")
    r.set_defaults(func=cmd_run)
    f = sub.add_parser("refuse", help="fuse every finished stream again with the current FusionConfig defaults")
    f.add_argument("outs", nargs="+", type=Path)
    f.add_argument("--jobs", type=int, default=2, help="streams fused at once")
    f.add_argument("--force", action="store_true", help="fuse again even streams fused with the same config")
    f.set_defaults(func=cmd_refuse)
    t = sub.add_parser("table", help="write one table per OUT into the results JSON")
    t.add_argument("outs", nargs="+", type=Path)
    t.add_argument("--json", type=Path, required=True)
    t.add_argument("--plot", type=Path, default=None, help="PATH.png: copies PATH_<out>.png per OUT")
    t.add_argument("--selectors", nargs="*", default=[], help="selector names, the main one first (default: all)")
    add_table_arguments(t, "python experiments/route_table.py run ...")
    t.set_defaults(func=cmd_table)
    args = parser.parse_args()
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
