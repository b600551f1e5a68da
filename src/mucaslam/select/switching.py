"""Switch-to-best on score grids: which camera per synchronised timestamp, and what that stream is worth.

Torch-free. Grids are ``(T, C)``: one row per synchronised frame set, one column per camera in rig
order; ``present (T, C)`` is False where a camera has no (labelled) frame, and such a camera is never
chosen. A *policy* is any function ``(scores (T, C), present (T, C)) -> chosen (T,)`` returning camera
columns (``-1`` where nothing is present); :func:`switch_to_best` is the paper's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import EvaluateError

ChoicePolicy = Callable[[NDArray[np.float64], NDArray[np.bool_]], NDArray[np.int64]]


def switch_to_best(scores: NDArray[np.float64], present: NDArray[np.bool_]) -> NDArray[np.int64]:
    """``(T,)`` argmax of the score over present cameras (NaN scores count as absent); -1 for none."""
    s = np.asarray(scores, dtype=np.float64)
    p = np.asarray(present, dtype=bool) & ~np.isnan(s)
    if s.shape != p.shape or s.ndim != 2:
        raise EvaluateError(f"scores {s.shape} and present {p.shape} must both be (T, C)")
    masked = np.where(p, s, -np.inf)
    chosen = np.argmax(masked, axis=1).astype(np.int64) if s.shape[1] else np.zeros(len(s), np.int64)
    chosen[~p.any(axis=1)] = -1
    return chosen


def oracle(n_good: NDArray[np.float64], present: NDArray[np.bool_]) -> NDArray[np.int64]:
    """The camera with the most true good features at each timestamp."""
    return switch_to_best(np.asarray(n_good, dtype=np.float64), present)


def from_mask(chosen_mask: NDArray[np.bool_], scores: NDArray[np.float64]) -> NDArray[np.int64]:
    """``(T, C)`` bool mask of a policy (e.g. ``mucaslam.select.policy.apply_policy``) -> ``(T,)`` columns.

    With several cameras chosen (top-k), the best-scored chosen one is the stream's frame.
    """
    mask = np.asarray(chosen_mask, dtype=bool)
    return switch_to_best(np.where(mask, scores, np.nan), mask)


@dataclass(frozen=True)
class SwitchStats:
    """Average true good features per frame set of a stream; ``pct_of_oracle`` = chosen / oracle."""

    chosen: float
    mean_camera: float
    oracle: float
    per_camera: dict[str, float]
    pct_of_oracle: float
    oracle_agreement: float  # fraction of timestamps where the chosen camera is the oracle's
    switches: int
    switches_per_minute: float
    n_timestamps: int


def switch_stats(
    chosen: NDArray[np.int64], n_good: NDArray[np.float64], present: NDArray[np.bool_],
    timestamps_ns: NDArray[np.int64], cameras: Sequence[str],
) -> SwitchStats:
    """Score a choice sequence against the true counts; rows with nothing present are left out."""
    n = np.asarray(n_good, dtype=np.float64)
    p = np.asarray(present, dtype=bool)
    c = np.asarray(chosen, dtype=np.int64)
    if n.shape != p.shape or c.shape != (len(n),) or len(cameras) != n.shape[1]:
        raise EvaluateError(
            f"shapes disagree: n_good {n.shape}, present {p.shape}, chosen {c.shape}, {len(cameras)} cameras"
        )
    if ((c >= 0) & ~p[np.arange(len(c)), np.clip(c, 0, None)]).any():
        raise EvaluateError("a policy chose a camera that has no frame at that timestamp")
    rows = p.any(axis=1)
    if not rows.any():
        raise EvaluateError("no timestamp has any labelled camera; nothing to evaluate")
    n, p, c, ts = n[rows], p[rows], c[rows], np.asarray(timestamps_ns)[rows]
    got = np.where(c >= 0, n[np.arange(len(c)), np.clip(c, 0, None)], 0.0)
    best = np.where(p, n, -np.inf).max(axis=1)
    mean_cam = np.where(p, n, 0).sum(axis=1) / p.sum(axis=1)
    switched = int(np.sum(c[1:] != c[:-1]))
    minutes = (int(ts[-1]) - int(ts[0])) / 60e9 if len(ts) > 1 else 0.0
    oracle_mean = float(best.mean())
    return SwitchStats(
        chosen=float(got.mean()),
        mean_camera=float(mean_cam.mean()),
        oracle=oracle_mean,
        per_camera={
            cam: float(n[p[:, k], k].mean()) if p[:, k].any() else float("nan") for k, cam in enumerate(cameras)
        },
        pct_of_oracle=100.0 * float(got.mean()) / oracle_mean if oracle_mean > 0 else float("nan"),
        oracle_agreement=float(np.mean(got >= best)),
        switches=switched,
        switches_per_minute=switched / minutes if minutes > 0 else float("nan"),
        n_timestamps=len(c),
    )
