"""Map keyframe files (slam.keyframes): naming, reading, snapping ORB-SLAM3's seconds to the frame-set stamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import SlamError
from mucaslam.slam.keyframes import read_snapshots, snapshot_path

STAMPS = np.array([1_700_000_000_000_000_000 + 50_000_000 * i for i in range(10)], dtype=np.int64)


def _write(folder: Path, index: int, rows: list[str]) -> Path:
    path = snapshot_path(folder, index, 4242)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(rows) + "\n")
    return path


def test_snapshots_are_read_in_stream_order_with_exact_stamps(tmp_path: Path) -> None:
    # ORB-SLAM3 writes seconds with 6 decimals: 1700000000.100000 is not exactly representable in a double
    _write(tmp_path, 12, ["1700000000.100000 1 2 3 0 0 0 1", "1700000000.350000 4 5 6 0 0 0.7071068 0.7071068"])
    _write(tmp_path, 3, ["1700000000.000000 0 0 0 0 0 0 1"])
    snaps = read_snapshots(tmp_path, STAMPS)
    assert [s.index for s in snaps] == [3, 12]
    assert snaps[1].stamps_ns.tolist() == [int(STAMPS[2]), int(STAMPS[7])]
    assert np.allclose(snaps[1].poses_wc[0][:3, 3], [1, 2, 3])
    assert np.allclose(snaps[1].poses_wc[1][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)


def test_stamps_of_another_stream_and_broken_files_are_errors(tmp_path: Path) -> None:
    _write(tmp_path / "a", 1, ["1700000000.125000 0 0 0 0 0 0 1"])  # 25 ms from any frame set
    with pytest.raises(SlamError, match="not those of the stream"):
        read_snapshots(tmp_path / "a", STAMPS)
    _write(tmp_path / "b", 1, ["1700000000.000000 0 0 0 0 0 1"])
    with pytest.raises(SlamError, match="expected 8 TUM columns"):
        read_snapshots(tmp_path / "b", STAMPS)
    with pytest.raises(SlamError, match="frame-set stamps"):
        read_snapshots(tmp_path / "b", np.array([], dtype=np.int64))


def test_an_empty_map_file_is_skipped(tmp_path: Path) -> None:
    _write(tmp_path, 5, [""])
    assert read_snapshots(tmp_path, STAMPS) == []
