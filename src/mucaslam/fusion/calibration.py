"""Odometry self-calibration from SLAM rotations: the yaw scale and yaw bias of a differential drive.

A differential drive's wheel odometry errs mostly systematically (Borenstein's UMBmark): a track-width error and
skid make every turn over- or under-counted by a fixed share, and unequal wheel radii make straight legs curve by
a fixed angle per metre. Both integrate into heading error, which the position error of a long drive is made of.
Monocular SLAM cannot see metric scale, but its relative rotations are metric: within a segment that passed the
gate, the body's yaw change from the map can be compared with odometry's over each gate window,

    dpsi_odometry - dpsi_slam = k * dpsi_slam + b * d + e

(``k``: yaw scale error, ``b``: yaw bias in rad per metre of path ``d``, ``e``: random heading error). The
estimate is the MAP of ``(k, b)`` under the drift model's own priors (``odom_rot_per_rad`` and ``odom_rot_per_m``
of :class:`~mucaslam.fusion.graph.FusionConfig` as their sigmas), so weak evidence leaves the odometry as it is;
windows whose residual is beyond ``calib_reject_z`` robust sigmas are rejected and the fit repeated. The
corrected odometry then replaces the raw one in the graph, which helps most where no SLAM is tracked: odometry
alone bridges those stretches. The forward (wheel) scale stays as it is: monocular SLAM cannot observe it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.fusion.graph import FusionConfig

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class YawWindow:
    """One window of a segment: odometry's and the SLAM's body yaw change, and odometry's path length."""

    odometry_yaw: float
    slam_yaw: float
    path_m: float
    steps: int  # frame sets the window spans (odometry steps)
    factors: int  # SLAM factors composed over it


@dataclass(frozen=True)
class OdometryCalibration:
    """The yaw correction applied to the odometry (``summary.json``: ``fusion.calibration``)."""

    yaw_scale: float  # k: odometry reports (1 + k) times the turn
    yaw_bias_per_m: float  # b: odometry adds this yaw (rad) per metre driven
    yaw_scale_sd: float
    yaw_bias_sd: float
    windows: int  # windows the estimate used
    rejected: int  # windows rejected as outliers
    applied: bool  # False: too few windows, the odometry is left as it is


def body_yaw(T: F64) -> float:
    """Signed rotation about the body z axis of a (mostly planar) relative motion."""
    return float(math.atan2(T[1, 0], T[0, 0]))


def estimate(windows: Sequence[YawWindow], config: FusionConfig) -> OdometryCalibration:
    """MAP ``(k, b)`` with the drift model's priors, robust to outlier windows."""
    c = config
    usable = [w for w in windows if w.path_m > 0 or abs(w.slam_yaw) > 0]
    if len(usable) < c.calib_min_windows:
        return OdometryCalibration(0.0, 0.0, c.odom_rot_per_rad, c.odom_rot_per_m, len(usable), 0, False)
    A = np.array([[w.slam_yaw, w.path_m] for w in usable])
    y = np.array([w.odometry_yaw - w.slam_yaw for w in usable])
    # random heading error of a window: odometry's per-step floor and SLAM's per-step rotation sigma
    sigma = np.sqrt([c.odom_floor_rad**2 * max(w.steps, 1) + c.slam_rot_rad**2 * max(w.factors, 1) for w in usable])
    prior = np.diag([1 / c.odom_rot_per_rad**2, 1 / c.odom_rot_per_m**2])
    keep = np.ones(len(usable), dtype=bool)
    for _ in range(5):
        W = 1 / sigma[keep] ** 2
        H = A[keep].T @ (W[:, None] * A[keep]) + prior
        theta = np.linalg.solve(H, A[keep].T @ (W * y[keep]))
        z = (y - A @ theta) / sigma
        scale = 1.4826 * float(np.median(np.abs(z[keep])))  # a robust sd of the whitened residuals
        new = np.abs(z) <= c.calib_reject_z * max(scale, 1.0)
        if (new == keep).all() or new.sum() < c.calib_min_windows:
            break
        keep = new
    cov = np.linalg.inv(H) * max(scale, 1.0) ** 2
    return OdometryCalibration(float(theta[0]), float(theta[1]), float(math.sqrt(cov[0, 0])),
                               float(math.sqrt(cov[1, 1])), int(keep.sum()), int((~keep).sum()), True)


def corrected(odometry: F64, calibration: OdometryCalibration) -> F64:
    """``(N, 4, 4)`` odometry poses re-integrated with each step's yaw corrected (the first pose unchanged)."""
    odo = np.asarray(odometry, dtype=np.float64)
    if not calibration.applied:
        return odo.copy()
    k, b = calibration.yaw_scale, calibration.yaw_bias_per_m
    out = np.empty_like(odo)
    out[0] = odo[0]
    for n in range(1, len(odo)):
        delta = np.linalg.inv(odo[n - 1]) @ odo[n]
        psi, d = body_yaw(delta), float(np.linalg.norm(delta[:3, 3]))
        fix = (psi - b * d) / (1 + k) - psi  # true turn minus what odometry reported
        step = delta.copy()
        step[:3, :3] = delta[:3, :3] @ _rz(fix)
        step[:3, 3] = _rz(fix / 2) @ delta[:3, 3]  # the step's direction turns by half the correction
        out[n] = out[n - 1] @ step
    return out


def _rz(angle: float) -> F64:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
