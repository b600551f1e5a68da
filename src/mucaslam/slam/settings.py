"""ORB-SLAM3 monocular settings YAML for one camera of a rig (written for each SLAM worker)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.errors import RigError
from mucaslam.core.types import Camera, DistortionModel


def _real(v: float) -> str:
    """A float that OpenCV's FileStorage reads as real (ORB-SLAM3 rejects ``500`` where it wants a float)."""
    if not math.isfinite(v):
        raise RigError(f"non-finite value {v} in ORB-SLAM3 settings")
    text = repr(float(v))
    return text if ("." in text or "e" in text) else text + ".0"


def orbslam3_settings(
    camera: Camera,
    *,
    new_format: bool = True,
    fps: float | None = None,
    n_features: int = 1000,
    scale_factor: float = 1.2,
    n_levels: int = 8,
    ini_th_fast: int = 20,
    min_th_fast: int = 7,
    rgb: bool = False,
) -> str:
    """ORB-SLAM3 monocular settings YAML for one camera.

    ``new_format`` writes the ``File.version: "1.0"`` layout (``Camera1.fx`` ...); otherwise the old
    one (``Camera.fx`` ...). ``Camera.fps`` is always an integer: ORB-SLAM3 aborts on a real there.
    """
    rate = fps if fps is not None else (camera.rate_hz or 20.0)
    fps_int = max(1, round(rate))
    prefix = "Camera1" if new_format else "Camera"
    if camera.distortion_model is DistortionModel.EQUIDISTANT:
        cam_type = "KannalaBrandt8"
        names = ["k1", "k2", "k3", "k4"]
    else:
        cam_type = "PinHole"
        names = ["k1", "k2", "p1", "p2", "k3"]
    coeffs = list(camera.distortion) or [0.0] * 4
    lines = ["%YAML:1.0", ""]
    if new_format:
        lines.append('File.version: "1.0"')
    lines.append(f'Camera.type: "{cam_type}"')
    for key, val in (("fx", camera.fx), ("fy", camera.fy), ("cx", camera.cx), ("cy", camera.cy)):
        lines.append(f"{prefix}.{key}: {_real(val)}")
    for key, val in zip(names, coeffs, strict=False):
        lines.append(f"{prefix}.{key}: {_real(val)}")
    lines += [
        f"Camera.width: {int(camera.width)}",
        f"Camera.height: {int(camera.height)}",
        f"Camera.fps: {fps_int}",
        f"Camera.RGB: {1 if rgb else 0}",
        "",
        f"ORBextractor.nFeatures: {int(n_features)}",
        f"ORBextractor.scaleFactor: {_real(scale_factor)}",
        f"ORBextractor.nLevels: {int(n_levels)}",
        f"ORBextractor.iniThFAST: {int(ini_th_fast)}",
        f"ORBextractor.minThFAST: {int(min_th_fast)}",
        "",
        "Viewer.KeyFrameSize: 0.05",
        "Viewer.KeyFrameLineWidth: 1.0",
        "Viewer.GraphLineWidth: 0.9",
        "Viewer.PointSize: 2.0",
        "Viewer.CameraSize: 0.08",
        "Viewer.CameraLineWidth: 3.0",
        "Viewer.ViewpointX: 0.0",
        "Viewer.ViewpointY: -0.7",
        "Viewer.ViewpointZ: -1.8",
        "Viewer.ViewpointF: 500.0",
    ]
    if new_format:
        lines.append("Viewer.imageViewScale: 1.0")
    return "\n".join(lines) + "\n"


def save_orbslam3_settings(camera: Camera, path: Path, **options: Any) -> Path:
    write_text_atomic(Path(path), orbslam3_settings(camera, **options))
    return Path(path)
