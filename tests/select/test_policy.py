from __future__ import annotations

import math

import numpy as np
import pytest

from mucaslam.core.errors import SelectorError
from mucaslam.select.policy import (
    ArgmaxPolicy,
    HysteresisPolicy,
    PolicyConfig,
    PolicyKind,
    TopKPolicy,
    apply_policy,
    make_policy,
    ranks,
    switches,
)

CAMS = ("cam0", "cam1", "cam2")


def test_argmax_picks_best_present_and_skips_missing() -> None:
    pol = ArgmaxPolicy()
    assert pol.update({"cam0": 0.2, "cam1": 0.9, "cam2": 0.5}) == ("cam1",)
    # cam1 is best but missing: never chosen
    assert pol.update({"cam0": 0.2, "cam1": 0.9, "cam2": 0.5}, present=("cam0", "cam2")) == ("cam2",)
    # NaN score counts as missing
    assert pol.update({"cam0": 0.2, "cam1": math.nan, "cam2": 0.1}) == ("cam0",)
    assert pol.update({"cam0": 0.2}, present=()) == ()


def test_argmax_ties_follow_camera_order() -> None:
    assert ArgmaxPolicy().update({"cam2": 0.5, "cam0": 0.5, "cam1": 0.1}) == ("cam2",)


def test_top_k_returns_k_distinct_best_cameras() -> None:
    pol = TopKPolicy(PolicyConfig(policy=PolicyKind.TOP_K, k=2))
    rng = np.random.default_rng(0)
    for _ in range(50):
        s = dict(zip(CAMS, rng.random(3).tolist(), strict=True))
        got = pol.update(s)
        assert len(got) == 2 and len(set(got)) == 2
        assert s[got[0]] >= s[got[1]] >= min(s.values())
        assert s[got[0]] == max(s.values())
    # fewer present than k: all present ones, still distinct, missing never included
    assert pol.update({"cam0": 0.1, "cam1": 0.9, "cam2": 0.5}, present=("cam0",)) == ("cam0",)


def test_hysteresis_ignores_one_frame_blip() -> None:
    cfg = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=0.05, confirm_frames=3, min_dwell=0)
    pol = HysteresisPolicy(cfg)
    seq = [(0.8, 0.3)] * 5 + [(0.2, 0.99)] + [(0.8, 0.3)] * 5
    out = [pol.update({"a": x, "b": y}) for x, y in seq]
    assert all(o == ("a",) for o in out)
    # two-frame blips too, when confirm_frames is 3
    pol.reset()
    seq = ([(0.8, 0.3)] * 3 + [(0.2, 0.99)] * 2) * 4
    assert {pol.update({"a": x, "b": y}) for x, y in seq} == {("a",)}


def test_hysteresis_switches_after_sustained_gain_and_respects_dwell() -> None:
    cfg = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=0.1, confirm_frames=3, min_dwell=0)
    pol = make_policy(cfg)
    scores = np.array([[0.9, 0.1]] * 3 + [[0.3, 0.8]] * 6)
    chosen = apply_policy(pol, scores, ("a", "b"))
    first = ["a" if r[0] else "b" for r in chosen]
    # b beats a from frame 3 on; confirmed on its 3rd frame (index 5)
    assert first == ["a"] * 5 + ["b"] * 4
    # beating by less than the margin never switches
    close = np.array([[0.50, 0.45]] + [[0.50, 0.59]] * 10)
    assert apply_policy(pol, close, ("a", "b"))[:, 0].all()
    # min dwell: after switching to b, a's comeback waits until b was held 4 frame sets
    dwell = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=0.1, confirm_frames=1, min_dwell=4)
    seq = np.array([[0.1, 0.9]] + [[0.9, 0.1]] * 6)
    got = apply_policy(make_policy(dwell), seq, ("a", "b"))
    assert ["a" if r[0] else "b" for r in got] == ["b"] * 4 + ["a"] * 3


def test_hysteresis_switches_at_once_when_current_camera_is_lost() -> None:
    cfg = PolicyConfig(policy=PolicyKind.HYSTERESIS, margin=0.1, confirm_frames=5, min_dwell=10)
    pol = HysteresisPolicy(cfg)
    assert pol.update({"a": 0.9, "b": 0.5, "c": 0.4}) == ("a",)
    assert pol.update({"a": 0.9, "b": 0.5, "c": 0.4}, present=("b", "c")) == ("b",)
    # a returns better, but b now dwells: stay on b
    assert pol.update({"a": 0.9, "b": 0.5, "c": 0.4}) == ("b",)
    assert pol.update({"a": 0.9, "b": math.nan, "c": 0.4}) == ("a",)
    assert pol.update({}, present=()) == ()


def test_missing_camera_never_chosen_by_any_policy() -> None:
    rng = np.random.default_rng(1)
    scores = rng.random((200, 4))
    present = rng.random((200, 4)) > 0.4
    for kind in PolicyKind:
        pol = make_policy(PolicyConfig(policy=kind, k=2, confirm_frames=2, min_dwell=1))
        chosen = apply_policy(pol, scores, ("a", "b", "c", "d"), present)
        assert not (chosen & ~present).any(), kind
        # something is chosen whenever a camera is present
        assert (chosen.any(axis=1) == present.any(axis=1)).all(), kind


def test_ranks_and_switch_count() -> None:
    assert ranks({"a": 0.1, "b": 0.7, "c": math.nan, "d": 0.3}) == {"a": 3, "b": 1, "c": 0, "d": 2}
    assert switches(["a", "a", None, "a", "b", "b", "a"]) == 2


def test_bad_configs_raise() -> None:
    with pytest.raises(SelectorError, match="k >= 1"):
        PolicyConfig(policy=PolicyKind.TOP_K, k=0)
    with pytest.raises(SelectorError, match="margin"):
        PolicyConfig(margin=-1.0)
    with pytest.raises(SelectorError, match=r"\(T, 2\)"):
        apply_policy(ArgmaxPolicy(), np.zeros((3, 3)), ("a", "b"))


def test_standby_adds_the_best_other_cameras_and_holds_them() -> None:
    from mucaslam.select.policy import with_standby

    cams = ["cam0", "cam1", "cam2"]
    scores = np.array([[9, 5, 1], [9, 1, 5], [9, 1, 5], [1, 9, 5], [9, np.nan, 5]], dtype=float)
    plan = [("cam0",), ("cam0",), ("cam0",), ("cam1",), ("cam0",)]
    out = with_standby(plan, scores, cams, standby=1, hold=3)
    # cam1 is held as standby for 3 frame sets although cam2 scores higher at 1-2; then cam2; chosen first
    assert out == [("cam0", "cam1"), ("cam0", "cam1"), ("cam0", "cam1"), ("cam1", "cam2"), ("cam0", "cam2")]
    assert with_standby(plan, scores, cams, standby=0, hold=3) == plan
    # a standby camera that becomes the chosen one is replaced at once (no camera is fed twice)
    assert all(len(set(entry)) == len(entry) for entry in with_standby(plan, scores, cams, standby=2, hold=10))


def test_standby_per_frame_set_skips_missing_cameras_and_resets() -> None:
    from mucaslam.select.policy import Standby

    picker = Standby(2, hold=5)
    assert picker.update(("cam0",), {"cam0": 3.0, "cam1": 2.0, "cam2": 1.0}) == ("cam1", "cam2")
    # cam2 has no frame in this set: still held (its SLAM keeps its map), but not returned to be fed
    assert picker.update(("cam0",), {"cam0": 3.0, "cam1": 2.0, "cam2": 1.0}, present=("cam0", "cam1")) == ("cam1",)
    assert picker.current == ["cam1", "cam2"]
    picker.reset()
    assert picker.current == [] and Standby(0).update(("cam0",), {"cam0": 1.0, "cam1": 2.0}) == ()


def test_sticky_order_keeps_the_tracking_camera_in_the_lead_while_it_has_a_frame() -> None:
    from mucaslam.select.policy import sticky_order

    assert sticky_order("cam2", ("cam0", "cam1"), present=("cam0", "cam1", "cam2")) == ("cam2", "cam0")
    assert sticky_order("cam1", ("cam0", "cam1"), present=("cam0", "cam1")) == ("cam1", "cam0")
    assert sticky_order("cam2", ("cam0",), present=("cam0", "cam1")) == ("cam0",)  # no frame: the policy's
    assert sticky_order(None, ("cam0", "cam1"), present=CAMS) == ("cam0", "cam1")
    assert sticky_order("cam2", (), present=CAMS) == ("cam2",)


def test_standby_config_refuses_negative_values() -> None:
    from mucaslam.select.policy import StandbyConfig

    with pytest.raises(SelectorError, match="standby"):
        StandbyConfig(standby=-1)
    with pytest.raises(SelectorError, match="standby_hold"):
        StandbyConfig(standby_hold=0)
