"""Pixel layouts of sensor_msgs/Image and the header-stamp parser, without a bag."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from mucaslam.core.errors import ImageDecodeError
from mucaslam.sources.rosimage import compressed_to_image, header_stamp_ns, raw_to_image

# colour of the top-left 2x2 cell for each ROS Bayer pattern: (row 0 col 0, row 0 col 1, row 1 col 0, row 1 col 1)
PATTERNS = {"rggb": "RGGB", "bggr": "BGGR", "gbrg": "GBRG", "grbg": "GRBG"}
CHANNEL = {"B": 0, "G": 1, "R": 2}


def _flat_bgr() -> np.ndarray:
    img = np.zeros((16, 16, 3), np.uint8)
    img[:] = (30, 120, 220)  # B, G, R
    return img


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
def test_every_bayer_pattern_recovers_the_colour(pattern: str) -> None:
    bgr = _flat_bgr()
    mosaic = np.empty((16, 16), np.uint8)
    for k, colour in enumerate(PATTERNS[pattern]):
        r, c = divmod(k, 2)
        mosaic[r::2, c::2] = bgr[r::2, c::2, CHANNEL[colour]]
    out = raw_to_image(mosaic.tobytes(), 16, 16, f"bayer_{pattern}8", 16, 0, "t")
    np.testing.assert_array_equal(out[4:-4, 4:-4], bgr[4:-4, 4:-4])


def test_step_padding_endianness_and_errors() -> None:
    values = np.arange(12, dtype=np.uint16).reshape(3, 4) * 0x1111
    big = np.hstack([values.astype(">u2").view(np.uint8), np.zeros((3, 4), np.uint8)])  # 4 bytes of padding a row
    out = raw_to_image(big.tobytes(), 4, 3, "mono16", 12, 1, "t")
    np.testing.assert_array_equal(out, (values >> 8).astype(np.uint8))
    with pytest.raises(ImageDecodeError, match="needs 36 bytes, message holds 20; the message is truncated"):
        raw_to_image(big.tobytes()[:20], 4, 3, "mono16", 12, 1, "t")
    with pytest.raises(ImageDecodeError, match="step 6 is smaller than a row"):
        raw_to_image(big.tobytes(), 4, 3, "mono16", 6, 1, "t")
    with pytest.raises(ImageDecodeError, match="compressedDepth"):
        compressed_to_image(b"\x00" * 20, "16UC1; compressedDepth", "t")


def test_header_stamp_in_ros1_and_both_cdr_byte_orders() -> None:
    ros1 = struct.pack("<III", 7, 1_700_000_000, 123_456_789) + b"\x00" * 8
    assert header_stamp_ns(ros1, ros2=False) == 1_700_000_000_123_456_789
    little = b"\x00\x01\x00\x00" + struct.pack("<iI", 1_700_000_000, 5) + b"\x00" * 8
    big = b"\x00\x00\x00\x00" + struct.pack(">iI", 1_700_000_000, 5) + b"\x00" * 8
    assert header_stamp_ns(little, ros2=True) == header_stamp_ns(big, ros2=True) == 1_700_000_000_000_000_005
    with pytest.raises(ImageDecodeError, match="too short"):
        header_stamp_ns(b"\x00" * 6, ros2=True)
