"""``mucaslam slam --odometry``: real ORB-SLAM3 on a short render fused with drifting wheel odometry."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from odometry_sim import OdometryNoise, write_odometry

# heading drift large enough to matter over the room's few metres
DRIFTY = OdometryNoise(wheel_scale=0.01, track_scale=-0.3, slip_per_rad=0.2, heading_drift_per_m=0.3)
# the fusion is told that drift (its defaults are synth's milder model, and its gate judges SLAM against them)
DRIFT_ARGS = ["--odom-trans-per-m", "0.03", "--odom-rot-per-rad", "0.5", "--odom-rot-per-m", "0.3"]


@pytest.fixture(scope="module")
def room_with_odometry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("pyorbslam3", reason="slam extra (pyorbslam3) not installed")
    pytest.importorskip("gtsam", reason="gtsam extra not installed")
    pytest.importorskip("skimage", reason="scikit-image (synth extra) renders the test room")
    from mucaslam.cli.main import main
    from slam_scene import write_room_dataset

    root = write_room_dataset(tmp_path_factory.mktemp("room") / "room", 80, ("cam1",))
    write_odometry(root / "seq1", seed=0, noise=DRIFTY)
    vocab = root / "voc.txt"
    assert main(["vocab", "build", str(root), "-o", str(vocab), "--levels", "3", "--max-descriptors", "8000"]) == 0
    return root


def test_fused_trajectory_has_every_frame_set_and_beats_odometry(
    room_with_odometry: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mucaslam.cli.main import main
    from mucaslam.core.poses import read_tum

    root, out = room_with_odometry, tmp_path / "runs"
    monkeypatch.chdir(root)  # --odometry seq1/odometry.txt as written, relative to where it is run
    code = main(["slam", str(root), "--stream", "cam1", "--vocab", "voc.txt", "--odometry", "seq1/odometry.txt",
                 "--out", str(out), "--pace-ms", "30", *DRIFT_ARGS])
    assert code == 0
    summary = json.loads((out / "cam1" / "summary.json").read_text())
    fusion = summary["fusion"]
    stamps, poses = read_tum(out / "cam1" / "trajectory_body.txt")
    assert poses.shape == (80, 4, 4) and np.isfinite(poses).all()
    assert len(stamps) == summary["frames"] == 80
    assert np.all(np.diff(stamps) > 0)
    with (out / "cam1" / "trajectory_source.csv").open() as fh:
        sources = [r["source"] for r in csv.DictReader(fh)]
    assert len(sources) == 80 and set(sources) <= {"slam", "odometry", "both"}
    tracked = summary["streams"]["stream"]["tracked"]
    assert tracked > 30, "ORB-SLAM3 must track most of the textured room"
    # every tracked frame set is constrained by SLAM, except each segment's first ones (until odometry has moved
    # enough to give its scale; initialisation is bridged) and what the gate left out: ORB-SLAM3 runs differ, and
    # on some a map is cut or a segment fails the gate
    gate = fusion["gate"]
    left_out = gate["blocked_frames"] + sum(s["factors"] for s in gate["segments"] if s["verdict"] == "dropped")
    assert sources.count("both") >= tracked - 5 * max(1, fusion["segments"]) - left_out
    assert sources.count("odometry") > 0
    assert fusion["slam_constrained"] == pytest.approx(sources.count("both") / 80, abs=1e-3)
    fused, odom = fusion["fused"], fusion["odometry_alone"]
    assert fused["ate_rmse_m"] < odom["ate_rmse_m"], (fused, odom)
    assert (out / "cam1" / "trajectory_fused.png").stat().st_size > 1000
    assert summary["config"]["fusion"]["config"]["robust"] == "cauchy"
    assert "live_gate" not in summary["config"]["fusion"]["config"]  # the live path's option: not in the run's stamp
    # the saved SLAM rows fuse again to the same trajectory, and with another config elsewhere
    from mucaslam.fusion.graph import FusionConfig
    from mucaslam.slam.fusion_run import refuse

    drift = FusionConfig(odom_trans_per_m=0.03, odom_rot_per_rad=0.5, odom_rot_per_m=0.3)
    again = refuse(out / "cam1", drift, tmp_path / "again")
    assert again["fused"]["ate_rmse_m"] == pytest.approx(fused["ate_rmse_m"], rel=1e-6)
    other = refuse(out / "cam1", dataclasses.replace(drift, slam_trans_rel=0.5), tmp_path / "other")
    assert other["config"]["slam_trans_rel"] == 0.5 and (tmp_path / "other" / "trajectory_body.txt").exists()
