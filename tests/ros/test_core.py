"""ROS-free logic of the live node: online sync, gaps, timeouts, drop-oldest, selection records, stats."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from mucaslam.core.errors import RosError
from mucaslam.core.sequence import SyncConfig, synchronise
from mucaslam.core.types import Choice, FrameSet, Score
from mucaslam.ros.core import (
    DropOldestQueue,
    LiveSyncConfig,
    LiveSynchronizer,
    Received,
    select_set,
    to_frameset,
)
from mucaslam.ros.stats import ERROR, OK, WARN, NodeStats

CAMS = ("cam0", "cam1", "cam2")
MS = 1_000_000
PERIOD = 50 * MS


def make(config: LiveSyncConfig | None = None, cams=CAMS):
    stats = NodeStats(cams)
    return LiveSynchronizer(cams, config or LiveSyncConfig(), stats), stats


def test_complete_sets_released_in_order_as_soon_as_full():
    sync, stats = make()
    out = []
    for k in range(5):
        t = 100 * MS + k * PERIOD
        for i, cam in enumerate(CAMS):
            released = sync.add(cam, t + i * MS, f"{cam}-{k}", now_ns=t + 3 * MS)
            # nothing goes out before the last camera of the set arrived
            assert len(released) == (1 if i == len(CAMS) - 1 else 0)
            out += released
    assert [s.index for s in out] == list(range(5))
    assert all(s.present == CAMS and not s.excluded for s in out)
    assert out[2].stamp_ns == 100 * MS + 2 * PERIOD + 1 * MS  # median of the three stamps
    assert out[3].frames["cam2"].payload == "cam2-3"
    assert stats.sets == stats.complete_sets == 5
    assert stats.events_total("sync_miss") == 0


def test_lost_frame_gives_a_counted_gap_once_the_camera_moves_on():
    sync, stats = make()
    t0, t1 = 0, PERIOD
    assert sync.add("cam0", t0, "a", 1) == []
    assert sync.add("cam1", t0, "b", 2) == []  # cam2's frame at t0 is lost
    assert sync.add("cam0", t1, "c", 3) == []
    assert sync.add("cam1", t1, "d", 4) == []
    out = sync.add("cam2", t1, "e", 5)  # cam2 moved past t0: both sets are done
    assert [s.stamp_ns for s in out] == [t0, t1]
    assert out[0].frames["cam2"] is None and out[0].present == ("cam0", "cam1")
    assert out[1].present == CAMS
    assert stats.event("sync_miss", "cam2") == 1
    assert stats.complete_sets == 1


def test_frames_beyond_tolerance_open_a_new_set_and_late_frames_are_counted():
    sync, stats = make(LiveSyncConfig(tolerance_ms=10))
    sync.add("cam0", 0, "a", 1)
    assert sync.add("cam1", 9 * MS, "b", 2) == []  # within 10 ms of the set's first stamp: same set
    out = sync.add("cam2", 11 * MS, "c", 3)  # beyond: cam2 moved past set 0, which goes out with a gap
    assert [s.present for s in out] == [("cam0", "cam1")]
    assert stats.event("sync_miss", "cam2") == 1
    assert sync.add("cam0", 12 * MS, "d", 4) == []  # joins the set opened by cam2 at 11 ms
    assert sync.add("cam1", 5 * MS, "e", 5) == []  # older than cam1's last frame: unusable
    assert stats.event("out_of_order", "cam1") == 1
    out = sync.add("cam1", 13 * MS, "f", 6)
    assert [(s.index, s.present) for s in out] == [(1, CAMS)]
    assert out[0].stamp_ns == 12 * MS
    # a frame whose set already went out is late: counted, never released out of order
    assert sync.add("cam2", 15 * MS, "g", 7) == []
    assert stats.event("late", "cam2") == 1
    assert sync._pending == []


def test_silent_camera_is_excluded_after_timeout_and_comes_back():
    cfg = LiveSyncConfig(camera_timeout_s=0.2, max_pending=3)
    sync, stats = make(cfg)
    released = []
    now = 0
    for k in range(20):
        t = k * PERIOD
        now = t + 2 * MS
        for cam in ("cam2", "cam0", "cam1"):  # the returning camera's first frame finds its set open
            if cam == "cam2" and 4 <= k < 14:
                continue  # cam2 silent for 10 frames (0.5 s > timeout)
            released += sync.add(cam, t, k, now)
    released += sync.poll(now + 10 * PERIOD)
    assert [s.index for s in released] == list(range(len(released)))
    assert [s.stamp_ns for s in released] == [k * PERIOD for k in range(20)]  # nothing lost
    gaps = [s.stamp_ns // PERIOD for s in released if s.frames["cam2"] is None]
    assert gaps == list(range(4, 14))
    excluded = [s.stamp_ns // PERIOD for s in released if "cam2" in s.excluded]
    # the first silent sets count as misses (cam2 still active), the rest as excluded
    assert excluded and excluded[-1] == 13 and excluded[0] > 4
    assert stats.event("sync_miss", "cam2") + len(excluded) == 10
    assert stats.event("camera_returned", "cam2") == 1
    assert released[-1].present == CAMS


def test_pending_cap_bounds_waiting_when_a_camera_stalls():
    sync, _ = make(LiveSyncConfig(max_pending=2, camera_timeout_s=10))
    out = []
    for k in range(6):
        out += sync.add("cam0", k * PERIOD, k, k * PERIOD)
        out += sync.add("cam1", k * PERIOD, k, k * PERIOD)
    # cam2 never speaks but is not timed out: at most 2 sets wait, the older ones go out with gaps
    assert len(sync._pending) == 2
    assert [s.stamp_ns for s in out] == [k * PERIOD for k in range(4)]


def test_min_cameras_drops_thin_sets():
    sync, stats = make(LiveSyncConfig(min_cameras=2))
    sync.add("cam0", 0, 0, 0)
    out = sync.add("cam0", PERIOD, 1, 1)
    out += sync.add("cam1", 2 * PERIOD, 2, 2)
    out += sync.add("cam2", 2 * PERIOD, 2, 3)
    assert stats.event("below_min_cameras") >= 1
    assert all(len(s.present) >= 2 for s in out)


def test_unknown_camera_and_bad_config_raise():
    sync, _ = make()
    with pytest.raises(RosError, match="unknown camera 'cam9'"):
        sync.add("cam9", 0, None, 0)
    with pytest.raises(RosError, match="tolerance_ms"):
        LiveSyncConfig(tolerance_ms=0)
    with pytest.raises(RosError, match="unique"):
        LiveSynchronizer(["a", "a"], LiveSyncConfig(), NodeStats(["a"]))


def test_online_sync_matches_offline_sync_on_jittered_streams_with_drops():
    rng = random.Random(3)
    cams = tuple(f"cam{i}" for i in range(6))
    stamps = {}
    for c in cams:
        ts = [1_700_000_000 * 10**9 + k * PERIOD + rng.randint(-3, 3) * MS for k in range(200)]
        stamps[c] = [t for t in ts if rng.random() > 0.05]  # 5% frames lost
    offline = synchronise({c: np.array(v, dtype=np.int64) for c, v in stamps.items()}, SyncConfig(tolerance_ms=20))
    # delivery: each camera in order, cameras interleaved with a random transport delay
    events = sorted(((t + rng.randint(0, 8) * MS, c, t) for c in cams for t in stamps[c]), key=lambda e: e[0])
    sync, stats = make(LiveSyncConfig(tolerance_ms=20), cams)
    released = []
    for arrival, cam, t in events:
        released += sync.add(cam, t, t, arrival)
    released += sync.poll(events[-1][0] + 10**12)
    assert len(released) == len(offline.timestamps)
    assert [s.stamp_ns for s in released] == [int(t) for t in offline.timestamps]
    for s, row in zip(released, offline.indices, strict=True):
        for k, c in enumerate(cams):
            r = s.frames[c]
            assert (r is None) == (row[k] < 0)
            if r is not None:
                assert r.stamp_ns == stamps[c][row[k]]
    assert stats.events_total("sync_miss") == sum(offline.report.gaps.values())


def test_drop_oldest_queue():
    q: DropOldestQueue[int] = DropOldestQueue(2)
    assert q.put(1) == [] and q.put(2) == []
    assert q.put(3) == [1]  # the oldest goes, the producer never blocks
    assert len(q) == 2
    assert q.get(0) == 2 and q.get(0) == 3
    assert q.get(0.01) is None
    # one release of several sets never drops its own sets, only older waiting ones
    q.put(4)
    assert q.put_many([5, 6, 7]) == [4]
    assert [q.get(0), q.get(0), q.get(0)] == [5, 6, 7]
    q.close()
    assert q.get(None) is None
    with pytest.raises(RosError):
        DropOldestQueue(0)


def test_drop_oldest_queue_spares_bursts_but_not_a_slow_selector():
    q: DropOldestQueue[int] = DropOldestQueue(2, grace_ns=50 * MS, hard_cap=6)
    # a timeout releases sets in two bursts 5 ms apart: nothing is dropped
    assert q.put_many([1, 2], now_ns=0) == [] and q.put_many([3, 4], now_ns=5 * MS) == []
    assert len(q) == 4
    # the selector is slow: 100 ms later the waiting sets are stale and make room
    assert q.put(5, now_ns=105 * MS) == [1, 2, 3]
    assert q.put_many(list(range(10, 17)), now_ns=106 * MS) == [4, 5, 10]  # hard cap of 6
    assert len(q) == 6


class BrightestCamera:
    """Stand-in selector: score = mean intensity; argmax over present cameras."""

    def __init__(self) -> None:
        self.calls = 0

    def choose(self, frames: FrameSet, *, timestamp_ns: int | None = None, index: int | None = None) -> Choice:
        self.calls += 1
        scores = []
        for cam, ref in frames.frames.items():
            scores.append(Score(cam, float(ref.load().mean()) if ref is not None else float("nan")))
        usable = [s for s in scores if s.score == s.score]
        chosen = (max(usable, key=lambda s: s.score).camera,) if usable else ()
        return Choice(index or 0, timestamp_ns or 0, chosen, tuple(scores))

    def reset(self) -> None:
        self.calls = 0


def test_select_set_decodes_lazily_and_records_latency():
    sync, stats = make()
    for i, cam in enumerate(CAMS[:2]):
        sync.add(cam, 0, np.full((4, 4), 10 * (i + 1), np.uint8), 1 * MS)
    [synced] = sync.add("cam2", PERIOD, np.zeros((4, 4), np.uint8), 2 * MS) or sync.poll(10**10)
    decoded = []

    def decode(r: Received) -> np.ndarray:
        decoded.append(r.camera)
        return r.payload

    clock = iter([5 * MS, 9 * MS])
    sel = select_set(synced, BrightestCamera(), decode, lambda: next(clock), stats)
    assert sel.chosen == ("cam1",)
    assert sorted(decoded) == ["cam0", "cam1"]  # the gap is never decoded
    assert sel.select_ms == pytest.approx(4.0)
    assert sel.latency_ms == pytest.approx(8.0)  # from the newest frame's arrival (1 ms)
    body = json.loads(json.dumps(sel.to_jsonable("argmax")))
    assert body["chosen"] == ["cam1"] and body["scores"]["cam2"] is None
    assert body["frame_stamps_ns"]["cam2"] is None and body["policy"] == "argmax"
    assert stats.latency.percentiles()["p95"] == pytest.approx(8.0)
    fs = to_frameset(synced, decode)
    assert fs.missing == ("cam2",) and fs.frames["cam0"].origin == "ros:cam0@0"


def test_diagnostics_levels_and_snapshot():
    stats = NodeStats(CAMS)
    for k in range(11):
        stats.on_message("cam0", k * PERIOD)
        stats.on_message("cam1", k * PERIOD)
    stats.count("sync_miss", "cam1")
    stats.on_selection(2.0, 5.0)
    now = 10 * PERIOD
    snap = stats.snapshot(now)
    assert snap["cameras"]["cam0"]["rate_hz"] == pytest.approx(20.0)
    assert snap["cameras"]["cam2"]["silent_s"] is None
    json.dumps(snap)
    diag = {d.name.split(": ")[1]: d for d in stats.diagnostics(now, timeout_s=1.0)}
    assert diag["selection"].level == OK and "p95 latency 5.0 ms" in diag["selection"].message
    assert diag["camera cam0"].level == OK
    assert diag["camera cam1"].level == WARN
    assert diag["camera cam2"].level == ERROR
    stats.on_dropped(3)
    assert stats.diagnostics(now, 1.0)[0].level == WARN


def test_cameras_not_heard_yet_are_waited_for_when_the_stream_starts_late():
    sync, stats = make(LiveSyncConfig(camera_timeout_s=1.0))
    late = 30 * 10**9  # the robot starts publishing 30 s after the node
    assert sync.add("cam0", 0, "a", late) == []
    assert sync.add("cam1", 0, "b", late + 1) == []
    [s] = sync.add("cam2", 0, "c", late + 2)
    assert s.present == CAMS and stats.events_total("sync_miss") == 0
    # a camera that never speaks stops being waited for one timeout after the stream started
    sync2, _ = make(LiveSyncConfig(camera_timeout_s=1.0))
    sync2.add("cam0", 0, "a", late)
    sync2.add("cam1", 0, "b", late)
    [s2] = sync2.poll(late + 2 * 10**9)
    assert s2.excluded == ("cam2",)
