"""ROS integration: the live camera-selection node, for ROS 1 (rospy) and ROS 2 (rclpy).

* :mod:`mucaslam.ros.core` — ROS-free live synchronisation, drop-oldest queueing, camera timeouts, selection.
* :mod:`mucaslam.ros.base` — :class:`~mucaslam.ros.base.LiveNode`, everything both nodes share (policies, warm
  standby and sticky switching, message checks, stats and diagnostics, fusion, terminal lines).
* :mod:`mucaslam.ros.node` — the ROS 1 plumbing (``mucaslam ros1``, ``rosrun``/``roslaunch``), needs Debian's
  ``python3-rospy`` linked into the venv (``scripts/link-ros.sh``).
* :mod:`mucaslam.ros.node_ros2` — the ROS 2 plumbing (``mucaslam ros2``), the ``ros2`` extra or a sourced ROS 2.
* :mod:`mucaslam.ros.fusion_node` — wheel odometry + SLAM poses fused live (the ROS-free bridge to the iSAM2
  fusion) and published as ``nav_msgs/Odometry`` (+ TF where ``tf2_msgs`` exists) when ``odometry_topic`` is set.

Nothing here imports ROS at import time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.ros.config import NodeConfig, resolve
    from mucaslam.ros.core import LiveSyncConfig, LiveSynchronizer
    from mucaslam.ros.fusion_node import FusionNodeConfig, LiveFusion
    from mucaslam.ros.node import run_node
    from mucaslam.ros.stats import NodeStats

# The modules load on first use of one of their names: importing the package imports no extra.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.ros.config": (
            "NodeConfig",
            "resolve",
        ),
        "mucaslam.ros.core": (
            "LiveSyncConfig",
            "LiveSynchronizer",
        ),
        "mucaslam.ros.fusion_node": (
            "FusionNodeConfig",
            "LiveFusion",
        ),
        "mucaslam.ros.node": ("run_node",),
        "mucaslam.ros.stats": ("NodeStats",),
    },
)

__all__ = [
    "FusionNodeConfig",
    "LiveFusion",
    "LiveSyncConfig",
    "LiveSynchronizer",
    "NodeConfig",
    "NodeStats",
    "resolve",
    "run_node",
]
