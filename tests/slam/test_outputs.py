"""Pose files of a stream run: raw map poses of every tracked frame, TUM seconds, EuRoC CSV that evo reads."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from mucaslam.slam.evaluation import StreamRow
from mucaslam.slam.outputs import convert_keyframes, frames_table, write_camera_poses
from mucaslam.slam.worker import FrameResult


def row(i: int, state: str, x: float = 0.0) -> StreamRow:
    pose = np.eye(4)
    pose[0, 3] = x
    tracked = state == "OK"
    return StreamRow("cam0", FrameResult(i, 1_700_000_000_000_000_000 + i * 50_000_000, "cam0", state, 90 * tracked,
                                         tuple(pose.ravel()) if state in ("OK", "RECENTLY_LOST") else None, 20.0))


def test_frames_table_has_the_raw_map_pose_of_every_tracked_frame_without_ground_truth() -> None:
    rows = [row(0, "NOT_INITIALIZED"), row(1, "OK", 0.5), row(2, "RECENTLY_LOST", 0.6), row(3, "OK", 0.7)]
    table = list(csv.DictReader(io.StringIO(frames_table(rows, aligned={}))))
    assert [r["map_x"] for r in table] == ["", "0.500000", "", "0.700000"]  # a RECENTLY_LOST pose is a guess
    assert [r["map"] for r in table] == ["", "0", "", "0"] and table[1]["map_qw"] == "1.000000"
    assert all(r["x"] == "" for r in table)  # no ground truth: nothing aligned
    aligned = {1: np.eye(4), 3: np.eye(4)}
    table = list(csv.DictReader(io.StringIO(frames_table(rows, aligned))))
    assert [r["x"] for r in table] == ["", "0.000000", "", "0.000000"]


def test_camera_poses_are_tum_seconds_of_every_tracked_frame(tmp_path: Path) -> None:
    from mucaslam.core.poses import read_tum

    rows = [row(0, "OK"), row(1, "LOST"), row(2, "OK", 1.0)]
    write_camera_poses(tmp_path / "camera_poses_stream.txt", rows)
    stamps, poses = read_tum(tmp_path / "camera_poses_stream.txt")
    assert list(stamps) == [rows[0].result.timestamp_ns, rows[2].result.timestamp_ns] and poses.shape == (2, 4, 4)
    first = (tmp_path / "camera_poses_stream.txt").read_text().splitlines()[1]
    assert first.startswith("1700000000.000000000 ")


def test_keyframes_become_tum_seconds_and_a_euroc_csv_that_evo_reads(tmp_path: Path) -> None:
    """ORB-SLAM3 writes ``1e9 * t`` with float64 error in a TUM layout; the converted files have the exact stamps."""
    folder = tmp_path / "trajectories" / "cam0"
    folder.mkdir(parents=True)
    raw = folder / "keyframes_euroc.txt"
    raw.write_text("1700000005249999872.000000 0.1 0.2 0.3 0.0 0.0 0.0 1.0\n"
                   "1700000005500000000.000000 0.2 0.2 0.3 0.0 0.0 0.70710678 0.70710678\n")
    frames = np.array([1_700_000_005_250_000_000, 1_700_000_005_500_000_000], dtype=np.int64)
    written = convert_keyframes(tmp_path / "trajectories", frames)
    assert sorted(p.name for p in written) == ["keyframes_euroc.csv", "keyframes_tum.txt"] and not raw.exists()
    tum = (folder / "keyframes_tum.txt").read_text().splitlines()
    assert tum[1] == "1700000005.250000000 0.1 0.2 0.3 0.0 0.0 0.0 1.0"
    euroc = (folder / "keyframes_euroc.csv").read_text().splitlines()
    assert euroc[0].startswith("#timestamp [ns],p_RS_R_x [m]") and "q_RS_w" in euroc[0]
    assert euroc[2] == "1700000005500000000,0.2,0.2,0.3,0.70710678,0.0,0.0,0.70710678"  # w first
    pytest.importorskip("evo", reason="slam extra (evo) not installed")
    from evo.tools import file_interface

    by_euroc = file_interface.read_euroc_csv_trajectory(str(folder / "keyframes_euroc.csv"))
    by_tum = file_interface.read_tum_trajectory_file(str(folder / "keyframes_tum.txt"))
    assert by_euroc.timestamps == pytest.approx([1_700_000_005.25, 1_700_000_005.5])
    assert by_tum.timestamps == pytest.approx(by_euroc.timestamps)
    assert np.allclose(by_euroc.orientations_quat_wxyz, by_tum.orientations_quat_wxyz)
    assert np.allclose(by_euroc.positions_xyz, by_tum.positions_xyz)
