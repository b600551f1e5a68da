"""Poses and trajectories: quaternions, TUM files (``t x y z qx qy qz qw``, t in seconds)."""

from __future__ import annotations

import math
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.atomic import open_atomic
from mucaslam.core.errors import SourceError

FloatArray = NDArray[np.float64]
TUM_FIELDS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")


def rotation_angle(R: FloatArray) -> float:
    """The angle (rad) of a rotation matrix: ``arccos((trace - 1) / 2)``, clipped against rounding."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def quat_to_matrix(qx: float, qy: float, qz: float, qw: float) -> FloatArray:
    """Unit quaternion (Hamilton, x y z w) to a ``(3, 3)`` rotation matrix."""
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    n = float(np.linalg.norm(q))
    if n == 0.0:
        raise ValueError("zero quaternion")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: FloatArray) -> tuple[float, float, float, float]:
    """``(3, 3)`` rotation to a unit quaternion ``(qx, qy, qz, qw)`` with ``qw >= 0``."""
    m = np.asarray(R, dtype=np.float64)
    tr = float(np.trace(m))
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def pose_matrix(translation: FloatArray, quat_xyzw: FloatArray) -> FloatArray:
    """``(4, 4)`` pose from a translation ``(3,)`` and quaternion ``(4,)`` x y z w."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(*[float(v) for v in quat_xyzw])
    T[:3, 3] = np.asarray(translation, dtype=np.float64)
    return T


def _stamp_ns(seconds: str) -> int:
    """Seconds as written to integer ns, exactly (a float64 loses ~100 ns at epoch times such as 1.7e9 s)."""
    return int((Decimal(seconds) * 1_000_000_000).to_integral_value(ROUND_HALF_EVEN))


def _seconds(stamp_ns: int) -> str:
    """Integer ns as exact decimal seconds (``1700000000.010000000``)."""
    sign, ns = ("-", -stamp_ns) if stamp_ns < 0 else ("", stamp_ns)
    return f"{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def read_tum(path: Path) -> tuple[NDArray[np.int64], FloatArray]:
    """Read a TUM trajectory: ``(N,)`` timestamps in ns and ``(N, 4, 4)`` poses."""
    path = Path(path)
    stamps: list[int] = []
    poses: list[FloatArray] = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise SourceError(f"cannot read trajectory {path}: {err}") from err
    except UnicodeDecodeError as err:
        bad_line = err.object[: err.start].count(b"\n") + 1
        bad = err.object[err.start:err.start + 1]
        raise SourceError(f"{path}:{bad_line}: not UTF-8 text (byte {bad!r}); a TUM file is text lines "
                          "'t x y z qx qy qz qw'") from err
    for lineno, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise SourceError(f"{path}:{lineno}: expected 8 TUM columns 't x y z qx qy qz qw', got {len(parts)}")
        try:
            vals = [float(p) for p in parts]
        except ValueError as err:
            raise SourceError(f"{path}:{lineno}: bad TUM line {line!r} ({err}); fix or delete it") from err
        for field, value in zip(TUM_FIELDS, vals, strict=True):
            if not math.isfinite(value):
                raise SourceError(f"{path}:{lineno}: {field} is {parts[TUM_FIELDS.index(field)]!r}; every TUM value "
                                  "must be a finite number (fix or delete the line)")
        try:
            pose = pose_matrix(np.array(vals[1:4]), np.array(vals[4:8]))
        except ValueError as err:
            raise SourceError(f"{path}:{lineno}: bad TUM line {line!r} ({err}); fix or delete it") from err
        stamps.append(_stamp_ns(parts[0]))
        poses.append(pose)
    return np.asarray(stamps, dtype=np.int64), np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)


def write_tum(path: Path, timestamps_ns: NDArray[np.int64], poses: FloatArray) -> None:
    """Write ``(N, 4, 4)`` poses with ``(N,)`` ns timestamps as a TUM file, atomically."""
    with open_atomic(Path(path)) as fh:
        fh.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, T in zip(timestamps_ns, poses, strict=True):
            qx, qy, qz, qw = matrix_to_quat(T[:3, :3])
            x, y, z = T[:3, 3]
            fh.write(f"{_seconds(int(t))} {x:.6f} {y:.6f} {z:.6f} {qx:.8f} {qy:.8f} {qz:.8f} {qw:.8f}\n")
