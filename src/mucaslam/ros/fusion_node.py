"""ROS 1 side of the live fusion: odometry and SLAM-pose subscribers, fused ``nav_msgs/Odometry`` + TF out.

Made by :func:`make_fusion` when ``~odometry_topic`` is set; the selection node calls :meth:`on_frame_set`
for every published frame set (the chosen camera and its image stamp). The fused pose of a frame set is
published once :class:`~mucaslam.fusion.live.LiveFusion` releases it, stamped with the image's stamp.

An odometry or SLAM-pose message with a non-finite value or a zero quaternion is skipped and counted
(``bad_odometry`` / ``bad_slam_pose`` in the node's stats and ``/diagnostics``): one NaN would otherwise
enter the iSAM2 graph and spoil every later estimate. The TF goes out as ``tf2_msgs/TFMessage`` on
``/tf``, which is all ``tf2_ros.TransformBroadcaster`` does, without its C++ dependencies.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import RosError
from mucaslam.core.poses import matrix_to_quat, pose_matrix
from mucaslam.fusion.live import FusedPose, FusionNodeConfig, LiveFusion
from mucaslam.ros.stats import NodeStats

log = logging.getLogger(__name__)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.secs) * 1_000_000_000 + int(header.stamp.nsecs)


def _pose_of(p: Any) -> NDArray[np.float64] | None:
    """The message's pose as a matrix, or None when it is not a pose (NaN/inf, zero quaternion)."""
    t = np.array([p.position.x, p.position.y, p.position.z], dtype=np.float64)
    q = np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w], dtype=np.float64)
    if not (np.isfinite(t).all() and np.isfinite(q).all()) or np.linalg.norm(q) < 0.5:
        return None
    return pose_matrix(t, q)


def _rig_poses(path: str | None) -> dict[str, NDArray[np.float64]]:
    from mucaslam.core.rig import default_rig, load_rig

    rig = load_rig(Path(path)) if path else default_rig()
    return {c.name: c.pose for c in rig.cameras}


class FusionPublisher:
    """Subscribes odometry (and SLAM poses), publishes the fused body pose."""

    def __init__(self, rospy: Any, config: FusionNodeConfig, stats: NodeStats | None = None) -> None:
        try:
            from nav_msgs.msg import Odometry
        except ImportError as err:
            raise RosError(f"~odometry_topic needs nav_msgs ({err}): apt-get install python3-nav-msgs "
                           "(and python3-tf2-msgs for the TF), then scripts/link-ros.sh") from err

        self.rospy = rospy
        self.config = config
        self.stats = stats or NodeStats(())
        self.stats.fusion = True
        self._dropped_counted = 0
        self.core = LiveFusion(_rig_poses(config.rig), config)
        self.lock = threading.Lock()
        self._odometry_cls = Odometry
        self.pub = rospy.Publisher(config.fused_topic, Odometry, queue_size=20)
        self.tf = None
        if config.publish_tf:
            try:
                from tf2_msgs.msg import TFMessage

                self.tf = rospy.Publisher("/tf", TFMessage, queue_size=100)
            except ImportError:
                log.warning("tf2_msgs is not installed: no TF %s -> %s", config.odom_frame, config.base_frame)
        self.subs = [rospy.Subscriber(config.odometry_topic, Odometry, self._on_odometry, queue_size=200)]
        if config.slam_pose_topic:
            from geometry_msgs.msg import PoseStamped

            self.subs.append(rospy.Subscriber(config.slam_pose_topic, PoseStamped, self._on_slam, queue_size=50))

    def _now(self) -> int:
        return int(self.rospy.Time.now().to_nsec())

    def _on_odometry(self, msg: Any) -> None:
        pose = _pose_of(msg.pose.pose)
        if pose is None:
            self.stats.count("bad_odometry")
            return
        with self.lock:
            self.core.add_odometry(_stamp_ns(msg.header), pose)
        self.flush()

    def _on_slam(self, msg: Any) -> None:
        pose = _pose_of(msg.pose)
        if pose is None:
            self.stats.count("bad_slam_pose")
            return
        with self.lock:
            self.core.add_slam_pose(_stamp_ns(msg.header), pose)
        self.flush()

    def on_frame_set(self, stamp_ns: int, camera: str) -> None:
        with self.lock:
            self.core.add_frame_set(stamp_ns, camera, self._now())
        self.flush()

    def flush(self) -> None:
        # under the lock: callbacks run in several threads, and the poses must go out in stamp order
        with self.lock:
            for fused in self.core.poll(self._now()):
                self.publish(fused)
                self.stats.count("fused", fused.source)
            for _ in range(self.core.dropped - self._dropped_counted):
                self.stats.count("fusion_dropped")  # out-of-order odometry or frame sets, outside the odometry
            self._dropped_counted = self.core.dropped

    def publish(self, fused: FusedPose) -> None:
        msg = self._odometry_cls()
        msg.header.stamp = self.rospy.Time(fused.stamp_ns // 1_000_000_000, fused.stamp_ns % 1_000_000_000)
        msg.header.frame_id = self.config.odom_frame
        msg.child_frame_id = self.config.base_frame
        x, y, z = (float(v) for v in fused.pose[:3, 3])
        qx, qy, qz, qw = matrix_to_quat(fused.pose[:3, :3])
        msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = x, y, z
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        self.pub.publish(msg)
        if self.tf is not None:
            from geometry_msgs.msg import TransformStamped

            t = TransformStamped()
            t.header = msg.header
            t.child_frame_id = self.config.base_frame
            t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = x, y, z
            r = t.transform.rotation
            r.x, r.y, r.z, r.w = qx, qy, qz, qw
            self.tf.publish(self.tf.data_class(transforms=[t]))


def make_fusion(rospy: Any, config: FusionNodeConfig, stats: NodeStats | None = None) -> FusionPublisher | None:
    """The fusion publisher, or ``None`` while ``odometry_topic`` is unset."""
    if not config.odometry_topic:
        return None
    return FusionPublisher(rospy, config, stats)
