"""Image decoding shared by every source: files, raw ROS buffers, compressed buffers.

Everything comes out as uint8 ``(H, W)`` grey or ``(H, W, 3)`` BGR. 16-bit images are scaled to 8 bits by
dropping the low byte (``>> 8``); alpha channels are dropped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import ImageDecodeError
from mucaslam.core.types import Image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")
# Largest frame decoded: 64 Mpixel (8 x 4K UHD). A header claiming more is refused before any pixel is
# allocated, so a hostile or damaged file cannot make a decoder ask for gigabytes (a 16-bit RGB frame of
# 64 Mpixel is already 384 MiB). Checked for PNG, JPEG, BMP and PGM/PPM headers; TIFF is left to OpenCV's
# own limit (2^30 pixels).
MAX_IMAGE_PIXELS = 64 * 1024 * 1024
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def to_uint8(img: NDArray[Any], origin: str) -> Image:
    """Normalise dtype and channels: uint16 -> uint8 (``>> 8``), BGRA -> BGR, ``(H, W, 1)`` -> ``(H, W)``."""
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ImageDecodeError(f"{origin}: unsupported pixel type {img.dtype}; expected 8- or 16-bit images")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    elif img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ImageDecodeError(f"{origin}: unsupported image shape {img.shape}")
    return np.ascontiguousarray(img)


def read_image(path: Path) -> Image:
    """Read one image file; a missing, empty, truncated or corrupt file raises :class:`ImageDecodeError`."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ImageDecodeError(f"cannot read image {path}: {err}") from err
    return decode_buffer(data, str(path))


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 9 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            i += 1 if marker == 0xFF else 2
            continue
        if marker in _JPEG_SOF:
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def _pnm_size(data: bytes) -> tuple[int, int] | None:
    tokens: list[bytes] = []
    for line in data[2:256].splitlines():
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            try:
                return int(tokens[0]), int(tokens[1])
            except ValueError:
                return None
    return None


def header_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` an encoded image's header claims, read without decoding (None: format not parsed)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    if data[:2] == b"BM" and len(data) >= 26:
        return (int.from_bytes(data[18:22], "little", signed=True),
                abs(int.from_bytes(data[22:26], "little", signed=True)))
    if data[:1] == b"P" and data[1:2] in (b"2", b"3", b"5", b"6"):
        return _pnm_size(data)
    return None


def decode_buffer(data: bytes, origin: str) -> Image:
    """Decode an encoded image (PNG, JPEG, ...) held in memory; a header claiming more than
    :data:`MAX_IMAGE_PIXELS` is refused before decoding."""
    if not data:
        raise ImageDecodeError(f"{origin}: empty image file; re-export it or delete it (the frame becomes a gap)")
    size = header_size(data)
    if size is not None and (size[0] <= 0 or size[1] <= 0 or size[0] * size[1] > MAX_IMAGE_PIXELS):
        raise ImageDecodeError(
            f"{origin}: its header claims {size[0]}x{size[1]} pixels, outside 1..{MAX_IMAGE_PIXELS} pixels; "
            "not decoded (the frame becomes a gap): re-export it at the camera's resolution"
        )
    if data[:8] == b"\x89PNG\r\n\x1a\n" and not data.rstrip(b"\x00").endswith(b"IEND\xaeB`\x82"):
        raise ImageDecodeError(
            f"{origin}: truncated PNG (no IEND chunk, {len(data)} bytes); re-export it or delete it "
            "(the frame becomes a gap)"
        )
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ImageDecodeError(
            f"{origin}: corrupt or unsupported image ({len(data)} bytes); re-export it or delete it "
            "(the frame becomes a gap)"
        )
    return to_uint8(img, origin)


def to_gray(img: Image) -> Image:
    """``(H, W, 3)`` BGR or ``(H, W)`` grey to ``(H, W)`` grey."""
    if img.ndim == 2:
        return img
    return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), dtype=np.uint8)


def encode_png(img: Image, origin: str = "image", compression: int = 1) -> bytes:
    """The PNG bytes of an image (fast compression: these are working files, not archives)."""
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise ImageDecodeError(f"cannot encode {origin} as PNG (shape {img.shape}, dtype {img.dtype})")
    return bytes(buf.tobytes())


def write_png(path: Path, img: Image, compression: int = 1) -> None:
    """Write a PNG atomically. A writer of a whole frame folder removes stale temporary files once
    (:func:`mucaslam.core.atomic.clean_stale_temps`); a scan per frame would cost a listing per file."""
    from mucaslam.core.atomic import write_bytes_atomic

    write_bytes_atomic(Path(path), encode_png(img, str(path), compression), clean=False)
