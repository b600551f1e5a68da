"""A textured box room rendered by ray casting, for SLAM tests that need parallax (not a test module).

Six walls (floor, ceiling, four sides) carry scikit-image's CC0 photos; the rig drives a circle inside
it. Images are ``(480, 640)`` uint8 grey; poses ``T_world_body`` (body: x forward, y left, z up).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

PHOTOS = ("astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "camera.png", "brick.png")


def textures(size: int = 512) -> list[NDArray[np.uint8]]:
    from mucaslam.synth.photos import load_photo  # the files bundled in scikit-image's wheel, never a download

    return [cv2.resize(cv2.cvtColor(load_photo(name), cv2.COLOR_BGR2GRAY), (size, size)) for name in PHOTOS]


def render(
    T_world_cam: NDArray[np.float64],
    K: NDArray[np.float64],
    tex: list[NDArray[np.uint8]],
    width: int = 640,
    height: int = 480,
    half: float = 4.0,
    ceiling: float = 3.0,
    px_per_m: float = 128.0,
) -> NDArray[np.uint8]:
    """``(height, width)`` view of the room from a camera pose (OpenCV camera axes)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    R = T_world_cam[:3, :3].astype(np.float32)
    x, y = (u - np.float32(K[0, 2])) / np.float32(K[0, 0]), (v - np.float32(K[1, 2])) / np.float32(K[1, 1])
    rays = [R[i, 0] * x + R[i, 1] * y + R[i, 2] for i in range(3)]
    origin = T_world_cam[:3, 3].astype(np.float32)
    nearest = np.full((height, width), np.inf, np.float32)
    image = np.zeros((height, width), np.float32)
    planes = [(0, -half), (0, half), (1, -half), (1, half), (2, 0.0), (2, ceiling)]
    for k, (axis, offset) in enumerate(planes):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (np.float32(offset) - origin[axis]) / rays[axis]
        hit = (t > 0) & (t < nearest)
        a, b = (i for i in range(3) if i != axis)
        tx = tex[k]
        mu = ((origin[a] + rays[a] * t) * np.float32(px_per_m)) % np.float32(tx.shape[1])
        mv = ((origin[b] + rays[b] * t) * np.float32(px_per_m)) % np.float32(tx.shape[0])
        mu = np.nan_to_num(mu, nan=0.0, posinf=0.0, neginf=0.0)
        mv = np.nan_to_num(mv, nan=0.0, posinf=0.0, neginf=0.0)
        value = cv2.remap(tx, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP).astype(np.float32)
        image = np.where(hit, value, image)
        nearest = np.where(hit, t, nearest)
    return image.astype(np.uint8)


def circle_poses(n: int, rate_hz: float = 20.0, radius: float = 1.5, speed: float = 0.25) -> list[NDArray[np.float64]]:
    """``T_world_body`` of a robot driving a circle (``speed`` rad/s), camera height from the rig."""
    poses = []
    for i in range(n):
        s = i / rate_hz
        yaw = speed * s + np.pi / 2
        T = np.eye(4)
        T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = [radius * np.cos(speed * s) - radius, radius * np.sin(speed * s), 0.0]
        poses.append(T)
    return poses


def write_room_dataset(
    root: Path,
    n_frames: int,
    cameras: tuple[str, ...] = ("cam1", "cam4"),
    blank: dict[str, tuple[int, int]] | None = None,
) -> Path:
    """A folder dataset of the room: ``cameras`` of the default rig, ground truth, one sequence ``seq1``.

    ``blank`` maps a camera to a frame range ``[a, b)`` rendered as a flat grey wall (no features).
    """
    from mucaslam.core.poses import write_tum
    from mucaslam.core.rig import default_rig
    from mucaslam.core.types import Rig
    from mucaslam.sources.folder import FolderWriter

    full = default_rig()
    rig = Rig(cameras=tuple(full.camera(c) for c in cameras), name="room")
    writer = FolderWriter(root, rig)
    tex = textures()
    poses = circle_poses(n_frames)
    stamps = np.array([1_000_000_000 + i * 50_000_000 for i in range(n_frames)], dtype=np.int64)
    for i, T in enumerate(poses):
        for cam in rig.cameras:
            a, b = (blank or {}).get(cam.name, (0, 0))
            image = np.full((cam.height, cam.width), 128, np.uint8) if a <= i < b else render(T @ cam.pose, cam.K, tex)
            writer.write("seq1", cam.name, int(stamps[i]), image)
    write_tum(Path(root) / "seq1" / "groundtruth_body.txt", stamps, np.array(poses))
    return Path(root)
