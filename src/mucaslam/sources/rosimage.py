"""ROS image messages to mucaslam images: ``sensor_msgs/Image`` pixel layouts and ``CompressedImage``.

Also the cheap header-stamp parser used to index a bag without deserialising any pixel data: every
message of interest starts with ``std_msgs/Header`` whose ``stamp`` occupies bytes 4..12 in both
serialisations (ROS 1: after ``uint32 seq``; ROS 2 CDR: after the 4-byte encapsulation header).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from mucaslam.core.errors import ImageDecodeError
from mucaslam.core.types import Image
from mucaslam.sources.images import decode_buffer, to_uint8

# encoding -> (dtype, channels, cv2 conversion to BGR / grey or None)
_RAW: dict[str, tuple[str, int, int | None]] = {
    "mono8": ("u1", 1, None),
    "8UC1": ("u1", 1, None),
    "mono16": ("u2", 1, None),
    "16UC1": ("u2", 1, None),
    "bgr8": ("u1", 3, None),
    "8UC3": ("u1", 3, None),
    "rgb8": ("u1", 3, cv2.COLOR_RGB2BGR),
    "bgra8": ("u1", 4, cv2.COLOR_BGRA2BGR),
    "8UC4": ("u1", 4, cv2.COLOR_BGRA2BGR),
    "rgba8": ("u1", 4, cv2.COLOR_RGBA2BGR),
    "bgr16": ("u2", 3, None),
    "rgb16": ("u2", 3, cv2.COLOR_RGB2BGR),
    # ROS names the Bayer pattern by its first row; OpenCV by the second (cv_bridge's mapping).
    "bayer_rggb8": ("u1", 1, cv2.COLOR_BayerBG2BGR),
    "bayer_bggr8": ("u1", 1, cv2.COLOR_BayerRG2BGR),
    "bayer_gbrg8": ("u1", 1, cv2.COLOR_BayerGR2BGR),
    "bayer_grbg8": ("u1", 1, cv2.COLOR_BayerGB2BGR),
    "bayer_rggb16": ("u2", 1, cv2.COLOR_BayerBG2BGR),
    "bayer_bggr16": ("u2", 1, cv2.COLOR_BayerRG2BGR),
    "bayer_gbrg16": ("u2", 1, cv2.COLOR_BayerGR2BGR),
    "bayer_grbg16": ("u2", 1, cv2.COLOR_BayerGB2BGR),
    "yuv422": ("u1", 2, cv2.COLOR_YUV2BGR_UYVY),
    "uyvy": ("u1", 2, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422_yuy2": ("u1", 2, cv2.COLOR_YUV2BGR_YUY2),
    "yuyv": ("u1", 2, cv2.COLOR_YUV2BGR_YUY2),
}

RAW_ENCODINGS: tuple[str, ...] = tuple(_RAW)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


def header_stamp_ns(raw: bytes | memoryview, ros2: bool) -> int:
    """``header.stamp`` of a serialised message in ns, read from bytes 4..12 (no deserialisation)."""
    if len(raw) < 12:
        raise ImageDecodeError(f"message of {len(raw)} bytes is too short to hold a std_msgs/Header")
    big = ros2 and raw[1] == 0  # CDR encapsulation: 0x00 0x00 big endian, 0x00 0x01 little endian
    sec = int.from_bytes(raw[4:8], "big" if big else "little", signed=ros2)
    nsec = int.from_bytes(raw[8:12], "big" if big else "little", signed=False)
    return sec * 1_000_000_000 + nsec


def raw_layout_problem(width: int, height: int, encoding: str, step: int, n_bytes: int) -> str | None:
    """Why a ``sensor_msgs/Image`` with this layout cannot be decoded, or None (no pixel is read: the live
    node checks every message on arrival with it)."""
    spec = _RAW.get(encoding)
    if spec is None:
        return (f"unknown image encoding {encoding!r}; supported: {', '.join(RAW_ENCODINGS)} "
                "(convert the topic, e.g. with image_proc, or leave this camera out with --topics)")
    kind, channels, _ = spec
    itemsize = 2 if kind == "u2" else 1
    row_bytes = width * channels * itemsize
    if width <= 0 or height <= 0:
        return f"empty image ({width}x{height})"
    if step < row_bytes:
        return f"step {step} is smaller than a row ({width} px x {channels * itemsize} B)"
    if n_bytes < step * (height - 1) + row_bytes:
        return (f"{encoding} image {width}x{height} with step {step} needs {step * height} bytes, "
                f"message holds {n_bytes}; the message is truncated")
    return None


def raw_to_image(
    data: Any, width: int, height: int, encoding: str, step: int, is_bigendian: int, origin: str
) -> Image:
    """Pixels of a ``sensor_msgs/Image`` as ``(H, W)`` grey or ``(H, W, 3)`` BGR uint8.

    Row padding (``step`` larger than ``width * pixel size``) is cut off; 16-bit data honours
    ``is_bigendian`` and is scaled to 8 bits by dropping the low byte.
    """
    problem = raw_layout_problem(width, height, encoding, step, len(memoryview(data).cast("B")))
    if problem is not None:
        raise ImageDecodeError(f"{origin}: {problem}")
    kind, channels, conversion = _RAW[encoding]
    row_bytes = width * channels * (2 if kind == "u2" else 1)
    buf = np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    if buf.size < step * height:
        buf = np.concatenate([buf, np.zeros(step * height - buf.size, np.uint8)])
    rows = buf[: step * height].reshape(height, step)[:, :row_bytes]
    dtype = np.dtype(kind).newbyteorder(">" if is_bigendian else "<")
    pixels = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    if kind == "u2":
        pixels = (pixels.astype(np.uint16) >> 8).astype(np.uint8)
    img = pixels[:, :, 0] if channels == 1 else pixels
    if conversion is not None:
        img = cv2.cvtColor(np.ascontiguousarray(img), conversion)
    return to_uint8(np.asarray(img), origin)


def compressed_to_image(data: Any, fmt: str, origin: str) -> Image:
    """Decode a ``sensor_msgs/CompressedImage`` (JPEG, PNG, ...); ``compressedDepth`` is refused."""
    if "compresseddepth" in fmt.lower().replace(" ", ""):
        raise ImageDecodeError(
            f"{origin}: format {fmt!r} (compressedDepth) is a depth image, not a camera image; "
            "leave this topic out with --topics"
        )
    raw = bytes(memoryview(data).cast("B"))
    if not raw:
        raise ImageDecodeError(f"{origin}: CompressedImage with no data (format {fmt!r})")
    try:
        return decode_buffer(raw, origin)
    except ImageDecodeError as err:
        raise ImageDecodeError(
            f"{origin}: corrupt {fmt or 'compressed'} data ({len(raw)} bytes) that OpenCV cannot decode; "
            "the recording is damaged at this stamp (re-record, or cut the message out)"
        ) from err


def message_to_image(msg: Any, msgtype: str, origin: str) -> Image:
    """A deserialised Image or CompressedImage message as an image."""
    if msgtype.endswith("CompressedImage"):
        return compressed_to_image(msg.data, str(msg.format), origin)
    return raw_to_image(
        msg.data, int(msg.width), int(msg.height), str(msg.encoding), int(msg.step), int(msg.is_bigendian), origin
    )
