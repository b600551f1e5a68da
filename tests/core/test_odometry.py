"""Odometry records: interpolation (linear translation, slerp rotation), relative poses, TUM files, drift."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import SourceError
from mucaslam.core.odometry import Odometry, align_se3, drift, read_odometry_file
from mucaslam.core.poses import write_tum
from odometry_sim import yaw_pose


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def test_at_interpolates_translation_linearly_and_rotation_by_slerp() -> None:
    odo = Odometry(np.array([0, 1_000_000_000], np.int64), np.stack([yaw_pose(0, 0, 0), yaw_pose(math.pi / 2, 2, 4)]))
    mid, quarter = odo.at([500_000_000, 250_000_000])
    np.testing.assert_allclose(mid[:3, 3], [1, 2, 0], atol=1e-12)
    assert _yaw(mid) == pytest.approx(math.pi / 4)
    assert _yaw(quarter) == pytest.approx(math.pi / 8)  # slerp: constant angular rate
    np.testing.assert_allclose(mid[:3, :3] @ mid[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(odo.at(1_000_000_000)[0], odo.poses[1], atol=1e-12)


def test_slerp_takes_the_short_way_across_the_yaw_wrap() -> None:
    odo = Odometry(np.array([0, 10], np.int64), np.stack([yaw_pose(math.radians(170), 0, 0),
                                                          yaw_pose(math.radians(-170), 0, 0)]))
    assert abs(_yaw(odo.at(5)[0])) == pytest.approx(math.pi)


def test_between_is_the_relative_body_pose() -> None:
    stamps = np.arange(5, dtype=np.int64) * 100
    poses = np.stack([yaw_pose(0.2 * k, k, 0.5 * k) for k in range(5)])
    odo = Odometry(stamps, poses)
    rel = odo.between(100, 300)
    np.testing.assert_allclose(rel, np.linalg.inv(poses[1]) @ poses[3], atol=1e-12)
    np.testing.assert_allclose(odo.between(200, 200), np.eye(4), atol=1e-12)
    assert odo.rate_hz == pytest.approx(1e7) and odo.duration_s == pytest.approx(4e-7)


def test_bad_stamps_and_out_of_span_queries_are_refused() -> None:
    poses = np.stack([np.eye(4)] * 3)
    with pytest.raises(SourceError, match="increase strictly"):
        Odometry(np.array([0, 5, 5], np.int64), poses)
    with pytest.raises(SourceError, match="at least two"):
        Odometry(np.array([0], np.int64), poses[:1])
    odo = Odometry(np.array([0, 5, 9], np.int64), poses)
    with pytest.raises(SourceError, match="outside its span"):
        odo.at([3, 10])


def test_tum_file_round_trip_keeps_epoch_stamps_exact(tmp_path: Path) -> None:
    stamps = 1_700_000_000_123_456_789 + np.arange(4, dtype=np.int64) * 10_000_001  # float64 seconds lose ~100 ns
    poses = np.stack([yaw_pose(0.3 * k, 0.1 * k, -0.2 * k) for k in range(4)])
    write_tum(tmp_path / "odometry.txt", stamps, poses)
    odo = read_odometry_file(tmp_path / "odometry.txt")
    np.testing.assert_array_equal(odo.stamps_ns, stamps)
    np.testing.assert_allclose(odo.poses, poses, atol=1e-6)
    assert odo.origin == str(tmp_path / "odometry.txt")


def test_drift_of_a_scaled_and_rotated_copy() -> None:
    stamps = np.arange(200, dtype=np.int64) * 50_000_000
    t = np.linspace(0, 2 * math.pi, 200)
    gt = np.stack([yaw_pose(a + math.pi / 2, 3 * math.cos(a), 3 * math.sin(a)) for a in t])
    offset = yaw_pose(1.0, 10, -4)
    same = drift(Odometry(stamps, np.stack([offset @ T for T in gt])), stamps, gt)
    assert same.ate_rmse_m == pytest.approx(0, abs=1e-9) and same.final_error_m == pytest.approx(0, abs=1e-9)
    scaled = gt.copy()
    scaled[:, :3, 3] *= 1.02
    d = drift(Odometry(stamps, scaled), stamps, gt)
    assert d.length_ratio == pytest.approx(1.02)
    assert d.path_length_m == pytest.approx(2 * math.pi * 3, rel=1e-3)
    # the start poses coincide, so the final error is 2 % of the final position's offset from the start
    start_to_end = np.linalg.norm(gt[-1, :3, 3] - gt[0, :3, 3])
    assert d.final_error_m == pytest.approx(0.02 * start_to_end, rel=1e-6)
    assert 0 < d.ate_rmse_m < 0.06 * 3


def test_align_se3_recovers_a_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3))
    T = yaw_pose(0.7, 1, 2)
    T[2, 3] = 0.5
    moved = pts @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(align_se3(pts, moved), T, atol=1e-9)
