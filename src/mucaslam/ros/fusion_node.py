"""ROS 1 side of the live fusion: odometry and SLAM-pose subscribers, fused ``nav_msgs/Odometry`` + TF out.

Made by :func:`make_fusion` when ``~odometry_topic`` is set; the selection node calls :meth:`on_frame_set`
for every published frame set (the chosen camera and its image stamp). The fused pose of a frame set is
published once :class:`~mucaslam.ros.fusion_live.LiveFusion` releases it, stamped with the image's stamp.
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
from mucaslam.ros.fusion_live import FusedPose, FusionNodeConfig, LiveFusion

log = logging.getLogger(__name__)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.secs) * 1_000_000_000 + int(header.stamp.nsecs)


def _pose_of(p: Any) -> NDArray[np.float64]:
    return pose_matrix(np.array([p.position.x, p.position.y, p.position.z]),
                       np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]))


def _rig_poses(path: str | None) -> dict[str, NDArray[np.float64]]:
    from mucaslam.core.rig import default_rig, load_rig

    rig = load_rig(Path(path)) if path else default_rig()
    return {c.name: c.pose for c in rig.cameras}


class FusionPublisher:
    """Subscribes odometry (and SLAM poses), publishes the fused body pose."""

    def __init__(self, rospy: Any, config: FusionNodeConfig) -> None:
        try:
            from nav_msgs.msg import Odometry
        except ImportError as err:
            raise RosError(f"~odometry_topic needs nav_msgs ({err}): apt-get install python3-nav-msgs "
                           "(and python3-tf2-ros for the TF), then scripts/link-ros.sh") from err

        self.rospy = rospy
        self.config = config
        self.core = LiveFusion(_rig_poses(config.rig), config)
        self.lock = threading.Lock()
        self._odometry_cls = Odometry
        self.pub = rospy.Publisher(config.fused_topic, Odometry, queue_size=20)
        self.tf = None
        if config.publish_tf:
            try:
                import tf2_ros

                self.tf = tf2_ros.TransformBroadcaster()
            except ImportError:
                log.warning("tf2_ros is not installed: no TF %s -> %s", config.odom_frame, config.base_frame)
        self.subs = [rospy.Subscriber(config.odometry_topic, Odometry, self._on_odometry, queue_size=200)]
        if config.slam_pose_topic:
            from geometry_msgs.msg import PoseStamped

            self.subs.append(rospy.Subscriber(config.slam_pose_topic, PoseStamped, self._on_slam, queue_size=50))

    def _now(self) -> int:
        return int(self.rospy.Time.now().to_nsec())

    def _on_odometry(self, msg: Any) -> None:
        with self.lock:
            self.core.add_odometry(_stamp_ns(msg.header), _pose_of(msg.pose.pose))
        self.flush()

    def _on_slam(self, msg: Any) -> None:
        with self.lock:
            self.core.add_slam_pose(_stamp_ns(msg.header), _pose_of(msg.pose))
        self.flush()

    def on_frame_set(self, stamp_ns: int, camera: str) -> None:
        with self.lock:
            self.core.add_frame_set(stamp_ns, camera, self._now())
        self.flush()

    def flush(self) -> None:
        with self.lock:
            released = self.core.poll(self._now())
        for fused in released:
            self.publish(fused)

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
            self.tf.sendTransform(t)


def make_fusion(rospy: Any, config: FusionNodeConfig) -> FusionPublisher | None:
    """The fusion publisher, or ``None`` while ``odometry_topic`` is unset."""
    if not config.odometry_topic:
        return None
    return FusionPublisher(rospy, config)
