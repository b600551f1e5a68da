"""Counters, rates and latency percentiles of the live node, and their diagnostics (ROS-free).

The node turns :meth:`NodeStats.diagnostics` into ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics``;
:meth:`NodeStats.snapshot` is the same as plain JSON (logs, benchmarks, the ROS 2 node).
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class DiagStatus:
    """One diagnostic entry (mirrors ``diagnostic_msgs/DiagnosticStatus``)."""

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...]


class LatencyWindow:
    """The last ``size`` latencies (ms) with percentiles."""

    def __init__(self, size: int = 2000) -> None:
        self._values: deque[float] = deque(maxlen=size)
        self.total = 0

    def add(self, value_ms: float) -> None:
        self._values.append(value_ms)
        self.total += 1

    def percentiles(self, qs: Sequence[float] = (50.0, 95.0, 99.0)) -> dict[str, float]:
        if not self._values:
            return {f"p{q:g}": float("nan") for q in qs}
        arr = np.fromiter(self._values, dtype=np.float64)
        return {f"p{q:g}": float(np.percentile(arr, q)) for q in qs}

    def __len__(self) -> int:
        return len(self._values)


class RateMeter:
    """Messages per second over the last ``window_s`` seconds (wall clock)."""

    def __init__(self, window_s: float = 5.0) -> None:
        self._window = round(window_s * 1e9)
        self._times: deque[int] = deque()

    def add(self, now_ns: int) -> None:
        self._times.append(now_ns)
        self._trim(now_ns)

    def rate(self, now_ns: int) -> float:
        self._trim(now_ns)
        if len(self._times) < 2:
            return 0.0
        span = max(now_ns - self._times[0], 1)
        return (len(self._times) - 1) * 1e9 / span if span < self._window else len(self._times) * 1e9 / span

    def _trim(self, now_ns: int) -> None:
        while self._times and now_ns - self._times[0] > self._window:
            self._times.popleft()


class NodeStats:
    """Everything the node counts (thread-safe): messages, sets, misses, drops, latency."""

    def __init__(self, cameras: Sequence[str], latency_window: int = 2000, rate_window_s: float = 5.0) -> None:
        self.cameras = tuple(cameras)
        self._lock = threading.Lock()
        self.messages: Counter[str] = Counter()
        self.events: Counter[tuple[str, str]] = Counter()  # (kind, camera or "") -> n
        self.rates = {c: RateMeter(rate_window_s) for c in self.cameras}
        self.last_seen_ns: dict[str, int | None] = dict.fromkeys(self.cameras)
        self.sets = 0
        self.complete_sets = 0
        self.excluded: Counter[str] = Counter()
        self.dropped_sets = 0
        self.selected = 0
        self.latency = LatencyWindow(latency_window)
        self.select_time = LatencyWindow(latency_window)
        self.fusion = False  # set by the odometry fusion: its counters join the snapshot and diagnostics

    def on_message(self, camera: str, now_ns: int) -> None:
        with self._lock:
            self.messages[camera] += 1
            self.last_seen_ns[camera] = now_ns
            self.rates[camera].add(now_ns)

    def count(self, kind: str, camera: str = "", n: int = 1) -> None:
        with self._lock:
            self.events[(kind, camera)] += n

    def on_set(self, complete: bool, excluded: Sequence[str]) -> None:
        with self._lock:
            self.sets += 1
            self.complete_sets += int(complete)
            for cam in excluded:
                self.excluded[cam] += 1

    def on_dropped(self, n: int) -> None:
        with self._lock:
            self.dropped_sets += n

    def on_selection(self, select_ms: float, latency_ms: float) -> None:
        with self._lock:
            self.selected += 1
            self.latency.add(latency_ms)
            self.select_time.add(select_ms)

    def event(self, kind: str, camera: str = "") -> int:
        with self._lock:
            return self.events[(kind, camera)]

    def events_total(self, kind: str) -> int:
        with self._lock:
            return sum(n for (k, _), n in self.events.items() if k == kind)

    def snapshot(self, now_ns: int) -> dict[str, Any]:
        """All counters as plain JSON values."""
        with self._lock:
            per_cam = {
                c: {
                    "messages": self.messages[c],
                    "rate_hz": round(self.rates[c].rate(now_ns), 2),
                    "sync_misses": self.events[("sync_miss", c)],
                    "late": self.events[("late", c)],
                    "out_of_order": self.events[("out_of_order", c)],
                    "excluded_sets": self.excluded[c],
                    "returned": self.events[("camera_returned", c)],
                    "bad_messages": self.events[("bad_message", c)],
                    "resized": self.events[("resized", c)],
                    "model_nan": self.events[("model_nan", c)],
                    "silent_s": (
                        round((now_ns - seen) / 1e9, 3) if (seen := self.last_seen_ns[c]) is not None else None
                    ),
                }
                for c in self.cameras
            }
            out: dict[str, Any] = {
                "sets": self.sets,
                "complete_sets": self.complete_sets,
                "selected": self.selected,
                "dropped_sets": self.dropped_sets,
                "below_min_cameras": self.events[("below_min_cameras", "")],
                "select_errors": self.events[("select_error", "")],
                "latency_ms": self.latency.percentiles(),
                "select_ms": self.select_time.percentiles(),
                "cameras": per_cam,
            }
            if self.fusion:
                out["fusion"] = {
                    "published": self.events[("fused", "both")] + self.events[("fused", "odometry")],
                    "bridged": self.events[("fused", "odometry")],
                    "bad_odometry": self.events[("bad_odometry", "")],
                    "bad_slam_pose": self.events[("bad_slam_pose", "")],
                    "dropped": self.events[("fusion_dropped", "")],
                    "slam_windows_admitted": self.events[("slam_window", "admitted")],
                    "slam_windows_rejected": self.events[("slam_window", "rejected")],
                }
            return out

    def diagnostics(self, now_ns: int, timeout_s: float, node: str = "mucaslam") -> list[DiagStatus]:
        """One status for the node (sets, drops, latency) and one per camera (rate, misses, timeouts)."""
        snap = self.snapshot(now_ns)
        lat: dict[str, float] = snap["latency_ms"]
        sel: dict[str, float] = snap["select_ms"]
        dropped = int(snap["dropped_sets"])
        errors = int(snap["select_errors"])
        level = WARN if dropped or errors else OK
        msg = f"{snap['selected']} sets selected, {dropped} dropped, p95 latency {lat['p95']:.1f} ms"
        if errors:
            msg += f", {errors} skipped on an error"
        values = [
            ("sets", snap["sets"]),
            ("complete_sets", snap["complete_sets"]),
            ("selected", snap["selected"]),
            ("dropped_sets", dropped),
            ("below_min_cameras", snap["below_min_cameras"]),
            ("select_errors", errors),
        ]
        values += [(f"latency_{k}_ms", f"{v:.2f}") for k, v in lat.items()]
        values += [(f"select_{k}_ms", f"{v:.2f}") for k, v in sel.items()]
        out = [DiagStatus(f"{node}: selection", level, msg, tuple((k, str(v)) for k, v in values))]
        cams: dict[str, dict[str, Any]] = snap["cameras"]
        for cam, info in cams.items():
            silent = info["silent_s"]
            if silent is None:
                c_level, c_msg = ERROR, "no message yet"
            elif silent > timeout_s:
                c_level, c_msg = ERROR, f"silent for {silent:.1f} s: excluded from selection"
            elif info["bad_messages"] or info["model_nan"] or info["resized"]:
                c_level = WARN
                c_msg = f"{info['rate_hz']:.1f} Hz, {info['bad_messages']} undecodable messages, " \
                        f"{info['model_nan']} NaN scores, {info['resized']} size changes"
            elif info["sync_misses"] or info["late"]:
                c_level, c_msg = WARN, f"{info['rate_hz']:.1f} Hz, {info['sync_misses']} sync misses"
            else:
                c_level, c_msg = OK, f"{info['rate_hz']:.1f} Hz"
            out.append(DiagStatus(f"{node}: camera {cam}", c_level, c_msg, tuple((k, str(v)) for k, v in info.items())))
        if "fusion" in snap:
            out.append(_fusion_status(snap["fusion"], node))
        return out


def _fusion_status(fusion: dict[str, int], node: str) -> DiagStatus:
    bad = fusion["bad_odometry"] + fusion["bad_slam_pose"]
    msg = f"{fusion['published']} fused poses, {fusion['bridged']} bridged by odometry"
    if bad:
        msg += f", {fusion['bad_odometry']} malformed odometry and {fusion['bad_slam_pose']} SLAM pose messages skipped"
    return DiagStatus(f"{node}: fusion", WARN if bad else OK, msg, tuple((k, str(v)) for k, v in fusion.items()))
