"""What each camera faces along a drive, from the floor plan alone (no rendering): textured walls or blind.

A camera is *blind* at a time when fewer than ``min_textured`` of its ``rays`` horizontal rays (spread over
its horizontal field of view) end on a textured, lit wall panel within ``far_m``: the rest end on blank paint,
dust, glass or a window, on a wall in shadow (radiance below ``dim_light``), closer than ``near_m`` (a wall
filling the image), or farther than ``far_m``. The route presets are designed with this (``docs/synth.md``):
every fixed camera is blind for long stretches, while at most times some camera is not. It is a design
check of the geometry, not a prediction of ORB-SLAM3's tracking.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.types import Rig
from mucaslam.synth.mesh import Panel
from mucaslam.synth.trajectory import Trajectory
from mucaslam.synth.world import World

F64 = NDArray[np.float64]
BLANK_KINDS = frozenset({"paint", "dust", "glass", "window", "clean"})


@dataclass(frozen=True)
class ViewCheck:
    rays: int = 5
    min_textured: int = 2
    near_m: float = 0.6
    far_m: float = 10.0
    dim_light: float = 0.3


def _segments(panels: Sequence[Panel]) -> tuple[F64, F64, NDArray[np.bool_]]:
    a = np.array([p.a for p in panels], dtype=np.float64)
    b = np.array([p.b for p in panels], dtype=np.float64)
    return a, b, np.array([p.kind not in BLANK_KINDS for p in panels])


def _first_hits(origin: F64, dirs: F64, a: F64, b: F64) -> tuple[F64, NDArray[np.int64]]:
    """Distance to and index of the first panel each ray ``origin + t * dir`` hits (``inf``, -1: none)."""
    e = b - a  # (P, 2)
    w = a - origin  # (P, 2)
    cross = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]  # (R, P)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / cross
        u = (w[None, :, 0] * dirs[:, None, 1] - w[None, :, 1] * dirs[:, None, 0]) / cross
    hit = (np.abs(cross) > 1e-12) & (t > 1e-6) & (u >= 0) & (u <= 1)
    t = np.where(hit, t, np.inf)
    idx = np.argmin(t, axis=1)
    dist = t[np.arange(len(dirs)), idx]
    return dist, np.where(np.isfinite(dist), idx, -1)


def blind_mask(world: World, trajectory: Trajectory, rig: Rig, times: Sequence[float],
               check: ViewCheck | None = None) -> dict[str, NDArray[np.bool_]]:
    """Per camera, whether it is blind at each of ``times`` (seconds of the drive)."""
    check = check or ViewCheck()
    a, b, textured = _segments(world.panels)
    light = np.array([p.light for p in world.panels])
    out: dict[str, NDArray[np.bool_]] = {}
    poses = [trajectory.pose(float(t)) for t in times]
    for cam in rig.cameras:
        half_fov = math.atan(cam.width / 2 / cam.K[0, 0])
        offsets = np.linspace(-half_fov, half_fov, check.rays)
        blind = np.zeros(len(poses), dtype=bool)
        for k, T in enumerate(poses):
            T_wc = T @ cam.pose
            axis = T_wc[:2, 2]
            yaw = math.atan2(axis[1], axis[0])
            dirs = np.stack([np.cos(yaw + offsets), np.sin(yaw + offsets)], axis=1)
            dist, idx = _first_hits(T_wc[:2, 3], dirs, a, b)
            ok = (idx >= 0) & (dist >= check.near_m) & (dist <= check.far_m)
            ok[ok] &= textured[idx[ok]] & (light[idx[ok]] >= check.dim_light)
            blind[k] = int(ok.sum()) < check.min_textured
        out[cam.name] = blind
    return out


def blind_shares(mask: dict[str, NDArray[np.bool_]]) -> tuple[dict[str, float], float]:
    """Share of the drive each camera is blind, and the share where every camera is."""
    shares = {name: float(m.mean()) for name, m in mask.items()}
    all_blind = float(np.logical_and.reduce(list(mask.values())).mean()) if mask else 1.0
    return shares, all_blind
