"""Quick label statistics of a synth preset without rendering whole sequences (docs/synth.md "Calibration").

    .venv/bin/python experiments/synth_calibrate.py --preset paper --frames 800 --every 40 [--sequences seq1]
    .venv/bin/python experiments/synth_calibrate.py --labels data/paper2/labels.parquet   # same numbers from labels

Renders frame pairs ``(i, i+1)`` every ``--every`` frames for every camera into a scratch folder (with the
auto-exposure history the full render has, so the pixels are the full render's), counts good features with
the ``mucaslam label`` defaults and prints per-sequence median, share >= 350, mean and best camera.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.rig import default_rig
from mucaslam.labels import Extractor, LabelConfig, count_good
from mucaslam.synth.presets import Preset, SynthConfig, resolve
from mucaslam.synth.scene import build_scene, rig_rate
from mucaslam.synth.stage import Job, Task, frame_path, render_task


def read_grey(path: Path) -> NDArray[np.uint8]:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"{path}: not rendered")
    return np.asarray(img, dtype=np.uint8)


def stats(name: str, table: np.ndarray, threshold: int) -> str:
    """One line of statistics of a ``(T, C)`` table of good-feature counts (NaN: unlabelled)."""
    best = np.nanmax(table, axis=1)
    return (f"{name}: median {np.nanmedian(table):.0f}, >= {threshold}: {np.nanmean(table >= threshold):.0%}, "
            f"mean camera {np.nanmean(table):.0f}, best camera median {np.nanmedian(best):.0f} "
            f"(>= {threshold} at {np.mean(best >= threshold):.0%} of frame sets), "
            f"< 100: {np.nanmean(table < 100):.0%}")


def from_labels(path: Path, threshold: int) -> None:
    from mucaslam.labels import read_labels

    df = read_labels(path)
    df = df[df["n_good"] >= 0]
    for seq, part in df.groupby("sequence"):
        table = part.pivot_table(index="frame", columns="camera", values="n_good").to_numpy(dtype=float)
        print(stats(str(seq), table, threshold))
        print("  per camera mean:", np.nanmean(table, axis=0).round().astype(int).tolist())
    table = df["n_good"].to_numpy(dtype=float)
    print(f"all: median {np.median(table):.0f}, >= {threshold}: {np.mean(table >= threshold):.0%}, mean "
          f"{table.mean():.0f}, p5/p25/p75/p95 {np.percentile(table, [5, 25, 75, 95]).round().astype(int).tolist()}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--frames", type=int, default=800)
    ap.add_argument("--every", type=int, default=40)
    ap.add_argument("--sequences", nargs="*", default=None)
    ap.add_argument("--threshold", type=int, default=350)
    ap.add_argument("--extractor", default="opencv", help="opencv (label default) or orbslam (grid FAST)")
    ap.add_argument("--labels", type=Path, default=None, help="summarise this labels.parquet instead of rendering")
    args = ap.parse_args(argv)
    if args.labels is not None:
        from_labels(args.labels, args.threshold)
        return 0
    os.environ.setdefault("LP_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory() as tmp:
        config = SynthConfig(out=Path(tmp), preset=Preset(args.preset), frames=args.frames, progress=False)
        label_config = LabelConfig(extractor=Extractor(args.extractor))
        rig = default_rig()
        job = Job(config, resolve(config), rig)
        allc: list[int] = []
        for si, spec in enumerate(job.resolved.sequences):
            if args.sequences and spec.name not in args.sequences:
                continue
            scene = build_scene(spec, rig_rate(rig))
            table = np.zeros((len(range(0, spec.frames - 1, args.every)), len(rig.cameras)), int)
            for ci, cam in enumerate(rig.cameras):
                for k, i in enumerate(range(0, spec.frames - 1, args.every)):
                    render_task(job, Task(si, ci, i, i + 2))
                    imgs = [read_grey(frame_path(Path(tmp), spec.name, cam.name, scene.timestamp(j)))
                            for j in (i, i + 1)]
                    table[k, ci] = count_good(imgs[0], imgs[1], label_config)[2]  # (keypoints, matches, good)
            allc += table.ravel().tolist()
            print(stats(spec.name, table.astype(float), args.threshold))
            print("  per camera mean:", table.mean(0).round().astype(int).tolist())
            print("  rows (frame: cams):", "; ".join(f"{i}:{'/'.join(map(str, r))}" for i, r in
                                                    zip(range(0, spec.frames - 1, args.every), table, strict=True)))
        a = np.asarray(allc)
        print(f"all: median {np.median(a):.0f}, >= {args.threshold}: {np.mean(a >= args.threshold):.0%}, "
              f"p5/p25/p75/p95 {np.percentile(a, [5, 25, 75, 95]).round().astype(int).tolist()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
