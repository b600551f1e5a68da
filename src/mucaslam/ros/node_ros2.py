"""The live ROS 2 node (rclpy): N camera topics in, the best camera's image + CameraInfo out (``mucaslam ros2``).

    mucaslam ros2 --image-topics /cam0/image_raw /cam1/image_raw ... [--ros-args -p policy:=hysteresis]
    python -m mucaslam.cli.ros2 --ros-args -p image_topics:="['/cam0/image_raw', '/cam1/image_raw']"

Everything but the rclpy plumbing is :class:`mucaslam.ros.base.LiveNode`, shared with the ROS 1 node.
Parameters have the names and defaults of ``mucaslam ros1`` (:func:`mucaslam.ros.config.parameter_names`);
lists are string arrays or comma-separated strings; command-line options override ``--ros-args -p``.

QoS: sensor-data QoS in (best effort, depth 5: what camera drivers publish; a reliable publisher matches it
too), reliable out (depth 4 for images, 20 for the selection, like ROS 1's queues), so a SLAM node
subscribing with default QoS gets every selected image. Outputs as in ROS 1: ``mucaslam/image_raw`` (+
``_2``... for top-k and standby), ``mucaslam/camera_info``, ``mucaslam/selection`` (``std_msgs/String``
JSON), ``/diagnostics`` and, with ``odometry_topic``, the fused ``nav_msgs/Odometry``. TF: ``tf2_msgs``
has no PyPI wheel, so with the wheels alone the node publishes no ``/tf`` (it says so); with a sourced ROS 2
install that has ``tf2_msgs`` it broadcasts ``/tf`` like ``tf2_ros.TransformBroadcaster``.

Fast DDS: unless ``FASTDDS_DEFAULT_PROFILES_FILE`` is set, the node loads the shipped profile
(:func:`fastdds_profile`): a 32 MB shared-memory segment plus UDPv4; 640x480 images do not fit the default
segment and get lost or delayed over UDP fragments.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import os
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from mucaslam.core.extras import require
from mucaslam.ros.base import LiveNode, make_selector, shutdown_watchdog, warm_up
from mucaslam.ros.config import CONFIG_CLASSES, ResolvedConfig, resolve
from mucaslam.ros.core import SetSelector
from mucaslam.ros.fusion_node import FusedPose, FusionBridge, fill_odometry, fill_transform
from mucaslam.ros.stats import DiagStatus
from mucaslam.sources.bagtopics import output_topic

PROFILE_ENV = "FASTDDS_DEFAULT_PROFILES_FILE"


def ros1_modules_out() -> None:
    """Take Debian's ROS 1 modules (``scripts/link-ros.sh``'s ``<venv>/ros-dist``) off this process's path.

    A process runs one ROS. The link folder holds ROS 1 packages the ROS 2 wheels lack (``tf2_msgs``): found
    there, a ROS 1 message class would reach rclpy, which refuses it. The ROS 1 node does the opposite
    (:func:`mucaslam.ros.node.ros1_modules_first`).
    """
    links = str(Path(sys.prefix) / "ros-dist")
    sys.path[:] = [p for p in sys.path if p != links]


def _rclpy() -> Any:
    ros1_modules_out()
    return require("rclpy", "ros2", "the ROS 2 node (pip install 'mucaslam[ros2]', or source a ROS 2 install)")


def fastdds_profile(environ: dict[str, str] | None = None) -> Path | None:
    """The Fast DDS profile the node sets, or None when the user set ``FASTDDS_DEFAULT_PROFILES_FILE``.

    Under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` the profile's UDP transport is held to 127.0.0.1 too.
    """
    env = os.environ if environ is None else environ
    if env.get(PROFILE_ENV):
        return None
    local = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST"
    name = "fastdds_localhost.xml" if local else "fastdds.xml"
    return Path(str(resources.files("mucaslam.ros") / "profiles" / name))


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _stamp_msg(stamp_ns: int) -> Any:
    from builtin_interfaces.msg import Time

    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def _default(value: Any) -> Any:
    """A config default as a ROS 2 parameter value (None: declared unset, any type accepted)."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple) and not value:
        return None  # an empty array has no type to declare
    return list(value) if isinstance(value, tuple) else value


def declare_parameters(node: Any) -> dict[str, Any]:
    """Declare every config field as a parameter with its default; return those given other values."""
    from rcl_interfaces.msg import ParameterDescriptor

    out: dict[str, Any] = {}
    for cls in CONFIG_CLASSES:
        for f in dataclasses.fields(cls):
            default = _default(f.default)
            doc = str(f.metadata.get("help", ""))
            node.declare_parameter(f.name, default, ParameterDescriptor(description=doc, dynamic_typing=True))
            value = node.get_parameter(f.name).value
            if value is not None and value != default:
                out[f.name] = list(value) if isinstance(value, (list, tuple)) else value
    return out


class Ros2Node(LiveNode):
    """rclpy subscriptions and publishers around :class:`~mucaslam.ros.base.LiveNode`."""

    ros = "ros2"

    def __init__(self, node: Any, cfg: ResolvedConfig, selector: SetSelector) -> None:
        super().__init__(cfg, selector)
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from sensor_msgs.msg import Image as ImageMsg
        from std_msgs.msg import String

        self.node = node
        self._image_cls, self._string = ImageMsg, String
        out_qos = QoSProfile(depth=4, reliability=ReliabilityPolicy.RELIABLE)
        n = cfg.n_outputs
        self.pub_images = [node.create_publisher(ImageMsg, output_topic(cfg.node.output_image_topic, i), out_qos)
                           for i in range(n)]
        self.pub_infos = [node.create_publisher(CameraInfo, output_topic(cfg.node.output_info_topic, i), out_qos)
                          for i in range(n)]
        self.pub_selection = node.create_publisher(String, cfg.node.selection_topic, 20)
        self.pub_diag = self._diagnostics_publisher()
        self.subs = []
        for cam, topic, info in zip(self.cameras, cfg.node.image_topics, cfg.node.resolved_info_topics(), strict=True):
            cls = CompressedImage if self.compressed[cam] else ImageMsg
            self.subs.append(node.create_subscription(
                cls, topic, lambda m, c=cam: self.on_image(c, m, _stamp_ns(m.header)), qos_profile_sensor_data))
            self.subs.append(node.create_subscription(
                CameraInfo, info, lambda m, c=cam: self.on_info(c, m), qos_profile_sensor_data))
        self._fusion_plumbing()

    def _diagnostics_publisher(self) -> Any:
        try:
            from diagnostic_msgs.msg import DiagnosticArray
        except ImportError:
            self.say("diagnostic_msgs not installed: diagnostics go to mucaslam/diagnostics as JSON")
            self._diag_json = True
            return self.node.create_publisher(self._string, "mucaslam/diagnostics", 2)
        self._diag_json = False
        return self.node.create_publisher(DiagnosticArray, self.cfg.node.diagnostics_topic, 2)

    def _fusion_plumbing(self) -> None:
        config = self.cfg.fusion
        if not config.odometry_topic:
            return
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry

        node = self.node
        self._odometry_cls = Odometry
        self.pub_fused = node.create_publisher(Odometry, config.fused_topic, 20)
        self.pub_tf = None
        if config.publish_tf:
            try:
                from tf2_msgs.msg import TFMessage

                self.pub_tf = node.create_publisher(TFMessage, "/tf", 100)
            except ImportError:
                self.say(f"tf2_msgs is not installed (no PyPI wheel): no TF {config.odom_frame} -> "
                         f"{config.base_frame}; the pose is on {config.fused_topic}")

        def now() -> int:
            return int(node.get_clock().now().nanoseconds)

        self.fusion = bridge = FusionBridge(config, self.stats, now, self._publish_fused)
        self.subs.append(node.create_subscription(
            Odometry, config.odometry_topic, lambda m: bridge.on_odometry(_stamp_ns(m.header), m.pose.pose), 200))
        if config.slam_pose_topic:
            self.subs.append(node.create_subscription(
                PoseStamped, config.slam_pose_topic, lambda m: bridge.on_slam_pose(_stamp_ns(m.header), m.pose), 50))

    def _publish_fused(self, fused: FusedPose) -> None:
        msg = fill_odometry(self._odometry_cls(), fused, self.cfg.fusion)
        msg.header.stamp = _stamp_msg(fused.stamp_ns)
        self.pub_fused.publish(msg)
        if self.pub_tf is not None:
            from geometry_msgs.msg import TransformStamped
            from tf2_msgs.msg import TFMessage

            self.pub_tf.publish(TFMessage(transforms=[fill_transform(TransformStamped(), msg)]))

    # --- plumbing (images, CameraInfo and the selection: LiveNode) ----------------------------------------
    def publish_statuses(self, statuses: Sequence[DiagStatus]) -> None:
        if self._diag_json:
            import json

            from mucaslam.core.config import to_jsonable

            self.pub_diag.publish(self._string(data=json.dumps([to_jsonable(s) for s in statuses])))
            return
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [
            DiagnosticStatus(level=bytes([s.level]), name=s.name, message=s.message, hardware_id="mucaslam",
                             values=[KeyValue(key=k, value=v) for k, v in s.values])
            for s in statuses
        ]
        self.pub_diag.publish(arr)


def run_node(overrides: dict[str, Any], ros_args: Sequence[str] = (), node_name: str = "mucaslam") -> int:
    """Start the node and spin until Ctrl-C / SIGTERM; ``ros_args`` are what follows ``--ros-args``."""
    profile = fastdds_profile()
    if profile is not None:
        os.environ[PROFILE_ENV] = str(profile)  # read by Fast DDS when rclpy creates the first participant
    rclpy = _rclpy()
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    args = ["mucaslam", "--ros-args", *ros_args] if ros_args else ["mucaslam"]
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.ALL)
    node = rclpy.create_node(node_name)
    wrapper: Ros2Node | None = None
    try:
        cfg = resolve(declare_parameters(node), overrides)
        cameras = cfg.node.resolved_cameras()
        selector = make_selector(cfg, cameras)
        warm_up(selector, cameras)
        wrapper = Ros2Node(node, cfg, selector)
        if profile is not None:
            wrapper.say(f"Fast DDS profile {profile} (set {PROFILE_ENV} to use your own)")
        wrapper.start()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            executor.spin()  # until Ctrl-C / SIGTERM (rclpy's handlers shut the context down)
    finally:
        with shutdown_watchdog("mucaslam ros2"):
            if wrapper is not None:
                wrapper.stop()
            node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return 0
