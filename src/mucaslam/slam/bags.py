"""A finished SLAM stream as a ROS 2 bag (``stream.mcap`` in the stream's folder), for ROS tools and replays.

Topics: ``/mucaslam/slam_pose`` (``geometry_msgs/PoseStamped``, ``frame_id`` = ``map_<camera>``: each camera's
instance has its own map; the camera pose ``T_map_cam`` of every tracked frame set, stamped with the frame
set) and, where the run fused odometry, ``/mucaslam/odometry_fused`` (``nav_msgs/Odometry``, ``odom`` ->
``base_link``, the fused body trajectory). One MCAP file: ``ros2 bag play``, rosbags and rclpy read it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mucaslam.slam.evaluation import StreamRow

BAG_NAME = "stream.mcap"


def write_stream_bag(stream_dir: Path, rows: Sequence[StreamRow], fused: Path | None = None) -> Path:
    """Write (replacing an older one) the bag of one stream's rows and its fused trajectory (TUM file)."""
    from mucaslam.sources.bagwriter import BagFormat, BagSink

    path = Path(stream_dir) / BAG_NAME
    with BagSink(path, BagFormat.MCAP, overwrite=True) as bag:
        for row in rows:
            r = row.result
            if r.tracked and r.pose_wc is not None:
                bag.pose("/mucaslam/slam_pose", r.timestamp_ns, np.asarray(r.pose_wc).reshape(4, 4), f"map_{r.camera}")
        if fused is not None and Path(fused).is_file():
            from mucaslam.core.poses import read_tum

            stamps, poses = read_tum(Path(fused))
            for stamp, pose in zip(stamps, poses, strict=True):
                bag.odometry("/mucaslam/odometry_fused", int(stamp), pose, "odom", "base_link")
    return path
