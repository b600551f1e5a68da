"""ROS-free heart of the live node: online time sync, drop-oldest hand-off, camera timeouts, selection.

The ROS 1 node (:mod:`mucaslam.ros.node`) and the ROS 2 node only move messages in and out; everything
that decides something lives here, driven by explicit clocks so tests can script it.

Online synchronisation follows the offline rule of :mod:`mucaslam.core.sequence` (``auto`` mode): a frame
joins the pending set whose first stamp is nearest and within the tolerance and that has no frame of its
camera yet; otherwise it opens a new set. A pending set is released, in stamp order, as soon as

* every *active* camera has a frame in it (the normal case), or
* every active camera still missing from it has already delivered a later frame (its frame for this
  set was lost: a counted sync miss, the set goes out with a gap), or
* it is older than ``camera_timeout`` in wall time, or more than ``max_pending`` sets wait (a silent
  camera must not stall the stream; these bound the latency a fault can add).

A camera is active while it has published within ``camera_timeout``; a camera that stops is excluded
(sets no longer wait for it, it shows as a gap) and is included again with its next frame.

Released sets go through a :class:`DropOldestQueue` of a few slots to the selection worker: when the
selector falls behind, the oldest waiting sets are dropped (and counted) instead of building a backlog.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

from mucaslam.core.config import opt
from mucaslam.core.errors import ImageDecodeError, RosError
from mucaslam.core.sequence import median_ns
from mucaslam.core.types import Choice, FrameRef, FrameSet, Image
from mucaslam.ros.stats import NodeStats

P = TypeVar("P")
T = TypeVar("T")


@dataclass(frozen=True)
class LiveSyncConfig:
    """How live camera messages are grouped into frame sets."""

    tolerance_ms: float = opt(24.0, "max distance of a frame's stamp from its set's first stamp (20 Hz: < 25)")
    camera_timeout_s: float = opt(1.0, "a camera silent this long is excluded until it publishes again")
    max_pending: int = opt(4, "sets waiting for missing frames; beyond this the oldest goes out with gaps")
    queue_size: int = opt(2, "released sets waiting for the selector; beyond this the oldest is dropped")
    burst_ms: float = opt(50.0, "sets released within this of each other (a timeout's burst) are not dropped")
    min_cameras: int = opt(1, "drop (and count) sets with fewer cameras present than this")

    def __post_init__(self) -> None:
        if not self.tolerance_ms > 0:
            raise RosError(f"tolerance_ms must be positive, got {self.tolerance_ms}")
        if not self.camera_timeout_s > 0:
            raise RosError(f"camera_timeout_s must be positive, got {self.camera_timeout_s}")
        if self.max_pending < 1 or self.queue_size < 1:
            raise RosError(f"max_pending and queue_size must be >= 1, got {self.max_pending} and {self.queue_size}")
        if self.min_cameras < 1:
            raise RosError(f"min_cameras must be >= 1, got {self.min_cameras}")


@dataclass(frozen=True)
class Received(Generic[P]):
    """One camera message as it arrived: stamp, the message itself, arrival (wall clock, ns)."""

    camera: str
    stamp_ns: int
    index: int  # position in this camera's own stream
    payload: P
    arrival_ns: int


@dataclass(frozen=True)
class SyncedSet(Generic[P]):
    """A released frame set: a message or a gap per camera (rig order), plus why gaps are there."""

    index: int
    stamp_ns: int
    frames: Mapping[str, Received[P] | None]
    excluded: tuple[str, ...]  # cameras left out because they timed out
    released_ns: int

    @property
    def present(self) -> tuple[str, ...]:
        return tuple(c for c, r in self.frames.items() if r is not None)

    @property
    def last_arrival_ns(self) -> int:
        return max((r.arrival_ns for r in self.frames.values() if r is not None), default=self.released_ns)


@dataclass
class _Pending(Generic[P]):
    anchor_ns: int
    opened_ns: int
    frames: dict[str, Received[P]] = field(default_factory=dict)


class LiveSynchronizer(Generic[P]):
    """Approximate-time sync of live camera messages (thread-safe; see the module doc for the rules)."""

    def __init__(self, cameras: Sequence[str], config: LiveSyncConfig, stats: NodeStats) -> None:
        if not cameras:
            raise RosError("no cameras to synchronise: give at least one camera topic")
        if len(set(cameras)) != len(cameras):
            raise RosError(f"camera names must be unique, got {list(cameras)}")
        self.cameras = tuple(cameras)
        self.config = config
        self.stats = stats
        self._tol = round(config.tolerance_ms * 1e6)
        self._timeout = round(config.camera_timeout_s * 1e9)
        self._first_ns: int | None = None
        self._pending: list[_Pending[P]] = []
        self._last_seen: dict[str, int | None] = dict.fromkeys(self.cameras)
        self._last_stamp: dict[str, int | None] = dict.fromkeys(self.cameras)
        self._count: dict[str, int] = dict.fromkeys(self.cameras, 0)
        self._released_anchor: int | None = None
        self._next_index = 0
        self._lock = threading.Lock()

    def active(self, now_ns: int) -> tuple[str, ...]:
        """Cameras a set waits for: heard within the timeout; one never heard is waited for until the
        timeout has passed since the first message of any camera (the node may start long before the robot)."""
        out = []
        for cam in self.cameras:
            seen = self._last_seen[cam]
            ref = seen if seen is not None else (self._first_ns if self._first_ns is not None else now_ns)
            if now_ns - ref <= self._timeout:
                out.append(cam)
        return tuple(out)

    def add(self, camera: str, stamp_ns: int, payload: P, now_ns: int) -> list[SyncedSet[P]]:
        """Take one message; return the sets this releases (oldest first)."""
        if camera not in self._last_seen:
            raise RosError(f"message from unknown camera {camera!r}; cameras are {list(self.cameras)}")
        with self._lock:
            self.stats.on_message(camera, now_ns)
            if self._first_ns is None:
                self._first_ns = now_ns
            last = self._last_stamp[camera]
            if last is not None and stamp_ns <= last:
                self.stats.count("out_of_order", camera)  # duplicate or backwards stamp: unusable
                return []
            seen = self._last_seen[camera]
            if seen is not None and now_ns - seen > self._timeout:
                self.stats.count("camera_returned", camera)
            self._last_seen[camera] = now_ns
            self._last_stamp[camera] = stamp_ns
            index = self._count[camera]
            self._count[camera] = index + 1
            if self._released_anchor is not None and stamp_ns <= self._released_anchor + self._tol:
                self.stats.count("late", camera)  # its set already went out with a gap
                return self._release(now_ns)
            target = self._find(camera, stamp_ns)
            if target is None:
                target = _Pending(anchor_ns=stamp_ns, opened_ns=now_ns)
                self._pending.append(target)
                self._pending.sort(key=lambda p: p.anchor_ns)
            target.frames[camera] = Received(camera, stamp_ns, index, payload, now_ns)
            return self._release(now_ns)

    def poll(self, now_ns: int) -> list[SyncedSet[P]]:
        """Release what the clock alone releases (timeouts); call this a few times a second."""
        with self._lock:
            return self._release(now_ns)

    def _find(self, camera: str, stamp_ns: int) -> _Pending[P] | None:
        best: _Pending[P] | None = None
        for p in self._pending:
            dist = abs(p.anchor_ns - stamp_ns)
            if camera not in p.frames and dist <= self._tol and (best is None or dist < abs(best.anchor_ns - stamp_ns)):
                best = p
        return best

    def _done(self, p: _Pending[P], active: tuple[str, ...], now_ns: int) -> bool:
        for cam in active:
            if cam in p.frames:
                continue
            last = self._last_stamp[cam]
            if last is None or last <= p.anchor_ns + self._tol:
                return now_ns - p.opened_ns > self._timeout  # still waiting for this camera
        return True

    def _release(self, now_ns: int) -> list[SyncedSet[P]]:
        active = self.active(now_ns)
        done = [self._done(p, active, now_ns) for p in self._pending]
        # Release in stamp order: everything up to the newest finished set, and the oldest beyond the cap.
        upto = max((i + 1 for i, d in enumerate(done) if d), default=0)
        upto = max(upto, len(self._pending) - self.config.max_pending)
        out = []
        for p in self._pending[:upto]:
            s = self._emit(p, active, now_ns)
            if s is not None:
                out.append(s)
        del self._pending[:upto]
        return out

    def _emit(self, p: _Pending[P], active: tuple[str, ...], now_ns: int) -> SyncedSet[P] | None:
        frames = {c: p.frames.get(c) for c in self.cameras}
        excluded = tuple(c for c in self.cameras if c not in active and c not in p.frames)
        for cam in self.cameras:
            if frames[cam] is None and cam not in excluded:
                self.stats.count("sync_miss", cam)
        self._released_anchor = max(p.anchor_ns, self._released_anchor or p.anchor_ns)
        if len(p.frames) < self.config.min_cameras:
            self.stats.count("below_min_cameras")
            return None
        index = self._next_index
        self._next_index += 1
        self.stats.on_set(len(p.frames) == len(self.cameras), excluded)
        # the set's stamp exactly as the offline sync computes it (an integer median, never through float64)
        return SyncedSet(index, median_ns([r.stamp_ns for r in p.frames.values()]), frames, excluded, now_ns)


class DropOldestQueue(Generic[T]):
    """A bounded hand-off between threads that drops the oldest items when full (never blocks the producer).

    "Full" means more than ``maxlen`` items, except that items which arrived within ``grace_ns`` of the
    newest are never dropped to make room: a camera timing out releases several waiting sets within a few
    milliseconds, and dropping them would punish the stream for the synchroniser's wait, not for a slow
    selector. A selector that cannot keep up sees the items age past the grace and loses the oldest;
    ``hard_cap`` bounds the queue in every case.
    """

    def __init__(self, maxlen: int, grace_ns: int = 0, hard_cap: int | None = None) -> None:
        if maxlen < 1:
            raise RosError(f"queue size must be >= 1, got {maxlen}")
        self._items: deque[tuple[int, T]] = deque()
        self._maxlen = maxlen
        self._grace = grace_ns
        self._cap = max(hard_cap or 4 * maxlen, maxlen)
        self._cond = threading.Condition()
        self._closed = False

    def put(self, item: T, now_ns: int = 0) -> list[T]:
        """Add an item; return what was dropped to make room (oldest first)."""
        return self.put_many([item], now_ns)

    def put_many(self, items: Sequence[T], now_ns: int = 0) -> list[T]:
        """Add the items one release produced (they never push each other out); return what was dropped."""
        with self._cond:
            dropped = []
            while self._items and (
                len(self._items) + len(items) > self._cap
                or (len(self._items) + len(items) > self._maxlen and now_ns - self._items[0][0] >= self._grace)
            ):
                dropped.append(self._items.popleft()[1])
            self._items.extend((now_ns, item) for item in items)
            while len(self._items) > self._cap:
                dropped.append(self._items.popleft()[1])
            self._cond.notify()
            return dropped

    def get(self, timeout_s: float | None = None) -> T | None:
        """The oldest waiting item, or None after ``timeout_s`` or once closed and empty."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout_s)
            return self._items.popleft()[1] if self._items else None

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class SetSelector(Protocol):
    """What the node needs of a selector (``mucaslam.select.selector.Selector`` has it)."""

    def choose(self, frames: FrameSet, *, timestamp_ns: int | None = None, index: int | None = None) -> Choice: ...

    def reset(self) -> None: ...


@dataclass(frozen=True)
class Selection(Generic[P]):
    """One processed set: the policy's choice and where the time went (ms)."""

    synced: SyncedSet[P]
    choice: Choice
    select_ms: float  # decode + score + policy
    latency_ms: float  # newest frame of the set arriving -> choice made (publishing adds ~0.1 ms)

    @property
    def chosen(self) -> tuple[str, ...]:
        return self.choice.chosen

    def payload(self, camera: str) -> P:
        r = self.synced.frames.get(camera)
        if r is None:
            raise RosError(f"camera {camera!r} has no frame in set {self.synced.index}")
        return r.payload

    def to_jsonable(self, policy: str = "") -> dict[str, Any]:
        """The body of the ``mucaslam/selection`` message."""
        s = self.synced
        return {
            "index": s.index,
            "stamp_ns": s.stamp_ns,
            "chosen": list(self.choice.chosen),
            "scores": {sc.camera: _finite(sc.score) for sc in self.choice.scores},
            "probabilities": {sc.camera: _finite(sc.probability) for sc in self.choice.scores},
            "present": list(s.present),
            "excluded": list(s.excluded),
            "frame_stamps_ns": {c: (r.stamp_ns if r is not None else None) for c, r in s.frames.items()},
            "select_ms": round(self.select_ms, 3),
            "latency_ms": round(self.latency_ms, 3),
            "policy": policy,
        }


def _finite(value: float | None) -> float | None:
    if value is None or value != value or value in (float("inf"), float("-inf")):
        return None
    return float(value)


def to_frameset(
    synced: SyncedSet[P], decode: Callable[[Received[P]], Image], stats: NodeStats | None = None,
    decoded: set[str] | None = None,
) -> FrameSet:
    """A :class:`FrameSet` whose frames decode their message only when the selector loads them.

    A message that cannot be decoded (unknown encoding, a step smaller than a row, data shorter than
    ``height x step``) is counted per camera as ``bad_message`` in ``stats``; the selector treats it as a
    missing frame. Cameras whose image decoded are added to ``decoded``.
    """
    frames: dict[str, FrameRef | None] = {}

    def load(r: Received[P]) -> Image:
        try:
            img = decode(r)
        except ImageDecodeError:
            if stats is not None:
                stats.count("bad_message", r.camera)
            raise
        if decoded is not None:
            decoded.add(r.camera)
        return img

    for cam, r in synced.frames.items():
        if r is None:
            frames[cam] = None
            continue
        frames[cam] = FrameRef(
            camera=cam,
            timestamp_ns=r.stamp_ns,
            index=r.index,
            origin=f"ros:{cam}@{r.stamp_ns}",
            loader=(lambda r=r: load(r)),  # type: ignore[misc]
        )
    return FrameSet(index=synced.index, timestamp_ns=synced.stamp_ns, frames=frames)


def select_set(
    synced: SyncedSet[P],
    selector: SetSelector,
    decode: Callable[[Received[P]], Image],
    clock_ns: Callable[[], int],
    stats: NodeStats,
) -> Selection[P]:
    """Run the selector (and its policy) on one released set and record its latency.

    A camera whose image decoded but whose score is NaN or infinite is counted as ``model_nan`` (the
    model failed on it; the policy sees it as absent for this set).
    """
    start = clock_ns()
    decoded: set[str] = set()
    frameset = to_frameset(synced, decode, stats, decoded)
    choice = selector.choose(frameset, timestamp_ns=synced.stamp_ns, index=synced.index)
    end = clock_ns()
    for score in choice.scores:
        if score.camera in decoded and not math.isfinite(score.score):
            stats.count("model_nan", score.camera)
    select_ms = (end - start) / 1e6
    latency_ms = (end - synced.last_arrival_ns) / 1e6
    stats.on_selection(select_ms, latency_ms)
    return Selection(synced, choice, select_ms, latency_ms)
