"""Figures and numbers for docs/synth.md: good-feature histogram (like the paper's Fig. 4) and a mosaic.

    .venv/bin/python experiments/synth_figures.py data/demo [--step 1] [--out docs/img]

Counts come from ``<dataset>/labels.parquet`` when it exists (``mucaslam label``), otherwise they are
computed here with :func:`mucaslam.labels.orb.count_good` (the same defaults: ORB 1000/1.2/8, BF Hamming,
F-RANSAC) on every ``--step``-th frame.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from mucaslam.core.sequence import Dataset
from mucaslam.core.types import FrameRef
from mucaslam.labels import count_good
from mucaslam.sources.folder import open_folder
from mucaslam.sources.images import to_gray


def frame_refs(ds: Dataset) -> dict[tuple[str, str], list[FrameRef]]:
    """Every camera stream's frames by ``(sequence, camera)``, in order."""
    return {(s, c): list(seq.frames(c)) for s, seq in ds.sequences.items() for c in ds.rig.names}


def counts(root: Path, step: int) -> dict[tuple[str, str, int], int]:
    labels = root / "labels.parquet"
    if labels.exists():
        from mucaslam.labels import read_labels

        df = read_labels(labels, labelled_only=True)
        return {(r.sequence, r.camera, int(r.frame)): int(r.n_good) for r in df.itertuples() if r.frame % step == 0}
    ds = open_folder(root)
    out: dict[tuple[str, str, int], int] = {}
    refs = frame_refs(ds)
    jobs = [(s, c, i) for s, seq in ds.sequences.items() for c in ds.rig.names
            for i in range(0, len(seq.timestamps(c)) - 1, step)]
    for s, c, i in tqdm(jobs, desc="count good features", unit="pair", disable=None):
        out[(s, c, i)] = count_good(refs[s, c][i].load(), refs[s, c][i + 1].load())[2]
    return out


def summary(res: dict[tuple[str, str, int], int]) -> str:
    v = np.array(list(res.values()))
    per_t: dict[tuple[str, int], list[int]] = defaultdict(list)
    for (s, _c, i), n in res.items():
        per_t[(s, i)].append(n)
    best = np.array([max(x) for x in per_t.values()])
    worst = np.array([min(x) for x in per_t.values()])
    mean = np.array([np.mean(x) for x in per_t.values()])
    ratio = (best + 1) / (worst + 1)
    lines = [
        f"pairs: {len(v)}; n_good min {v.min()}, p10 {np.percentile(v, 10):.0f}, median {np.median(v):.0f}, "
        f"p90 {np.percentile(v, 90):.0f}, max {v.max()}",
        f"share of pairs with n_good < 50: {np.mean(v < 50):.2f}; >= 350 (good): {np.mean(v >= 350):.2f}",
        f"per timestamp: best camera mean {best.mean():.0f}, mean camera {mean.mean():.0f}, worst {worst.mean():.0f}",
        f"best/worst (+1) ratio: median {np.median(ratio):.1f}; share of timestamps with ratio >= 3: "
        f"{np.mean(ratio >= 3):.2f}",
    ]
    cams = sorted({c for _s, c, _i in res})
    lines.append("mean per camera: " + ", ".join(
        f"{c} {np.mean([n for (_s, cc, _i), n in res.items() if cc == c]):.0f}" for c in cams))
    return "\n".join(lines)


def histogram(res: dict[tuple[str, str, int], int], path: Path, title: str) -> None:
    v = np.array(list(res.values()))
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=100)
    ax.hist(v, bins=list(range(0, 1001, 25)), color="#4477aa")
    ax.axvline(350, color="#cc3311", ls="--", label="threshold 350")
    ax.set_xlabel("good features (F-RANSAC inliers to the next frame)")
    ax.set_ylabel("frames")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def mosaic(root: Path, path: Path, picks: list[tuple[str, int]], res: dict[tuple[str, str, int], int]) -> None:
    """One row of all cameras per ``(sequence, frame)`` pick, each tile labelled with its good-feature count."""
    ds = open_folder(root)
    refs = frame_refs(ds)
    rows = []
    for seq, i in picks:
        tiles = []
        for c in ds.rig.names:
            img = cv2.resize(to_gray(refs[seq, c][i].load()), (240, 180), interpolation=cv2.INTER_AREA)
            n = res.get((seq, c, i))
            label = f"{seq} {c} good={n}" if n is not None else f"{seq} {c}"
            cv2.rectangle(img, (0, 0), (240, 22), 0, -1)
            cv2.putText(img, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 255, 1, cv2.LINE_AA)
            tiles.append(img)
        rows.append(np.hstack(tiles))
    cv2.imwrite(str(path), np.vstack(rows), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--step", type=int, default=1, help="use every N-th frame")
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--name", default="synth_demo")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    res = counts(args.dataset, args.step)
    print(summary(res))
    histogram(res, args.out / f"{args.name}_hist.png", f"{args.dataset.name}: good ORB features per frame")
    picks = []
    for seq in sorted({k[0] for k in res}):
        frames = sorted({k[2] for k in res if k[0] == seq})
        picks.append((seq, frames[len(frames) // 2]))
    mosaic(args.dataset, args.out / f"{args.name}_mosaic.png", picks, res)
    print(f"wrote {args.out / (args.name + '_hist.png')} and {args.out / (args.name + '_mosaic.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
