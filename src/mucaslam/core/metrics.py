"""Classification and ranking metrics in numpy (no scikit-learn): what Table I and training report.

Positive class = good frame. Scores are higher-is-better; ``labels`` are 0/1 ``(N,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BinaryMetrics:
    """Counts and rates of one set of predictions; ``confusion`` is ``[[tn, fp], [fn, tp]]``."""

    n: int
    accuracy: float
    precision: float
    recall: float
    f1: float
    roc_auc: float
    confusion: tuple[tuple[int, int], tuple[int, int]]


def confusion_matrix(labels: ArrayLike, predicted: ArrayLike) -> NDArray[np.int64]:
    """``(2, 2)``: rows true class (bad, good), columns predicted class."""
    y, p = np.asarray(labels, dtype=bool), np.asarray(predicted, dtype=bool)
    return np.array([[np.sum(~y & ~p), np.sum(~y & p)], [np.sum(y & ~p), np.sum(y & p)]], dtype=np.int64)


def f1_score(labels: ArrayLike, predicted: ArrayLike) -> float:
    """F1 of the good class; NaN (undefined) when there are no true and no predicted positives."""
    (_, fp), (fn, tp) = confusion_matrix(labels, predicted)
    denom = 2 * tp + fp + fn
    return float(2 * tp / denom) if denom else float("nan")


def rankdata(values: ArrayLike) -> FloatArray:
    """Ranks 1..N, ties share their average rank (as scipy's ``rankdata``)."""
    x = np.asarray(values, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    sorted_x = x[order]
    ranks = np.empty(len(x), dtype=np.float64)
    starts = np.r_[0, np.nonzero(np.diff(sorted_x))[0] + 1]
    ends = np.r_[starts[1:], len(x)]
    for s, e in zip(starts, ends, strict=True):
        ranks[order[s:e]] = (s + e + 1) / 2.0
    return ranks


def roc_auc(labels: ArrayLike, scores: ArrayLike) -> float:
    """Area under the ROC curve (Mann-Whitney U, ties count half); NaN when only one class is present."""
    y = np.asarray(labels, dtype=bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    r = rankdata(scores)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def ranked_counts(labels: ArrayLike, scores: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
    """For every distinct score as a cut (``score >= cut`` predicted positive), highest first: true positives
    ``(K,)``, false positives ``(K,)`` and the cuts ``(K,)``; ties fall on one side of a cut together."""
    y = np.asarray(labels, dtype=bool)
    s = np.asarray(scores, dtype=np.float64)
    order = np.argsort(-s, kind="mergesort")
    y, s = y[order], s[order]
    cut = np.r_[np.nonzero(np.diff(s))[0], len(s) - 1] if len(s) else np.zeros(0, np.int64)
    return np.cumsum(y)[cut], np.cumsum(~y)[cut], s[cut]


def roc_curve(labels: ArrayLike, scores: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """False- and true-positive rates ``(K,)`` over every distinct threshold, from (0, 0) to (1, 1)."""
    y = np.asarray(labels, dtype=bool)
    tp, fp, _ = ranked_counts(y, scores)
    tpr = np.r_[0.0, tp / max(1, int(y.sum()))]
    fpr = np.r_[0.0, fp / max(1, int((~y).sum()))]
    return fpr, tpr


def spearman(x: ArrayLike, y: ArrayLike) -> float:
    """Spearman rank correlation; NaN when either side is constant or has fewer than 2 values."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(a) < 2 or np.all(a == a[0]) or np.all(b == b[0]):
        return float("nan")
    return float(np.corrcoef(rankdata(a), rankdata(b))[0, 1])


def binary_metrics(labels: ArrayLike, scores: ArrayLike, score_threshold: float) -> BinaryMetrics:
    """Predicted good = ``score >= score_threshold``."""
    y = np.asarray(labels, dtype=bool)
    s = np.asarray(scores, dtype=np.float64)
    p = s >= score_threshold
    cm = confusion_matrix(y, p)
    (tn, fp), (fn, tp) = cm
    n = len(y)
    return BinaryMetrics(
        n=n,
        accuracy=float((tp + tn) / n) if n else float("nan"),
        precision=float(tp / (tp + fp)) if tp + fp else 0.0,
        recall=float(tp / (tp + fn)) if tp + fn else 0.0,
        f1=f1_score(y, p),
        roc_auc=roc_auc(y, s),
        confusion=((int(tn), int(fp)), (int(fn), int(tp))),
    )


def pct_of_oracle(chosen_good: ArrayLike, best_good: ArrayLike) -> float:
    """Switch-to-best quality: the mean good features of the chosen frames as % of the mean of the best frame of
    each set (the oracle's); NaN when there are no sets or the oracle's mean is 0."""
    chosen = np.asarray(chosen_good, dtype=np.float64)
    best = np.asarray(best_good, dtype=np.float64)
    if best.size == 0 or not best.mean() > 0:
        return float("nan")
    return 100.0 * float(chosen.mean()) / float(best.mean())


def grouped_pct_of_oracle(scores: ArrayLike, n_good: ArrayLike, groups: ArrayLike) -> float:
    """:func:`pct_of_oracle` of frames grouped into sets (``groups`` = set id per frame): in each set the
    best-scored frame is chosen (the first of equal scores; a non-finite score is never chosen unless the whole
    set has one)."""
    s = np.asarray(scores, dtype=np.float64)
    n = np.asarray(n_good, dtype=np.float64)
    g = np.asarray(groups, dtype=np.int64)
    if g.size == 0:
        return float("nan")
    s = np.where(np.isfinite(s), s, -np.inf)
    order = np.lexsort((-s, g))  # by set, best score first; stable, so ties keep their order
    first = np.ones(len(order), dtype=bool)
    first[1:] = g[order][1:] != g[order][:-1]
    starts = np.flatnonzero(first)
    return pct_of_oracle(n[order][first], np.maximum.reduceat(n[order], starts))
