"""Image decoding: good files, and corrupt / truncated / empty ones that must name the file."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from mucaslam.core.errors import ImageDecodeError
from mucaslam.sources.images import decode_buffer, read_image, to_gray, write_png


def _picture() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8)


def test_png_round_trip_and_conversions(tmp_path: Path) -> None:
    img = _picture()
    write_png(tmp_path / "a.png", img)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), img)
    deep = (img[:, :, 0].astype(np.uint16) << 8) | 0xFF
    cv2.imwrite(str(tmp_path / "d.png"), deep)
    np.testing.assert_array_equal(read_image(tmp_path / "d.png"), img[:, :, 0])  # 16 bit -> >> 8
    cv2.imwrite(str(tmp_path / "rgba.png"), np.dstack([img, np.zeros(img.shape[:2], np.uint8)]))
    np.testing.assert_array_equal(read_image(tmp_path / "rgba.png"), img)  # alpha dropped
    assert to_gray(img).shape == (24, 32) and to_gray(to_gray(img)) is not None


def test_corrupt_png_names_the_file(tmp_path: Path) -> None:
    data = bytearray(cv2.imencode(".png", _picture())[1].tobytes())
    data[60:100] = bytes(b ^ 0xFF for b in data[60:100])  # inside IDAT; IEND still there
    bad = tmp_path / "seq1" / "cam0" / "1000.png"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(bytes(data))
    with pytest.raises(ImageDecodeError, match=rf"{re.escape(str(bad))}: corrupt or unsupported image \(\d+ bytes\)"):
        read_image(bad)


def test_truncated_png_names_the_file(tmp_path: Path) -> None:
    data = cv2.imencode(".png", _picture())[1].tobytes()
    cut = tmp_path / "2000.png"
    cut.write_bytes(data[: len(data) // 2])
    want = rf"{re.escape(str(cut))}: truncated PNG \(no IEND chunk, {len(data) // 2} bytes\)"
    with pytest.raises(ImageDecodeError, match=want):
        read_image(cut)


def test_empty_missing_and_garbage(tmp_path: Path) -> None:
    (tmp_path / "e.png").write_bytes(b"")
    with pytest.raises(ImageDecodeError, match=r"e\.png: empty image file"):
        read_image(tmp_path / "e.png")
    with pytest.raises(ImageDecodeError, match=r"cannot read image .*nope\.png"):
        read_image(tmp_path / "nope.png")
    with pytest.raises(ImageDecodeError, match="frame 7: corrupt or unsupported"):
        decode_buffer(b"definitely not an image", "frame 7")
    jpeg = cv2.imencode(".jpg", _picture())[1].tobytes()
    with pytest.raises(ImageDecodeError, match=r"half\.jpg"):
        decode_buffer(jpeg[: len(jpeg) // 3], "half.jpg")
