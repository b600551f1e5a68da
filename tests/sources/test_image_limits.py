"""Memory stays bounded whatever a frame's header claims: the size is checked before any pixel is decoded."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from mucaslam.core.errors import ImageDecodeError
from mucaslam.sources.images import MAX_IMAGE_PIXELS, decode_buffer, header_size, read_image


def _png_claiming(width: int, height: int) -> bytes:
    """A well-formed PNG whose IHDR claims ``width x height`` (one compressed row of zeros: a few bytes)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    ihdr = struct.pack(">IIBBBBB", width, height, 16, 2, 0, 0, 0)  # 16-bit RGB: 6 bytes a pixel
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


@pytest.mark.parametrize("fmt", [".png", ".jpg", ".bmp", ".pgm", ".ppm"])
def test_header_size_reads_what_opencv_writes(fmt: str) -> None:
    img = np.zeros((37, 53, 1 if fmt == ".pgm" else 3), np.uint8)
    ok, buf = cv2.imencode(fmt, img)
    assert ok
    assert header_size(buf.tobytes()) == (53, 37)


def test_a_header_claiming_too_many_pixels_is_refused_before_decoding(tmp_path: Path) -> None:
    path = tmp_path / "1000000000.png"
    path.write_bytes(_png_claiming(30000, 30000))  # 900 Mpixel, 5.4 GB of 16-bit RGB
    assert MAX_IMAGE_PIXELS < 30000 * 30000
    with pytest.raises(ImageDecodeError) as err:
        read_image(path)
    assert "claims 30000x30000 pixels" in str(err.value) and str(path) in str(err.value)


def test_a_header_claiming_zero_pixels_is_refused() -> None:
    with pytest.raises(ImageDecodeError, match="claims 0x10 pixels"):
        decode_buffer(_png_claiming(0, 10), "zero.png")


def test_frames_within_the_limit_still_decode() -> None:
    ok, buf = cv2.imencode(".png", np.full((4, 6), 7, np.uint8))
    assert ok and decode_buffer(buf.tobytes(), "small.png").shape == (4, 6)
