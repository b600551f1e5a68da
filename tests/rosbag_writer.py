"""Test helper: write small REAL ROS 1 / ROS 2 (sqlite3, mcap) bags with rosbags, and know what they hold."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

T0_NS = 1_700_000_000 * 10**9
RATE_HZ = 20.0


@dataclass(frozen=True)
class CamSpec:
    name: str
    encoding: str = "mono8"  # a sensor_msgs/Image encoding, or "jpeg"/"png" for CompressedImage
    skew_ns: int = 0  # constant offset of this camera's stamps
    drop: tuple[int, ...] = ()  # frame numbers never written
    info: bool = True  # write a CameraInfo
    bigendian: bool = False  # for 16-bit encodings
    pad: int = 0  # extra bytes per row (step > width * pixel size)
    stop_after: int | None = None  # the camera stops after this many frames
    topic: str | None = None
    zero_stamps: bool = False  # header stamps left at 0 (some drivers do that)

    @property
    def image_topic(self) -> str:
        if self.topic:
            return self.topic
        return f"/{self.name}/image_raw" + ("/compressed" if self.encoding in ("jpeg", "png") else "")


def source_bgr(cam_index: int, frame: int, width: int, height: int) -> np.ndarray:
    """``(H, W, 3)`` deterministic, textured, JPEG-friendly test picture."""
    y, x = np.mgrid[0:height, 0:width]
    b = (x * 3 + frame * 7 + cam_index * 30) % 256
    g = (y * 4 + frame * 5) % 256
    r = ((x + y) * 2 + cam_index * 50) % 256
    return np.stack([b, g, r], axis=-1).astype(np.uint8)


def expected_image(spec: CamSpec, cam_index: int, frame: int, width: int, height: int) -> np.ndarray:
    """What the reader should return for a frame (exact for raw encodings except Bayer)."""
    bgr = source_bgr(cam_index, frame, width, height)
    if spec.encoding in ("mono8", "mono16"):
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    return bgr


def _bayer_rggb(bgr: np.ndarray) -> np.ndarray:
    out = np.empty(bgr.shape[:2], np.uint8)
    out[0::2, 0::2] = bgr[0::2, 0::2, 2]  # R
    out[0::2, 1::2] = bgr[0::2, 1::2, 1]  # G
    out[1::2, 0::2] = bgr[1::2, 0::2, 1]  # G
    out[1::2, 1::2] = bgr[1::2, 1::2, 0]  # B
    return out


def _raw_pixels(spec: CamSpec, bgr: np.ndarray) -> tuple[bytes, int]:
    """``(data, step)`` of a sensor_msgs/Image for the spec's encoding."""
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    enc = spec.encoding
    if enc == "mono8":
        px = gray
    elif enc == "mono16":
        px = (gray.astype(np.uint16) << 8 | 0x5A).astype(">u2" if spec.bigendian else "<u2")
    elif enc == "bgr8":
        px = bgr
    elif enc == "rgb8":
        px = bgr[:, :, ::-1]
    elif enc == "bgra8":
        px = np.dstack([bgr, np.full(gray.shape, 255, np.uint8)])
    elif enc == "rgba8":
        px = np.dstack([bgr[:, :, ::-1], np.full(gray.shape, 128, np.uint8)])
    elif enc == "bayer_rggb8":
        px = _bayer_rggb(bgr)
    else:  # unknown encodings are written as mono8 bytes, to test the reader's refusal
        px = gray
    h = px.shape[0]
    rows = np.ascontiguousarray(px).view(np.uint8).reshape(h, -1)
    if spec.pad:
        rows = np.hstack([rows, np.full((h, spec.pad), 0xEE, np.uint8)])
    return rows.tobytes(), rows.shape[1]


def write_bag(
    path: Path,
    storage: str,
    cams: list[CamSpec],
    n_frames: int = 10,
    width: int = 64,
    height: int = 48,
    rate_hz: float = RATE_HZ,
    corrupt: tuple[str, int] | None = None,
    extra_topics: bool = True,
    shuffle: tuple[str, int] | None = None,
    duplicate: tuple[str, int] | None = None,
    first_frame: int = 0,
    odometry: Mapping[str, Sequence[tuple[int, np.ndarray]]] | None = None,
) -> Path:
    """Write a bag; ``storage`` is ``ros1``, ``sqlite3`` or ``mcap``. Messages are written in receive-time order.

    ``corrupt=(cam, frame)`` garbles that compressed frame; ``shuffle=(cam, frame)`` swaps that frame's
    receive time with the next one (a backwards stamp in bag order); ``duplicate=(cam, frame)`` writes that
    frame a second time, later, with the same header stamp and different pixels. ``first_frame`` numbers the
    frames from there (stamps and pixels continue), as the later parts of a split recording. ``odometry`` maps
    a topic to ``(stamp_ns, (4, 4) T_odom_body)`` samples, written as ``nav_msgs/Odometry`` (received 1 ms later).
    """
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = store.types
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    Image, Compressed = types["sensor_msgs/msg/Image"], types["sensor_msgs/msg/CompressedImage"]
    Info, Roi = types["sensor_msgs/msg/CameraInfo"], types["sensor_msgs/msg/RegionOfInterest"]
    String = types["std_msgs/msg/String"]

    def header(stamp: int, seq: int) -> object:
        t = Time(sec=stamp // 10**9, nanosec=stamp % 10**9)
        return Header(seq=seq, stamp=t, frame_id="cam") if ros1 else Header(stamp=t, frame_id="cam")

    period = round(1e9 / rate_hz)
    events: list[tuple[int, int, str, str, object]] = []  # (receive time, order, topic, msgtype, msg)
    for c, spec in enumerate(cams):
        limit = spec.stop_after if spec.stop_after is not None else first_frame + n_frames
        for i in range(first_frame, min(first_frame + n_frames, limit)):
            if i in spec.drop:
                continue
            stamp = T0_NS + i * period + spec.skew_ns
            bgr = source_bgr(c, i, width, height)
            header_stamp = 0 if spec.zero_stamps else stamp
            if spec.encoding in ("jpeg", "png"):
                ext = ".jpg" if spec.encoding == "jpeg" else ".png"
                data = cv2.imencode(ext, bgr, [cv2.IMWRITE_JPEG_QUALITY, 95] if ext == ".jpg" else [])[1].tobytes()
                if corrupt == (spec.name, i):
                    data = data[:20] + bytes(len(data) - 20)
                msg: object = Compressed(header=header(header_stamp, i), format=spec.encoding,
                                         data=np.frombuffer(data, np.uint8))
                mtype = "sensor_msgs/msg/CompressedImage"
            else:
                data, step = _raw_pixels(spec, bgr)
                msg = Image(header=header(header_stamp, i), height=height, width=width, encoding=spec.encoding,
                            is_bigendian=int(spec.bigendian), step=step, data=np.frombuffer(data, np.uint8))
                mtype = "sensor_msgs/msg/Image"
            receive = stamp + 2_000_000 + c * 1000
            if shuffle == (spec.name, i):
                receive += period + 1
            events.append((receive, len(events), spec.image_topic, mtype, msg))
            if duplicate == (spec.name, i):
                dup = Image(header=header(stamp, i), height=height, width=width, encoding=spec.encoding,
                            is_bigendian=int(spec.bigendian), step=step,
                            data=np.zeros(len(data), np.uint8))
                events.append((receive + 3 * period, len(events), spec.image_topic, mtype, dup))
            if spec.info and i < first_frame + 2:
                f = 0.8 * width + c
                K = np.array([f, 0, width / 2, 0, f + 1, height / 2, 0, 0, 1], np.float64)
                D = np.array([0.1, -0.05, 0.001, 0.002, 0.0], np.float64)
                info_fields = dict(header=header(stamp, i), height=height, width=width, distortion_model="plumb_bob",
                                   binning_x=0, binning_y=0,
                                   roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
                if ros1:
                    info = Info(D=D, K=K, R=np.eye(3).ravel(), P=np.zeros(12), **info_fields)
                else:
                    info = Info(d=D, k=K, r=np.eye(3).ravel(), p=np.zeros(12), **info_fields)
                topic = spec.image_topic.removesuffix("/compressed").rsplit("/", 1)[0] + "/camera_info"
                events.append((receive, len(events), topic, "sensor_msgs/msg/CameraInfo", info))
        if extra_topics and c == 0:
            for i in range(first_frame, first_frame + 3):
                events.append((T0_NS + i * period, len(events), "/rosout_text", "std_msgs/msg/String",
                               String(data=f"hello {i}")))
    for topic, samples in (odometry or {}).items():
        for k, (stamp, pose) in enumerate(samples):
            events.append((stamp + 1_000_000, len(events), topic, "nav_msgs/msg/Odometry",
                           _odometry_message(types, header(stamp, k), pose)))
    events.sort(key=lambda e: (e[0], e[1]))
    path = Path(path)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(path) as writer:
            conns: dict[str, object] = {}
            for receive, _, topic, mtype, msg in events:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, mtype, typestore=store)
                writer.write(conns[topic], receive, store.serialize_ros1(msg, mtype))
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        with Writer2(path, version=9, storage_plugin=plugin) as writer:
            conns = {}
            for receive, _, topic, mtype, msg in events:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, mtype, typestore=store)
                writer.write(conns[topic], receive, store.serialize_cdr(msg, mtype))
    return path


def _odometry_message(types: Mapping[str, Any], header: object, pose: np.ndarray) -> object:
    from mucaslam.core.poses import matrix_to_quat

    qx, qy, qz, qw = matrix_to_quat(pose[:3, :3])
    x, y, z = (float(v) for v in pose[:3, 3])
    geo = {n: types[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Pose", "PoseWithCovariance",
                                                         "Twist", "TwistWithCovariance", "Vector3")}
    zero = geo["Vector3"](x=0.0, y=0.0, z=0.0)
    return types["nav_msgs/msg/Odometry"](
        header=header, child_frame_id="base_link",
        pose=geo["PoseWithCovariance"](pose=geo["Pose"](position=geo["Point"](x=x, y=y, z=z),
                                                         orientation=geo["Quaternion"](x=qx, y=qy, z=qz, w=qw)),
                                        covariance=np.zeros(36)),
        twist=geo["TwistWithCovariance"](twist=geo["Twist"](linear=zero, angular=zero), covariance=np.zeros(36)))


def six_cameras() -> list[CamSpec]:
    """The paper-like rig in miniature: a dropped frame on cam2, skewed stamps, cam5 JPEG-compressed."""
    return [
        CamSpec("cam0", "mono8"),
        CamSpec("cam1", "mono8", skew_ns=1_000_000),
        CamSpec("cam2", "bgr8", skew_ns=2_000_000, drop=(3,)),
        CamSpec("cam3", "rgb8", skew_ns=-1_500_000),
        CamSpec("cam4", "mono16", skew_ns=3_000_000),
        CamSpec("cam5", "jpeg", skew_ns=4_000_000),
    ]
