import math

import numpy as np
import pytest

from mucaslam.core.errors import SelectorError
from mucaslam.select.policy import ArgmaxPolicy, apply_policy, from_mask, oracle, switch_stats, switch_to_best, switches


def test_switch_to_best_never_chooses_missing_cameras():
    scores = np.array([[0.9, 0.1, 0.5], [0.9, 0.8, np.nan], [0.2, 0.3, 0.4], [0.1, 0.1, 0.1]])
    present = np.array([[False, True, True], [True, True, True], [False, False, False], [True, True, True]])
    chosen = switch_to_best(scores, present)
    np.testing.assert_array_equal(chosen, [2, 0, -1, 0])


def test_switch_stats_by_hand():
    n_good = np.array([[100.0, 600.0], [500.0, 200.0], [300.0, 0.0], [0.0, 0.0]])
    present = np.array([[True, True], [True, True], [True, False], [False, False]])
    ts = np.array([0, 30, 60, 90], dtype=np.int64) * 1_000_000_000
    chosen = np.array([1, 1, 0, -1])
    s = switch_stats(chosen, n_good, present, ts, ("a", "b"))
    # rows 0..2 count: chosen 600, 200, 300 -> 366.67; oracle 600, 500, 300 -> 466.67
    assert s.n_timestamps == 3
    assert math.isclose(s.chosen, 1100 / 3) and math.isclose(s.oracle, 1400 / 3)
    assert math.isclose(s.mean_camera, (350 + 350 + 300) / 3)
    assert math.isclose(s.per_camera["a"], 300.0) and math.isclose(s.per_camera["b"], 400.0)
    assert math.isclose(s.pct_of_oracle, 100 * 1100 / 1400)
    assert math.isclose(s.oracle_agreement, 2 / 3)
    assert s.switches == 1 and math.isclose(s.switches_per_minute, 1.0)  # 1 switch over 60 s
    np.testing.assert_array_equal(oracle(n_good, present), [1, 0, 0, -1])


def test_policy_masks_and_bad_choices():
    scores = np.array([[0.2, 0.9, 0.5]])
    assert from_mask(np.array([[True, False, True]]), scores)[0] == 2
    with pytest.raises(SelectorError):
        switch_stats(np.array([0]), np.ones((1, 2)), np.array([[False, True]]), np.zeros(1, np.int64), ("a", "b"))


def test_grid_switch_to_best_is_the_argmax_policy_and_gaps_are_not_switches():
    rng = np.random.default_rng(3)
    scores = rng.random((40, 4))
    present = rng.random((40, 4)) > 0.3
    present[7] = False  # a frame set with no camera: a gap, not a switch
    cams = ("a", "b", "c", "d")
    by_policy = from_mask(apply_policy(ArgmaxPolicy(), scores, cams, present), scores)
    np.testing.assert_array_equal(switch_to_best(scores, present), by_policy)
    chosen = switch_to_best(scores, present)
    assert chosen[7] == -1
    n_good = rng.integers(0, 900, (40, 4)).astype(float)
    stats = switch_stats(chosen, n_good, present, np.arange(40, dtype=np.int64) * 50_000_000, cams)
    assert stats.switches == switches(cams[k] if k >= 0 else None for k in chosen)
    gap = switch_stats(np.array([0, -1, 0, 1]), np.ones((4, 2)), np.array([[1, 0], [0, 0], [1, 0], [0, 1]], bool),
                       np.arange(4, dtype=np.int64) * 10**9, ("a", "b"))
    assert gap.switches == 1  # a -> (nothing) -> a -> b: the gap is not a switch, as policy.switches counts
