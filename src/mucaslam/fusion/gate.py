"""The gate that keeps a fused trajectory from losing to odometry alone: consistency tests, never ground truth.

The batch fusion (:func:`mucaslam.fusion.core.fuse`) first solves with every SLAM segment. Then:

1. **Segment test.** Each segment's metric body motion (its factors composed at its solved scale) is compared with
   odometry's over windows of about ``gate_window_m`` of odometry path (or ``gate_window_rad`` of turn). The
   difference is whitened by what the two can disagree by: the odometry drift over that window (the
   :class:`~mucaslam.fusion.graph.FusionConfig` odometry sigmas summed linearly, since wheel-scale and
   track-width errors are systematic, plus the lateral error a heading error causes) and SLAM's own sigmas;
   ``z = max(rotation z, translation z)``.
2. **Weights.** A segment whose median ``z`` exceeds ``gate_drop_z`` is dropped (it disagrees with odometry). The
   others keep a sigma inflation: ``max(1, median z)``, times ``sqrt(gate_min_factors / factors)`` for a short
   segment, ``sqrt(gate_ref_points / map points)`` for a thin map (when the SLAM reported its map points) and
   ``cv / gate_scale_cv`` for a segment whose local scale wanders (``cv``: the spread of its local scales).
3. **Final check.** The fused trajectory is compared with odometry over the same windows, whitened by the
   odometry drift alone: a window where the fused motion departs from odometry's by more than ``gate_final_z``
   sigmas is one where SLAM pulled the trajectory further than odometry can be wrong. No SLAM factor may touch
   its frame sets in the next solve (odometry bridges them); after ``gate_passes`` solves with windows still
   failing, the result is odometry alone.

Every decision is counted in :class:`GateReport` (the ``gate`` block of a run's ``summary.json``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.poses import rotation_angle
from mucaslam.fusion.graph import FusionConfig, slam_measurement, slam_sigmas

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SegmentVerdict:
    """The gate's decision on one segment: ``kept``, ``down-weighted`` (``weight`` > 1) or ``dropped``."""

    segment: str
    factors: int
    windows: int
    z_median: float
    z_max: float
    weight: float
    verdict: str


@dataclass(frozen=True)
class GateReport:
    segments: tuple[SegmentVerdict, ...]
    dropped: int
    down_weighted: int
    solves: int
    failed_windows: int  # windows of the last solve still departing from odometry (0 unless fell back)
    blocked_frames: int  # frame sets no SLAM factor was allowed to touch
    fallback: bool  # True: the result is odometry alone


class OdometryEnvelope:
    """Path length and turn along the odometry, and how far odometry can be wrong between two frame sets.

    Built from a whole trajectory (the batch gate) or grown one pose at a time (:meth:`append`, the live gate)."""

    def __init__(self, odometry: Sequence[F64] | F64, config: FusionConfig) -> None:
        self.config = config
        self.odometry: list[F64] = []
        self.path: list[float] = []
        self.turn: list[float] = []
        for pose in np.asarray(odometry, dtype=np.float64).reshape(-1, 4, 4):
            self.append(pose)

    def append(self, pose: F64) -> None:
        pose = np.asarray(pose, dtype=np.float64)
        if self.odometry:
            step = np.linalg.inv(self.odometry[-1]) @ pose
            self.path.append(self.path[-1] + float(np.linalg.norm(step[:3, 3])))
            self.turn.append(self.turn[-1] + rotation_angle(step[:3, :3]))
        else:
            self.path.append(0.0)
            self.turn.append(0.0)
        self.odometry.append(pose)

    def spans_window(self, i: int, j: int) -> bool:
        """Whether ``i -> j`` covers a gate window: ``gate_window_m`` of path or ``gate_window_rad`` of turn."""
        c = self.config
        return self.path[j] - self.path[i] >= c.gate_window_m or self.turn[j] - self.turn[i] >= c.gate_window_rad

    def sigmas(self, i: int, j: int) -> tuple[float, float]:
        """``(rotation rad, translation m)`` sigma of odometry's relative motion from frame set ``i`` to ``j``."""
        c = self.config
        length, turn, n = self.path[j] - self.path[i], self.turn[j] - self.turn[i], max(j - i, 1)
        rot = c.odom_floor_rad * math.sqrt(n) + c.odom_rot_per_rad * turn + c.odom_rot_per_m * length
        trans = c.odom_floor_m * math.sqrt(n) + c.odom_trans_per_m * length + 0.5 * length * rot
        return float(rot), float(trans)

    def window_end(self, i: int, last: int) -> int:
        """The first frame set after ``i`` (up to ``last``) a window's worth of path or turn away."""
        c = self.config
        j = i + 1
        while j < last and self.path[j] - self.path[i] < c.gate_window_m and self.turn[j] - self.turn[i] < \
                c.gate_window_rad:
            j += 1
        return j

    def z(self, i: int, j: int, motion: F64, extra_rot: float = 0.0, extra_trans: float = 0.0) -> float:
        """How many sigmas a relative motion ``i -> j`` departs from odometry's (``extra_*``: its own sigmas)."""
        odo = np.linalg.inv(self.odometry[i]) @ self.odometry[j]
        rot, trans = self.sigmas(i, j)
        rot, trans = math.hypot(rot, extra_rot), math.hypot(trans, extra_trans)
        e_rot = rotation_angle(motion[:3, :3].T @ odo[:3, :3])
        e_trans = float(np.linalg.norm(motion[:3, 3] - odo[:3, 3]))
        return max(e_rot / rot, e_trans / trans)


Factor = tuple[int, int, F64, F64, F64]  # (i, j, map-frame camera motion dC, T_body_cam_i, T_body_cam_j)


def window_z(envelope: OdometryEnvelope, factors: Sequence[Factor], log_scale: float) -> float:
    """``z`` of consecutive factors composed at ``log_scale`` against odometry over the frame sets they span."""
    c = envelope.config
    M, var_rot, var_trans = np.eye(4), 0.0, 0.0
    for fi, fj, dC, T_i, T_j in factors:
        M = M @ slam_measurement(dC, T_i, T_j, log_scale)
        rot, trans = slam_sigmas(c, fj - fi, envelope.path[fj] - envelope.path[fi])
        var_rot += rot**2
        var_trans += trans**2
    return envelope.z(factors[0][0], factors[-1][1], M, math.sqrt(var_rot), math.sqrt(var_trans))


def segment_windows(envelope: OdometryEnvelope, factors: Sequence[Factor], log_scale: float) -> list[float]:
    """``z`` of each window of a segment's consecutive factors."""
    out: list[float] = []
    start = 0
    while start < len(factors):
        end = start + 1
        while end < len(factors) and not envelope.spans_window(factors[start][0], factors[end - 1][1]):
            end += 1
        out.append(window_z(envelope, factors[start:end], log_scale))
        start = end
    return out


class CausalGate:
    """The live path's gate: each segment's factors wait until they span one window, and enter the graph only if
    that window agrees with odometry within ``gate_drop_z`` sigmas (at the segment's scale then: odometry's path
    over the map's, over its last ``scale_window`` observations).

    iSAM2 keeps what it was given, so a window is judged once, when it completes; a segment that drifts away
    loses its later windows, not the ones already admitted. The factors lag the frame sets by up to one window
    (odometry bridges them meanwhile). A segment's last, shorter window is judged when it ends (:meth:`close`),
    as the batch gate judges it."""

    def __init__(self, config: FusionConfig) -> None:
        self.config = config
        self.envelope = OdometryEnvelope(np.zeros((0, 4, 4)), config)
        self.waiting: dict[str, tuple[list[tuple[Factor, Any]], float]] = {}  # factors and the latest log scale
        self.admitted = 0  # windows
        self.rejected = 0

    def offer(self, segment: str, factors: Sequence[tuple[Factor, Any]], log_scale: float
              ) -> list[tuple[Factor, Any]]:
        """Add a segment's new factors (each with its caller's payload); returns the ones admitted now."""
        waiting = [*self.waiting.get(segment, ([], log_scale))[0], *factors]
        out: list[tuple[Factor, Any]] = []
        start = 0
        for end in range(1, len(waiting) + 1):  # every full window, in order
            if self.envelope.spans_window(waiting[start][0][0], waiting[end - 1][0][1]):
                out += self._judge(waiting[start:end], log_scale)
                start = end
        self.waiting[segment] = (waiting[start:], log_scale)
        return out

    def close(self, segment: str) -> list[tuple[Factor, Any]]:
        """The segment ended (a cut, a new map): judge what still waits; returns the factors admitted."""
        waiting, log_scale = self.waiting.pop(segment, ([], 0.0))
        return self._judge(waiting, log_scale) if waiting else []

    def _judge(self, window: list[tuple[Factor, Any]], log_scale: float) -> list[tuple[Factor, Any]]:
        if window_z(self.envelope, [f for f, _ in window], log_scale) > self.config.gate_drop_z:
            self.rejected += 1
            return []
        self.admitted += 1
        return window


def segment_weight(
    config: FusionConfig, z: Sequence[float], factors: int, scales: Sequence[float], map_points: Sequence[int]
) -> tuple[float, str]:
    """The sigma inflation of a segment (``inf``: dropped) and its verdict, from its window ``z`` and its data."""
    if not z or factors == 0:
        return math.inf, "dropped"
    z_med = float(np.median(z))
    if z_med > config.gate_drop_z:
        return math.inf, "dropped"
    weight = max(1.0, z_med)
    if factors < config.gate_min_factors:
        weight *= math.sqrt(config.gate_min_factors / factors)
    known = [p for p in map_points if p > 0]
    if known and config.gate_ref_points > 0:
        weight *= max(1.0, math.sqrt(config.gate_ref_points / max(float(np.median(known)), 1.0)))
    if len(scales) >= 3 and config.gate_scale_cv > 0:
        cv = float(np.std(scales)) / max(float(np.mean(scales)), 1e-12)
        weight *= max(1.0, cv / config.gate_scale_cv)
    return weight, "kept" if weight <= 1.0 else "down-weighted"


def failing_windows(envelope: OdometryEnvelope, poses: F64) -> list[tuple[int, int]]:
    """Windows ``(i, j)`` where the fused motion departs from odometry's by more than ``gate_final_z`` sigmas."""
    last = len(poses) - 1
    out: list[tuple[int, int]] = []
    i = 0
    while i < last:
        j = envelope.window_end(i, last)
        if envelope.z(i, j, np.linalg.inv(poses[i]) @ poses[j]) > envelope.config.gate_final_z:
            out.append((i, j))
        i = j
    return out
