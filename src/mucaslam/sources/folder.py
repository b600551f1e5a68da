"""The folder layout: ``<root>/<sequence>/<camera>/<timestamp_ns>.png|jpg`` plus ``<root>/rig.yaml``.

This is what the paper converted its bags into, what ``mucaslam convert`` and ``mucaslam synth`` write,
and what every later stage reads. Ground truth, when present, is
``<root>/<sequence>/groundtruth_<camera|body>.txt`` in TUM format; wheel odometry, when present, is
``<root>/<sequence>/odometry.txt`` (TUM, ``T_odom_body``).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SourceError
from mucaslam.core.odometry import Odometry, read_odometry_file
from mucaslam.core.rig import load_rig, save_rig
from mucaslam.core.sequence import Dataset, Sequence, check_increasing
from mucaslam.core.stamps import regular_file
from mucaslam.core.types import Camera, FrameRef, Image, Rig
from mucaslam.sources.images import IMAGE_SUFFIXES, read_image, write_png

log = logging.getLogger(__name__)

RIG_FILE = "rig.yaml"
ODOMETRY_FILE = "odometry.txt"


def _stamp_of(path: Path) -> int | None:
    """The timestamp a frame's name gives (``None``: not a ``<timestamp_ns>`` name); negative stamps are refused."""
    try:
        stamp = int(path.stem)
    except ValueError:
        return None
    if stamp < 0:
        raise SourceError(f"{path}: a frame's timestamp must be >= 0 ns, not {stamp}; rename or delete the file")
    return stamp


class FolderSequence(Sequence):
    """One sequence folder; image listings are read once and cached, images on demand."""

    def __init__(self, root: Path, rig: Rig) -> None:
        self.root = Path(root)
        self.name = self.root.name
        self.rig = rig
        self._sizes: dict[str, tuple[int, int, str]] = {}  # camera -> (width, height, file) of its first frame
        self._size_warned: set[str] = set()

    @functools.cache  # noqa: B019 - one listing per sequence object is the point
    def _listing(self, camera: str) -> tuple[NDArray[np.int64], tuple[Path, ...]]:
        cam_dir = self.root / camera
        if not cam_dir.is_dir():
            log.warning("sequence %s has no folder for camera %s: every frame set has a gap there", self.name, camera)
            return np.zeros(0, dtype=np.int64), ()
        files = []
        skipped = []
        special = []
        for p in cam_dir.iterdir():
            if p.suffix.lower() not in IMAGE_SUFFIXES or p.name.startswith("."):
                continue
            t = _stamp_of(p)
            if t is None:
                skipped.append(p.name)
                continue
            if not regular_file(p):  # a FIFO or device would block its reader forever
                special.append(p.name)
                continue
            files.append((t, p))
        if skipped:
            log.warning(
                "%s: %d image(s) not named <timestamp_ns>.<ext> were ignored, e.g. %s",
                cam_dir, len(skipped), skipped[0],
            )
        if special:
            log.warning("%s: %d entr(y/ies) named like frames are not regular files (FIFO, socket, device) and were "
                        "skipped: %s", cam_dir, len(special), ", ".join(sorted(special)[:5]))
        files.sort()
        stamps = np.array([t for t, _ in files], dtype=np.int64)
        check_increasing(camera, stamps, str(cam_dir))
        return stamps, tuple(p for _, p in files)

    def timestamps(self, camera: str) -> NDArray[np.int64]:
        return self._listing(camera)[0]

    def path(self, camera: str, index: int) -> Path:
        return self._listing(camera)[1][index]

    def frame(self, camera: str, index: int) -> FrameRef:
        stamps, paths = self._listing(camera)
        p = paths[index]
        return FrameRef(camera, int(stamps[index]), index, str(p), functools.partial(self._load, camera, p))

    def _load(self, camera: str, path: Path) -> Image:
        """Read one frame; warn once per camera when its size differs from the rig or from its first frame."""
        img = read_image(path)
        h, w = img.shape[:2]
        first = self._sizes.setdefault(camera, (w, h, str(path)))
        if camera in self._size_warned:
            return img
        cam = self.rig.camera(camera) if camera in self.rig.names else None
        if cam is not None and (cam.width, cam.height) != (w, h):
            self._size_warned.add(camera)
            log.warning("%s: camera %s frame %s is %dx%d but the rig says %dx%d; scores and labels of this camera "
                        "are computed at the frame's own size", self.name, camera, path, w, h, cam.width, cam.height)
        elif first[:2] != (w, h):
            self._size_warned.add(camera)
            log.warning("%s: camera %s changes frame size: %dx%d in %s, then %dx%d in %s", self.name, camera,
                        first[0], first[1], first[2], w, h, path)
        return img

    def frames(self, camera: str) -> Iterator[FrameRef]:
        for i in range(len(self._listing(camera)[1])):
            yield self.frame(camera, i)

    def input_folders(self) -> tuple[Path, ...]:
        return tuple(self.root / cam for cam in self.rig.names)

    def side_files(self) -> tuple[Path, ...]:
        return tuple(sorted(p for p in self.root.glob("groundtruth_*.txt") if p.is_file())) + tuple(
            p for p in (self.root / ODOMETRY_FILE,) if p.is_file())

    def own_odometry(self) -> Odometry | None:
        """``<sequence>/odometry.txt`` (TUM ``T_odom_body``) when present."""
        path = self.root / ODOMETRY_FILE
        return read_odometry_file(path) if path.is_file() else None

    def groundtruth_path(self, frame: str = "body") -> Path | None:
        p = self.root / f"groundtruth_{frame}.txt"
        return p if p.exists() else None


def _is_sequence_dir(path: Path, cameras: tuple[str, ...] | None) -> bool:
    if not path.is_dir():
        return False
    subdirs = [d for d in path.iterdir() if d.is_dir()]
    if cameras is not None:
        return any(d.name in cameras for d in subdirs)
    return any(any(f.suffix.lower() in IMAGE_SUFFIXES for f in d.iterdir()) for d in subdirs)


def rig_from_images(root: Path, sequences: list[Path]) -> Rig:
    """A rig guessed from the images (no calibration): camera names from folders, size from a frame."""
    names = sorted({d.name for s in sequences for d in s.iterdir() if d.is_dir()})
    cams = []
    for name in names:
        candidates = (f for s in sequences for f in sorted((s / name).glob("*"))
                      if f.suffix.lower() in IMAGE_SUFFIXES and regular_file(f))
        sample = next(candidates, None)
        if sample is None:
            continue
        h, w = read_image(sample).shape[:2]
        f = 0.8 * w
        cams.append(Camera(name=name, width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, guessed=True))
    if not cams:
        raise SourceError(f"{root}: no camera folders with images found")
    log.warning(
        "%s has no %s: camera intrinsics are guessed (fx = fy = 0.8 * width) and extrinsics are identity; "
        "write one (mucaslam convert --rig, or a Kalibr camchain) for SLAM and ground-truth work", root, RIG_FILE,
    )
    return Rig(cameras=tuple(cams), name=root.name)


def _warn_unlisted_cameras(rig: Rig, seq_dirs: list[Path]) -> None:
    """Name the camera folders with images that the rig does not list (they are not read)."""
    listed = set(rig.names)
    unlisted = sorted({d.name for s in seq_dirs for d in s.iterdir()
                       if d.is_dir() and d.name not in listed and _has_images(d)})
    if unlisted:
        log.warning("the rig lists cameras %s; the camera folder(s) %s hold images but are not in the rig and are "
                    "ignored (add them to rig.yaml to use them)", list(rig.names), unlisted)


def _has_images(folder: Path) -> bool:
    return any(f.suffix.lower() in IMAGE_SUFFIXES for f in folder.iterdir())


def open_folder(root: Path, rig: Rig | None = None) -> Dataset:
    """Open a folder dataset; ``root`` may also be a single sequence folder."""
    root = Path(root)
    if not root.is_dir():
        raise SourceError(f"{root} is not a folder; expected <root>/<sequence>/<camera>/<timestamp_ns>.png")
    if rig is None:
        for candidate in (root / RIG_FILE, root.parent / RIG_FILE):
            if candidate.exists():
                rig = load_rig(candidate)
                break
    cams = rig.names if rig is not None else None
    if _is_sequence_dir(root, cams) and not any(_is_sequence_dir(d, cams) for d in root.iterdir() if d.is_dir()):
        seq_dirs = [root]
    else:
        seq_dirs = sorted(d for d in root.iterdir() if _is_sequence_dir(d, cams))
    if not seq_dirs:
        raise SourceError(
            f"{root}: no sequences found; expected <root>/<sequence>/<camera>/<timestamp_ns>.png"
            + (f" with camera folders {list(cams)} from rig.yaml" if cams else "")
        )
    if rig is None:
        rig = rig_from_images(root, seq_dirs)
    else:
        _warn_unlisted_cameras(rig, seq_dirs)
    seqs = {d.name: FolderSequence(d, rig) for d in seq_dirs}
    return Dataset(rig=rig, sequences=seqs, root=root)


class FolderWriter:
    """Writes frames into the folder layout; existing files are kept, so a rerun resumes."""

    def __init__(self, root: Path, rig: Rig) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        save_rig(rig, self.root / RIG_FILE)

    def frame_path(self, sequence: str, camera: str, timestamp_ns: int, suffix: str = ".png") -> Path:
        return self.root / sequence / camera / f"{int(timestamp_ns)}{suffix}"

    def exists(self, sequence: str, camera: str, timestamp_ns: int) -> bool:
        return self.frame_path(sequence, camera, timestamp_ns).exists()

    def write(self, sequence: str, camera: str, timestamp_ns: int, image: Image) -> Path:
        path = self.frame_path(sequence, camera, timestamp_ns)
        write_png(path, image)
        return path
