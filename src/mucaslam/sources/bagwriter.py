"""Write camera streams — above all the selected stream — to ROS 1 and ROS 2 bags with ``rosbags``.

ROS 1 bags use the ROS 1 Noetic type store, so connection md5sums and message definitions are those of
Debian's ``sensor_msgs``/``std_msgs``: ``rosbag info``, ``rosbag play`` and every ROS 1 node accept them.
ROS 2 bags (``sqlite3`` or ``mcap`` storage) use the Humble type store (CDR; the message definitions of
Image, CameraInfo, String, Odometry are those of Jazzy and Kilted, so rclpy deserialises them). A name ending
in ``.mcap`` gives one MCAP file of that name; other ROS 2 names give a rosbag2 folder. Bags are written under
a temporary name and renamed when complete, so an interrupted run leaves no half bag behind.

The selected stream (:func:`write_selection_bag`, ``mucaslam select --bag-out``) holds, per frame set,
the chosen camera's image on ``/mucaslam/image_raw`` (header stamp = that frame's own stamp, ``frame_id``
= the camera name), its ``CameraInfo`` from the rig on ``/mucaslam/camera_info`` and the selection as
JSON (``std_msgs/String``, the live node's format) on ``/mucaslam/selection`` — what the live node would
have published. With top-k, rank ``i > 0`` goes to ``..._<i+1>`` topics.
"""

from __future__ import annotations

import enum
import json
import logging
import math
import os
import shutil
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from mucaslam.core.atomic import make_temp_dir
from mucaslam.core.choices import policy_name, read_choices_table, read_metadata
from mucaslam.core.errors import ChoicesError, RosError
from mucaslam.core.sequence import Dataset, SyncConfig
from mucaslam.core.types import Camera, Image
from mucaslam.sources.bagtopics import output_topic

log = logging.getLogger(__name__)


class BagFormat(enum.Enum):
    ROS1 = "ros1"
    SQLITE3 = "sqlite3"
    MCAP = "mcap"

    @classmethod
    def for_path(cls, path: Path, fmt: BagFormat | str | None = None) -> BagFormat:
        """Explicit format, else from the name: ``.bag`` -> ROS 1, ``.mcap`` -> ROS 2 mcap, else ROS 2 sqlite3."""
        if fmt is not None:
            try:
                return fmt if isinstance(fmt, BagFormat) else BagFormat(fmt)
            except ValueError as err:
                raise RosError(f"unknown bag format {fmt!r}; choose one of {[f.value for f in cls]}") from err
        suffix = Path(path).suffix.lower()
        return cls.ROS1 if suffix == ".bag" else cls.MCAP if suffix == ".mcap" else cls.SQLITE3


class BagSink:
    """Typed messages into one bag: images (raw or compressed), CameraInfo, strings.

    ``with BagSink(path, BagFormat.ROS1) as bag: bag.image("/cam0/image_raw", t, img, "cam0")``.
    Messages must be written in non-decreasing bag time per topic (``rosbag play`` replays in that order).
    """

    def __init__(self, path: Path, fmt: BagFormat | str | None = None, overwrite: bool = False) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.format = BagFormat.for_path(self.path, fmt)
        self.ros1 = self.format is BagFormat.ROS1
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        self.types = self.store.types
        if self.path.exists() and not overwrite:
            raise RosError(f"bag {self.path} already exists; delete it or choose another name")
        self.overwrite = overwrite
        self._tmpdir = make_temp_dir(self.path)  # a killed writer's is removed by the next one
        self._tmp = self._tmpdir / self.path.name
        self._conns: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        if self.ros1:
            from rosbags.rosbag1 import Writer as Writer1

            self._writer: Any = Writer1(self._tmp)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if self.format is BagFormat.MCAP else StoragePlugin.SQLITE3
            self._writer = Writer2(self._tmp, version=9, storage_plugin=plugin)
        self._writer.open()

    def __enter__(self) -> BagSink:
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()

    @property
    def bare_mcap(self) -> bool:
        """A ROS 2 MCAP bag named ``*.mcap`` is written as that one file (rosbag2 would make a folder
        ``x.mcap/`` holding ``x.mcap.mcap``); MCAP carries its schemas, so it needs no ``metadata.yaml``
        (``ros2 bag play x.mcap`` and rosbags read it)."""
        return self.format is BagFormat.MCAP and self.path.suffix.lower() == ".mcap"

    def close(self) -> Path:
        """Finish the bag and move it into place."""
        self._writer.close()
        if self.bare_mcap:
            inner = self._tmp / f"{self._tmp.name}.mcap"
            if not inner.is_file():
                raise RosError(f"the MCAP writer left no {inner.name} in {self._tmp}")
            if self.overwrite and self.path.is_dir():
                shutil.rmtree(self.path)  # a folder bag of an earlier version of this writer
            os.replace(inner, self.path)
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            return self.path
        if self.overwrite and self.path.is_dir() and not self._tmp.is_dir():
            shutil.rmtree(self.path)
        elif self.overwrite and self._tmp.is_dir() and self.path.exists():
            # a ROS 2 bag is a folder, which os.replace cannot put over another: move the old one aside first
            old = self._tmpdir / (self.path.name + ".old")
            os.replace(self.path, old)
        os.replace(self._tmp, self.path)
        shutil.rmtree(self._tmpdir, ignore_errors=True)
        return self.path

    def abort(self) -> None:
        try:
            self._writer.close()
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def _header(self, topic: str, stamp_ns: int, frame_id: str) -> Any:
        t = self.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        header = self.types["std_msgs/msg/Header"]
        if self.ros1:
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return header(seq=seq, stamp=t, frame_id=frame_id)
        return header(stamp=t, frame_id=frame_id)

    def write(self, topic: str, msgtype: str, bag_time_ns: int, msg: Any) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=self.store)
        data = self.store.serialize_ros1(msg, msgtype) if self.ros1 else self.store.serialize_cdr(msg, msgtype)
        self._writer.write(conn, int(bag_time_ns), data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def image(
        self,
        topic: str,
        stamp_ns: int,
        img: Image,
        frame_id: str,
        bag_time_ns: int | None = None,
        compressed: str | None = None,
    ) -> None:
        """``(H, W)`` grey -> mono8, ``(H, W, 3)`` BGR -> bgr8; ``compressed="jpeg"|"png"`` -> CompressedImage."""
        header = self._header(topic, stamp_ns, frame_id)
        when = stamp_ns if bag_time_ns is None else bag_time_ns
        if compressed:
            import cv2

            ok, buf = cv2.imencode(".jpg" if compressed == "jpeg" else ".png", img)
            if not ok:
                raise RosError(f"cannot encode a {img.shape} image as {compressed} for {topic}")
            msg = self.types["sensor_msgs/msg/CompressedImage"](header=header, format=compressed, data=buf.ravel())
            self.write(topic, "sensor_msgs/msg/CompressedImage", when, msg)
            return
        px = np.ascontiguousarray(img)
        if px.dtype != np.uint8 or px.ndim not in (2, 3) or (px.ndim == 3 and px.shape[2] != 3):
            raise RosError(f"{topic}: expected a uint8 (H, W) or (H, W, 3) image, got {px.dtype} {px.shape}")
        msg = self.types["sensor_msgs/msg/Image"](
            header=header,
            height=px.shape[0],
            width=px.shape[1],
            encoding="mono8" if px.ndim == 2 else "bgr8",
            is_bigendian=0,
            step=int(px.strides[0]),
            data=px.reshape(-1),
        )
        self.write(topic, "sensor_msgs/msg/Image", when, msg)

    def camera_info(
        self, topic: str, stamp_ns: int, camera: Camera, frame_id: str, bag_time_ns: int | None = None
    ) -> None:
        """The rig camera as ``sensor_msgs/CameraInfo`` (plumb_bob / equidistant, no rectification)."""
        k = np.array([camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1], np.float64)
        p = np.array([camera.fx, 0, camera.cx, 0, 0, camera.fy, camera.cy, 0, 0, 0, 1, 0], np.float64)
        d = np.array(camera.distortion or (0.0,) * 5, np.float64)
        model = "equidistant" if camera.distortion_model.value == "equidistant" else "plumb_bob"
        roi = self.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        fields = dict(
            header=self._header(topic, stamp_ns, frame_id),
            height=camera.height,
            width=camera.width,
            distortion_model=model,
            binning_x=0,
            binning_y=0,
            roi=roi,
        )
        info_cls = self.types["sensor_msgs/msg/CameraInfo"]
        if self.ros1:
            msg = info_cls(D=d, K=k, R=np.eye(3).ravel(), P=p, **fields)
        else:
            msg = info_cls(d=d, k=k, r=np.eye(3).ravel(), p=p, **fields)
        when = stamp_ns if bag_time_ns is None else bag_time_ns
        self.write(topic, "sensor_msgs/msg/CameraInfo", when, msg)

    def string(self, topic: str, bag_time_ns: int, text: str) -> None:
        self.write(topic, "std_msgs/msg/String", bag_time_ns, self.types["std_msgs/msg/String"](data=text))

    def _pose(self, pose: np.ndarray) -> Any:
        from mucaslam.core.poses import matrix_to_quat

        m = np.asarray(pose, dtype=np.float64).reshape(4, 4)
        qx, qy, qz, qw = matrix_to_quat(m[:3, :3])
        point = self.types["geometry_msgs/msg/Point"](x=float(m[0, 3]), y=float(m[1, 3]), z=float(m[2, 3]))
        quat = self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)
        return self.types["geometry_msgs/msg/Pose"](position=point, orientation=quat)

    def pose(self, topic: str, stamp_ns: int, pose: np.ndarray, frame_id: str) -> None:
        """A ``(4, 4)`` pose as ``geometry_msgs/PoseStamped`` in ``frame_id``."""
        msg = self.types["geometry_msgs/msg/PoseStamped"](header=self._header(topic, stamp_ns, frame_id),
                                                          pose=self._pose(pose))
        self.write(topic, "geometry_msgs/msg/PoseStamped", stamp_ns, msg)

    def odometry(self, topic: str, stamp_ns: int, pose: np.ndarray, frame_id: str, child_frame_id: str) -> None:
        """A ``(4, 4)`` body pose as ``nav_msgs/Odometry`` (no twist, zero covariances: unknown)."""
        t = self.types
        zeros = np.zeros(36, np.float64)
        vec = t["geometry_msgs/msg/Vector3"]
        twist = t["geometry_msgs/msg/Twist"](linear=vec(x=0.0, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0))
        msg = t["nav_msgs/msg/Odometry"](
            header=self._header(topic, stamp_ns, frame_id), child_frame_id=child_frame_id,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(pose), covariance=zeros),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zeros.copy()),
        )
        self.write(topic, "nav_msgs/msg/Odometry", stamp_ns, msg)


def _choice_rows(choices: Path) -> Iterator[tuple[str, int, int, list[dict[str, Any]]]]:
    """``(sequence, index, timestamp_ns, rows)`` per frame set of a ``mucaslam select`` Parquet file."""
    table = read_choices_table(choices, ("sequence", "index", "timestamp_ns", "camera", "present", "score",
                                         "probability", "chosen", "rank"))
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for row in table.to_pylist():
        groups.setdefault((str(row["sequence"]), int(row["index"])), []).append(row)
    for (seq, index), rows in sorted(groups.items()):
        yield seq, index, int(rows[0]["timestamp_ns"]), rows


def selection_body(index: int, stamp_ns: int, rows: list[dict[str, Any]], policy: str = "") -> dict[str, Any]:
    """The live node's selection JSON for one frame set of the choices table."""
    ranked = sorted((r for r in rows if r["chosen"]), key=lambda r: (int(r["rank"]) or 10**6, str(r["camera"])))

    def finite(v: Any) -> float | None:
        return float(v) if v is not None and math.isfinite(float(v)) else None

    return {
        "index": index,
        "stamp_ns": stamp_ns,
        "chosen": [str(r["camera"]) for r in ranked],
        "scores": {str(r["camera"]): finite(r["score"]) for r in rows},
        "probabilities": {str(r["camera"]): finite(r["probability"]) for r in rows},
        "present": [str(r["camera"]) for r in rows if r["present"]],
        "policy": policy,
    }


def write_selection_bag(
    dataset: Dataset,
    choices: Path,
    out: Path,
    fmt: BagFormat | str | None = None,
    sequence: str | None = None,
    image_topic: str = "/mucaslam/image_raw",
    info_topic: str = "/mucaslam/camera_info",
    selection_topic: str = "/mucaslam/selection",
    max_streams: int = 8,
    sync: SyncConfig | None = None,
    overwrite: bool = False,
) -> Path:
    """The selected stream of one sequence (default: the only one) as a bag; returns its path. ``sync`` must be
    the synchronisation the choices were made with; ``overwrite`` replaces an existing bag (atomically)."""
    policy = ""
    try:
        policy = policy_name(read_metadata(choices))
    except ChoicesError as err:
        log.warning("%s: policy name not readable from the file metadata (%s); bag selection messages leave it empty",
                    choices, err)
    rows_by_set = [r for r in _choice_rows(Path(choices)) if sequence is None or r[0] == sequence]
    seqs = sorted({r[0] for r in rows_by_set})
    if not seqs:
        raise RosError(f"{choices} holds no frame sets" + (f" of sequence {sequence!r}" if sequence else ""))
    if len(seqs) > 1:
        raise RosError(f"{choices} holds sequences {seqs}; a bag holds one: pass sequence=... (--bag-sequence)")
    seq = dataset.sequence(seqs[0])
    frames = {fs.index: fs for fs in seq.framesets(sync)}
    n_written = 0
    with BagSink(Path(out), fmt, overwrite=overwrite) as bag:
        for _, index, stamp, rows in rows_by_set:
            body = selection_body(index, stamp, rows, policy)
            fs = frames.get(index)
            if fs is None or fs.timestamp_ns != stamp:
                raise RosError(
                    f"frame set {index} at {stamp} ns of {choices} is not in {seqs[0]} of the dataset "
                    "(was it selected from another dataset or sync setting?)"
                )
            for rank, cam in enumerate(body["chosen"][:max_streams]):
                ref = fs.frames.get(cam)
                if ref is None:
                    continue
                img = ref.load()
                bag.image(output_topic(image_topic, rank), ref.timestamp_ns, img, cam, bag_time_ns=stamp)
                bag.camera_info(
                    output_topic(info_topic, rank), ref.timestamp_ns, dataset.rig.camera(cam), cam, bag_time_ns=stamp
                )
            bag.string(selection_topic, stamp, json.dumps(body))
            n_written += 1
    log.info("wrote %d frame sets of %s to %s (%s)", n_written, seqs[0], out, BagFormat.for_path(Path(out), fmt).value)
    return Path(out)


def selection_bag_paths(out: Path, sequences: list[str]) -> list[Path]:
    """Where :func:`write_selection_bags` puts the bag of each sequence: ``out``, or ``<stem>_<sequence><suffix>``
    when there are several."""
    out = Path(out)
    if len(sequences) == 1:
        return [out]
    return [out.with_name(f"{out.stem}_{name}{out.suffix}") for name in sequences]


def write_selection_bags(
    dataset: Dataset, choices: Path, out: Path, fmt: BagFormat | str | None = None,
    sync: SyncConfig | None = None, overwrite: bool = False,
) -> list[Path]:
    """One bag per sequence of the choices file (see :func:`selection_bag_paths`). Bags that already exist are
    kept unless ``overwrite``: the caller (``mucaslam select``) knows whether they still match the choices."""
    names = sorted(set(read_choices_table(choices, ["sequence"]).column("sequence").to_pylist()))
    paths = []
    for name, path in zip(names, selection_bag_paths(Path(out), names), strict=True):
        if path.exists() and not overwrite:
            log.info("%s exists; delete it to write it again", path)
        else:
            write_selection_bag(dataset, choices, path, fmt, sequence=name, sync=sync, overwrite=overwrite)
        paths.append(path)
    return paths


def write_camera_bag(
    path: Path,
    sets: Iterable[Mapping[str, tuple[int, Image] | None]],
    rig_cameras: Mapping[str, Camera],
    fmt: BagFormat | str | None = None,
    compressed: Mapping[str, str] | None = None,
    receive_delay_ns: int = 2_000_000,
) -> Path:
    """Per-camera image + CameraInfo topics (``/<cam>/image_raw[/compressed]``, ``/<cam>/camera_info``).

    ``sets`` yields, per frame set, ``camera -> (stamp_ns, image)`` or None for a frame that is missing.
    """
    compressed = dict(compressed or {})
    with BagSink(Path(path), fmt) as bag:
        for frames in sets:
            for cam, item in frames.items():
                if item is None:
                    continue
                stamp, img = item
                when = stamp + receive_delay_ns
                topic = f"/{cam}/image_raw" + ("/compressed" if cam in compressed else "")
                bag.camera_info(f"/{cam}/camera_info", stamp, rig_cameras[cam], cam, bag_time_ns=when)
                bag.image(topic, stamp, img, cam, bag_time_ns=when, compressed=compressed.get(cam))
    return Path(path)
