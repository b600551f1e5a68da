"""Rig files: mucaslam's ``rig.yaml`` and Kalibr ``camchain.yaml`` (ORB-SLAM3 settings: :mod:`mucaslam.slam.settings`).

``rig.yaml`` (ours)::

    name: mucaslam-6cam
    cameras:
      - name: cam0
        resolution: [640, 480]          # width, height
        intrinsics: [fx, fy, cx, cy]
        distortion_model: radtan        # none | radtan | equidistant
        distortion: [k1, k2, p1, p2]
        T_body_cam: [[...], [...], [...], [...]]   # row-major 4x4, camera pose in the body frame
        rate_hz: 20.0
        topic: /cam0/image_raw          # optional

Kalibr's camchain has no body frame: cam0 is the body unless every camera has ``T_cam_imu``, in
which case the IMU frame is the body.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.errors import RigError
from mucaslam.core.types import IDENTITY_4X4, Camera, DistortionModel, Rig

_KALIBR_DISTORTION = {
    "radtan": DistortionModel.RADTAN,
    "plumb_bob": DistortionModel.RADTAN,
    "equidistant": DistortionModel.EQUIDISTANT,
    "equi": DistortionModel.EQUIDISTANT,
    "fisheye": DistortionModel.EQUIDISTANT,
    "none": DistortionModel.NONE,
}


def _matrix(value: Any, where: str) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError) as err:
        raise RigError(f"{where}: expected a 4x4 matrix, got {value!r}") from err
    if not np.isfinite(arr).all():
        raise RigError(f"{where}: holds {arr[~np.isfinite(arr)][0]} (every entry must be a finite number)")
    if not np.allclose(arr[3], [0, 0, 0, 1]) or not np.allclose(arr[:3, :3] @ arr[:3, :3].T, np.eye(3), atol=1e-4):
        raise RigError(f"{where}: not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
    return tuple(float(v) for v in arr.ravel())


def _distortion(model: Any, coeffs: Any, where: str) -> tuple[DistortionModel, tuple[float, ...]]:
    name = str(model or "none").lower()
    if name not in _KALIBR_DISTORTION:
        raise RigError(f"{where}: unknown distortion model {model!r}; use one of radtan, equidistant, none")
    dist = _KALIBR_DISTORTION[name]
    try:
        values = tuple(float(v) for v in (coeffs or ()))
    except (TypeError, ValueError) as err:
        raise RigError(f"{where}: distortion {coeffs!r} must be a list of numbers") from err
    if not all(math.isfinite(v) for v in values):
        raise RigError(f"{where}: distortion {list(values)} must hold finite numbers")
    expected = {DistortionModel.RADTAN: (4, 5), DistortionModel.EQUIDISTANT: (4,), DistortionModel.NONE: (0,)}
    if dist is DistortionModel.NONE and values and not any(values):
        values = ()
    if len(values) not in expected[dist]:
        raise RigError(f"{where}: {dist.value} distortion needs {expected[dist]} coefficients, got {len(values)}")
    return dist, values


def _camera_from_dict(entry: Mapping[str, Any], where: str) -> Camera:
    try:
        width, height = (int(v) for v in entry["resolution"])
        fx, fy, cx, cy = (float(v) for v in entry["intrinsics"])
        name = str(entry["name"])
    except (KeyError, TypeError, ValueError) as err:
        raise RigError(f"{where}: needs name, resolution [w, h] and intrinsics [fx, fy, cx, cy] ({err})") from err
    if width <= 0 or height <= 0:
        raise RigError(f"{where}: resolution {[width, height]} must be positive pixels [w, h]")
    for field, value in (("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)):
        if not math.isfinite(value) or (field in ("fx", "fy") and value <= 0):
            raise RigError(f"{where}: intrinsics {field} = {value} must be a finite number"
                           + (" above 0" if field in ("fx", "fy") else ""))
    dist, coeffs = _distortion(entry.get("distortion_model"), entry.get("distortion"), where)
    rate = entry.get("rate_hz")
    try:
        rate = None if rate is None else float(rate)
    except (TypeError, ValueError) as err:
        raise RigError(f"{where}: rate_hz {rate!r} is not a number") from err
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise RigError(f"{where}: rate_hz {rate} must be a finite number above 0 (or left out)")
    return Camera(
        name=name,
        width=width,
        height=height,
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        distortion_model=dist,
        distortion=coeffs,
        T_body_cam=_matrix(entry.get("T_body_cam", np.eye(4)), f"{where}.T_body_cam"),
        rate_hz=rate,
        topic=entry.get("topic"),
    )


def rig_from_dict(data: Mapping[str, Any], where: str = "rig") -> Rig:
    cams = data.get("cameras") if isinstance(data, Mapping) else None
    if not isinstance(cams, list) or not cams:
        raise RigError(f"{where}: expected a 'cameras' list with at least one camera")
    return Rig(
        cameras=tuple(_camera_from_dict(c, f"{where}: cameras[{i}]") for i, c in enumerate(cams)),
        name=str(data.get("name", "rig")),
    )


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    cams = []
    for c in rig.cameras:
        entry: dict[str, Any] = {
            "name": c.name,
            "resolution": [c.width, c.height],
            "intrinsics": [c.fx, c.fy, c.cx, c.cy],
            "distortion_model": c.distortion_model.value,
            "distortion": list(c.distortion),
            "T_body_cam": [[round(float(v), 12) for v in row] for row in c.pose],
        }
        if c.rate_hz is not None:
            entry["rate_hz"] = float(c.rate_hz)
        if c.topic is not None:
            entry["topic"] = c.topic
        cams.append(entry)
    return {"name": rig.name, "cameras": cams}


def yaml_problem(err: yaml.YAMLError) -> str:
    """A parser error as one line: where (line, column) and what, without the parser's context lines."""
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None) or str(err).splitlines()[0]
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}" if mark is not None else str(problem)


def _load_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as err:
        raise RigError(f"cannot read rig file {path}: {err}") from err
    except UnicodeDecodeError as err:
        bad = err.object[err.start:err.start + 1]
        raise RigError(f"rig file {path} is not UTF-8 text (byte {err.start}: {bad!r}); "
                       "give a rig.yaml or a Kalibr camchain.yaml") from err
    except yaml.YAMLError as err:
        raise RigError(f"rig file {path} is not valid YAML ({yaml_problem(err)}); fix it there") from err


def load_rig(path: Path) -> Rig:
    """Read ``rig.yaml`` or a Kalibr ``camchain.yaml`` (detected by its ``camN`` keys)."""
    data = _load_yaml(path)
    if isinstance(data, Mapping) and "cameras" not in data and any(str(k).startswith("cam") for k in data):
        return rig_from_kalibr(data, where=str(path))
    return rig_from_dict(data, where=str(path))


def save_rig(rig: Rig, path: Path) -> Path:
    write_text_atomic(Path(path), yaml.safe_dump(rig_to_dict(rig), sort_keys=False))
    return Path(path)


def rig_from_kalibr(data: Mapping[str, Any], where: str = "camchain") -> Rig:
    keys = sorted((k for k in data if str(k).startswith("cam")), key=lambda k: int(str(k)[3:] or 0))
    if not keys:
        raise RigError(f"{where}: no cam0, cam1, ... entries")
    use_imu = all("T_cam_imu" in data[k] for k in keys)
    cameras = []
    T_c0_prev = np.eye(4)
    for i, key in enumerate(keys):
        entry = data[key]
        loc = f"{where}: {key}"
        model = str(entry.get("camera_model", "pinhole")).lower()
        if model != "pinhole":
            raise RigError(f"{loc}: camera_model {model!r} is not supported; mucaslam handles pinhole cameras")
        if use_imu:
            T_body_cam = np.linalg.inv(np.asarray(_matrix(entry["T_cam_imu"], loc)).reshape(4, 4))
        elif i == 0:
            T_body_cam = np.eye(4)
        else:
            if "T_cn_cnm1" not in entry:
                raise RigError(f"{loc}: needs T_cn_cnm1 (or T_cam_imu on every camera)")
            T_cn_cnm1 = np.asarray(_matrix(entry["T_cn_cnm1"], loc)).reshape(4, 4)
            T_body_cam = T_c0_prev @ np.linalg.inv(T_cn_cnm1)
        T_c0_prev = T_body_cam
        cameras.append(
            _camera_from_dict(
                {
                    "name": str(key),
                    "resolution": entry.get("resolution"),
                    "intrinsics": entry.get("intrinsics"),
                    "distortion_model": entry.get("distortion_model"),
                    "distortion": entry.get("distortion_coeffs"),
                    "T_body_cam": T_body_cam,
                    "topic": entry.get("rostopic"),
                },
                loc,
            )
        )
    return Rig(cameras=tuple(cameras), name="kalibr")


def save_kalibr(rig: Rig, path: Path) -> Path:
    """Write a Kalibr camchain; the body frame is written as Kalibr's IMU frame (``T_cam_imu``)."""
    out: dict[str, Any] = {}
    prev: NDArray[np.float64] | None = None
    for i, c in enumerate(rig.cameras):
        entry: dict[str, Any] = {
            "camera_model": "pinhole",
            "intrinsics": [c.fx, c.fy, c.cx, c.cy],
            # Kalibr has no "none": zero radtan coefficients are the same lens
            "distortion_model": "radtan" if c.distortion_model is DistortionModel.NONE else c.distortion_model.value,
            "distortion_coeffs": list(c.distortion) or [0.0, 0.0, 0.0, 0.0],
            "resolution": [c.width, c.height],
            "T_cam_imu": np.linalg.inv(c.pose).round(12).tolist(),
        }
        if prev is not None:
            entry["T_cn_cnm1"] = (np.linalg.inv(c.pose) @ prev).round(12).tolist()
        if c.topic:
            entry["rostopic"] = c.topic
        out[f"cam{i}"] = entry
        prev = c.pose
    write_text_atomic(Path(path), yaml.safe_dump(out, sort_keys=False))
    return Path(path)


def default_rig(
    n_cameras: int = 6,
    width: int = 640,
    height: int = 480,
    hfov_deg: float = 80.0,
    height_m: float = 0.5,
    rate_hz: float = 20.0,
    yaws_deg: tuple[float, ...] = (45.0, 90.0, 135.0, -135.0, -90.0, -45.0),
) -> Rig:
    """The paper's rig: cameras facing sideways and at 45 degrees to the sides, ~0.5 m up.

    Body frame: x forward, y left, z up (ROS REP 103); yaw is measured from forward, positive left.
    """
    if n_cameras != len(yaws_deg):
        yaws_deg = tuple(float(v) for v in np.linspace(0, 360, n_cameras, endpoint=False))
    fx = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    # camera (x right, y down, z forward) expressed in body axes when looking along +x_body
    R_body_cam0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cams = []
    for i, yaw in enumerate(yaws_deg):
        a = math.radians(yaw)
        Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, :3] = Rz @ R_body_cam0
        T[:3, 3] = [0.1 * math.cos(a), 0.1 * math.sin(a), height_m]
        cams.append(
            Camera(
                name=f"cam{i}",
                width=width,
                height=height,
                fx=fx,
                fy=fx,
                cx=(width - 1) / 2,
                cy=(height - 1) / 2,
                T_body_cam=tuple(float(v) for v in T.ravel()),
                rate_hz=rate_hz,
            )
        )
    return Rig(cameras=tuple(cams), name=f"mucaslam-{n_cameras}cam")


__all__ = [
    "IDENTITY_4X4",
    "default_rig",
    "load_rig",
    "rig_from_dict",
    "rig_from_kalibr",
    "rig_to_dict",
    "save_kalibr",
    "save_rig",
]
