"""TUM trajectories and quaternion conversions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import SourceError
from mucaslam.core.poses import matrix_to_quat, pose_matrix, quat_to_matrix, read_tum, write_tum


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_matrix(*(q / np.linalg.norm(q)))


def test_quaternion_round_trip_covers_every_branch() -> None:
    rng = np.random.default_rng(0)
    rotations = [_random_rotation(rng) for _ in range(50)]
    # 180-degree turns about each axis exercise the trace <= 0 branches
    rotations += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for R in rotations:
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        q = matrix_to_quat(R)
        assert q[3] >= 0
        assert np.allclose(quat_to_matrix(*q), R, atol=1e-9)


def test_tum_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    stamps = np.array([1_000_000_000, 1_050_000_000, 1_100_000_001], dtype=np.int64)
    poses = np.stack([pose_matrix(rng.normal(size=3), rng.normal(size=4)) for _ in stamps])
    path = tmp_path / "gt.txt"
    write_tum(path, stamps, poses)
    got_t, got_T = read_tum(path)
    assert np.array_equal(got_t, stamps)
    assert np.allclose(got_T, poses, atol=1e-6)


@pytest.mark.parametrize(
    ("line", "needle"),
    [("1.0 0 0 0 0 0 0", "expected 8 TUM columns"), ("1.0 0 0 x 0 0 0 1", "bad TUM line"), ("1 0 0 0 0 0 0 0", "zero")],
)
def test_bad_tum_lines_name_the_file_and_line(tmp_path: Path, line: str, needle: str) -> None:
    path = tmp_path / "gt.txt"
    path.write_text("# header\n" + line + "\n")
    with pytest.raises(SourceError, match=needle) as info:
        read_tum(path)
    assert f"{path}:2" in str(info.value)
