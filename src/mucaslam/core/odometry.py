"""Wheel odometry as data: body poses ``T_odom_body`` over time, interpolated, and their drift against ground truth.

The file format is TUM (``t x y z qx qy qz qw``, t in seconds, strictly increasing), one body pose per line,
at the frame rate or faster: ``<root>/<sequence>/odometry.txt`` in the folder layout (see docs/formats.md).
Poses between two samples are interpolated: translation linearly, rotation by slerp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SourceError
from mucaslam.core.poses import matrix_to_quat, read_tum

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def _quats(poses: F64) -> F64:
    """``(N, 4)`` unit quaternions ``x y z w`` of ``(N, 4, 4)`` poses, signs chained so neighbours agree."""
    q = np.array([matrix_to_quat(T[:3, :3]) for T in poses], dtype=np.float64).reshape(-1, 4)
    for i in range(1, len(q)):
        if float(q[i] @ q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def _quat_matrices(q: F64) -> F64:
    """``(N, 4)`` quaternions ``x y z w`` to ``(N, 3, 3)`` rotations."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def slerp(q0: F64, q1: F64, f: F64) -> F64:
    """Row-wise spherical interpolation of ``(N, 4)`` unit quaternions at fractions ``(N,)`` in [0, 1]."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    small = angle < 1e-6  # nearly equal: linear interpolation is exact to rounding
    sin = np.where(small, 1.0, np.sin(angle))
    a = np.where(small, 1.0 - f, np.sin((1.0 - f) * angle) / sin)
    b = np.where(small, f, np.sin(f * angle) / sin)
    out = a[:, None] * q0 + b[:, None] * q1
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Odometry:
    """Body poses ``T_odom_body`` at ``stamps_ns`` (strictly increasing); ``origin`` names the file or bag topic."""

    stamps_ns: I64
    poses: F64
    origin: str = ""
    _quat: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        poses = np.asarray(self.poses, dtype=np.float64)
        where = f" ({self.origin})" if self.origin else ""
        if poses.shape != (len(stamps), 4, 4):
            raise SourceError(f"odometry{where}: {len(stamps)} stamps but poses of shape {poses.shape}")
        if len(stamps) < 2:
            raise SourceError(f"odometry{where}: {len(stamps)} pose(s); need at least two to interpolate")
        finite = np.isfinite(poses).all(axis=(1, 2))
        if not finite.all():  # a bag message with NaN (a TUM file is checked line by line when read)
            i = int(np.nonzero(~finite)[0][0])
            raise SourceError(f"odometry{where}: pose {i} at {int(stamps[i])} ns is not finite ({int((~finite).sum())} "
                              f"of {len(stamps)} poses hold NaN or inf); fix the source")
        bad = np.nonzero(np.diff(stamps) <= 0)[0]
        if len(bad):
            i = int(bad[0])
            raise SourceError(f"odometry{where}: stamp {int(stamps[i + 1])} ns at pose {i + 1} is not after "
                              f"{int(stamps[i])} ns; odometry stamps must increase strictly")
        object.__setattr__(self, "stamps_ns", stamps)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "_quat", _quats(poses))

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @property
    def duration_s(self) -> float:
        return float(self.stamps_ns[-1] - self.stamps_ns[0]) / 1e9

    @property
    def rate_hz(self) -> float:
        """Median sample rate."""
        return float(1e9 / np.median(np.diff(self.stamps_ns)))

    @property
    def path_length_m(self) -> float:
        """Length of the path through the samples' positions."""
        return float(np.linalg.norm(np.diff(self.poses[:, :3, 3], axis=0), axis=1).sum())

    def covers(self, stamp_ns: int) -> bool:
        return int(self.stamps_ns[0]) <= int(stamp_ns) <= int(self.stamps_ns[-1])

    def at(self, stamps_ns: I64 | list[int] | int) -> F64:
        """``(N, 4, 4)`` interpolated ``T_odom_body`` at ``stamps_ns`` (each within the recorded span)."""
        t = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        outside = (t < self.stamps_ns[0]) | (t > self.stamps_ns[-1])
        if outside.any():
            first = int(t[np.nonzero(outside)[0][0]])
            raise SourceError(f"odometry{' ' + self.origin if self.origin else ''}: no pose at {first} ns, outside "
                              f"its span {int(self.stamps_ns[0])}..{int(self.stamps_ns[-1])} ns")
        right = np.clip(np.searchsorted(self.stamps_ns, t, side="right"), 1, len(self.stamps_ns) - 1)
        left = right - 1
        t0, t1 = self.stamps_ns[left], self.stamps_ns[right]
        f = np.clip((t - t0).astype(np.float64) / (t1 - t0).astype(np.float64), 0.0, 1.0)
        q = self._quat
        out = np.tile(np.eye(4), (len(t), 1, 1))
        out[:, :3, :3] = _quat_matrices(slerp(q[left], q[right], f))
        p = self.poses[:, :3, 3]
        out[:, :3, 3] = p[left] + f[:, None] * (p[right] - p[left])
        return out

    def between(self, t0_ns: int, t1_ns: int) -> F64:
        """``(4, 4)`` relative pose ``T_body(t0)_body(t1)`` = ``inv(T_odom_body(t0)) @ T_odom_body(t1)``."""
        a, b = self.at([int(t0_ns), int(t1_ns)])
        return np.asarray(np.linalg.inv(a) @ b, dtype=np.float64)


def read_odometry_file(path: Path) -> Odometry:
    """A TUM odometry file (``t x y z qx qy qz qw``)."""
    stamps, poses = read_tum(Path(path))
    return Odometry(stamps, poses, origin=str(path))


def align_se3(source: F64, target: F64) -> F64:
    """``(4, 4)`` rigid transform (no scale) that best maps ``(N, 3)`` points ``source`` onto ``target`` (Umeyama)."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    cov = (target - mu_t).T @ (source - mu_s) / len(source)
    U, _, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    T = np.eye(4)
    T[:3, :3] = U @ D @ Vt
    T[:3, 3] = mu_t - T[:3, :3] @ mu_s
    return T


@dataclass(frozen=True)
class Drift:
    """How far odometry is from ground truth over the stamps they share."""

    poses: int
    path_length_m: float  # of the ground truth
    final_error_m: float  # start poses made to coincide, position error at the last stamp
    final_error_pct: float  # of the path length
    ate_rmse_m: float  # position RMSE after one SE(3) alignment (no scale) of the whole run
    heading_error_deg: float  # final yaw error, start poses coinciding
    length_ratio: float  # odometry's path length / ground truth's, at the shared stamps


def drift(odometry: Odometry, gt_stamps: I64, gt_poses: F64) -> Drift:
    """Drift of ``odometry`` against ground truth ``T_world_body`` at the ground-truth stamps it covers."""
    keep = (gt_stamps >= odometry.stamps_ns[0]) & (gt_stamps <= odometry.stamps_ns[-1])
    if keep.sum() < 2:
        raise SourceError(f"odometry {odometry.origin}: fewer than two ground-truth poses inside its span")
    stamps, gt = gt_stamps[keep], gt_poses[keep]
    odo = odometry.at(stamps)
    world_odom = gt[0] @ np.linalg.inv(odo[0])
    est = world_odom @ odo
    length = float(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum())
    odo_length = float(np.linalg.norm(np.diff(odo[:, :3, 3], axis=0), axis=1).sum())
    final = float(np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]))
    R = est[-1, :3, :3].T @ gt[-1, :3, :3]
    heading = math.degrees(math.atan2(R[1, 0], R[0, 0]))
    T = align_se3(odo[:, :3, 3], gt[:, :3, 3])
    aligned = odo[:, :3, 3] @ T[:3, :3].T + T[:3, 3]
    ate = float(np.sqrt(np.mean(np.sum((aligned - gt[:, :3, 3]) ** 2, axis=1))))
    return Drift(len(stamps), length, final, 100.0 * final / length if length > 0 else float("nan"), ate,
                 heading, odo_length / length if length > 0 else float("nan"))
