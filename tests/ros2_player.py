"""Play a folder dataset as live ROS 2 camera topics and record what the selection node answers (rclpy).

``python tests/ros2_player.py DATASET --record out.jsonl`` publishes every camera's frames as
``/<cam>/image_raw`` (``sensor_msgs/Image``, reliable, depth 5) plus ``/<cam>/camera_info`` at the dataset's
rate in real time, stamped with the dataset's timestamps (shifted forward on every further loop). It listens
to ``mucaslam/selection`` (and the output images, ``/diagnostics`` and the fused odometry) and writes the
format of ``tests/ros1_player.py``: one JSON header line (``published_sets``, ``set_stamps_ns``, ``images``,
``diagnostics``, ``fused``), then one line per answer with ``e2e_ms`` = answer received - last frame of the
set published (``CLOCK_MONOTONIC`` is shared by every process of the machine).

``--faults`` makes cam1 send a step smaller than a row (set 5), an unknown encoding (6), data shorter than
``height x step`` (7) and a half-size image (8, a resize), and cam2 stop for sets 12-39; ``--odometry TOPIC``
publishes a straight-line ``nav_msgs/Odometry`` at 50 Hz from before the first set to after the last.
Run it with the environment of the node (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``, the Fast DDS
profile: :func:`ros2_support.ros2_env`).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from player_record import Answers

FAULT_SETS = {5: "step", 6: "encoding", 7: "short", 8: "resized"}
SILENT_SETS = range(12, 40)  # 2 s: longer than the node's camera_timeout_s (1 s)


def _stamp(ns: int) -> Any:
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def image_msg(img: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import Image

    px = np.ascontiguousarray(img)
    msg = Image(height=int(px.shape[0]), width=int(px.shape[1]), encoding="mono8" if px.ndim == 2 else "bgr8",
                is_bigendian=0, step=int(px.strides[0]), data=px.tobytes())
    msg.header.stamp = _stamp(stamp_ns)
    msg.header.frame_id = frame_id
    return msg


def faulty(msg: Any, kind: str) -> Any:
    """``msg`` broken the way ``kind`` says (see the module doc)."""
    if kind == "step":
        msg.step = msg.width // 2
    elif kind == "encoding":
        msg.encoding = "weird16"
    elif kind == "short":
        msg.data = bytes(msg.data)[: len(msg.data) // 2]
    elif kind == "resized":
        px = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)[::2, ::2]
        out = image_msg(px, 0, msg.header.frame_id)
        out.header = msg.header
        return out
    return msg


class Recorder(Answers):
    """Subscribes to the node's outputs; keeps selections, output image headers, diagnostics, fused poses."""

    def __init__(self, node: Any, selection_topic: str, image_topics: list[str], fused_topic: str | None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Image
        from std_msgs.msg import String

        super().__init__(image_topics)
        self.extra["fused"] = []
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = [node.create_subscription(String, selection_topic, lambda m: self.on_selection_text(m.data),
                                              reliable)]
        for t in image_topics:
            self.subs.append(node.create_subscription(
                Image, t, lambda m, t=t: self.add_image(t, _ns(m.header.stamp), m.header.frame_id, m.encoding),
                reliable))
        self.subs.append(node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 10))
        if fused_topic:
            self.subs.append(node.create_subscription(Odometry, fused_topic, self.on_fused, reliable))

    def on_diag(self, msg: Any) -> None:
        self.add_diagnostics([(s.name, int.from_bytes(s.level, "little") if isinstance(s.level, bytes)
                               else int(s.level), s.message, {v.key: v.value for v in s.values}) for s in msg.status])

    def on_fused(self, msg: Any) -> None:
        p = msg.pose.pose.position
        self.add("fused", {"stamp_ns": _ns(msg.header.stamp), "frame_id": msg.header.frame_id,
                           "child_frame_id": msg.child_frame_id, "xyz": [p.x, p.y, p.z]})


def play(args: argparse.Namespace) -> int:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image

    from mucaslam.sources.folder import open_folder

    ds = open_folder(Path(args.dataset))
    seq = ds.sequence(args.sequence) if args.sequence else next(iter(ds.sequences.values()))
    cams = list(ds.rig.names)
    sets = list(seq.framesets())[: args.frames or None]
    if not sets:
        print("player: no frame sets in the sequence", file=sys.stderr)
        return 1
    rclpy.init()
    node = rclpy.create_node("mucaslam_player")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {c: node.create_publisher(Image, f"/{c}/image_raw", qos) for c in cams}
    info_pubs = {c: node.create_publisher(CameraInfo, f"/{c}/camera_info", qos) for c in cams}
    odom_pub = node.create_publisher(Odometry, args.odometry, 50) if args.odometry else None
    rec = Recorder(node, args.selection_topic, list(args.image_topics), args.fused_topic)
    spinner.start()
    try:
        deadline = time.monotonic() + args.wait
        while time.monotonic() < deadline and (
            any(p.get_subscription_count() == 0 for p in pubs.values())
            or rec.subs[0].get_publisher_count() == 0
        ):
            time.sleep(0.05)
        if any(p.get_subscription_count() == 0 for p in pubs.values()) or rec.subs[0].get_publisher_count() == 0:
            print(f"player: the node did not connect within {args.wait} s", file=sys.stderr)
            return 1
        time.sleep(0.5)  # discovery of the remaining endpoints (camera_info, outputs)
        def load(ref: Any) -> np.ndarray:
            img = ref.load()
            if args.bgr and img.ndim == 2:  # grey datasets played as colour: 3x the bytes
                import cv2

                img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            return np.asarray(img)

        images = [{c: (ref.timestamp_ns, load(ref)) for c, ref in s.frames.items() if ref is not None}
                  for s in sets]
        msgs = [{c: image_msg(img, t, c) for c, (t, img) in frame.items()} for frame in images]
        infos = {c: CameraInfo(width=ds.rig.camera(c).width, height=ds.rig.camera(c).height) for c in cams}
        period = round(1e9 / args.rate)
        span = sets[-1].timestamp_ns - sets[0].timestamp_ns + period
        n_total = len(sets) if args.duration is None else max(1, round(args.duration * 1e9 / period))
        published: list[tuple[int, int]] = []
        start = time.monotonic_ns() + period
        odom_t0 = sets[0].timestamp_ns - 10 * period
        next_odom = 0

        def publish_odometry(upto_ns: int) -> None:
            nonlocal next_odom
            while odom_pub is not None and odom_t0 + next_odom * 20_000_000 <= upto_ns:
                t = odom_t0 + next_odom * 20_000_000
                msg = Odometry()
                msg.header.stamp = _stamp(t)
                msg.header.frame_id = "odom"
                msg.pose.pose.position.x = (t - odom_t0) / 1e9 * 0.5  # 0.5 m/s along x
                msg.pose.pose.orientation.w = 1.0
                odom_pub.publish(msg)
                next_odom += 1

        for n in range(n_total):
            loop, i = divmod(n, len(sets))
            due = start + n * period
            while (wait := due - time.monotonic_ns()) > 0:
                time.sleep(wait / 1e9)
            shift = loop * span
            for c, msg in msgs[i].items():
                if args.faults and c == "cam2" and n in SILENT_SETS:
                    continue
                stamp = images[i][c][0] + shift
                msg.header.stamp = _stamp(stamp)
                out = faulty(image_msg(images[i][c][1], stamp, c), FAULT_SETS[n]) \
                    if args.faults and c == "cam1" and n in FAULT_SETS else msg
                infos[c].header.stamp = out.header.stamp
                info_pubs[c].publish(infos[c])
                pubs[c].publish(out)
            publish_odometry(sets[i].timestamp_ns + shift + 2 * period)
            published.append((sets[i].timestamp_ns + shift, time.monotonic_ns()))
        end = time.monotonic() + args.linger
        while time.monotonic() < end:
            publish_odometry(published[-1][0] + 3 * period)
            time.sleep(0.05)
        out = {"published_sets": len(published), "rate_hz": args.rate, "cameras": cams,
               "set_stamps_ns": [p[0] for p in published]}
        n_lines = rec.dump(Path(args.record), out, dict(published)) if args.record else len(rec.lines)
        print(f"player: published {len(published)} sets x {len(cams)} cameras, {n_lines} selections received")
        return 0
    finally:
        executor.shutdown(timeout_sec=5)  # stops the spinning thread (a C++ thread left running aborts the exit)
        spinner.join(5)
        node.destroy_node()
        rclpy.shutdown()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python tests/ros2_player.py", description=__doc__.splitlines()[0])
    p.add_argument("dataset", type=Path, help="folder dataset to play")
    p.add_argument("--sequence", default=None)
    p.add_argument("--rate", type=float, default=20.0, help="frame sets per second (default 20)")
    p.add_argument("--frames", type=int, default=0, help="play only the first N sets (0: all)")
    p.add_argument("--duration", type=float, default=None, help="seconds to play (loops the sequence)")
    p.add_argument("--record", type=Path, default=None, help="write the received selections as JSON lines")
    p.add_argument("--selection-topic", default="/mucaslam/selection")
    p.add_argument("--image-topics", nargs="*", default=["/mucaslam/image_raw"], help="output topics to record")
    p.add_argument("--fused-topic", default=None, help="also record this nav_msgs/Odometry topic")
    p.add_argument("--odometry", default=None, metavar="TOPIC", help="publish straight-line odometry here")
    p.add_argument("--faults", action="store_true", help="inject the faults of the module doc")
    p.add_argument("--bgr", action="store_true", help="publish grey frames as bgr8 (3x the bytes)")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the node to subscribe")
    p.add_argument("--linger", type=float, default=1.5, help="seconds to keep listening after the last set")
    return play(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
