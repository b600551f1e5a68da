"""Play a folder dataset as live ROS 1 camera topics and record what the selection node answers.

``python tests/ros1_player.py DATASET --sequence seq1 --record out.jsonl`` publishes every camera's
frames as ``/<cam>/image_raw`` (``sensor_msgs/Image``, or ``/<cam>/image_raw/compressed`` for the cameras
named in ``--compressed``) plus ``/<cam>/camera_info`` at the dataset's rate in real time, stamped with the
dataset's timestamps (shifted forward on every further loop, so stamps keep increasing). It listens to
``mucaslam/selection`` and writes one JSON line per answer with its arrival time, so the integration test
and the soak benchmark measure end-to-end latency on one clock (``CLOCK_MONOTONIC`` is shared by every
process of the machine): ``e2e_ms`` = answer received - last frame of the set published.

All frames are serialised into messages before playing, so the player's own cost while playing is a
socket write per message.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mucaslam.core.extras import require
from mucaslam.core.types import Camera, FrameRef, FrameSet
from player_record import Answers


def _image_msg(rospy: Any, img: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import Image as ImageMsg

    msg = ImageMsg()
    msg.header.stamp = rospy.Time(stamp_ns // 10**9, stamp_ns % 10**9)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
    msg.encoding = "mono8" if img.ndim == 2 else "bgr8"
    msg.step = int(img.strides[0])
    msg.is_bigendian = 0
    msg.data = np.ascontiguousarray(img).tobytes()
    return msg


def _compressed_msg(rospy: Any, img: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import CompressedImage

    msg = CompressedImage()
    msg.header.stamp = rospy.Time(stamp_ns // 10**9, stamp_ns % 10**9)
    msg.header.frame_id = frame_id
    msg.format = "png"
    msg.data = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1].tobytes()
    return msg


def camera_info_msg(camera: Camera, frame_id: str) -> Any:
    """``sensor_msgs/CameraInfo`` of a rig camera (plumb_bob / equidistant, no rectification)."""
    from sensor_msgs.msg import CameraInfo

    info = CameraInfo()
    info.header.frame_id = frame_id
    info.width, info.height = camera.width, camera.height
    model = camera.distortion_model.value
    info.distortion_model = {"radtan": "plumb_bob", "equidistant": "equidistant"}.get(model, "plumb_bob")
    info.D = list(camera.distortion) or [0.0] * 5
    info.K = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0]
    info.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.P = [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fy, camera.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return info


class Recorder(Answers):
    """Subscribes to the node's outputs; keeps selections, output image headers and diagnostics counts."""

    def __init__(self, rospy: Any, selection_topic: str, image_topics: list[str], diagnostics: bool) -> None:
        from sensor_msgs.msg import Image as ImageMsg
        from std_msgs.msg import String

        super().__init__(image_topics)
        self.subs = [rospy.Subscriber(selection_topic, String, lambda m: self.on_selection_text(m.data),
                                      queue_size=1000)]
        for t in image_topics:
            self.subs.append(
                rospy.Subscriber(t, ImageMsg, self.on_image, callback_args=t, queue_size=1000, buff_size=64 << 20)
            )
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray

            self.subs.append(rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diag, queue_size=10))

    def on_image(self, msg: Any, topic: str) -> None:
        self.add_image(topic, int(msg.header.stamp.to_nsec()), str(msg.header.frame_id), str(msg.encoding))

    def on_diag(self, msg: Any) -> None:
        self.add_diagnostics([(s.name, int(s.level), s.message, {v.key: v.value for v in s.values})
                              for s in msg.status])

    def wait_connected(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(s.get_num_connections() > 0 for s in self.subs[: 1 + len(self.images)]):
                return True
            time.sleep(0.05)
        return False


def listen(args: argparse.Namespace) -> int:
    """Only record the node's outputs (while e.g. ``rosbag play`` feeds it) until it is quiet."""
    rospy = require("rospy", "ros", "the ROS 1 listener")
    rospy.init_node(args.name, disable_signals=True)
    rec = Recorder(rospy, args.selection_topic, list(args.image_topics), args.diagnostics)
    if not rec.wait_connected(args.wait):
        print("listener: the node's output topics did not connect", file=sys.stderr)
        return 1
    print("listener: ready", flush=True)
    start = time.monotonic_ns()
    while True:
        time.sleep(0.1)
        now = time.monotonic_ns()
        with rec.lock:
            got, last = len(rec.lines), rec.last_ns
        if (got and now - last > args.linger * 1e9) or now - start > args.listen_only * 1e9:
            break
    n = rec.dump(Path(args.record), {"listen_only": True}) if args.record else len(rec.lines)
    print(f"listener: {n} selections received")
    return 0


def play(args: argparse.Namespace) -> int:
    rospy = require("rospy", "ros", "the ROS 1 player")
    from mucaslam.sources.folder import open_folder

    ds = open_folder(Path(args.dataset))
    seq = ds.sequence(args.sequence) if args.sequence else next(iter(ds.sequences.values()))
    cams = ds.rig.names
    compressed = set(args.compressed or ())
    rospy.init_node(args.name, disable_signals=True)
    sets: list[FrameSet] = list(seq.framesets())[: args.frames or None]
    if not sets:
        print("player: no frame sets in the sequence", file=sys.stderr)
        return 1

    def frame(ref: FrameRef | None) -> np.ndarray | None:
        img = ref.load() if ref is not None else None
        if args.bgr and img is not None and img.ndim == 2:  # grey datasets played as colour: 3x the bytes
            return np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        return img

    images = [{c: frame(f) for c, f in s.frames.items()} for s in sets]
    period = round(1e9 / args.rate)
    span = sets[-1].timestamp_ns - sets[0].timestamp_ns + period
    pubs, info_pubs, infos = {}, {}, {}
    for c in cams:
        if c in compressed:
            from sensor_msgs.msg import CompressedImage

            pubs[c] = rospy.Publisher(f"/{c}/image_raw/compressed", CompressedImage, queue_size=4)
        else:
            from sensor_msgs.msg import Image as ImageMsg

            pubs[c] = rospy.Publisher(f"/{c}/image_raw", ImageMsg, queue_size=4)
        from sensor_msgs.msg import CameraInfo

        info_pubs[c] = rospy.Publisher(f"/{c}/camera_info", CameraInfo, queue_size=4, latch=True)
        infos[c] = camera_info_msg(ds.rig.camera(c), c)
    rec = Recorder(rospy, args.selection_topic, list(args.image_topics), args.diagnostics)
    deadline = time.monotonic() + args.wait
    while time.monotonic() < deadline and any(p.get_num_connections() == 0 for p in pubs.values()):
        time.sleep(0.05)
    if any(p.get_num_connections() == 0 for p in pubs.values()):
        print(f"player: no subscriber on every camera topic after {args.wait} s", file=sys.stderr)
        return 1
    if not rec.wait_connected(args.wait):
        print("player: the node's output topics did not connect", file=sys.stderr)
        return 1
    loops = args.loops if args.duration is None else max(1, int(np.ceil(args.duration * 1e9 / (len(sets) * period))))
    make = {c: (_compressed_msg if c in compressed else _image_msg) for c in cams}
    msgs = [
        {c: make[c](rospy, img, s.timestamp_ns, c) for c, img in imgs.items() if img is not None}
        for s, imgs in zip(sets, images, strict=True)
    ]
    published = []  # (stamp of the set, mono ns when its last frame went out)
    start = time.monotonic_ns() + period
    end_by = None if args.duration is None else start + round(args.duration * 1e9)
    n = 0
    for loop in range(loops):
        for i, s in enumerate(sets):
            due = start + n * period
            if end_by is not None and due >= end_by:
                break
            frame_msgs = msgs[i]
            for c, msg in frame_msgs.items():  # each camera keeps its own stamp (skew), shifted per loop
                t = s.frames[c].timestamp_ns + loop * span  # type: ignore[union-attr]
                msg.header.stamp = rospy.Time(t // 10**9, t % 10**9)
            while (wait := due - time.monotonic_ns()) > 0:
                time.sleep(wait / 1e9)
            order = list(frame_msgs)
            if args.shuffle:
                order = order[n % len(order) :] + order[: n % len(order)]
            for c in order:
                info = infos[c]
                info.header.stamp = frame_msgs[c].header.stamp
                info_pubs[c].publish(info)
                pubs[c].publish(frame_msgs[c])
            published.append((s.timestamp_ns + loop * span, time.monotonic_ns()))
            n += 1
    time.sleep(args.linger)
    out = {
        "published_sets": len(published),
        "rate_hz": args.rate,
        "cameras": list(cams),
        "set_stamps_ns": [p[0] for p in published],
    }
    n_lines = rec.dump(Path(args.record), out, dict(published)) if args.record else len(rec.lines)
    print(f"player: published {len(published)} sets x {len(cams)} cameras, {n_lines} selections received")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python tests/ros1_player.py", description=__doc__.splitlines()[0])
    p.add_argument("dataset", type=Path, nargs="?", help="folder dataset to play (not with --listen-only)")
    p.add_argument("--sequence", default=None)
    p.add_argument("--rate", type=float, default=20.0, help="frame sets per second (default 20)")
    p.add_argument("--frames", type=int, default=0, help="play only the first N sets (0: all)")
    p.add_argument("--loops", type=int, default=1)
    p.add_argument("--duration", type=float, default=None, help="seconds to play (loops the sequence)")
    p.add_argument("--compressed", nargs="*", default=(), help="cameras published as CompressedImage (PNG)")
    p.add_argument("--bgr", action="store_true", help="publish grey frames as bgr8 (3x the bytes)")
    p.add_argument("--shuffle", action="store_true", help="rotate the camera publish order every set")
    p.add_argument("--record", type=Path, default=None, help="write the received selections as JSON lines")
    p.add_argument("--selection-topic", default="/mucaslam/selection")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the node to subscribe")
    p.add_argument("--linger", type=float, default=1.0, help="seconds to keep listening after the last set")
    p.add_argument("--image-topics", nargs="*", default=["/mucaslam/image_raw"], help="output topics to record")
    p.add_argument("--diagnostics", action="store_true", help="also record /diagnostics")
    p.add_argument(
        "--listen-only",
        type=float,
        default=None,
        metavar="S",
        help="publish nothing; record for at most S seconds, until the node is quiet for --linger",
    )
    p.add_argument("--name", default="mucaslam_player")
    args = p.parse_args(argv)
    if args.listen_only is not None:
        return listen(args)
    if args.dataset is None:
        p.error("give a DATASET to play, or --listen-only")
    return play(args)


if __name__ == "__main__":
    raise SystemExit(main())
