"""A SLAM stream as one MCAP file: rosbags and rclpy read its poses back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.poses import pose_matrix, write_tum
from mucaslam.slam.bags import write_stream_bag
from mucaslam.slam.evaluation import StreamRow
from mucaslam.slam.worker import FrameResult

T0 = 1_700_000_000_000_000_000


def _rows() -> list[StreamRow]:
    rows = []
    for k in range(6):
        pose = pose_matrix(np.array([0.1 * k, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]))
        state = "OK" if k != 3 else "LOST"
        cam = "cam0" if k < 4 else "cam2"
        rows.append(StreamRow(cam, FrameResult(k, T0 + k * 50_000_000, cam, state, 100,
                                               tuple(pose.ravel()) if state == "OK" else None, 1.0)))
    return rows


def test_stream_bag_holds_the_tracked_poses_and_the_fused_trajectory(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    fused = tmp_path / "trajectory_body.txt"
    stamps = np.array([T0 + k * 50_000_000 for k in range(6)], dtype=np.int64)
    write_tum(fused, stamps, np.stack([pose_matrix(np.array([0.5 * k, 0.0, 0.0]), np.array([0, 0, 0, 1.0]))
                                       for k in range(6)]))
    path = write_stream_bag(tmp_path, _rows(), fused)
    assert path == tmp_path / "stream.mcap" and path.is_file()
    with AnyReader([path]) as reader:
        raw = [(c.topic, c.msgtype, bytes(r)) for c, _, r in reader.messages()]
        msgs = [(topic, reader.deserialize(r, t)) for topic, t, r in raw]
    slam = [m for topic, m in msgs if topic == "/mucaslam/slam_pose"]
    assert [m.header.frame_id for m in slam] == ["map_cam0"] * 3 + ["map_cam2"] * 2  # the LOST set left out
    assert [round(m.pose.position.x, 6) for m in slam] == [0.0, 0.1, 0.2, 0.4, 0.5]
    odom = [m for topic, m in msgs if topic == "/mucaslam/odometry_fused"]
    assert len(odom) == 6 and odom[-1].pose.pose.position.x == pytest.approx(2.5)
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    assert write_stream_bag(tmp_path, _rows()[:2]) == path  # a rerun replaces it
    rclpy_ser = pytest.importorskip("rclpy.serialization", reason="ros2 extra (rclpy) not installed")
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry

    types = {"geometry_msgs/msg/PoseStamped": PoseStamped, "nav_msgs/msg/Odometry": Odometry}
    back = [rclpy_ser.deserialize_message(r, types[t]) for _, t, r in raw]
    assert back[0].header.stamp.sec * 10**9 + back[0].header.stamp.nanosec == T0
    assert back[-1].pose.pose.position.x == pytest.approx(2.5)
