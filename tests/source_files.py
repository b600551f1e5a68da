"""Small source files written by the source tests: an EuRoC/ASL folder and per-camera videos."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rosbag_writer import source_bgr

PERIOD = 50_000_000

SENSOR = """%YAML:1.0
sensor_type: camera
comment: VI-Sensor {name}
T_BS:
  cols: 4
  rows: 4
  data: {T}
rate_hz: 20
resolution: [64, 48]
camera_model: pinhole
intrinsics: [{fx}, 51.0, 31.5, 23.5]
distortion_model: radial-tangential
distortion_coefficients: [-0.28, 0.07, 0.0002, 1.8e-05]
"""


def write_euroc(seq_root: Path, n: int = 4) -> list[np.ndarray]:
    poses = []
    for c in range(2):
        cam_dir = seq_root / "mav0" / f"cam{c}"
        (cam_dir / "data").mkdir(parents=True)
        T = np.eye(4)
        T[:3, 3] = [0.01 * c, -0.05 + 0.1 * c, 0.0]
        poses.append(T)
        (cam_dir / "sensor.yaml").write_text(SENSOR.format(name=f"cam{c}", T=T.ravel().tolist(), fx=50.0 + c))
        lines = ["#timestamp [ns],filename"]
        for i in range(n):
            stamp = 1_403_636_579_763_555_584 + i * PERIOD
            grey = cv2.cvtColor(source_bgr(c, i, 64, 48), cv2.COLOR_BGR2GRAY)
            cv2.imwrite(str(cam_dir / "data" / f"{stamp}.png"), grey)
            lines.append(f"{stamp},{stamp}.png")
        (cam_dir / "data.csv").write_text("\n".join(lines) + "\n")
    return poses


def write_video(path: Path, cam_index: int, n: int, fps: float = 15.0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (64, 48))
    if not writer.isOpened():
        pytest.skip("OpenCV has no mp4v encoder here")
    for i in range(n):
        writer.write(source_bgr(cam_index, i, 64, 48))
    writer.release()
    return path
