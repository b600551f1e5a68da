"""The records every stage passes around: cameras, rigs, frames, frame sets, sequences, labels, choices.

Images are numpy arrays: ``(H, W)`` uint8 for grey, ``(H, W, 3)`` uint8 BGR for colour (OpenCV order).
Timestamps are integer nanoseconds (``timestamp_ns``) everywhere inside mucaslam; seconds only appear in
TUM files. Poses are 4x4 homogeneous matrices ``T_a_b`` that map points from frame ``b`` into frame ``a``.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]
"""``(H, W)`` grey or ``(H, W, 3)`` BGR, uint8."""

IDENTITY_4X4: tuple[float, ...] = tuple(float(v) for v in np.eye(4).ravel())


class DistortionModel(enum.Enum):
    """Lens distortion models mucaslam reads and writes (Kalibr / ORB-SLAM3 names)."""

    NONE = "none"
    RADTAN = "radtan"  # k1 k2 p1 p2 [k3], OpenCV / plumb bob
    EQUIDISTANT = "equidistant"  # k1 k2 k3 k4, Kannala-Brandt / OpenCV fisheye


@dataclass(frozen=True)
class Camera:
    """One pinhole camera of a rig.

    ``T_body_cam`` is the row-major 4x4 pose of the camera in the body (robot) frame; the camera frame is
    OpenCV's (x right, y down, z forward).
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: DistortionModel = DistortionModel.NONE
    distortion: tuple[float, ...] = ()
    T_body_cam: tuple[float, ...] = IDENTITY_4X4
    rate_hz: float | None = None
    topic: str | None = None
    guessed: bool = False  # intrinsics guessed from the image size (no rig file, no CameraInfo), not calibrated

    @property
    def K(self) -> NDArray[np.float64]:
        """``(3, 3)`` intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def pose(self) -> NDArray[np.float64]:
        """``(4, 4)`` ``T_body_cam`` as an array."""
        return np.asarray(self.T_body_cam, dtype=np.float64).reshape(4, 4)

    @property
    def resolution(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)


@dataclass(frozen=True)
class Rig:
    """An ordered set of cameras rigidly mounted on one body."""

    cameras: tuple[Camera, ...]
    name: str = "rig"

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            from mucaslam.core.errors import RigError

            raise RigError(f"camera names must be unique, got {names}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    def camera(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        from mucaslam.core.errors import RigError

        raise RigError(f"no camera named {name!r} in rig {self.name!r}; cameras are {list(self.names)}")

    def __len__(self) -> int:
        return len(self.cameras)


@dataclass(frozen=True)
class FrameRef:
    """One camera frame, not yet decoded: ``load()`` reads it when needed.

    ``index`` is the position of the frame in its camera's own stream (0-based), which is what "the next
    frame of the same camera" refers to. ``origin`` names where it came from (a path, or ``bag:topic@t``)
    for error messages.
    """

    camera: str
    timestamp_ns: int
    index: int
    origin: str
    loader: Callable[[], Image] = field(repr=False, compare=False)

    def load(self) -> Image:
        return self.loader()


@dataclass(frozen=True)
class FrameSet:
    """One synchronised set: a frame or a gap (``None``) for every camera of the rig, in rig order."""

    index: int
    timestamp_ns: int
    frames: Mapping[str, FrameRef | None]

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.frames)

    @property
    def present(self) -> tuple[str, ...]:
        return tuple(c for c, f in self.frames.items() if f is not None)

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(c for c, f in self.frames.items() if f is None)

    def images(self) -> dict[str, Image | None]:
        """Decode every present frame; gaps stay ``None``."""
        return {c: (f.load() if f is not None else None) for c, f in self.frames.items()}

    @property
    def max_skew_ns(self) -> int:
        stamps = [f.timestamp_ns for f in self.frames.values() if f is not None]
        return (max(stamps) - min(stamps)) if stamps else 0


@dataclass(frozen=True)
class LabelRow:
    """One labelled frame (schema of the labels Parquet file, see docs/formats.md)."""

    sequence: str
    camera: str
    frame: int
    timestamp_ns: int
    n_keypoints: int
    n_matches: int
    n_good: int


@dataclass(frozen=True)
class Score:
    """The selector's verdict on one camera of one frame set; higher ``score`` is better."""

    camera: str
    score: float
    probability: float | None = None


@dataclass(frozen=True)
class Choice:
    """What a policy picked for one frame set: cameras in order of preference, plus all scores."""

    index: int
    timestamp_ns: int
    chosen: tuple[str, ...]
    scores: tuple[Score, ...]

    @property
    def best(self) -> str | None:
        return self.chosen[0] if self.chosen else None
