"""One video file per camera: ``<root>/<cam>.mp4`` (one sequence) or ``<root>/<seq>/<cam>.mp4``.

A frame is stamped with its presentation time in the container (packet PTS read with PyAV, relative to
the stream's first frame), so variable-frame-rate videos and dropped frames keep their timing; without
PyAV, without PTS in the file, or when ``fps`` is given (it overrides the container), frame ``i`` is
stamped ``i / fps``. All cameras of a sequence are assumed to start together: videos carry no clock shared
across cameras. Frames are decoded one at a time while streaming (OpenCV; PyAV when OpenCV cannot open it).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SourceError
from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.core.types import FrameRef, Image, Rig
from mucaslam.sources.bagtopics import guessed_camera

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")


def _videos_in(folder: Path) -> dict[str, Path]:
    files = sorted(f for f in folder.iterdir() if f.is_file() and f.suffix.lower() in VIDEO_SUFFIXES)
    out: dict[str, Path] = {}
    for f in files:
        if f.stem in out:
            raise SourceError(f"{folder}: two videos for camera {f.stem!r} ({out[f.stem].name}, {f.name}); keep one")
        out[f.stem] = f
    return out


def _identity(image: Image) -> Image:
    return image


Probe = tuple[int, float, int, int, NDArray[np.int64] | None]


def _pts_ns(pts: list[int | None], time_base: Any) -> NDArray[np.int64] | None:
    """Presentation times in ns from the first frame, in presentation (= decoded) order; None if any is missing."""
    if not pts or any(p is None for p in pts) or time_base is None:
        return None
    ordered = np.sort(np.asarray(pts, dtype=np.int64))
    if len(np.unique(ordered)) != len(ordered):
        return None  # repeated stamps: the file's clock cannot order its frames
    stamps: NDArray[np.int64] = np.round((ordered - ordered[0]) * float(time_base) * 1e9).astype(np.int64)
    return stamps


def _probe(path: Path) -> Probe:
    """``(frame count, fps, width, height, PTS in ns or None)``; count and PTS from the packets with PyAV."""
    cap = cv2.VideoCapture(str(path))
    if cap.isOpened():
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        cap.release()
    else:
        fps, count, width, height = 0.0, 0, 0, 0
    try:
        import av
    except ImportError:
        if not width:
            raise SourceError(
                f"{path}: OpenCV cannot open this video; install PyAV: pip install 'mucaslam[video]'"
            ) from None
        return count, fps, width, height, None
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            width, height = width or int(stream.width), height or int(stream.height)
            fps = fps or float(stream.average_rate or 0.0)
            # container frame counts are estimates; the packets are exact and cheap (no decoding)
            pts = [p.pts for p in container.demux(stream) if p.size]
            count = len(pts)
            stamps = _pts_ns(pts, stream.time_base)
    except (av.FFmpegError, IndexError) as err:
        raise SourceError(f"{path}: cannot read video ({err})") from err
    return count, fps, width, height, stamps


def _decode_cv2(path: Path) -> Iterator[Image] | None:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        return None

    def frames() -> Iterator[Image]:
        try:
            while True:
                ok, img = cap.read()
                if not ok:
                    return
                yield np.ascontiguousarray(img, dtype=np.uint8)
        finally:
            cap.release()

    return frames()


def _decode_av(path: Path) -> Iterator[Image]:
    av: Any = __import__("av")
    with av.open(str(path)) as container:
        for frame in container.decode(video=0):
            yield np.ascontiguousarray(frame.to_ndarray(format="bgr24"), dtype=np.uint8)


class VideoSequence(Sequence):
    """One sequence of per-camera video files."""

    def __init__(self, name: str, files: Mapping[str, Path], rig: Rig, fps: Mapping[str, float],
                 counts: Mapping[str, int], pts_ns: Mapping[str, NDArray[np.int64]] | None = None) -> None:
        self.name = name
        self.rig = rig
        self.files = dict(files)
        self.fps = dict(fps)
        self.counts = dict(counts)
        self.pts_ns = dict(pts_ns or {})  # cameras whose frames are stamped by the container's clock

    def source_files(self) -> tuple[Path, ...]:
        return tuple(sorted(self.files.values()))

    @functools.cache  # noqa: B019 - one array per camera and sequence
    def timestamps(self, camera: str) -> NDArray[np.int64]:
        if camera not in self.files:
            return np.zeros(0, dtype=np.int64)
        if camera in self.pts_ns:
            return self.pts_ns[camera]
        n, fps = self.counts[camera], self.fps[camera]
        return np.round(np.arange(n) * (1e9 / fps)).astype(np.int64)

    def frames(self, camera: str) -> Iterator[FrameRef]:
        if camera not in self.files:
            return
        path = self.files[camera]
        stamps = self.timestamps(camera)
        decoded = _decode_cv2(path)
        images = decoded if decoded is not None else _decode_av(path)
        i = -1
        for i, img in enumerate(images):
            if i >= len(stamps):
                log.warning("%s: more frames than the %d counted; the extra ones are ignored", path, len(stamps))
                break
            yield FrameRef(camera, int(stamps[i]), i, f"{path}#{i}", functools.partial(_identity, img))
        if i + 1 < len(stamps):
            raise SourceError(f"{path}: decoding stopped at frame {i + 1} of {len(stamps)}; the file is truncated "
                              "or damaged (re-encode it, e.g. ffmpeg -i in.mp4 -c:v libx264 out.mp4)")

    def iter_all_frames(self) -> Iterator[FrameRef]:
        """Every camera's frames in time order, decoding all videos side by side (one frame each at a time)."""
        import heapq

        return heapq.merge(*(self.frames(c) for c in self.rig.names), key=lambda f: (f.timestamp_ns, f.camera))


def _layout(path: Path) -> dict[str, dict[str, Path]]:
    """``sequence -> camera -> file``."""
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise SourceError(f"{path}: not a video ({', '.join(VIDEO_SUFFIXES)})")
        return {path.parent.name or "video": {path.stem: path}}
    if not path.is_dir():
        raise SourceError(f"{path} does not exist")
    here = _videos_in(path)
    if here:
        return {path.name: here}
    seqs = {d.name: _videos_in(d) for d in sorted(path.iterdir()) if d.is_dir()}
    seqs = {name: vids for name, vids in seqs.items() if vids}
    if not seqs:
        raise SourceError(f"{path}: no videos; expected <root>/<cam>.mp4 or <root>/<sequence>/<cam>.mp4")
    return seqs


def open_video(path: Path, rig: Rig | None = None, fps: float | None = None) -> Dataset:
    """Open per-camera videos as a dataset; ``fps`` overrides the containers' frame rates and clocks."""
    path = Path(path)
    if fps is not None and fps <= 0:
        raise SourceError(f"fps must be positive, got {fps}")
    layout = _layout(path)
    names = sorted({cam for vids in layout.values() for cam in vids})
    if rig is not None:
        unknown = [c for c in rig.names if c not in names]
        if unknown:
            raise SourceError(f"{path}: rig cameras {unknown} have no video (videos: {names}); name them <cam>.mp4")
        ignored = [c for c in names if c not in rig.names]
        if ignored:
            log.warning("%s: videos %s are not rig cameras and are left out", path, ignored)
        names = list(rig.names)
    probes = {(s, c): _probe(f) for s, vids in layout.items() for c, f in vids.items() if c in names}
    seqs: dict[str, Sequence] = {}
    sizes: dict[str, tuple[int, int, float]] = {}
    for seq_name, vids in layout.items():
        rates: dict[str, float] = {}
        counts: dict[str, int] = {}
        clocks: dict[str, NDArray[np.int64]] = {}
        for cam in names:
            if cam not in vids:
                log.warning("sequence %s has no video for camera %s: every frame set has a gap there", seq_name, cam)
                continue
            count, container_fps, width, height, stamps = probes[(seq_name, cam)]
            if fps is None and stamps is not None and len(stamps) == count:
                clocks[cam] = stamps
            rate = fps or container_fps
            if not rate or rate <= 0:
                raise SourceError(f"{vids[cam]}: the container has no frame rate; give one with --fps")
            if count == 0:
                log.warning("%s holds no frames", vids[cam])
            rates[cam], counts[cam] = rate, count
            sizes.setdefault(cam, (width, height, rate))
        files = {c: vids[c] for c in names if c in vids}
        seqs[seq_name] = VideoSequence(seq_name, files, rig or Rig(cameras=()), rates, counts, clocks)
    if rig is None:
        log.warning("%s: videos carry no calibration; intrinsics are guessed (fx = fy = 0.8 * width) and "
                    "extrinsics are identity; pass --rig for SLAM work", path)
        rig = Rig(cameras=tuple(guessed_camera(c, *sizes[c][:2], None, sizes[c][2]) for c in names if c in sizes),
                  name=path.stem)
        for seq in seqs.values():
            seq.rig = rig
    return Dataset(rig=rig, sequences=seqs, root=path)


__all__ = ["VIDEO_SUFFIXES", "VideoSequence", "open_video"]
