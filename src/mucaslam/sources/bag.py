"""ROS bags through ``rosbags``: ROS 1 ``.bag``, ROS 2 bag folders (sqlite3 or mcap), bare ``.mcap`` / ``.db3``.

One bag is one sequence (named after the bag). Opening a bag reads it once, parsing only the header
stamp of each image message (bytes 4..12, no pixel data) to build per-camera indexes sorted by
header stamp; the first ``CameraInfo`` of each camera fills the rig when no rig is given. Frames are
streamed afterwards: a :class:`~mucaslam.core.types.FrameRef` holds the raw bytes of its own message only.

Topic -> camera mapping: ``topics={"cam0": "/cam0/image_raw", ...}``, else the rig's ``topic`` fields,
else every image topic, named after its namespace (``/cam0/image_raw`` -> ``cam0``). Wheel odometry is the
bag's ``nav_msgs/Odometry`` topic (:mod:`mucaslam.sources.odometry`), read on first use.
"""

from __future__ import annotations

import functools
import logging
import threading
import weakref
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import ImageDecodeError, SourceError
from mucaslam.core.odometry import Odometry
from mucaslam.core.sequence import Sequence
from mucaslam.core.stamps import regular_file
from mucaslam.core.types import Camera, FrameRef, Rig
from mucaslam.sources.bagreader import close_quietly, decode_message, open_reader, reading
from mucaslam.sources.bagtopics import camera_from_info, guessed_camera, info_topic_for, resolve_topics
from mucaslam.sources.odometry import odometry_topic, read_bag_odometry
from mucaslam.sources.rosimage import CAMERA_INFO_TYPE, header_stamp_ns

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class CameraIndex:
    """One camera's stream: sorted unique header stamps and what indexing found wrong."""

    camera: str
    topic: str
    msgtype: str
    stamps: NDArray[np.int64]
    in_bag_order: bool  # stamps rise in bag order, so streaming needs no reordering
    backwards: int  # messages whose stamp is earlier than one before them in the bag
    duplicates: int  # later messages with an already seen stamp (dropped)
    receive_time: bool  # header stamps are zero: the bag's receive time is used instead
    log_times: NDArray[np.int64]  # the bag's receive time of each kept message (random access by time window)


def _summarise(
    camera: str, topic: str, msgtype: str, stamps: list[int], log_times: list[int], receive_time: bool
) -> CameraIndex:
    arr = np.asarray(stamps, dtype=np.int64)
    backwards = int((arr[1:] < np.maximum.accumulate(arr)[:-1]).sum()) if len(arr) > 1 else 0
    order = np.argsort(arr, kind="stable")  # stable: among equal stamps the first in the bag is kept
    ordered = arr[order]
    keep = np.ones(len(arr), dtype=bool)
    keep[1:] = ordered[1:] != ordered[:-1]
    logs = np.asarray(log_times, dtype=np.int64)[order][keep]
    return CameraIndex(camera, topic, msgtype, ordered[keep], backwards == 0, backwards, int((~keep).sum()),
                       receive_time, logs)


class BagSequence(Sequence):
    """One bag; ``index`` maps each camera to its :class:`CameraIndex` (built by :func:`index_bag`)."""

    def __init__(self, path: Path, rig: Rig, index: Mapping[str, CameraIndex], ros2: bool,
                 odometry_topic: str | None = None) -> None:
        self.path = Path(path)
        self.odometry_topic = odometry_topic  # None: the bag's only nav_msgs/Odometry topic, if any
        self.name = self.path.stem if self.path.is_file() else self.path.name
        self.rig = rig
        self.index = dict(index)
        self.ros2 = ros2
        self.warnings: list[str] = []
        self._lock = threading.Lock()
        self._random_access: Any = None  # an open reader for frame(), opened on first use
        self._finalizer: weakref.finalize[Any, Any] | None = None

    def source_files(self) -> tuple[Path, ...]:
        """The bag file, or every file of a ROS 2 bag folder (metadata.yaml and its storage files)."""
        if self.path.is_file():
            return (self.path,)
        return tuple(sorted(f for f in self.path.rglob("*") if regular_file(f)))

    def own_odometry(self) -> Odometry | None:
        """The bag's ``nav_msgs/Odometry`` messages (one read of that topic), or None without such a topic."""
        return read_bag_odometry(self.path, self.odometry_topic)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_lock"], state["_random_access"], state["_finalizer"] = None, None, None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def close(self) -> None:
        """Close the reader :meth:`frame` keeps open (streaming readers close themselves)."""
        with self._lock:
            if self._finalizer is not None:
                self._finalizer()  # runs at most once
            self._random_access, self._finalizer = None, None

    def frame(self, camera: str, index: int) -> FrameRef:
        """Random access to one frame: a query of the bag at that message's receive time (no walk from the
        start). Labelling and training use this; the reader stays open until :meth:`close`."""
        entry = self.index.get(camera)
        if entry is None:
            raise SourceError(f"bag {self.path} has no camera {camera!r}; cameras are {sorted(self.index)}")
        if not 0 <= index < len(entry.stamps):
            raise SourceError(f"{self.path}: camera {camera} has {len(entry.stamps)} frames, no frame {index}")
        stamp, log_time = int(entry.stamps[index]), int(entry.log_times[index])
        with self._lock:
            if self._random_access is None:
                self._random_access = open_reader(self.path)
                self._finalizer = weakref.finalize(self, close_quietly, self._random_access)
            reader = self._random_access
            conns = [c for c in reader.connections if c.topic == entry.topic]
            for _, t, raw in reader.messages(connections=conns, start=log_time, stop=log_time + 1):
                if (int(t) if entry.receive_time else header_stamp_ns(raw, self.ros2)) == stamp:
                    origin = f"{self.path}:{entry.topic}@{stamp}"
                    loader = functools.partial(decode_message, bytes(raw), entry.msgtype, self.ros2, origin)
                    return FrameRef(camera, stamp, index, origin, loader)
        raise SourceError(f"{self.path}: {entry.topic} has no message with stamp {stamp} at receive time "
                          f"{log_time}; was the bag changed since it was opened? reopen it")

    def timestamps(self, camera: str) -> NDArray[np.int64]:
        if camera not in self.index:
            raise SourceError(f"bag {self.path} has no camera {camera!r}; cameras are {sorted(self.index)}")
        return self.index[camera].stamps

    def _stream(self, cameras: tuple[str, ...]) -> Iterator[FrameRef]:
        """Frames of ``cameras`` in bag order, each with its index in its camera's sorted stream."""
        by_topic = {self.index[c].topic: self.index[c] for c in cameras if c in self.index}
        seen = {e.camera: np.zeros(len(e.stamps), dtype=bool) for e in by_topic.values()}
        with reading(self.path) as reader:
            conns = [c for c in reader.connections if c.topic in by_topic]
            if not conns:
                return
            for conn, log_time, raw in reader.messages(connections=conns):
                entry = by_topic[conn.topic]
                stamp = int(log_time) if entry.receive_time else header_stamp_ns(raw, self.ros2)
                stamps = entry.stamps
                i = int(np.searchsorted(stamps, stamp))
                if i >= len(stamps) or stamps[i] != stamp:
                    raise SourceError(f"{self.path}: {conn.topic} stamp {stamp} ns is not in the index; "
                                      "was the bag changed while it was read? reopen it")
                done = seen[entry.camera]
                if done[i]:
                    continue  # later duplicate, counted when indexing
                done[i] = True
                origin = f"{self.path}:{conn.topic}@{stamp}"
                loader = functools.partial(decode_message, bytes(raw), entry.msgtype, self.ros2, origin)
                yield FrameRef(entry.camera, stamp, i, origin, loader)

    def _ordered(self, cameras: tuple[str, ...]) -> Iterator[FrameRef]:
        """:meth:`_stream`, but each camera's frames in index order: a message that arrived early in the
        bag (a backwards stamp) is held until the frames before it have been yielded."""
        if all(self.index[c].in_bag_order for c in cameras if c in self.index):
            yield from self._stream(cameras)
            return
        pending: dict[str, dict[int, FrameRef]] = {c: {} for c in cameras}
        nxt = dict.fromkeys(cameras, 0)
        for frame in self._stream(cameras):
            held = pending[frame.camera]
            held[frame.index] = frame
            while nxt[frame.camera] in held:
                yield held.pop(nxt[frame.camera])
                nxt[frame.camera] += 1

    def frames(self, camera: str) -> Iterator[FrameRef]:
        """One camera's frames in header-stamp order. Each call reads the bag once: to walk all cameras,
        use :meth:`iter_all_frames` (one pass for all)."""
        if camera not in self.index:
            raise SourceError(f"bag {self.path} has no camera {camera!r}; cameras are {sorted(self.index)}")
        return self._ordered((camera,))

    def iter_all_frames(self) -> Iterator[FrameRef]:
        """Every camera's frames in ONE pass: cameras interleaved in bag order, each camera's frames in
        index order (what sync, convert and the contact sheet stream from)."""
        return self._ordered(tuple(self.rig.names))


@dataclass
class _Pass:
    stamps: dict[str, list[int]]
    log_times: dict[str, list[int]]
    receive_time: dict[str, bool]
    first_raw: dict[str, bytes]
    infos: dict[str, Any]
    samples: dict[str, list[bytes]]  # the first few messages of each image topic (a size when there is no CameraInfo)


SIZE_SAMPLES = 16  # messages tried for a camera's size when its first ones do not decode


def _index_pass(reader: Any, image_topics: Mapping[str, str], info_topics: Mapping[str, str], ros2: bool) -> _Pass:
    """One pass over the bag: header stamps of image topics, first message of each CameraInfo topic."""
    from mucaslam.core.progress import progress_bar

    result = _Pass({t: [] for t in image_topics}, {t: [] for t in image_topics}, {}, {}, {}, {})
    conns = [c for c in reader.connections if c.topic in image_topics or c.topic in info_topics]
    total = sum(c.msgcount for c in conns)
    with progress_bar(total=total, desc="index bag", unit="msg", disable=total < 5000, leave=False) as bar:
        for conn, log_time, raw in reader.messages(connections=conns):
            bar.update(1)
            topic = conn.topic
            if topic in image_topics:
                stamp = header_stamp_ns(raw, ros2)
                if topic not in result.receive_time:
                    result.receive_time[topic] = stamp == 0
                    result.first_raw[topic] = bytes(raw)
                    if stamp == 0:
                        log.warning("%s: header stamps are zero; using the bag's receive time instead", topic)
                samples = result.samples.setdefault(topic, [])
                if len(samples) < SIZE_SAMPLES:
                    samples.append(bytes(raw))
                result.stamps[topic].append(int(log_time) if result.receive_time[topic] else stamp)
                result.log_times[topic].append(int(log_time))
            elif topic not in result.infos:
                try:
                    result.infos[topic] = reader.deserialize(raw, conn.msgtype)
                except Exception as err:  # a damaged CameraInfo only costs the calibration
                    log.warning("%s: cannot deserialise CameraInfo (%s); intrinsics are guessed", topic, err)
                    result.infos[topic] = None
    return result


def _check_streams(seq: BagSequence) -> None:
    """Counted warnings for what indexing repaired and cameras that start late or stop early."""
    for entry in seq.index.values():
        if entry.duplicates:
            seq.warnings.append(f"{entry.topic}: {entry.duplicates} message(s) repeat an earlier header stamp "
                                "and were dropped")
        if entry.backwards:
            seq.warnings.append(f"{entry.topic}: {entry.backwards} message(s) arrived with a stamp earlier than a "
                                "previous one; frames are sorted by header stamp")
    live = [e for e in seq.index.values() if len(e.stamps)]
    for entry in seq.index.values():
        if not len(entry.stamps):
            seq.warnings.append(f"{entry.topic}: no messages; camera {entry.camera} is a gap in every frame set")
    if len(live) > 1:
        periods = [float(np.median(np.diff(e.stamps))) for e in live if len(e.stamps) > 1]
        slack = 5 * (float(np.median(periods)) if periods else 1e8)
        start = min(int(e.stamps[0]) for e in live)
        end = max(int(e.stamps[-1]) for e in live)
        for e in live:
            if int(e.stamps[-1]) < end - slack:
                seq.warnings.append(f"{e.topic}: camera {e.camera} stops at {int(e.stamps[-1])} ns after "
                                    f"{len(e.stamps)} frames, {(end - int(e.stamps[-1])) / 1e9:.2f} s before the "
                                    "others; later frame sets have a gap there")
            if int(e.stamps[0]) > start + slack:
                seq.warnings.append(f"{e.topic}: camera {e.camera} starts {(int(e.stamps[0]) - start) / 1e9:.2f} s "
                                    "after the others; earlier frame sets have a gap there")
    for line in seq.warnings:
        log.warning("%s: %s", seq.name, line)


def index_bag(path: Path, rig: Rig | None = None, topics: Mapping[str, str] | None = None,
              odometry: str | None = None) -> BagSequence:
    """Read ``path`` once: resolve the cameras, index their header stamps, build or check the rig.

    ``odometry`` names the ``nav_msgs/Odometry`` topic (checked here; read when asked for); None finds it."""
    path = Path(path)
    with reading(path) as reader:
        ros2 = bool(reader.is2)
        kinds = {name: info.msgtype for name, info in reader.topics.items()}
        if not kinds:
            raise SourceError(f"bag {path} is empty (no topics); record the camera topics first")
        mapping = resolve_topics(path, kinds, rig, topics)
        if odometry is not None:
            odometry_topic(path, kinds, odometry)
        image_topics = {t: cam for cam, t in mapping.items()}
        info_topics = {info_topic_for(t): cam for t, cam in image_topics.items()}
        info_topics = {t: c for t, c in info_topics.items() if kinds.get(t) == CAMERA_INFO_TYPE}
        scan = _index_pass(reader, image_topics, info_topics, ros2)
    index = {
        cam: _summarise(cam, topic, kinds[topic], scan.stamps[topic], scan.log_times[topic],
                        scan.receive_time.get(topic, False))
        for cam, topic in mapping.items()
    }
    if not any(len(e.stamps) for e in index.values()):
        raise SourceError(f"bag {path}: the image topics {sorted(image_topics)} hold no messages")
    info_by_cam = {cam: scan.infos.get(t) for t, cam in info_topics.items()}
    cameras: list[Camera] = []
    for cam, topic in mapping.items():
        rate = _rate(index[cam].stamps)
        info = info_by_cam.get(cam)
        made = camera_from_info(cam, info, topic, rate) if info is not None else None
        if rig is not None:
            given = rig.camera(cam)
            if made is not None and (made.width, made.height) != (given.width, given.height):
                log.warning("%s: CameraInfo says %dx%d but the rig says %dx%d for %s; using the rig",
                            topic, made.width, made.height, given.width, given.height, cam)
            continue
        if made is None:
            made = _camera_from_first_frame(cam, topic, scan.samples.get(topic, []), kinds[topic], ros2, rate, path)
        cameras.append(made)
    if rig is None:
        log.warning("%s: rig built from the bag (CameraInfo has no extrinsics: T_body_cam is identity); "
                    "pass --rig rig.yaml or a Kalibr camchain for SLAM and ground-truth work", path.name)
        rig = Rig(cameras=tuple(cameras), name=path.stem)
    seq = BagSequence(path, rig, index, ros2, odometry)
    for cam, topic in mapping.items():  # an unknown encoding shows up at open, not only at the first load()
        raw = scan.first_raw.get(topic)
        if raw is not None:
            try:
                decode_message(raw, kinds[topic], ros2, f"{topic} (first message)")
            except ImageDecodeError as err:
                seq.warnings.append(f"camera {cam}: {err}")
    _check_streams(seq)
    return seq


def _rate(stamps: NDArray[np.int64]) -> float | None:
    return float(1e9 / np.median(np.diff(stamps))) if len(stamps) > 1 else None


def _camera_from_first_frame(
    cam: str, topic: str, samples: list[bytes], msgtype: str, ros2: bool, rate: float | None, path: Path
) -> Camera:
    """A guessed camera sized like the first decodable of the topic's first messages (bad ones are counted)."""
    if not samples:
        raise SourceError(f"bag {path}: topic {topic} has no messages and no CameraInfo, so camera {cam} has "
                          "no size; pass a rig (--rig) or leave the topic out (--topics)")
    errors: list[ImageDecodeError] = []
    img = None
    for i, raw in enumerate(samples):
        try:
            img = decode_message(raw, msgtype, ros2, f"{path}:{topic} (message {i})")
            break
        except ImageDecodeError as err:
            errors.append(err)
    if img is None:
        raise SourceError(f"bag {path}: none of the first {len(samples)} messages of {topic} decodes and there is "
                          f"no CameraInfo, so camera {cam} has no size ({errors[0]}); pass a rig (--rig)"
                          ) from errors[0]
    if errors:
        log.warning("%s: %d undecodable message(s) before the first good one; camera %s takes its size %dx%d from "
                    "message %d (the bad ones are gaps)", topic, len(errors), cam, img.shape[1], img.shape[0],
                    len(errors))
    log.warning("%s: no CameraInfo; %s intrinsics are guessed (fx = fy = 0.8 * width); pass --rig for real ones",
                topic, cam)
    return guessed_camera(cam, img.shape[1], img.shape[0], topic, rate)


__all__ = ["BagSequence", "CameraIndex", "index_bag"]
