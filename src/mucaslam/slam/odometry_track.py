"""Wheel odometry for the fusion: a TUM file of ``T_odom_body``, interpolated at the frame-set stamps.

Translation is interpolated linearly and rotation by quaternion slerp between the two odometry samples
around each stamp; stamps before the first or after the last sample take the end pose when they are
within ``tolerance_ns`` of it and are an error otherwise (the fusion needs odometry at every frame set).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SlamError, SourceError


def read_odometry_file(path: Path) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``(N,)`` stamps in ns and ``(N, 4, 4)`` poses ``T_odom_body`` of a TUM odometry file, time-sorted."""
    from mucaslam.core.poses import read_tum

    try:
        stamps, poses = read_tum(Path(path))
    except SourceError as err:
        raise SlamError(f"cannot read odometry {path}: {err}") from err
    if len(stamps) < 2:
        raise SlamError(f"odometry {path} has {len(stamps)} poses; it needs at least 2 (TUM 't x y z qx qy qz qw')")
    if np.any(np.diff(stamps) <= 0):
        raise SlamError(f"odometry {path}: timestamps must increase strictly (sort the file, drop duplicates)")
    return stamps, poses


def _quat(R: NDArray[np.float64]) -> NDArray[np.float64]:
    from mucaslam.core.poses import matrix_to_quat

    return np.array(matrix_to_quat(R), dtype=np.float64)


def _slerp(q0: NDArray[np.float64], q1: NDArray[np.float64], u: float) -> NDArray[np.float64]:
    dot = float(np.dot(q0, q1))
    if dot < 0:  # the shorter way round
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return np.asarray((np.sin((1 - u) * theta) * q0 + np.sin(u * theta) * q1) / np.sin(theta), dtype=np.float64)


def interpolate_poses(
    stamps: NDArray[np.int64],
    poses: NDArray[np.float64],
    at: NDArray[np.int64],
    tolerance_ns: int = 100_000_000,
) -> NDArray[np.float64]:
    """``(M, 4, 4)`` poses at the stamps ``at`` (linear translation, slerp rotation)."""
    from mucaslam.core.poses import quat_to_matrix

    at = np.asarray(at, dtype=np.int64)
    if len(at) and (at.min() < stamps[0] - tolerance_ns or at.max() > stamps[-1] + tolerance_ns):
        raise SlamError(
            f"odometry covers {stamps[0] / 1e9:.3f}..{stamps[-1] / 1e9:.3f} s but the frame sets span "
            f"{at.min() / 1e9:.3f}..{at.max() / 1e9:.3f} s: pass the odometry of this sequence"
        )
    out = np.empty((len(at), 4, 4))
    if len(stamps) == 1:  # one sample (the live path's first): hold it
        out[:] = poses[0]
        return out
    right = np.clip(np.searchsorted(stamps, at), 1, len(stamps) - 1)
    for m, (t, j) in enumerate(zip(at, right, strict=True)):
        i = j - 1
        u = float(np.clip((t - stamps[i]) / (stamps[j] - stamps[i]), 0.0, 1.0))
        T = np.eye(4)
        T[:3, 3] = (1 - u) * poses[i, :3, 3] + u * poses[j, :3, 3]
        q = _slerp(_quat(poses[i, :3, :3]), _quat(poses[j, :3, :3]), u)
        T[:3, :3] = quat_to_matrix(*[float(v) for v in q])
        out[m] = T
    return out


def odometry_at(path: Path, at: NDArray[np.int64]) -> NDArray[np.float64]:
    """Odometry body poses ``T_odom_body`` of the file ``path`` at the stamps ``at``."""
    stamps, poses = read_odometry_file(path)
    return interpolate_poses(stamps, poses, at)
