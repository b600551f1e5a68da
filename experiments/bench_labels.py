"""Labelling throughput (frames/s) for 1 and 2 workers, both extractors, measured side by side in one run.

    .venv/bin/python experiments/bench_labels.py [DATASET] [--frames 120] [--json out.json]

Uses the same code path as ``mucaslam label`` (chunk plan -> worker pool -> per-chunk counting); only
the Parquet writing (milliseconds) is left out. Wall time includes starting the worker processes.
It also prints the mean counts per extractor, which is how docs/labels.md compares cv2.ORB with the
ORB-SLAM-style extractor. Goal: >= 40 frames/s on 2 cores with the OpenCV extractor.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mucaslam.core.threads import cpu_model
from mucaslam.labels import Extractor, LabelConfig, Matcher, extract
from mucaslam.labels.chunks import ChunkJob, map_local, open_source, plan_chunks

DEFAULT_DATA = Path(__file__).resolve().parents[1] / "data" / "demo"


def subset(jobs: list[ChunkJob], frames_per_stream: int) -> list[ChunkJob]:
    """The first ``frames_per_stream`` frames of every camera stream (whole chunks)."""
    return [j for j in jobs if j.start < frames_per_stream]


def measure(dataset: Path, config: LabelConfig, frames_per_stream: int) -> dict[str, float]:
    jobs = subset(plan_chunks(open_source(str(dataset), None), config), frames_per_stream)
    n_frames = sum(len(j.timestamps) for j in jobs)
    t0 = time.perf_counter()
    results = list(map_local(jobs, str(dataset), None, config))
    wall = time.perf_counter() - t0
    kp = np.concatenate([r.n_keypoints for r in results])
    matches = np.concatenate([r.n_matches for r in results])
    good = np.concatenate([r.n_good for r in results])
    lab = good >= 0
    cpu = sum(r.cpu_s for r in results)
    return {
        "frames": n_frames,
        "wall_s": wall,
        "frames_per_s": n_frames / wall,
        "cpu_s": cpu,
        "frames_per_cpu_s": n_frames / cpu,
        "mean_keypoints": float(kp[kp >= 0].mean()),
        "mean_matches": float(matches[lab].mean()),
        "mean_good": float(good[lab].mean()),
        "median_good": float(np.median(good[lab])),
    }


def spread(
    dataset: Path, extractors: Sequence[str], n_frames: int = 30, cell_px: int = 40
) -> dict[str, dict[str, float]]:
    """Per extractor: mean keypoints and the share of ``cell_px`` grid cells holding at least one."""
    ds = open_source(str(dataset), None)
    refs = []
    for seq in ds.sequences.values():
        for cam in ds.rig.names:
            refs += list(seq.frames(cam))[:: max(1, seq.frame_count(cam) // 3)][:3]
    refs = refs[:n_frames]
    out: dict[str, dict[str, float]] = {}
    for name in extractors:
        cfg = LabelConfig(extractor=Extractor(name))
        counts, coverage = [], []
        for ref in refs:
            img = ref.load()
            pts = extract(img, cfg).points
            h, w = img.shape[:2]
            cells = {(int(x) // cell_px, int(y) // cell_px) for x, y in pts}
            counts.append(len(pts))
            coverage.append(len(cells) / (-(-w // cell_px) * -(-h // cell_px)))
        out[name] = {"frames": len(refs), "mean_keypoints": float(np.mean(counts)),
                     "cell_coverage": float(np.mean(coverage))}
        print(f"{name:8s} spread over {len(refs)} frames: mean keypoints {np.mean(counts):6.1f}, "
              f"{100 * np.mean(coverage):.0f}% of {cell_px}px cells hold a keypoint", flush=True)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path, nargs="?", default=DEFAULT_DATA)
    parser.add_argument("--frames", type=int, default=120, help="frames per camera stream (default 120)")
    parser.add_argument("--extractors", nargs="*", default=["opencv", "orbslam"])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--spread-frames", type=int, default=30, help="frames of the keypoint-spread check")
    parser.add_argument("--compare-matchers", action="store_true",
                        help="also count with ratio 0.7 / 0.9 and cross-check (2 workers, opencv extractor)")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    rows = []
    for name in args.extractors:
        for workers in (1, 2):
            cfg = LabelConfig(extractor=Extractor(name), workers=workers, chunk_frames=20, progress=False)
            res = measure(args.dataset, cfg, args.frames)
            rows.append({"extractor": name, "workers": workers, **res})
            print(
                f"{name:8s} workers={workers}: {res['frames']:.0f} frames in {res['wall_s']:6.2f} s = "
                f"{res['frames_per_s']:6.1f} frames/s ({res['frames_per_cpu_s']:5.1f} per CPU-s) | mean keypoints "
                f"{res['mean_keypoints']:6.1f}, matches {res['mean_matches']:6.1f}, good {res['mean_good']:6.1f} "
                f"(median {res['median_good']:.0f})",
                flush=True,
            )
    for name in args.extractors:
        one = next(r for r in rows if r.get("extractor") == name and r.get("workers") == 1)
        two = next(r for r in rows if r.get("extractor") == name and r.get("workers") == 2)
        print(f"{name:8s} speed-up 2 vs 1 workers: {two['frames_per_s'] / one['frames_per_s']:.2f}x (wall); "
              f"CPU cost per frame {1e3 / one['frames_per_cpu_s']:.1f} ms -> {2 * one['frames_per_cpu_s']:.0f} "
              "frames/s on 2 idle cores")
    if args.compare_matchers:
        variants = {"ratio 0.7": {"ratio": 0.7}, "ratio 0.9": {"ratio": 0.9},
                    "crosscheck": {"matcher": Matcher.CROSSCHECK}, "ransac 1px": {"ransac_px": 1.0}}
        for label, fields in variants.items():
            cfg = LabelConfig(workers=2, chunk_frames=20, progress=False, **fields)  # type: ignore[arg-type]
            res = measure(args.dataset, cfg, args.frames)
            rows.append({"variant": label, **res})
            print(f"{label:12s}: mean matches {res['mean_matches']:6.1f}, good {res['mean_good']:6.1f} "
                  f"(median {res['median_good']:.0f})", flush=True)
    spread_report = spread(args.dataset, args.extractors, args.spread_frames)
    load_after = os.getloadavg()
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} on {os.cpu_count()} cores")
    if args.json:
        report = {
            "machine": {"cpu": cpu_model(), "cores": os.cpu_count(),
                        "load_before": load_before, "load_after": load_after},
            "dataset": str(args.dataset), "frames_per_stream": args.frames, "results": rows, "spread": spread_report,
        }
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
