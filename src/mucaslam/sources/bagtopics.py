"""Which bag topic is which camera, and cameras from ``sensor_msgs/CameraInfo``."""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.core.errors import RigError, SourceError
from mucaslam.core.rig import rig_from_dict
from mucaslam.core.types import Camera, Rig
from mucaslam.sources.rosimage import IMAGE_TYPES

log = logging.getLogger(__name__)


def _base(topic: str) -> str:
    return topic.removesuffix("/compressed")


def info_topic_for(image_topic: str) -> str:
    """``/cam0/image_raw`` and ``/cam0/image_raw/compressed`` -> ``/cam0/camera_info`` (image_transport rule).

    A topic without a namespace (``image_raw``, ``/image_raw``) pairs with the relative ``camera_info``.
    """
    parts = _base(image_topic).rstrip("/").split("/")
    ns = "/".join(parts[:-1])
    return f"{ns}/camera_info" if ns else "camera_info"


def _namespace_name(topic: str) -> str:
    parts = [p for p in _base(topic).split("/") if p]
    return parts[-2] if len(parts) >= 2 else (parts[0] if parts else "cam")


def _sanitise(topic: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", topic.strip("/")) or "cam"


def auto_cameras(kinds: Mapping[str, str | None]) -> dict[str, str]:
    """Every image topic, sorted, named after its namespace; ``.../compressed`` twins of raw topics dropped."""
    image = sorted(t for t, k in kinds.items() if k in IMAGE_TYPES)
    raw_bases = {t for t in image if not t.endswith("/compressed")}
    chosen = []
    for topic in image:
        if topic.endswith("/compressed") and _base(topic) in raw_bases:
            log.info("%s ignored: the raw topic %s carries the same camera", topic, _base(topic))
            continue
        chosen.append(topic)
    names = [_namespace_name(t) for t in chosen]
    if len(set(names)) != len(names):
        names = [_sanitise(t) for t in chosen]
    return dict(zip(names, chosen, strict=True))


def _image_topics_text(kinds: Mapping[str, str | None]) -> str:
    image = sorted(t for t, k in kinds.items() if k in IMAGE_TYPES)
    return ", ".join(image) if image else "none"


def resolve_topics(
    path: Path, kinds: Mapping[str, str | None], rig: Rig | None, topics: Mapping[str, str] | None
) -> dict[str, str]:
    """``camera -> topic`` in rig order (or the option's order, or sorted topics)."""
    auto = auto_cameras(kinds)
    if not auto and not topics:
        raise SourceError(
            f"bag {path} has no sensor_msgs/Image or CompressedImage topics (topics: "
            f"{', '.join(f'{t} [{k}]' for t, k in sorted(kinds.items()))}); record the camera topics"
        )
    if topics:
        wanted = dict(topics)
    elif rig is not None:
        wanted = {}
        for cam in rig.cameras:
            if cam.topic:
                wanted[cam.name] = cam.topic
            elif cam.name in auto:
                wanted[cam.name] = auto[cam.name]
            else:
                raise SourceError(
                    f"bag {path}: rig camera {cam.name!r} has no topic and no image topic is named after it "
                    f"(image topics: {_image_topics_text(kinds)}); map it with --topics {cam.name}=TOPIC"
                )
    else:
        return auto
    if rig is not None:
        extra = [c for c in wanted if c not in rig.names]
        missing_cams = [c for c in rig.names if c not in wanted]
        if extra or missing_cams:
            raise SourceError(
                f"bag {path}: cameras {sorted(wanted)} from --topics do not match the rig's {list(rig.names)}; "
                "give one CAMERA=TOPIC per rig camera"
            )
        wanted = {c: wanted[c] for c in rig.names}
        unused = sorted(set(auto.values()) - set(wanted.values()))
        if unused:
            log.warning("bag %s: image topics %s are not mapped to a rig camera and are left out", path.name, unused)
    for cam_name, topic in wanted.items():
        if topic not in kinds:
            raise SourceError(
                f"bag {path}: topic {topic} (camera {cam_name}) is not in the bag; image topics are "
                f"{_image_topics_text(kinds)}; fix --topics or the rig's topic"
            )
        if kinds[topic] not in IMAGE_TYPES:
            raise SourceError(
                f"bag {path}: topic {topic} (camera {cam_name}) is a {kinds[topic]}, not an image; image topics are "
                f"{_image_topics_text(kinds)}"
            )
    return wanted


def guessed_camera(name: str, width: int, height: int, topic: str | None, rate: float | None) -> Camera:
    f = 0.8 * width
    return Camera(name=name, width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2,
                  rate_hz=rate, topic=topic, guessed=True)


def _field(msg: Any, upper: str) -> Any:
    # ROS 1 CameraInfo has K, D; ROS 2 has k, d
    return getattr(msg, upper) if hasattr(msg, upper) else getattr(msg, upper.lower())


def camera_from_info(name: str, info: Any, topic: str, rate: float | None) -> Camera | None:
    """A camera from a CameraInfo message; ``None`` when it holds no calibration (K all zero)."""
    K = np.asarray(_field(info, "K"), dtype=np.float64).reshape(-1)
    D = [float(v) for v in np.asarray(_field(info, "D"), dtype=np.float64).reshape(-1)]
    width, height = int(info.width), int(info.height)
    if K.size != 9 or not K[0] or not K[4] or width <= 0 or height <= 0:
        log.warning("%s: CameraInfo holds no calibration (K = %s, %dx%d); ignoring it",
                    topic, K.tolist(), width, height)
        return None
    model = str(info.distortion_model or "").lower()
    if model in ("", "none") and not any(D):
        model, D = "none", []
    elif model == "rational_polynomial":
        if any(D[5:]):
            log.warning("%s: rational_polynomial distortion is not supported; only k1 k2 p1 p2 k3 are kept "
                        "(pass a rig for an exact calibration)", topic)
        model, D = "plumb_bob", D[:5]
    elif model in ("plumb_bob", "radtan") and len(D) > 5:
        D = D[:5] if not any(D[5:]) else D
    elif model in ("equidistant", "fisheye", "kannala_brandt") and len(D) > 4:
        model, D = "equidistant", D[:4]
    entry = {
        "name": name,
        "resolution": [width, height],
        "intrinsics": [K[0], K[4], K[2], K[5]],
        "distortion_model": model,
        "distortion": D,
        "rate_hz": rate,
        "topic": topic,
    }
    try:
        return rig_from_dict({"cameras": [entry]}, where=f"CameraInfo on {info_topic_for(topic)}").cameras[0]
    except RigError as err:
        log.warning("%s; intrinsics are guessed instead", err)
        return None


def output_topic(base: str, rank: int) -> str:
    """Output topic of the ``rank``-th chosen camera (0-based): rank 0 keeps the name ORB-SLAM is remapped to."""
    return base if rank == 0 else f"{base}_{rank + 1}"
