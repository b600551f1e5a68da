"""Text summaries of a labels file: per-camera percentiles of ``n_good`` and a balanced class threshold."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

PERCENTILES = (5, 25, 50, 75, 95)


def percentile_lines(df: pd.DataFrame, threshold: int) -> list[str]:
    """Per camera: labelled frames, ``n_good`` percentiles and the share at or above ``threshold``."""
    lab = df[df["n_good"] >= 0]
    head = " ".join(f"p{p:<4d}" for p in PERCENTILES)
    lines = [f"{'camera':<12s} {'frames':>7s}  {head} >={threshold}"]
    groups = [(str(c), g["n_good"].to_numpy()) for c, g in lab.groupby("camera", sort=True)]
    groups.append(("all", lab["n_good"].to_numpy()))
    for cam, good in groups:
        if len(good) == 0:
            lines.append(f"{cam:<12s} {0:>7d}  (no labelled frames)")
            continue
        pct = " ".join(f"{int(v):<5d}" for v in np.percentile(good, PERCENTILES))
        lines.append(f"{cam:<12s} {len(good):>7d}  {pct} {100 * float(np.mean(good >= threshold)):.0f}%")
    return lines


def suggest_threshold(df: pd.DataFrame) -> int | None:
    """The median ``n_good`` of all labelled frames: splits them into two equal classes (None if none)."""
    good = df.loc[df["n_good"] >= 0, "n_good"].to_numpy()
    return int(np.median(good)) if len(good) else None


