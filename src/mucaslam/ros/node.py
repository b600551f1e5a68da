"""The live ROS 1 node: N camera topics in, the best camera's image + CameraInfo out (``mucaslam ros1``).

Run it as ``mucaslam ros1 --image-topics /cam0/image_raw ...``, with ``rosrun mucaslam mucaslam_node``
or from a launch file (``mucaslam.launch`` wires it in front of an ORB-SLAM monocular node). Parameters come
from the parameter server (``~image_topics``, ``~policy``, ``~k``, ``~tolerance_ms``, ... see
:mod:`mucaslam.ros.config`); command-line options override them.

Everything but the rospy plumbing is :class:`mucaslam.ros.base.LiveNode`, shared with the ROS 2 node.

The selection message is a ``std_msgs/String`` holding JSON (chosen cameras, every score, per-camera
stamps, latency): a custom message would need a catkin build and message generation on every machine
that reads it (and a registered type in every bag reader), which a pip-installed package cannot give.
The fused pose's TF goes out as ``tf2_msgs/TFMessage`` on ``/tf``, which is all
``tf2_ros.TransformBroadcaster`` does, without its C++ dependencies.
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import RosError
from mucaslam.core.extras import require
from mucaslam.ros.base import LiveNode, make_selector, shutdown_watchdog, warm_up
from mucaslam.ros.config import ResolvedConfig, parameter_names, resolve
from mucaslam.ros.core import SetSelector
from mucaslam.ros.fusion_node import FusedPose, FusionBridge, fill_odometry, fill_transform
from mucaslam.ros.stats import DiagStatus
from mucaslam.sources.bagtopics import output_topic

log = logging.getLogger(__name__)


def ros1_modules_first() -> None:
    """Put Debian's ROS 1 modules (``scripts/link-ros.sh``'s ``<venv>/ros-dist``) before the venv's own packages.

    The ``ros2`` extra installs packages of the same names (``sensor_msgs``, ``std_msgs``, ``rosgraph_msgs``...);
    link-ros.sh's ``.pth`` adds its folder after them, so ``import rospy`` would find ROS 2's messages. A process
    runs one ROS, so the ROS 1 node moves the folder to the front before it imports anything of ROS.
    """
    links = str(Path(sys.prefix) / "ros-dist")
    if Path(links).is_dir():
        if links in sys.path:
            sys.path.remove(links)
        sys.path.insert(0, links)


def _ros() -> Any:
    ros1_modules_first()
    return require("rospy", "ros", "the ROS 1 node (apt-get install python3-rospy; scripts/link-ros.sh)")


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.secs) * 1_000_000_000 + int(header.stamp.nsecs)


class Ros1Node(LiveNode):
    """rospy subscribers and publishers around :class:`~mucaslam.ros.base.LiveNode`."""

    ros = "ros1"

    def __init__(self, cfg: ResolvedConfig, selector: SetSelector) -> None:
        super().__init__(cfg, selector)
        rospy = _ros()
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from sensor_msgs.msg import Image as ImageMsg
        from std_msgs.msg import String

        self.rospy = rospy
        self._image_cls, self._string = ImageMsg, String
        n = cfg.n_outputs
        self.pub_images = [rospy.Publisher(output_topic(cfg.node.output_image_topic, i), ImageMsg, queue_size=2)
                           for i in range(n)]
        self.pub_infos = [rospy.Publisher(output_topic(cfg.node.output_info_topic, i), CameraInfo, queue_size=2)
                          for i in range(n)]
        self.pub_selection = rospy.Publisher(cfg.node.selection_topic, String, queue_size=20)
        self.pub_diag = self._diagnostics_publisher()
        buff = int(cfg.node.buff_size_mb) << 20
        self.subs = []
        for cam, topic, info in zip(self.cameras, cfg.node.image_topics, cfg.node.resolved_info_topics(), strict=True):
            msg_cls = CompressedImage if self.compressed[cam] else ImageMsg
            # queue of 4 (200 ms at 20 Hz): a callback thread starved for a moment must not lose frames;
            # the backlog the node refuses to build is bounded by max_pending/queue_size, not here
            self.subs.append(rospy.Subscriber(topic, msg_cls, self._on_image, callback_args=cam, queue_size=4,
                                              buff_size=buff, tcp_nodelay=True))
            self.subs.append(rospy.Subscriber(info, CameraInfo, self.on_info_cb, callback_args=cam, queue_size=2))
        self._fusion_plumbing()

    def _diagnostics_publisher(self) -> Any:
        try:
            from diagnostic_msgs.msg import DiagnosticArray
        except ImportError:
            self.say("diagnostic_msgs not installed: diagnostics go to mucaslam/diagnostics as JSON")
            self._diag_json = True
            return self.rospy.Publisher("mucaslam/diagnostics", self._string, queue_size=2)
        self._diag_json = False
        return self.rospy.Publisher(self.cfg.node.diagnostics_topic, DiagnosticArray, queue_size=2)

    def _fusion_plumbing(self) -> None:
        config = self.cfg.fusion
        if not config.odometry_topic:
            return
        try:
            from nav_msgs.msg import Odometry
        except ImportError as err:
            raise RosError(f"odometry_topic needs nav_msgs ({err}): apt-get install python3-nav-msgs "
                           "(and python3-tf2-msgs for the TF), then scripts/link-ros.sh") from err
        rospy = self.rospy
        self._odometry_cls = Odometry
        self.pub_fused = rospy.Publisher(config.fused_topic, Odometry, queue_size=20)
        self.pub_tf = None
        if config.publish_tf:
            try:
                from tf2_msgs.msg import TFMessage

                self.pub_tf = rospy.Publisher("/tf", TFMessage, queue_size=100)
            except ImportError:
                self.say(f"tf2_msgs is not installed: no TF {config.odom_frame} -> {config.base_frame}")
        self.fusion = FusionBridge(config, self.stats, lambda: int(rospy.Time.now().to_nsec()), self._publish_fused)
        bridge = self.fusion
        self.subs.append(rospy.Subscriber(config.odometry_topic, Odometry,
                                          lambda m: bridge.on_odometry(_stamp_ns(m.header), m.pose.pose),
                                          queue_size=200))
        if config.slam_pose_topic:
            from geometry_msgs.msg import PoseStamped

            self.subs.append(rospy.Subscriber(config.slam_pose_topic, PoseStamped,
                                              lambda m: bridge.on_slam_pose(_stamp_ns(m.header), m.pose),
                                              queue_size=50))

    def _publish_fused(self, fused: FusedPose) -> None:
        msg = fill_odometry(self._odometry_cls(), fused, self.cfg.fusion)
        msg.header.stamp = self.rospy.Time(fused.stamp_ns // 1_000_000_000, fused.stamp_ns % 1_000_000_000)
        self.pub_fused.publish(msg)
        if self.pub_tf is not None:
            from geometry_msgs.msg import TransformStamped

            self.pub_tf.publish(self.pub_tf.data_class(transforms=[fill_transform(TransformStamped(), msg)]))

    # --- rospy callbacks -------------------------------------------------------------------------------
    def _on_image(self, msg: Any, cam: str) -> None:
        self.on_image(cam, msg, int(msg.header.stamp.to_nsec()))

    def on_info_cb(self, msg: Any, cam: str) -> None:
        self.on_info(cam, msg)

    # --- plumbing (images, CameraInfo and the selection: LiveNode) ----------------------------------------
    def publish_statuses(self, statuses: Sequence[DiagStatus]) -> None:
        if self._diag_json:
            self.pub_diag.publish(self._string(data=json.dumps([to_jsonable(s) for s in statuses])))
            return
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        arr = DiagnosticArray()
        arr.header.stamp = self.rospy.Time.now()
        arr.status = [
            DiagnosticStatus(level=s.level, name=s.name, message=s.message, hardware_id="mucaslam",
                             values=[KeyValue(key=k, value=v) for k, v in s.values])
            for s in statuses
        ]
        self.pub_diag.publish(arr)


def read_params(rospy: Any) -> dict[str, Any]:
    """The node's private parameters that are set (``~name``)."""
    out = {}
    for name in parameter_names():
        if rospy.has_param("~" + name):
            out[name] = rospy.get_param("~" + name)
    return out


def run_node(overrides: dict[str, Any], argv: Sequence[str] | None = None, node_name: str = "mucaslam") -> int:
    """Start the node, spin until shutdown (Ctrl-C, ``rosnode kill``, master gone)."""
    rospy = _ros()
    import rosgraph

    if not rosgraph.is_master_online():
        raise RosError(f"no ROS master at {rosgraph.get_master_uri()}: start roscore or set ROS_MASTER_URI")
    rospy.init_node(node_name, argv=list(argv) if argv is not None else None, disable_signals=False)
    cfg = resolve(read_params(rospy), overrides)
    cameras = cfg.node.resolved_cameras()
    selector = make_selector(cfg, cameras)
    warm_up(selector, cameras)
    node = Ros1Node(cfg, selector)

    def stop() -> None:
        with shutdown_watchdog("mucaslam ros1"):
            node.stop()

    rospy.on_shutdown(stop)  # Ctrl-C, rosnode kill: rospy runs the hook while it shuts down
    node.start()
    rospy.spin()
    stop()
    return 0


__all__ = ["Ros1Node", "make_selector", "read_params", "run_node", "warm_up"]
