"""Approximate time synchronisation: gaps for dropped frames (never a shift), skew, modes, bad stamps."""

from __future__ import annotations

import functools
from collections.abc import Iterator

import numpy as np
import pytest
from numpy.typing import NDArray

from mucaslam.core.errors import SyncError
from mucaslam.core.sequence import Sequence, SyncConfig, SyncMode, iter_framesets, synchronise
from mucaslam.core.types import Camera, FrameRef, Image, Rig

MS = 1_000_000
PERIOD = 50 * MS


def grid(n: int, offset_ms: float = 0.0, drop: tuple[int, ...] = ()) -> NDArray[np.int64]:
    return np.array([i * PERIOD + round(offset_ms * MS) for i in range(n) if i not in drop], dtype=np.int64)


def test_dropped_frame_is_a_gap_not_a_shift() -> None:
    plan = synchronise({"a": grid(6), "b": grid(6, 3.0, drop=(2,)), "c": grid(6, -2.0)})
    assert len(plan.timestamps) == 6
    np.testing.assert_array_equal(plan.indices[:, 1], [0, 1, -1, 2, 3, 4])
    np.testing.assert_array_equal(plan.indices[:, 0], np.arange(6))
    rep = plan.report
    assert rep.complete_sets == 5 and rep.gaps == {"a": 0, "b": 1, "c": 0}
    assert rep.unmatched == {"a": 0, "b": 0, "c": 0}
    assert rep.max_skew_ns == 5 * MS and rep.tolerance_ns == PERIOD // 2 - 1
    assert "1 gaps" in "\n".join(rep.lines())


def test_skew_beyond_tolerance_splits_sets() -> None:
    plan = synchronise({"a": grid(4), "b": grid(4, 10.0)}, SyncConfig(tolerance_ms=5.0))
    assert plan.report.complete_sets == 0 and len(plan.timestamps) == 8
    assert plan.report.gaps == {"a": 4, "b": 4}
    wide = synchronise({"a": grid(4), "b": grid(4, 10.0)}, SyncConfig(tolerance_ms=12.0))
    assert wide.report.complete_sets == 4 and wide.report.max_skew_ns == 10 * MS
    np.testing.assert_array_equal(wide.timestamps, grid(4, 5.0))  # median of the set


def test_reference_mode_follows_one_camera() -> None:
    stamps = {"a": grid(10, drop=(4,)), "b": grid(10, 1.0)}
    plan = synchronise(stamps, SyncConfig(mode=SyncMode.REFERENCE, reference="a"))
    np.testing.assert_array_equal(plan.timestamps, stamps["a"])
    assert plan.report.gaps == {"a": 0, "b": 0} and plan.report.unmatched == {"a": 0, "b": 1}
    with pytest.raises(SyncError, match=r"reference camera 'z' not among \['a', 'b'\]"):
        synchronise(stamps, SyncConfig(mode=SyncMode.REFERENCE, reference="z"))


def test_rate_mode_grid() -> None:
    plan = synchronise({"a": grid(10), "b": grid(10, 2.0)}, SyncConfig(mode=SyncMode.RATE, rate_hz=10.0))
    np.testing.assert_array_equal(plan.timestamps, np.arange(5) * 2 * PERIOD)
    np.testing.assert_array_equal(plan.indices[:, 0], [0, 2, 4, 6, 8])
    assert plan.report.unmatched == {"a": 5, "b": 5} and plan.report.complete_sets == 5
    with pytest.raises(SyncError, match=r"rate_hz must be positive, got 0\.0"):
        synchronise({"a": grid(3)}, SyncConfig(mode=SyncMode.RATE, rate_hz=0.0))


@pytest.mark.parametrize(
    ("stamps", "kind"), [([0, PERIOD, PERIOD, 3 * PERIOD], "duplicate"), ([0, 2 * PERIOD, PERIOD], "backwards")]
)
def test_backwards_and_duplicate_stamps_raise(stamps: list[int], kind: str) -> None:
    with pytest.raises(SyncError, match=rf"camera b: {kind} timestamp {PERIOD} ns at frame 2 .*fix the stamps"):
        synchronise({"a": grid(4), "b": np.array(stamps, dtype=np.int64)})


def test_min_cameras_drops_and_counts_sets() -> None:
    plan = synchronise({"a": grid(5), "b": grid(5, drop=(1, 2)), "c": grid(5, drop=(2,))}, SyncConfig(min_cameras=2))
    assert len(plan.timestamps) == 4 and plan.report.dropped_sets == 1
    assert "1 sets dropped" in "\n".join(plan.report.lines())


def test_bad_configs() -> None:
    with pytest.raises(SyncError, match="no cameras"):
        synchronise({})
    with pytest.raises(SyncError, match="tolerance_ms must be positive"):
        synchronise({"a": grid(3)}, SyncConfig(tolerance_ms=0.0))


def _image(value: int) -> Image:
    return np.full((2, 2), value, np.uint8)


class _ListSequence(Sequence):
    def __init__(self, stamps: dict[str, NDArray[np.int64]], lose: tuple[str, int] | None = None) -> None:
        self.name = "mem"
        self.rig = Rig(cameras=tuple(Camera(c, 2, 2, 1.0, 1.0, 0.5, 0.5) for c in stamps))
        self.stamps = stamps
        self.lose = lose
        self.loaded = 0

    def timestamps(self, camera: str) -> NDArray[np.int64]:
        return self.stamps[camera]

    def frames(self, camera: str) -> Iterator[FrameRef]:
        for i, t in enumerate(self.stamps[camera]):
            if self.lose != (camera, i):
                yield FrameRef(camera, int(t), i, f"{camera}#{i}", functools.partial(_image, i))


def test_streamed_framesets_match_the_plan() -> None:
    seq = _ListSequence({"a": grid(5), "b": grid(5, 4.0, drop=(0,))})
    sets = list(seq.framesets())
    assert [s.index for s in sets] == list(range(5)) and len(seq) == 5
    assert sets[0].missing == ("b",) and sets[0].frames["a"] is not None
    assert [s.present for s in sets[1:]] == [("a", "b")] * 4
    assert sets[3].max_skew_ns == 4 * MS
    images = sets[3].images()
    assert images["a"] is not None and int(images["a"][0, 0]) == 3 and int(images["b"][0, 0]) == 2


def test_stream_missing_a_planned_frame_raises() -> None:
    seq = _ListSequence({"a": grid(3), "b": grid(3)}, lose=("b", 1))
    with pytest.raises(SyncError, match="stream ended before frame set 1 of 3"):
        list(iter_framesets(seq))


EPOCH_NS = 1_700_000_000 * 10**9  # real recordings: float64 seconds or ns lose up to 128 ns here


@pytest.mark.parametrize("mode", [SyncMode.AUTO, SyncMode.REFERENCE, SyncMode.RATE])
def test_epoch_stamps_stay_exact_integers(mode: SyncMode) -> None:
    period = 50_000_000
    stamps = {
        "cam0": EPOCH_NS + np.arange(8, dtype=np.int64) * period,
        "cam1": EPOCH_NS + np.arange(8, dtype=np.int64) * period,
        "cam2": EPOCH_NS + 1 + np.arange(8, dtype=np.int64) * period,  # 1 ns skew: the median is still cam0's stamp
    }
    plan = synchronise(stamps, SyncConfig(mode=mode, rate_hz=20.0 if mode is SyncMode.RATE else None))
    assert plan.timestamps.dtype == np.int64
    assert [int(t) for t in plan.timestamps] == [EPOCH_NS + i * period for i in range(8)]


def test_set_stamp_of_two_cameras_is_the_integer_midpoint() -> None:
    plan = synchronise({"a": np.array([EPOCH_NS + 50_000_001]), "b": np.array([EPOCH_NS + 50_000_004])})
    assert int(plan.timestamps[0]) == EPOCH_NS + 50_000_002  # floor of the mean of the two middle stamps
