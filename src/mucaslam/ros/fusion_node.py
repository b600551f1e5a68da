"""The node's side of the live fusion, ROS-free: pose messages in, fused poses out, counted in the node's stats.

Made by the node when ``odometry_topic`` is set. The node subscribes the odometry (``nav_msgs/Odometry``)
and, with ``slam_pose_topic``, the SLAM's camera poses (``geometry_msgs/PoseStamped``) and hands them to
:meth:`FusionBridge.on_odometry` / :meth:`FusionBridge.on_slam_pose`; it calls
:meth:`FusionBridge.on_frame_set` for every published frame set (the first-ranked camera and its image stamp).
The fused pose of a frame set goes to the node's ``publish`` callback once
:class:`~mucaslam.fusion.live.LiveFusion` releases it, stamped with the image's stamp. Pose fields have
the same names in ROS 1 and ROS 2, so :func:`fill_odometry` / :func:`fill_transform` serve both.

An odometry or SLAM-pose message with a non-finite value or a zero quaternion is skipped and counted
(``bad_odometry`` / ``bad_slam_pose`` in the node's stats and ``/diagnostics``): one NaN would otherwise
enter the iSAM2 graph and spoil every later estimate.

The SLAM poses also say which camera tracks: :meth:`FusionBridge.tracking_camera` (the camera of the
latest frame set that got a SLAM pose, while it is recent) is what sticky switching keeps first in line.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.poses import matrix_to_quat, pose_matrix

# The one import of the live fusion core (it moves with the fusion package; change it here only).
from mucaslam.fusion import FusedPose, FusionNodeConfig, LiveFusion
from mucaslam.ros.stats import NodeStats

__all__ = ["FusedPose", "FusionBridge", "FusionNodeConfig", "LiveFusion", "fill_odometry", "fill_transform", "pose_of"]


def pose_of(p: Any) -> NDArray[np.float64] | None:
    """A ``geometry_msgs/Pose`` as a matrix, or None when it is not a pose (NaN/inf, zero quaternion)."""
    t = np.array([p.position.x, p.position.y, p.position.z], dtype=np.float64)
    q = np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w], dtype=np.float64)
    if not (np.isfinite(t).all() and np.isfinite(q).all()) or np.linalg.norm(q) < 0.5:
        return None
    return pose_matrix(t, q)


def _rig_poses(path: str | None) -> dict[str, NDArray[np.float64]]:
    from mucaslam.core.rig import default_rig, load_rig

    rig = load_rig(Path(path)) if path else default_rig()
    return {c.name: c.pose for c in rig.cameras}


def fill_odometry(msg: Any, fused: FusedPose, config: FusionNodeConfig) -> Any:
    """``nav_msgs/Odometry`` fields (frames, position, orientation) of a fused pose; the caller sets the stamp."""
    msg.header.frame_id = config.odom_frame
    msg.child_frame_id = config.base_frame
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in fused.pose[:3, 3])
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = matrix_to_quat(fused.pose[:3, :3])
    return msg


def fill_transform(t: Any, odometry: Any) -> Any:
    """``geometry_msgs/TransformStamped`` odom -> base of a filled odometry message (same header)."""
    t.header = odometry.header
    t.child_frame_id = odometry.child_frame_id
    p = odometry.pose.pose
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
        p.position.x, p.position.y, p.position.z)
    r = t.transform.rotation
    r.x, r.y, r.z, r.w = p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w
    return t


class FusionBridge:
    """Buffers the node's messages into :class:`LiveFusion` (thread-safe) and hands out fused poses in order."""

    def __init__(
        self, config: FusionNodeConfig, stats: NodeStats, now_ns: Callable[[], int],
        publish: Callable[[FusedPose], None],
    ) -> None:
        self.config = config
        self.stats = stats
        self.stats.fusion = True
        self.now_ns = now_ns
        self.publish = publish
        self.core = LiveFusion(_rig_poses(config.rig), config)
        self.lock = threading.Lock()
        self._recent: deque[tuple[int, str]] = deque(maxlen=256)  # (image stamp, camera) of published sets
        self._sets = 0
        self._tracked: tuple[str, int] | None = None  # camera of the latest set with a SLAM pose, its set number

    def on_odometry(self, stamp_ns: int, pose: Any) -> None:
        matrix = pose_of(pose)
        if matrix is None:
            self.stats.count("bad_odometry")
            return
        with self.lock:
            self.core.add_odometry(stamp_ns, matrix)
        self.flush()

    def on_slam_pose(self, stamp_ns: int, pose: Any) -> None:
        matrix = pose_of(pose)
        if matrix is None:
            self.stats.count("bad_slam_pose")
            return
        with self.lock:
            self.core.add_slam_pose(stamp_ns, matrix)
            for stamp, cam in reversed(self._recent):
                if abs(stamp - stamp_ns) <= self.core.tolerance:
                    self._tracked = (cam, self._sets)
                    break
        self.flush()

    def on_frame_set(self, stamp_ns: int, camera: str) -> None:
        with self.lock:
            self.core.add_frame_set(stamp_ns, camera, self.now_ns())
            self._recent.append((stamp_ns, camera))
            self._sets += 1
        self.flush()

    def tracking_camera(self) -> str | None:
        """The camera whose SLAM gave the latest pose, unless ``slam_gap_frames`` sets went out since."""
        with self.lock:
            if self._tracked is None or self._sets - self._tracked[1] > self.config.slam_gap_frames:
                return None
            return self._tracked[0]

    def flush(self) -> None:
        # under the lock: callbacks run in several threads, and the poses must go out in stamp order
        with self.lock:
            for fused in self.core.poll(self.now_ns()):
                self.publish(fused)
                self.stats.count("fused", fused.source)
            # the fusion keeps running totals: the stats catch up with them (only this bridge counts these)
            totals = [("fusion_dropped", "", self.core.dropped)]  # out-of-order odometry or frame sets, outside it
            gate = self.core.fusion.gate  # the live gate's windows of SLAM factors: admitted or kept out
            if gate is not None:
                totals += [("slam_window", "admitted", gate.admitted), ("slam_window", "rejected", gate.rejected)]
            for kind, key, total in totals:
                self.stats.count(kind, key, total - self.stats.event(kind, key))
