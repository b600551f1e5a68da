"""One "% of oracle": the grid (select), the frame-set (training) and the sampled-set (real data) forms agree."""

from __future__ import annotations

import math

import numpy as np

from mucaslam.core.metrics import grouped_pct_of_oracle, pct_of_oracle
from mucaslam.select.policy import switch_stats, switch_to_best


def test_pct_of_oracle_is_chosen_over_best() -> None:
    assert pct_of_oracle([50, 100], [100, 100]) == 75.0
    assert math.isnan(pct_of_oracle([], []))
    assert math.isnan(pct_of_oracle([0], [0]))


def test_grouped_form_equals_the_grid_form() -> None:
    rng = np.random.default_rng(0)
    n_good = rng.integers(0, 500, size=(40, 3)).astype(np.float64)
    scores = n_good + rng.normal(0, 150, size=n_good.shape)
    present = np.ones_like(n_good, dtype=bool)
    grid = switch_stats(switch_to_best(scores, present), n_good, present, np.arange(40) * 10**8, ["a", "b", "c"])
    groups = np.repeat(np.arange(40), 3)
    assert grouped_pct_of_oracle(scores.ravel(), n_good.ravel(), groups) == grid.pct_of_oracle


def test_grouped_form_never_chooses_a_non_finite_score_and_keeps_tie_order() -> None:
    n_good = np.array([100.0, 10.0, 40.0, 80.0])
    groups = np.array([0, 0, 1, 1])
    assert grouped_pct_of_oracle(np.array([np.nan, 0.0, 1.0, 1.0]), n_good, groups) == 100.0 * 25 / 90
    assert math.isnan(grouped_pct_of_oracle(np.array([]), np.array([]), np.array([], dtype=np.int64)))
