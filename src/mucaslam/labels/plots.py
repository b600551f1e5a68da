"""Plots of a labels file: the histogram of good features (the paper's Fig. 4) and per-camera curves."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mucaslam.core.plotting import pyplot

if TYPE_CHECKING:
    import pandas as pd


# tab10 without brown (too close to red at thin line widths)
_COLORS = ("C0", "C1", "C2", "C3", "C4", "C6", "C9", "C8", "C7", "C5")


def plot_histogram(df: pd.DataFrame, threshold: int, path: Path) -> Path:
    """Histogram of ``n_good`` over every labelled frame, per camera stacked, with the class threshold."""
    plt = pyplot()
    lab = df[df["n_good"] >= 0]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    top = max(int(lab["n_good"].max()) if len(lab) else 1, threshold + 1)
    bins = np.linspace(0, top, 41)
    cams = sorted(lab["camera"].unique())
    ax.hist([lab.loc[lab["camera"] == c, "n_good"].to_numpy() for c in cams], bins=bins, stacked=True, label=cams)
    ax.axvline(threshold, color="k", linestyle="--", label=f"threshold {threshold}")
    frac = float((lab["n_good"] >= threshold).mean()) if len(lab) else 0.0
    ax.set_title(f"good ORB features per frame ({len(lab)} frames, {100 * frac:.0f}% >= {threshold})")
    ax.set_xlabel("good features (RANSAC inliers to the next frame)")
    ax.set_ylabel("frames")
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_curves(df: pd.DataFrame, threshold: int, out_dir: Path) -> list[Path]:
    """One PNG per sequence: ``n_good`` over time for every camera (gaps and unlabelled frames left out)."""
    plt = pyplot()
    paths = []
    for seq, part in df.groupby("sequence", sort=True):
        fig, ax = plt.subplots(figsize=(9, 4), dpi=100)
        t0 = int(part["timestamp_ns"].min())
        for k, (cam, rows) in enumerate(part.groupby("camera", sort=True)):
            rows = rows[rows["n_good"] >= 0]
            t = (rows["timestamp_ns"].to_numpy() - t0) / 1e9
            ax.plot(t, rows["n_good"].to_numpy(), lw=0.9, color=_COLORS[k % len(_COLORS)], label=str(cam))
        ax.axhline(threshold, color="k", linestyle="--", lw=0.8)
        ax.set_title(f"{seq}: good features per camera")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("good features")
        ax.legend(fontsize=8, ncol=3)
        fig.tight_layout()
        path = out_dir / f"labels_{seq}_curves.png"
        out_dir.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths
