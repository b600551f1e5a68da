"""The selection node for ROS 2 (rclpy) — NOT TESTED LIVE: rclpy cannot be installed on the machines
mucaslam is developed on. It is the ROS 1 node's twin around the same ROS-free core
(:mod:`mucaslam.ros.core`: sync, drop-oldest queue, timeouts, selection; :mod:`mucaslam.ros.config`:
parameters), so only the message plumbing below is unverified.

    python -m mucaslam.ros.node_ros2 --ros-args -p image_topics:="['/cam0/image_raw', ...]" -p policy:=argmax

Parameters are declared with the names of :func:`mucaslam.ros.config.parameter_names` (lists as string
arrays or comma-separated strings). Outputs as in ROS 1: ``mucaslam/image_raw``, ``mucaslam/camera_info``,
``mucaslam/selection`` (``std_msgs/String`` JSON), ``/diagnostics``. Sensor-data QoS (best effort, depth 4)
on the camera subscriptions, like camera drivers publish.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time
from typing import Any

from mucaslam.core.errors import MucaslamError
from mucaslam.core.extras import require
from mucaslam.core.types import Image
from mucaslam.ros.config import CONFIG_CLASSES, ResolvedConfig, is_compressed, resolve
from mucaslam.ros.core import DropOldestQueue, LiveSynchronizer, Received, SyncedSet, select_set
from mucaslam.ros.stats import NodeStats
from mucaslam.sources.bagtopics import output_topic


def _rclpy() -> Any:
    return require("rclpy", "ros", "the ROS 2 node (install ROS 2 and source its setup script)")


def _declare_all(node: Any) -> dict[str, Any]:
    """Declare every config field as a parameter (default: unset) and return the ones that were set."""
    from rcl_interfaces.msg import ParameterDescriptor

    out: dict[str, Any] = {}
    for cls in CONFIG_CLASSES:
        for f in dataclasses.fields(cls):
            # no default and dynamic typing: unset unless given with --ros-args -p, any type accepted
            node.declare_parameter(f.name, None, ParameterDescriptor(dynamic_typing=True))
            value = node.get_parameter(f.name).value
            if value is not None:
                out[f.name] = value
    return out


class Ros2Node:
    """rclpy plumbing around the shared core (mirrors :class:`mucaslam.ros.node.Ros1Node`)."""

    def __init__(self, node: Any, cfg: ResolvedConfig, selector: Any) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from sensor_msgs.msg import Image as ImageMsg
        from std_msgs.msg import String

        self.node, self.cfg, self.selector = node, cfg, selector
        self.cameras = cfg.node.resolved_cameras()
        self.stats = NodeStats(self.cameras)
        self.sync: LiveSynchronizer[Any] = LiveSynchronizer(self.cameras, cfg.sync, self.stats)
        self.queue: DropOldestQueue[SyncedSet[Any]] = DropOldestQueue(
            cfg.sync.queue_size, round(cfg.sync.burst_ms * 1e6), cfg.sync.queue_size + cfg.sync.max_pending
        )
        self.infos: dict[str, Any] = {}
        self.compressed = {c: is_compressed(t) for c, t in zip(self.cameras, cfg.node.image_topics, strict=True)}
        self._string = String
        self.pub_images = [
            node.create_publisher(ImageMsg, output_topic(cfg.node.output_image_topic, i), 4)
            for i in range(cfg.n_outputs)
        ]
        self.pub_infos = [
            node.create_publisher(CameraInfo, output_topic(cfg.node.output_info_topic, i), 4)
            for i in range(cfg.n_outputs)
        ]
        self.pub_selection = node.create_publisher(String, cfg.node.selection_topic, 20)
        for cam, topic, info in zip(self.cameras, cfg.node.image_topics, cfg.node.resolved_info_topics(), strict=True):
            cls = CompressedImage if self.compressed[cam] else ImageMsg
            node.create_subscription(cls, topic, lambda m, c=cam: self._on_image(m, c), qos_profile_sensor_data)
            node.create_subscription(CameraInfo, info, lambda m, c=cam: self.infos.__setitem__(c, m), 4)
        self._stop = threading.Event()
        self.worker = threading.Thread(target=self._work, daemon=True)
        self._diag = self._diagnostics_publisher()
        node.create_timer(cfg.node.diagnostics_period_s, self._publish_diagnostics)

    def _diagnostics_publisher(self) -> Any:
        try:
            from diagnostic_msgs.msg import DiagnosticArray
        except ImportError:
            return None
        return self.node.create_publisher(DiagnosticArray, self.cfg.node.diagnostics_topic, 2)

    def _on_image(self, msg: Any, cam: str) -> None:
        stamp = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
        released = self.sync.add(cam, stamp, msg, time.monotonic_ns())
        if released and (dropped := self.queue.put_many(released, time.monotonic_ns())):
            self.stats.on_dropped(len(dropped))

    def _work(self) -> None:
        from mucaslam.sources.rosimage import message_to_image

        def decode(r: Received[Any]) -> Image:
            kind = "CompressedImage" if self.compressed[r.camera] else "Image"
            return message_to_image(r.payload, kind, f"ros2:{r.camera}@{r.stamp_ns}")

        while not self._stop.is_set():
            synced = self.queue.get(timeout_s=0.05)
            if synced is None:
                released = self.sync.poll(time.monotonic_ns())
                if released and (dropped := self.queue.put_many(released, time.monotonic_ns())):
                    self.stats.on_dropped(len(dropped))
                continue
            try:
                sel = select_set(synced, self.selector, decode, time.monotonic_ns, self.stats)
            except MucaslamError as err:
                self.stats.count("select_error")
                self.node.get_logger().warning(f"set {synced.index} skipped: {err}")
                continue
            for rank, cam in enumerate(sel.chosen[: len(self.pub_images)]):
                if self.compressed[cam]:
                    continue  # raw re-encoding of compressed input: see the ROS 1 node (not ported)
                msg = sel.payload(cam)
                self.pub_images[rank].publish(msg)
                info = self.infos.get(cam)
                if info is not None:
                    info.header.stamp = msg.header.stamp
                    self.pub_infos[rank].publish(info)
            self.pub_selection.publish(self._string(data=json.dumps(sel.to_jsonable(self.cfg.policy.describe()))))

    def _publish_diagnostics(self) -> None:
        if self._diag is None:
            return
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        for s in self.stats.diagnostics(time.monotonic_ns(), self.cfg.sync.camera_timeout_s):
            arr.status.append(
                DiagnosticStatus(
                    level=bytes([s.level]),
                    name=s.name,
                    message=s.message,
                    values=[KeyValue(key=k, value=v) for k, v in s.values],
                )
            )
        self._diag.publish(arr)

    def start(self) -> None:
        self.worker.start()

    def stop(self) -> None:
        self._stop.set()
        self.queue.close()
        self.worker.join(timeout=5)


def main(argv: list[str] | None = None) -> int:
    rclpy = _rclpy()
    from mucaslam.ros.node import make_selector, warm_up

    rclpy.init(args=argv if argv is not None else sys.argv)
    node = rclpy.create_node("mucaslam")
    try:
        cfg = resolve(_declare_all(node), {})
        cameras = cfg.node.resolved_cameras()
        selector = make_selector(cfg, cameras)
        warm_up(selector, cameras)
        wrapper = Ros2Node(node, cfg, selector)
        wrapper.start()
        rclpy.spin(node)
        wrapper.stop()
    except MucaslamError as err:
        print(f"mucaslam ros2 node: error: {err}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
