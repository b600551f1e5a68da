"""Reference scores that cost ORB: what the labels themselves allow, to tell a model's limits from the data's.

A selector sees one frame and must guess how many of its ORB features will survive matching with the
*next* frame. Two scores read from the labels show how far such a guess can go on a given sequence:

- ``orb-keypoints``: ORB's own keypoint count on the frame (``n_keypoints`` of ``labels.parquet``), i.e.
  a selector that runs ORB extraction on every camera and skips only the matching;
- ``previous-frame``: the same camera's good-feature count one frame earlier, what a tracker on that
  camera knew a frame ago (needs ORB and matching on every camera; NaN on a camera's first frame).

:func:`best_f1` picks the cut of a score that maximises F1 on the evaluated frames themselves: an
optimistic ceiling for comparing scores, never a result to report as a model's F1.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mucaslam.core.metrics import ranked_counts
from mucaslam.labels.table import FrameTable, label_columns, read_frame_table, read_labels_table

log = logging.getLogger(__name__)

def best_f1(labels: ArrayLike, scores: ArrayLike) -> tuple[float, float]:
    """``(F1, cut)``: the best F1 of ``score >= cut`` over every cut; NaN scores are left out.

    ``(nan, nan)`` when no finite score or no positive label remains.
    """
    y = np.asarray(labels, dtype=bool)
    s = np.asarray(scores, dtype=np.float64)
    keep = np.isfinite(s)
    y, s = y[keep], s[keep]
    n_pos = int(y.sum())
    if n_pos == 0 or len(s) == 0:
        return float("nan"), float("nan")
    tp, fp, cuts = ranked_counts(y, s)
    f1 = 2.0 * tp / (tp + fp + n_pos)
    k = int(np.argmax(f1))
    return float(f1[k]), float(cuts[k])


def previous_frame(table: FrameTable, full: FrameTable | None = None) -> NDArray[np.float64]:
    """``(N,)`` the same camera's ``n_good`` at the previous frame index; NaN where that frame is unlabelled.

    ``full``: the labels to look the previous frames up in (all of them, when ``table`` is every k-th frame).
    """
    source = full if full is not None else table
    lookup = {(str(q), str(c), int(f)): int(n)
              for q, c, f, n in zip(source.sequence, source.camera, source.frame, source.n_good, strict=True)}
    out = np.full(len(table), np.nan)
    for i, (q, c, f) in enumerate(zip(table.sequence, table.camera, table.frame, strict=True)):
        prev = lookup.get((str(q), str(c), int(f) - 1))
        if prev is not None:
            out[i] = prev
    return out


def orb_keypoints(labels_path: Path, table: FrameTable) -> NDArray[np.float64] | None:
    """``(N,)`` ORB keypoint counts of the table's rows; None when the labels carry no ``n_keypoints``."""
    cols = ("sequence", "camera", "frame", "n_keypoints")
    if "n_keypoints" not in label_columns(labels_path):
        log.info("%s has no n_keypoints column: no orb-keypoints reference", labels_path)
        return None
    data = read_labels_table(labels_path, cols).to_pydict()
    lookup = {(str(q), str(c), int(f)): float(n) if n is not None else np.nan
              for q, c, f, n in zip(*(data[k] for k in cols), strict=True)}
    keys = zip(table.sequence, table.camera, table.frame, strict=True)
    return np.asarray([lookup.get((str(q), str(c), int(f)), np.nan) for q, c, f in keys], dtype=np.float64)


def reference_scores(labels_path: Path, table: FrameTable, full: FrameTable | None = None
                     ) -> dict[str, NDArray[np.float64]]:
    """``{name: (N,)}`` for the references the labels allow (see the module docstring).

    ``full``: the labels of ``table``'s sequences before any frame stride (read from ``labels_path`` when
    not given; a caller that has read them passes them).
    """
    out: dict[str, NDArray[np.float64]] = {}
    keypoints = orb_keypoints(labels_path, table)
    if keypoints is not None:
        out["orb-keypoints"] = keypoints
    if full is None:
        full = read_frame_table(labels_path).only(table.sequences())
    previous = previous_frame(table, full)
    if np.isfinite(previous).any():  # a table of first frames only has no previous frames
        out["previous-frame"] = previous
    return out
