"""The node's live odometry + SLAM fusion against a real roscore (private master), with synthetic topics.

A child process (:func:`fusion_drive.play`) drives 4 s at 20 Hz: two camera topics, a drifting wheel
odometry at 40 Hz (one sample with a NaN position, one with a zero quaternion) and, as the external ORB-SLAM
node would, the chosen camera's ``T_map_cam`` in a map at 3x scale, lost for 0.4 s. The node publishes the
fused body pose as ``nav_msgs/Odometry`` and TF; it is closer to the true drive than the odometry alone,
bridges the SLAM gap with odometry, and counts the malformed odometry in ``/diagnostics`` without stopping.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fusion_drive as fd
from ros_support import node_cmd, ros_missing_reason, roscore, start, stop


def _missing_reason() -> str | None:
    reason = ros_missing_reason()
    if reason is not None:
        return reason
    try:
        import nav_msgs.msg  # noqa: F401
        import tf2_msgs.msg  # noqa: F401
    except ImportError as err:
        return f"ROS 1 message packages missing ({err}); scripts/system-deps.sh, then scripts/link-ros.sh"
    return None


REASON = _missing_reason()
pytestmark = [pytest.mark.ros, pytest.mark.skipif(REASON is not None, reason=REASON or "")]

FUSED_TOPIC = "/mucaslam/odometry_fused"  # the documented default of ~fused_topic
SLAM_TOPIC = "/orb_slam3/camera_pose"


def _log(path: Path) -> str:
    return path.read_text()[-3000:] if path.exists() else ""


@pytest.fixture(scope="module")
def drive_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict]:
    """Run the node and the drive once; what the drive recorded and the node's counters."""
    pytest.importorskip("gtsam", reason="gtsam extra not installed (the fusion needs it)")
    work = tmp_path_factory.mktemp("fusion_live")
    stats, record = work / "stats.json", work / "drive.json"
    with roscore(work / "ros_home") as master:
        node = start(node_cmd(
            "_image_topics:=[/cam0/image_raw,/cam1/image_raw]", "_selector_factory:=ros_support:standin_selector",
            "_odometry_topic:=/odom", f"_slam_pose_topic:={SLAM_TOPIC}", "_diagnostics_period_s:=0.3",
            # the drive's odometry drifts far more than the defaults assume: the node is told so, as a robot is
            "_odom_trans_per_m:=0.03", "_odom_rot_per_rad:=0.03", "_odom_rot_per_m:=0.02",
            "_slam_rot_rad:=0.002",  # and its SLAM poses are exact
            f"_stats_path:={stats}",
        ), master, work / "node.log")
        try:
            drive = subprocess.run(
                [sys.executable, "-c", f"import fusion_drive; fusion_drive.play({str(record)!r})"],
                env=master, capture_output=True, text=True, timeout=120,
            )
            assert drive.returncode == 0, drive.stderr[-2000:] + _log(work / "node.log")
            assert node.poll() is None, _log(work / "node.log")  # still running after the malformed odometry
        finally:
            assert stop(node) == 0, _log(work / "node.log")
    return json.loads(record.read_text()), json.loads(stats.read_text())


def _errors(positions: np.ndarray, stamps: np.ndarray, drive: fd.Drive) -> np.ndarray:
    """Distance of each position to the true body position at the same image stamp (both in the odom frame)."""
    index = {int(t): k for k, t in enumerate(drive.frame_stamps)}
    truth = np.stack([drive.truth[index[int(t)], :3, 3] for t in stamps])
    return np.linalg.norm(positions - truth, axis=1)


def test_fused_odometry_and_tf_follow_the_drive_better_than_odometry(drive_run: tuple[dict, dict]) -> None:
    from mucaslam.core.odometry import Odometry

    got, _ = drive_run
    drive = fd.make_drive()
    fused = got["fused"]
    stamps = np.array([f["stamp_ns"] for f in fused], dtype=np.int64)
    chosen = [s["frame_stamps_ns"][s["chosen"][0]] for s in got["selection"] if s["chosen"]]
    # one fused pose per frame set the node published, in order, stamped with the chosen image's stamp
    assert list(stamps) == chosen
    assert set(chosen) <= {int(t) for t in drive.frame_stamps}
    assert len(fused) >= 0.9 * len(drive.frame_stamps), (len(fused), len(drive.frame_stamps))
    assert {(f["frame_id"], f["child_frame_id"]) for f in fused} == {("odom", "base_link")}
    # the same poses as TF odom -> base_link
    assert [(t["parent"], t["child"]) for t in got["tf"]] == [("odom", "base_link")] * len(fused)
    assert [t["stamp_ns"] for t in got["tf"]] == list(stamps)
    assert np.allclose([t["xyz"] for t in got["tf"]], [f["xyz"] for f in fused])

    positions = np.array([f["xyz"] for f in fused])
    odometry = Odometry(drive.odom_stamps, drive.odometry).at(stamps)
    fused_err = _errors(positions, stamps, drive)
    odom_err = _errors(odometry[:, :3, 3], stamps, drive)
    after_slam = stamps >= fd.T0_NS + fd.FRAME_OFFSET_NS + 10 * fd.FRAME_PERIOD_NS  # the map's scale is known
    assert fused_err[after_slam].mean() < 0.75 * odom_err[after_slam].mean(), (fused_err, odom_err)
    assert fused_err.max() < odom_err.max()

    # the SLAM gap: bridged by odometry (a pose per frame set, each step the odometry's step)
    gap = {int(drive.frame_stamps[k]) for k in fd.SLAM_GAP}
    assert gap <= set(int(t) for t in stamps)
    assert not gap & set(got["slam_sent"])
    quats = np.array([f["quat"] for f in fused])
    from mucaslam.core.poses import pose_matrix

    poses = np.stack([pose_matrix(p, q) for p, q in zip(positions, quats, strict=True)])
    in_gap = [k for k in range(1, len(stamps)) if int(stamps[k]) in gap and int(stamps[k - 1]) in gap]
    assert len(in_gap) >= len(gap) - 2
    for k in in_gap:
        fused_step = np.linalg.inv(poses[k - 1]) @ poses[k]
        odom_step = np.linalg.inv(odometry[k - 1]) @ odometry[k]
        assert np.allclose(fused_step[:3, 3], odom_step[:3, 3], atol=2e-3)


def test_malformed_odometry_is_counted_in_diagnostics(drive_run: tuple[dict, dict]) -> None:
    got, stats = drive_run
    assert stats["fusion"]["bad_odometry"] == len(fd.BAD_ODOMETRY)  # skipped, the fusion goes on
    assert stats["fusion"]["bad_slam_pose"] == 0
    assert stats["fusion"]["published"] == len(got["fused"])
    assert stats["fusion"]["bridged"] >= len(fd.SLAM_GAP) - 2
    # the stand-in SLAM agrees with the drive: the live gate lets its windows in and keeps none out
    assert stats["fusion"]["slam_windows_admitted"] > 0 and stats["fusion"]["slam_windows_rejected"] == 0
    last = got["diagnostics"][-1]["mucaslam: fusion"]
    assert last["values"]["bad_odometry"] == str(len(fd.BAD_ODOMETRY))
    assert last["level"] == 1  # WARN
    assert f"{len(fd.BAD_ODOMETRY)} malformed odometry" in last["message"]
