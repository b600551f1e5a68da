"""Metric accuracy of a whole body trajectory (evo): ONE SE(3) alignment, no scale, no per-segment alignment.

* ``ate_rmse_m``: RMSE of the body position after aligning the whole trajectory to the ground truth with
  one rigid transform (Umeyama without scale);
* ``rpe_1m_rmse_m``: RMSE of the relative translation error over pairs 1 m of ground-truth path apart;
* ``rpe_5s_rmse_m``: the same over pairs 5 s apart (drift per 5 s);
* ``rpe_1m_rot_deg``: RMSE of the relative rotation error (degrees) over the 1 m pairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import FusionError


@dataclass(frozen=True)
class TrajectoryMetrics:
    frames: int
    ate_rmse_m: float
    ate_max_m: float
    rpe_1m_rmse_m: float | None
    rpe_1m_rot_deg: float | None
    rpe_5s_rmse_m: float | None
    path_m: float
    rpe_10s_rmse_m: float | None = None  # over 10 s pairs: the drift a long route accumulates between SLAM segments


def _evo() -> tuple[Any, Any]:
    from mucaslam.core.extras import require

    require("evo", "slam", "trajectory evaluation")
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D

    return metrics, PoseTrajectory3D


def se3_aligned(
    est: NDArray[np.float64], ref: NDArray[np.float64], stamps_ns: NDArray[np.int64]
) -> NDArray[np.float64]:
    """``(N, 4, 4)`` estimated poses after one rigid (SE(3)) alignment to the reference."""
    _, Traj = _evo()
    t = np.asarray(stamps_ns, dtype=np.float64) / 1e9
    traj = Traj(poses_se3=list(est), timestamps=t)
    try:
        traj.align(Traj(poses_se3=list(ref), timestamps=t), correct_scale=False)
    except Exception as err:  # evo's GeometryException on a degenerate trajectory
        raise FusionError(f"cannot align a trajectory of {len(t)} poses: {err}") from err
    return np.asarray(traj.poses_se3)


def _rpe(metrics: Any, ref: Any, est: Any, relation: Any, delta: float, unit: Any) -> float | None:
    rpe = metrics.RPE(relation, delta=delta, delta_unit=unit, all_pairs=False)
    try:
        rpe.process_data((ref, est))
    except Exception:  # evo raises when no pair is that far apart (a short trajectory)
        return None
    err = np.asarray(rpe.error, dtype=np.float64)
    return float(math.sqrt(float(np.mean(err**2)))) if len(err) else None


def trajectory_metrics(
    est: NDArray[np.float64], ref: NDArray[np.float64], stamps_ns: NDArray[np.int64], rate_hz: float | None = None
) -> TrajectoryMetrics:
    """ATE after one SE(3) alignment and RPE per metre, per 5 s and per 10 s of ``(N, 4, 4)`` body poses."""
    metrics, Traj = _evo()
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    if len(est) != len(ref) or len(est) != len(stamps_ns) or len(est) < 3:
        raise FusionError(f"trajectory evaluation needs >= 3 matched poses ({len(est)} est, {len(ref)} ref)")
    t = stamps_ns.astype(np.float64) / 1e9
    aligned = Traj(poses_se3=list(se3_aligned(est, ref, stamps_ns)), timestamps=t)
    reference = Traj(poses_se3=list(ref), timestamps=t)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((reference, aligned))
    ate = np.asarray(ape.error, dtype=np.float64)
    rate = rate_hz or (len(t) - 1) / max(t[-1] - t[0], 1e-9)
    def rpe_over(seconds: float) -> float | None:
        frames = max(1, round(seconds * rate))
        return (_rpe(metrics, reference, aligned, metrics.PoseRelation.translation_part, frames, metrics.Unit.frames)
                if len(t) > frames else None)

    return TrajectoryMetrics(
        frames=len(t),
        ate_rmse_m=float(math.sqrt(float(np.mean(ate**2)))),
        ate_max_m=float(ate.max()),
        rpe_1m_rmse_m=_rpe(metrics, reference, aligned, metrics.PoseRelation.translation_part, 1.0,
                           metrics.Unit.meters),
        rpe_1m_rot_deg=_rpe(metrics, reference, aligned, metrics.PoseRelation.rotation_angle_deg, 1.0,
                            metrics.Unit.meters),
        rpe_5s_rmse_m=rpe_over(5.0),
        path_m=float(reference.path_length),
        rpe_10s_rmse_m=rpe_over(10.0),
    )
