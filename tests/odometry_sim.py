"""Simulated wheel odometry from ground truth, with seeded differential-drive errors (not a test module).

Per step between two ground-truth body poses: the planar forward distance is scaled by the wheel-radius
error, the yaw change by the track-width error, plus slip on turns (noise proportional to the yaw change),
a constant heading drift per metre and small white noise; the result is integrated in the plane (z, roll
and pitch are zero, as a wheel odometry reports them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class OdometryNoise:
    wheel_scale: float = 0.015  # wheel-radius error: distances 1.5 % long
    track_scale: float = -0.02  # track-width error: yaw changes 2 % short
    slip_per_rad: float = 0.03  # yaw noise sigma per radian turned (slip on turns)
    heading_drift_per_m: float = 0.01  # rad per metre
    trans_noise_m: float = 0.002  # per step, each axis
    yaw_noise_rad: float = 0.001  # per step


def yaw_pose(yaw: float, x: float = 0.0, y: float = 0.0) -> NDArray[np.float64]:
    """A 4x4 pose turned ``yaw`` about z, at ``(x, y, 0)``."""
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:2, 3] = [x, y]
    return T


def _yaw(R: NDArray[np.float64]) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def simulate_odometry(
    gt: NDArray[np.float64], seed: int = 0, noise: OdometryNoise | None = None
) -> NDArray[np.float64]:
    """``(N, 4, 4)`` odometry ``T_odom_body`` integrated from ``(N, 4, 4)`` ground-truth body poses."""
    noise = noise or OdometryNoise()
    rng = np.random.default_rng(seed)
    x, y, yaw = 0.0, 0.0, 0.0
    out = []
    for k in range(len(gt)):
        if k > 0:
            delta = np.linalg.inv(gt[k - 1]) @ gt[k]
            dx, dy = delta[0, 3], delta[1, 3]
            dyaw = _yaw(delta[:3, :3])
            dist = float(np.hypot(dx, dy))
            dx, dy = (np.array([dx, dy]) * (1 + noise.wheel_scale) + rng.normal(0, noise.trans_noise_m, 2))
            dyaw = (dyaw * (1 + noise.track_scale) + rng.normal(0, noise.slip_per_rad * abs(dyaw) + noise.yaw_noise_rad)
                    + noise.heading_drift_per_m * dist)
            x += np.cos(yaw) * dx - np.sin(yaw) * dy
            y += np.sin(yaw) * dx + np.cos(yaw) * dy
            yaw += dyaw
        out.append(yaw_pose(yaw, x, y))
    return np.array(out)


def write_odometry(sequence_dir: Path, seed: int = 0, noise: OdometryNoise | None = None) -> Path:
    """Write ``sequence_dir/odometry.txt`` (TUM) from its ``groundtruth_body.txt``; returns the path."""
    from mucaslam.core.poses import read_tum, write_tum

    stamps, gt = read_tum(Path(sequence_dir) / "groundtruth_body.txt")
    path = Path(sequence_dir) / "odometry.txt"
    write_tum(path, stamps, simulate_odometry(gt, seed, noise))
    return path


def legged_route(n: int, leg: int = 60, turn_speed: float = 0.0) -> NDArray[np.float64]:
    """``n`` body poses at 20 Hz: 3 m straight at 1 m/s, then a 90 degree turn over ``leg`` frames, repeated.

    ``turn_speed`` 0 turns on the spot (the hard case for monocular scale); above 0 (metres per frame) the
    turn is an arc."""
    poses, x, y, yaw = [], 0.0, 0.0, 0.0
    for i in range(n):
        v, w = (0.05, 0.0) if (i // leg) % 2 == 0 else (turn_speed, np.pi / 2 / leg)
        x, y, yaw = x + np.cos(yaw) * v, y + np.sin(yaw) * v, yaw + w
        poses.append(yaw_pose(yaw, x, y))
    return np.array(poses)
