"""ROS integration: the live camera-selection node.

* :mod:`mucaslam.ros.core` — ROS-free live synchronisation, drop-oldest queueing, camera timeouts,
  selection and statistics (shared by the ROS 1 node and the ROS 2 node, testable without ROS).
* :mod:`mucaslam.ros.node` — the ROS 1 node (``mucaslam ros1``, ``rosrun``/``roslaunch``), needs Debian's
  ``python3-rospy`` linked into the venv (``scripts/link-ros.sh``).
* :mod:`mucaslam.fusion.live` / :mod:`mucaslam.ros.fusion_node` — wheel odometry + SLAM poses fused live
  (iSAM2, ROS-free core) and published as ``nav_msgs/Odometry`` + TF when ``~odometry_topic`` is set.
* :mod:`mucaslam.ros.node_ros2` — an rclpy node behind an import guard (not tested live here).

Nothing here imports ROS at import time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.fusion.live import FusionNodeConfig, LiveFusion
    from mucaslam.ros.config import NodeConfig, resolve
    from mucaslam.ros.core import LiveSyncConfig, LiveSynchronizer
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
        "mucaslam.fusion.live": (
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
