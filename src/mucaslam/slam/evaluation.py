"""Tracking and accuracy of a SLAM stream: coverage, lost events, maps, ATE / RPE against ground truth.

A stream is one :class:`~mucaslam.slam.worker.FrameResult` per frame set, in time order, each tagged with
the SLAM instance that produced it. Monocular ORB-SLAM3 has a free scale and a free frame per map, so
every map segment (one instance, one map) is Sim(3)-aligned to the ground truth on its own with evo
(Umeyama); ATE and RPE pool the aligned errors of all segments with at least ``min_segment`` frames.

ORB-SLAM3's binding does not expose map ids, so maps are inferred from the states: an instance that
reaches a tracking state after ``NOT_INITIALIZED`` / ``NO_IMAGES_YET`` has initialised a new map (the
first one, or after a reset / a new Atlas map); one that reaches it after ``RECENTLY_LOST`` / ``LOST``
without that has relocalised in its current map. ``map_changed`` (loop closure, map merge, global BA)
events are counted as ``map_changes``.

Ground truth poses are ``T_world_body``; the camera that was fed is at ``T_world_body @ T_body_cam``.
ATE and RPE are errors of the body position (see :func:`align_body`).
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SlamError
from mucaslam.select.policy import switches as camera_switches
from mucaslam.slam.worker import FrameResult

log = logging.getLogger(__name__)

UNINITIALISED_STATES = ("NOT_INITIALIZED", "NO_IMAGES_YET", "SYSTEM_NOT_READY")


@dataclass(frozen=True)
class StreamRow:
    """One frame set of a stream: what was fed (camera, or none) and what the instance answered."""

    instance: str
    result: FrameResult


@dataclass(frozen=True)
class StreamMetrics:
    """Summary of one stream (see the module docstring for the definitions)."""

    frames: int
    tracked: int
    coverage: float
    lost_events: int
    new_maps: int
    reinitialisations: int
    relocalisations: int
    map_changes: int
    switches: int
    crashed: int
    ate_rmse_m: float | None
    rpe_rmse_m: float | None
    ate_frames: int
    aligned_segments: int
    median_ms: float | None
    mean_ms: float | None
    p90_ms: float | None
    per_segment: tuple[dict[str, float | int | str], ...] = field(default=())


def map_ids(rows: Sequence[StreamRow]) -> tuple[list[int | None], dict[str, int], int]:
    """Map id of each row (``None`` when not tracked), maps started per instance, relocalisations."""
    counter = 0
    current: dict[str, int | None] = {}
    lost: dict[str, bool] = {}
    started: dict[str, int] = {}
    relocalised = 0
    ids: list[int | None] = []
    for row in rows:
        inst, r = row.instance, row.result
        if r.tracked:
            if current.get(inst) is None:
                current[inst] = counter
                counter += 1
                started[inst] = started.get(inst, 0) + 1
            elif lost.get(inst):
                relocalised += 1
            lost[inst] = False
            ids.append(current[inst])
            continue
        if r.state in UNINITIALISED_STATES or r.state == "CRASHED":
            current[inst] = None
        elif r.state in ("RECENTLY_LOST", "LOST"):
            lost[inst] = True
        ids.append(None)
    return ids, started, relocalised


def lost_events(tracked: Sequence[bool]) -> int:
    """Transitions from tracked to not tracked."""
    return sum(1 for a, b in itertools.pairwise(tracked) if a and not b)


def ground_truth_at(
    gt_stamps: NDArray[np.int64],
    gt_poses: NDArray[np.float64],
    stamps: NDArray[np.int64],
    tolerance_ns: int = 20_000_000,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``(N, 4, 4)`` nearest ground-truth poses at ``stamps`` and a mask of those within ``tolerance_ns``."""
    if len(gt_stamps) == 0:
        return np.tile(np.eye(4), (len(stamps), 1, 1)), np.zeros(len(stamps), dtype=bool)
    order = np.argsort(gt_stamps)
    gs, gp = gt_stamps[order], gt_poses[order]
    pos = np.clip(np.searchsorted(gs, stamps), 1, max(1, len(gs) - 1))
    left = np.clip(pos - 1, 0, len(gs) - 1)
    right = np.clip(pos, 0, len(gs) - 1)
    pick = np.where(np.abs(gs[right] - stamps) < np.abs(gs[left] - stamps), right, left)
    ok = np.abs(gs[pick] - stamps) <= tolerance_ns
    return gp[pick], ok


def align_segment(
    est_wc: NDArray[np.float64], ref_wc: NDArray[np.float64], stamps_ns: NDArray[np.int64], rpe_delta: int = 10
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Sim(3)-align ``(N, 4, 4)`` estimated camera poses to the reference with evo.

    Returns the aligned poses ``(N, 4, 4)``, ATE errors ``(N,)`` (m), RPE errors ``(M,)`` (m, over
    ``rpe_delta`` frames) and the scale.
    """
    from mucaslam.core.extras import require

    require("evo", "slam", "ATE/RPE evaluation")
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D

    t = stamps_ns.astype(np.float64) / 1e9
    est = PoseTrajectory3D(poses_se3=list(est_wc), timestamps=t)
    ref = PoseTrajectory3D(poses_se3=list(ref_wc), timestamps=t)
    try:
        _, _, scale = est.align(ref, correct_scale=True)
    except Exception as err:  # evo raises its own GeometryException on degenerate segments
        raise SlamError(f"cannot align a segment of {len(t)} poses: {err}") from err
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rpe_err = np.zeros(0)
    if len(t) > rpe_delta:
        rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=rpe_delta, delta_unit=metrics.Unit.frames)
        rpe.process_data((ref, est))
        rpe_err = np.asarray(rpe.error, dtype=np.float64)
    return np.asarray(est.poses_se3), np.asarray(ape.error, dtype=np.float64), rpe_err, float(scale)


def align_body(
    est_map_cam: NDArray[np.float64],
    gt_world_body: NDArray[np.float64],
    cameras: Sequence[str],
    T_body_cam: Mapping[str, NDArray[np.float64]],
    stamps_ns: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Body poses of one map segment, Sim(3)-aligned to the ground-truth body poses.

    The camera-to-body lever arm is metric but the map is not: a first camera-to-camera alignment gives
    the map's scale, the lever is applied in map units, then the body poses are aligned. Aligning the
    cameras and adding the lever afterwards would turn any rotation left free by a nearly straight
    segment into a body offset of lever-arm size.
    """
    ref_cam = np.stack([gt_world_body[i] @ T_body_cam[c] for i, c in enumerate(cameras)])
    _, _, _, scale = align_segment(est_map_cam, ref_cam, stamps_ns)
    if not math.isfinite(scale) or scale <= 0:
        raise SlamError(f"segment of {len(cameras)} poses has a degenerate scale {scale}")
    est_body = []
    for T, cam in zip(est_map_cam, cameras, strict=True):
        T_cam_body = np.linalg.inv(T_body_cam[cam])
        T_cam_body[:3, 3] /= scale
        est_body.append(T @ T_cam_body)
    return align_segment(np.stack(est_body), gt_world_body, stamps_ns)


def _rms(values: list[NDArray[np.float64]]) -> float | None:
    if not values or sum(len(v) for v in values) == 0:
        return None
    cat = np.concatenate(values)
    return float(math.sqrt(float(np.mean(cat**2))))


def evaluate_stream(
    rows: Sequence[StreamRow],
    T_body_cam: Mapping[str, NDArray[np.float64]],
    ground_truth: tuple[NDArray[np.int64], NDArray[np.float64]] | None,
    min_segment: int = 10,
) -> tuple[StreamMetrics, dict[int, NDArray[np.float64]]]:
    """Metrics of one stream, and the Sim(3)-aligned body poses ``T_world_body`` by row position."""
    n = len(rows)
    tracked = [r.result.tracked for r in rows]
    ids, started, relocalised = map_ids(rows)
    walls = np.array([r.result.wall_ms for r in rows if r.result.state not in ("CRASHED", "NOT_FED")])
    aligned: dict[int, NDArray[np.float64]] = {}
    ate_errs: list[NDArray[np.float64]] = []
    rpe_errs: list[NDArray[np.float64]] = []
    segments: list[dict[str, float | int | str]] = []
    if ground_truth is not None and any(tracked):
        stamps = np.array([r.result.timestamp_ns for r in rows], dtype=np.int64)
        gt_body, gt_ok = ground_truth_at(ground_truth[0], ground_truth[1], stamps)
        for map_id in sorted({i for i in ids if i is not None}):
            where = [k for k, i in enumerate(ids) if i == map_id and gt_ok[k]]
            if len(where) < min_segment:
                continue
            est = np.stack([np.asarray(rows[k].result.pose_wc).reshape(4, 4) for k in where])
            cams = [rows[k].result.camera for k in where]
            try:
                poses, ate, rpe, scale = align_body(est, gt_body[where], cams, T_body_cam, stamps[where])
            except SlamError as err:
                log.warning("%s", err)
                continue
            for k, T in zip(where, poses, strict=True):
                aligned[k] = T
            ate_errs.append(ate)
            rpe_errs.append(rpe)
            segments.append(
                {
                    "map": map_id,
                    "instance": rows[where[0]].instance,
                    "frames": len(where),
                    "scale": round(scale, 4),
                    "ate_rmse_m": round(float(np.sqrt(np.mean(ate**2))), 4),
                }
            )
    metrics = StreamMetrics(
        frames=n,
        tracked=int(sum(tracked)),
        coverage=float(sum(tracked) / n) if n else 0.0,
        lost_events=lost_events(tracked),
        new_maps=int(sum(started.values())),
        reinitialisations=int(sum(max(0, v - 1) for v in started.values())),
        relocalisations=relocalised,
        map_changes=int(sum(1 for r in rows if r.result.map_changed)),
        switches=camera_switches([r.result.camera if r.result.state != "NOT_FED" else None for r in rows]),
        crashed=int(sum(1 for r in rows if r.result.state == "CRASHED")),
        ate_rmse_m=_rms(ate_errs),
        rpe_rmse_m=_rms(rpe_errs),
        ate_frames=int(sum(len(e) for e in ate_errs)),
        aligned_segments=len(segments),
        median_ms=float(np.median(walls)) if len(walls) else None,
        mean_ms=float(np.mean(walls)) if len(walls) else None,
        p90_ms=float(np.percentile(walls, 90)) if len(walls) else None,
        per_segment=tuple(segments),
    )
    return metrics, aligned
