"""Wheel odometry + SLAM map segments fused into one metric body trajectory (extra ``gtsam``).

A *segment* is one SLAM instance's map (its caller names them: ``slam/`` by instance and map id, the live path by
gaps without a pose). Every frame set gets a body pose; odometry links consecutive frame sets and each segment
adds relative-pose factors between its consecutive observations with one unknown scale
(factors: :mod:`mucaslam.fusion.graph`).

:class:`FusionCore` consumes the frame sets in time order and decides, causally, what enters the graph, so
the offline batch (:func:`fuse`, Levenberg-Marquardt) and the live path (:class:`IncrementalFusion`,
iSAM2) build the same factors:

* a segment's factors wait until odometry has moved its camera ``scale_min_motion_m`` (path length): the
  ratio of odometry's camera path to the map's over that stretch gives its first scale (the *reference*);
* after that, every observation measures the local scale over the last ``scale_window`` observations;
  when it leaves ``[ref / scale_factor, ref * scale_factor]`` (a scale collapse at an on-the-spot turn,
  or drift on weak texture) the segment is cut: later observations of that map form a new segment with
  its own scale, and the event is recorded (``scale_breaks``). The one or two factors between the
  collapse and its detection are left to the robust loss.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

import mucaslam.fusion.gate as gate
from mucaslam.core.errors import FusionError
from mucaslam.core.poses import rotation_angle
from mucaslam.fusion.graph import FactorBuilder, FusionConfig, S, X


def revisit_sigma(config: FusionConfig, revisit: Revisit) -> float:
    """A revisit's yaw sigma: as uncertain as its camera pairs disagree, never below ``revisit_yaw_rad``; one pair
    gives no such evidence and gets 3 x ``revisit_yaw_rad``. On the tuning render one 4.5 deg wrong revisit among
    34 moved the fused ATE from 0.56 to 0.80 x odometry with one sigma for all; with these 0.56-0.60 x."""
    if revisit.views < 2:
        return 3.0 * config.revisit_yaw_rad
    return max(config.revisit_yaw_rad, revisit.spread_rad)

log = logging.getLogger(__name__)

SOURCES = ("slam", "odometry", "both")


@dataclass(frozen=True)
class Observation:
    """One tracked SLAM pose at a frame set: its segment (instance and map), camera and ``T_map_cam``."""

    segment: str
    camera: str
    pose_wc: NDArray[np.float64]
    map_points: int = 0  # map points the SLAM tracked in this frame (0: unknown)


@dataclass(frozen=True)
class Revisit:
    """The body's yaw from frame set ``first`` to frame set ``second`` (``first < second``), measured where the robot
    came back to a place it had seen (``slam/revisits.py``): a loop closure that holds the heading only."""

    first: int
    second: int
    yaw_rad: float
    views: int = 1  # camera pairs whose two-view yaws it is the median of
    spread_rad: float = 0.0  # their range (largest minus smallest yaw; 0 with one pair)


@dataclass
class _Segment:
    name: str
    var: int | None = None
    last: tuple[int, NDArray[np.float64], str] | None = None
    window: deque[tuple[NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=deque)
    rotations: deque[tuple[NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=deque)
    ref_scale: float | None = None
    pending: list[tuple[int, int, NDArray[np.float64], str, str, float]] = field(default_factory=list)


@dataclass
class SegmentRecord:
    """What a segment put into the graph: its scale variable, its factors, its local scales and map points."""

    name: str
    var: int
    factors: list[tuple[int, int, NDArray[np.float64], str, str]] = field(default_factory=list)
    scales: list[float] = field(default_factory=list)
    map_points: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class ScaleBreak:
    """A segment cut: ``kind`` ``scale`` (local scale outside the band around the reference; the two values are
    scales) or ``rotation`` (the SLAM's rotation over the window against odometry's; the two values are angles)."""

    frame: int
    segment: str
    local_scale: float
    ref_scale: float
    kind: str = "scale"


@dataclass(frozen=True)
class FusedTrajectory:
    """The fused body poses ``T_odom_body`` at every frame set, the source of each and the scale breaks."""

    stamps_ns: NDArray[np.int64]
    poses: NDArray[np.float64]
    sources: tuple[str, ...]
    breaks: tuple[ScaleBreak, ...]
    segments: int
    segment_scales: tuple[float, ...]
    gate: Any = None  # the GateReport of the batch fusion (mucaslam.fusion.gate); None on the live path
    revisits: int = 0  # revisit factors in the graph that gave these poses

    @property
    def slam_share(self) -> float:
        """Share of frame sets constrained by a SLAM factor."""
        return float(np.mean([s != "odometry" for s in self.sources])) if self.sources else 0.0


class FusionCore:
    """Turns frame sets (odometry pose + SLAM observations) into factors and initial values, causally."""

    def __init__(
        self,
        config: FusionConfig,
        T_body_cam: Mapping[str, NDArray[np.float64]],
        weights: Mapping[str, float] | None = None,
        blocked: frozenset[int] = frozenset(),
        causal_gate: gate.CausalGate | None = None,
    ) -> None:
        """``weights``: sigma inflation per segment name (``inf``: the segment is dropped); ``blocked``: frame sets
        no SLAM factor may touch (where the gate fell back to odometry); ``causal_gate``: the live path's gate
        (each segment's factors enter one agreeing window at a time)."""
        self.config = config
        self.causal_gate = causal_gate
        self.weights = dict(weights or {})
        self.blocked = blocked
        self.records: dict[str, SegmentRecord] = {}
        self.T_body_cam = {k: np.asarray(v, dtype=np.float64) for k, v in T_body_cam.items()}
        self.builder = FactorBuilder(config)
        self.gtsam = self.builder.gtsam
        self.segments: dict[str, _Segment] = {}
        self.n_scales = 0
        self.scale_init: list[float] = []
        self.breaks: list[ScaleBreak] = []
        self.constrained: set[int] = set()
        self.odometry: list[NDArray[np.float64]] = []
        self.anchor: NDArray[np.float64] | None = None  # the estimate of the last pose (iSAM2 updates it)

    @property
    def frames(self) -> int:
        return len(self.odometry)

    def add(self, odom_pose: NDArray[np.float64], observations: Sequence[Observation]) -> tuple[Any, Any]:
        """Factors and new values of the next frame set; returns ``(NonlinearFactorGraph, Values)``."""
        g = self.gtsam
        graph, values = g.NonlinearFactorGraph(), g.Values()
        k = self.frames
        odom_pose = np.asarray(odom_pose, dtype=np.float64)
        if k == 0:
            graph.add(self.builder.pose_prior(0, odom_pose))
            initial = odom_pose
        else:
            prev = self.odometry[-1]
            graph.add(self.builder.odometry_factor(k - 1, prev, odom_pose))
            base = self.anchor if self.anchor is not None else prev
            initial = base @ np.linalg.inv(prev) @ odom_pose
        self.odometry.append(odom_pose)
        if self.causal_gate is not None:
            self.causal_gate.envelope.append(odom_pose)
        self.anchor = initial
        values.insert(X(k), g.Pose3(initial))
        for obs in observations:
            self._observe(k, obs, graph, values)
        return graph, values

    def _camera(self, camera: str) -> NDArray[np.float64]:
        T = self.T_body_cam.get(camera)
        if T is None:
            raise FusionError(f"camera {camera!r} is not in the rig ({sorted(self.T_body_cam)})")
        return T

    def _observe(self, k: int, obs: Observation, graph: Any, values: Any) -> None:
        seg = self.segments.get(obs.segment)
        if seg is None:
            seg = self.segments[obs.segment] = _Segment(obs.segment)
        pose = np.asarray(obs.pose_wc, dtype=np.float64).reshape(4, 4)
        odo_cam = (self.odometry[k] @ self._camera(obs.camera))[:3, 3]
        seg.window.append((pose[:3, 3].copy(), odo_cam))
        seg.rotations.append((pose[:3, :3].copy(), self.odometry[k][:3, :3]))
        while len(seg.window) > self.config.scale_window:
            seg.window.popleft()
            seg.rotations.popleft()
        local = self._local_scale(seg)
        cut = self._rotation_break(k, seg)
        if cut is None and seg.ref_scale is not None and local is not None:
            f = self.config.scale_factor
            if not (seg.ref_scale / f <= local <= seg.ref_scale * f):
                cut = ScaleBreak(k, seg.name, local, seg.ref_scale)
        if cut is not None:
            self._close(seg, graph)
            self.breaks.append(cut)
            log.info("segment %s: %s %.3g vs %.3g at frame set %d: new segment", seg.name, cut.kind,
                     cut.local_scale, cut.ref_scale, k)
            seg = self.segments[obs.segment] = _Segment(f"{obs.segment}#{len(self.breaks)}")
            seg.window.append((pose[:3, 3].copy(), odo_cam))
            seg.rotations.append((pose[:3, :3].copy(), self.odometry[k][:3, :3]))
            local = None
        if seg.last is not None:
            i, prev_pose, prev_cam = seg.last
            step = float(np.linalg.norm(self.odometry[k][:3, 3] - self.odometry[i][:3, 3]))
            seg.pending.append((i, k, np.linalg.inv(prev_pose) @ pose, prev_cam, obs.camera, step))
        seg.last = (k, pose, obs.camera)
        weight = self.weights.get(seg.name, 1.0)
        if seg.ref_scale is None and local is not None:
            seg.ref_scale = local
            if math.isfinite(weight):
                seg.var = self.n_scales
                self.n_scales += 1
                self.scale_init.append(local)
                values.insert(S(seg.var), np.array([math.log(local)]))
                graph.add(self.builder.scale_prior(seg.var, math.log(local)))
                self.records[seg.name] = SegmentRecord(seg.name, seg.var)
            # a dropped segment (weight inf): its scale checks still run, nothing of it enters the graph
        record = self.records.get(seg.name)
        if record is not None:
            if local is not None:
                record.scales.append(local)
            record.map_points.append(obs.map_points)
        if seg.var is not None and record is not None:
            pending = seg.pending
            if self.causal_gate is not None:
                offered = [((i, j, dC, self._camera(ci), self._camera(cj)), (i, j, dC, ci, cj, step))
                           for i, j, dC, ci, cj, step in pending]
                scale = local if local is not None else seg.ref_scale
                pending = [p for _, p in self.causal_gate.offer(seg.name, offered, math.log(scale or 1.0))]
            self._admit(seg, record, pending, weight, graph)
            seg.pending.clear()
        elif not math.isfinite(weight):
            seg.pending.clear()

    def _admit(self, seg: _Segment, record: SegmentRecord, factors: Sequence[tuple[int, int, NDArray[np.float64],
               str, str, float]], weight: float, graph: Any) -> None:
        if seg.var is None:
            return
        for i, j, dC, cam_i, cam_j, step in factors:
            record.factors.append((i, j, dC, cam_i, cam_j))
            if i in self.blocked or j in self.blocked:
                continue
            graph.add(self.builder.slam_factor(i, j, seg.var, dC, self._camera(cam_i), self._camera(cam_j), step,
                                               weight))
            self.constrained.update((i, j))

    def _close(self, seg: _Segment, graph: Any) -> None:
        """A segment ended: the live gate judges its last, shorter window (nothing to do without the gate)."""
        if self.causal_gate is None:
            return
        tail = [p for _, p in self.causal_gate.close(seg.name)]
        record = self.records.get(seg.name)
        if record is not None:
            self._admit(seg, record, tail, self.weights.get(seg.name, 1.0), graph)

    def end_segment(self, segment: str) -> Any:
        """The live path's map ``segment`` ended (a SLAM gap): the factor graph of what its last window admits."""
        graph = self.gtsam.NonlinearFactorGraph()
        seg = self.segments.get(segment)
        if seg is not None:
            self._close(seg, graph)
        return graph

    def _rotation_break(self, k: int, seg: _Segment) -> ScaleBreak | None:
        """A cut when the map's rotation over the window disagrees with odometry's (a map that drifts)."""
        if self.config.rot_tolerance_rad <= 0 or seg.ref_scale is None or len(seg.rotations) < 3:
            return None
        (c0, o0), (c1, o1) = seg.rotations[0], seg.rotations[-1]
        # conjugation by T_body_cam keeps the angle
        slam_angle, odo_angle = rotation_angle(c0.T @ c1), rotation_angle(o0.T @ o1)
        if abs(slam_angle - odo_angle) > self.config.rot_tolerance_rad + self.config.rot_tolerance_rel * odo_angle:
            return ScaleBreak(k, seg.name, slam_angle, odo_angle, kind="rotation")
        return None

    def _local_scale(self, seg: _Segment) -> float | None:
        """Metres per map unit over the window: odometry's camera path length over the map's."""
        if len(seg.window) < 3:
            return None
        cams = np.array([c for c, _ in seg.window])
        odo = np.array([o for _, o in seg.window])
        path_odo = float(np.linalg.norm(np.diff(odo, axis=0), axis=1).sum())
        path_map = float(np.linalg.norm(np.diff(cams, axis=0), axis=1).sum())
        if path_odo < self.config.scale_min_motion_m or path_map <= 1e-9:
            return None
        return path_odo / path_map

    def result(self, stamps_ns: NDArray[np.int64], estimate: Any) -> FusedTrajectory:
        poses = np.stack([np.asarray(estimate.atPose3(X(k)).matrix()) for k in range(self.frames)])
        scales = tuple(float(math.exp(estimate.atVector(S(n))[0])) for n in range(self.n_scales))
        sources = tuple("both" if k in self.constrained else "odometry" for k in range(self.frames))
        return FusedTrajectory(np.asarray(stamps_ns, dtype=np.int64), poses, sources, tuple(self.breaks),
                               self.n_scales, scales)


def fuse(
    stamps_ns: NDArray[np.int64],
    odometry: NDArray[np.float64],
    observations: Sequence[Sequence[Observation]],
    T_body_cam: Mapping[str, NDArray[np.float64]],
    config: FusionConfig | None = None,
    revisits: Sequence[Revisit] = (),
) -> FusedTrajectory:
    """Batch fusion (Levenberg-Marquardt) of ``(N, 4, 4)`` odometry poses and per-frame-set observations, then the
    gate (:mod:`mucaslam.fusion.gate`, unless ``config.gate`` is off). ``revisits`` enter every solve; where the
    gate falls back to odometry alone, they are left out too."""
    if len(stamps_ns) != len(odometry) or len(odometry) != len(observations):
        raise FusionError(f"fusion needs one odometry pose and one observation list per frame set "
                          f"({len(stamps_ns)} stamps, {len(odometry)} poses, {len(observations)} lists)")
    if len(stamps_ns) == 0:
        raise FusionError("fusion needs at least one frame set")
    config = config or FusionConfig()
    for r in revisits:
        if not (0 <= r.first < r.second < len(stamps_ns)) or not math.isfinite(r.yaw_rad):
            raise FusionError(f"revisit {r}: needs 0 <= first < second < {len(stamps_ns)} frame sets and a finite yaw")
    core, estimate = _solve(odometry, observations, T_body_cam, config, revisits=revisits)
    if not config.gate:
        return dataclasses.replace(core.result(stamps_ns, estimate), revisits=len(revisits))
    envelope = gate.OdometryEnvelope(odometry, config)
    verdicts = []
    for rec in core.records.values():
        log_scale = float(estimate.atVector(S(rec.var))[0])
        factors = [(i, j, dC, core._camera(ci), core._camera(cj)) for i, j, dC, ci, cj in rec.factors]
        z = gate.segment_windows(envelope, factors, log_scale)
        weight, verdict = gate.segment_weight(config, z, len(factors), rec.scales, rec.map_points)
        verdicts.append(gate.SegmentVerdict(rec.name, len(factors), len(z), float(np.median(z)) if z else math.nan,
                                            max(z) if z else math.nan, round(weight, 3), verdict))
    weights = {v.segment: v.weight for v in verdicts}
    blocked: set[int] = set()
    failed: list[tuple[int, int]] = []
    solves = 1
    for _ in range(config.gate_passes + 1):
        solves += 1
        core, estimate = _solve(odometry, observations, T_body_cam, config, weights, frozenset(blocked), revisits)
        fused = dataclasses.replace(core.result(stamps_ns, estimate), revisits=len(revisits))
        failed = gate.failing_windows(envelope, fused.poses)
        if not failed:
            break
        log.info("fusion gate: %d window(s) depart from odometry beyond its drift model: odometry bridges them",
                 len(failed))
        for i, j in failed:
            blocked.update(range(i, j + 1))
    fallback = bool(failed)
    if fallback:
        log.warning("fusion gate: SLAM still disagrees with odometry after %d solves: the result is odometry alone",
                    solves)
        fused = FusedTrajectory(fused.stamps_ns, np.asarray(odometry, dtype=np.float64).copy(),
                                ("odometry",) * len(odometry), fused.breaks, fused.segments, fused.segment_scales)
    report = gate.GateReport(tuple(verdicts), sum(v.verdict == "dropped" for v in verdicts),
                             sum(v.verdict == "down-weighted" for v in verdicts), solves, len(failed),
                             len(blocked), fallback)
    return dataclasses.replace(fused, gate=report)


def _solve(
    odometry: NDArray[np.float64],
    observations: Sequence[Sequence[Observation]],
    T_body_cam: Mapping[str, NDArray[np.float64]],
    config: FusionConfig,
    weights: Mapping[str, float] | None = None,
    blocked: frozenset[int] = frozenset(),
    revisits: Sequence[Revisit] = (),
) -> tuple[FusionCore, Any]:
    core = FusionCore(config, T_body_cam, weights, blocked)
    g = core.gtsam
    graph, values = g.NonlinearFactorGraph(), g.Values()
    for T, obs in zip(odometry, observations, strict=True):
        new_graph, new_values = core.add(T, obs)
        graph.push_back(new_graph)
        values.insert(new_values)
    for r in revisits:
        graph.add(core.builder.revisit_factor(r.first, r.second, r.yaw_rad, revisit_sigma(config, r)))
    params = g.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    return core, g.LevenbergMarquardtOptimizer(graph, values, params).optimize()


class IncrementalFusion:
    """The live path: the same factors, one frame set at a time, solved by iSAM2."""

    def __init__(self, T_body_cam: Mapping[str, NDArray[np.float64]], config: FusionConfig | None = None) -> None:
        config = config or FusionConfig()
        self.gate = gate.CausalGate(config) if config.live_gate else None
        self.core = FusionCore(config, T_body_cam, causal_gate=self.gate)
        g = self.core.gtsam
        params = g.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        self.isam = g.ISAM2(params)
        self.stamps: list[int] = []
        self.estimate: Any = None

    def step(self, stamp_ns: int, odom_pose: NDArray[np.float64], observations: Sequence[Observation]) -> NDArray[
            np.float64]:
        """Add one frame set; returns the fused body pose ``T_odom_body`` now."""
        if self.stamps and stamp_ns <= self.stamps[-1]:
            raise FusionError(f"fusion stamps must increase: {stamp_ns} after {self.stamps[-1]}")
        graph, values = self.core.add(odom_pose, observations)
        self.isam.update(graph, values)
        self.estimate = self.isam.calculateEstimate()
        k = self.core.frames - 1
        self.stamps.append(int(stamp_ns))
        pose = np.asarray(self.estimate.atPose3(X(k)).matrix())
        self.core.anchor = pose
        return pose

    def end_segment(self, segment: str) -> None:
        """Observations of ``segment`` have stopped (the live node's SLAM gap): its last window is judged now."""
        graph = self.core.end_segment(segment)
        if graph.size():
            self.isam.update(graph, self.core.gtsam.Values())
            self.estimate = self.isam.calculateEstimate()

    def trajectory(self) -> FusedTrajectory:
        return self.core.result(np.asarray(self.stamps, dtype=np.int64), self.estimate)
