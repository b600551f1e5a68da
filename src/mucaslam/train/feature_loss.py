"""The features-mlp training objective: a Huber fit of the log-count plus a ranking term within frame sets, and the
learning-rate schedule. Pure torch; the loop that uses them is :func:`mucaslam.train.features.fit`."""

from __future__ import annotations

import enum
import math

import torch


class RankLoss(enum.Enum):
    """How the cameras of one frame set are compared during training."""

    LISTWISE = "listwise"  # softmax over the set vs softmax of the true log-counts: weighs the best cameras most
    PAIRWISE = "pairwise"  # logistic loss on every ordered pair beyond the margin: all pairs alike


def learning_rate(step: int, total_steps: int, peak: float) -> float:
    """Cosine decay from ``peak`` at step 0 to 0 at ``total_steps`` (pure)."""
    progress = min(1.0, step / max(1, total_steps))
    return peak * 0.5 * (1.0 + math.cos(math.pi * progress))


def _set_log_softmax(x: torch.Tensor, sets: torch.Tensor, n_sets: int) -> torch.Tensor:
    """``(N,)`` log-softmax of ``x`` within each frame set (``sets`` = 0..n_sets-1 per row)."""
    top = torch.zeros(n_sets, dtype=x.dtype).scatter_reduce(0, sets, x.detach(), "amax", include_self=False)
    shifted = x - top[sets]
    total = torch.zeros(n_sets, dtype=x.dtype).index_add(0, sets, torch.exp(shifted))
    return shifted - torch.log(total[sets])


def loss_terms(
    pred: torch.Tensor, target: torch.Tensor, groups: torch.Tensor, kind: RankLoss = RankLoss.LISTWISE,
    margin: float = 0.2, temperature: float = 0.6,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Huber on the log-count, and the ranking term within frame sets.

    ``listwise``: cross-entropy between ``softmax(target / T)`` and ``softmax(pred / T)`` per set (ListNet),
    so getting the best camera right matters most — that is what switch-to-best uses. ``pairwise``: mean
    logistic loss over same-set pairs whose targets differ by at least ``margin``.
    """
    fit = torch.nn.functional.smooth_l1_loss(pred, target)
    if kind is RankLoss.LISTWISE:
        sets = torch.unique(groups, return_inverse=True)[1]
        n_sets = int(sets.max()) + 1 if len(sets) else 0
        if n_sets == 0:
            return fit, pred.sum() * 0.0
        q = torch.exp(_set_log_softmax(target / temperature, sets, n_sets))
        return fit, -(q * _set_log_softmax(pred / temperature, sets, n_sets)).sum() / n_sets
    same = groups[:, None] == groups[None, :]
    pairs = same & (target[:, None] - target[None, :] >= margin)
    if not bool(pairs.any()):
        return fit, pred.sum() * 0.0
    diff_p = pred[:, None] - pred[None, :]
    return fit, torch.nn.functional.softplus(-diff_p[pairs]).mean()
