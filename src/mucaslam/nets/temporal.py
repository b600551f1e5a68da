"""Temporal measurements: how a camera's frame moved since that camera's previous frame (torch-free).

A frame's label counts the ORB features that match the *next* frame of its camera, so it depends on the
motion between the two, which no single-frame measurement sees. Motion is smooth over a frame period, so
the motion since the *previous* frame predicts it. On an 80x60 grey thumbnail (~0.05 ms a frame):

* ``t_has_prev``: 1 when the previous frame of this camera is usable, else 0 and every other entry 0
  (the model falls back to its single-frame cue, which training teaches it by dropping histories);
* ``t_log_diff``: ``log1p`` mean absolute grey difference to the previous thumbnail;
* ``t_shift``: the phase-correlation shift between them, as a fraction of the thumbnail diagonal;
* ``t_response``: the phase-correlation peak (near 1 for a pure shift, near 0 when nothing matches);
* ``t_overlap``: the share of the image expected to survive to the next frame at that shift;
* ``t_log_residual``: ``log1p`` mean absolute difference left after undoing the shift (rotation,
  parallax, blur, exposure change).

:class:`CameraHistory` keeps one camera's previous thumbnail, stream index and stamp. The previous frame is
not used (a *fallback*, counted by kind) on a camera's first frame, after a dropped frame (its stream
index skipped), after a gap longer than ``max_gap`` times the camera's median frame period (the
labeller's rule for a missing successor), when the stream restarts (index or stamp going back) and when
the frame size changes. Training, ``mucaslam select``, the bench and the live nodes all go through this
class (via :class:`mucaslam.select.selector.Selector`), so a model is fed the same numbers everywhere.
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import build, opt, to_jsonable
from mucaslam.core.errors import ModelError
from mucaslam.core.types import Image
from mucaslam.sources.images import to_gray

log = logging.getLogger(__name__)

TEMPORAL_VERSION = 1
ALL_INPUTS = ("log_diff", "shift", "response", "overlap", "log_residual")
Thumb = NDArray[np.uint8]


class Fallback(enum.Enum):
    """Why a frame was scored without its camera's previous frame."""

    FIRST = "first"  # the camera's first frame (or the first after a reset)
    DROPPED = "dropped"  # the camera's stream index skipped: a frame in between is missing
    GAP = "gap"  # longer than max_gap x the camera's median frame period since its previous frame
    RESTART = "restart"  # the stream index or the stamp went back: a new recording
    SIZE = "size"  # the frame size changed


@dataclass(frozen=True)
class TemporalConfig:
    """How the temporal measurements are taken (the sidecar's ``input.temporal``)."""

    inputs: tuple[str, ...] = opt(ALL_INPUTS, "temporal measurements the model reads (t_has_prev is always first)")
    thumb_width: int = opt(80, "thumbnail width in pixels")
    thumb_height: int = opt(60, "thumbnail height in pixels")
    max_gap: float = opt(1.5, "a previous frame older than this many median frame periods is not used")

    def __post_init__(self) -> None:
        unknown = sorted(set(self.inputs) - set(ALL_INPUTS))
        if unknown or not self.inputs:
            raise ModelError(f"temporal inputs {list(self.inputs)}: choose a non-empty subset of {list(ALL_INPUTS)}")
        if self.thumb_width < 16 or self.thumb_height < 12:
            raise ModelError(f"thumbnail {self.thumb_width}x{self.thumb_height} is too small; use at least 16x12")
        if not self.max_gap > 1.0:
            raise ModelError(f"max_gap {self.max_gap} must be above 1 frame period")


def temporal_names(cfg: TemporalConfig) -> tuple[str, ...]:
    return ("t_has_prev", *(f"t_{name}" for name in ALL_INPUTS if name in cfg.inputs))


def thumbnail(image: Image, cfg: TemporalConfig) -> Thumb:
    """``(thumb_height, thumb_width)`` grey uint8 copy of a frame (any size, grey or BGR)."""
    grey = to_gray(np.asarray(image))
    while grey.shape[1] >= 4 * cfg.thumb_width:  # halvings are cheap; one arbitrary INTER_AREA step is not
        grey = np.asarray(cv2.resize(grey, (grey.shape[1] // 2, grey.shape[0] // 2), interpolation=cv2.INTER_AREA))
    return np.asarray(cv2.resize(grey, (cfg.thumb_width, cfg.thumb_height), interpolation=cv2.INTER_AREA))


def thumbnail_from_level(level: Thumb, shape: tuple[int, ...], cfg: TemporalConfig) -> Thumb | None:
    """:func:`thumbnail` of a frame of ``shape`` from ``level``, a grey copy of it made by INTER_AREA halvings
    alone (the measurement pyramid's middle level), when ``level`` is a step of the thumbnail's own halving
    chain: the same pixels without converting and halving the full frame again (~0.2 ms a 640x480 colour
    frame). None when it is not such a step (then :func:`thumbnail` is the only way)."""
    h, w = int(shape[0]), int(shape[1])
    while w >= 4 * cfg.thumb_width and (h, w) != level.shape:
        h, w = h // 2, w // 2
    if (h, w) != level.shape or (h, w) == (int(shape[0]), int(shape[1])):
        return None
    grey = level
    while grey.shape[1] >= 4 * cfg.thumb_width:
        grey = np.asarray(cv2.resize(grey, (grey.shape[1] // 2, grey.shape[0] // 2), interpolation=cv2.INTER_AREA))
    return np.asarray(cv2.resize(grey, (cfg.thumb_width, cfg.thumb_height), interpolation=cv2.INTER_AREA))


_WINDOWS: dict[tuple[int, int], NDArray[np.float32]] = {}


def _window(shape: tuple[int, int]) -> NDArray[np.float32]:
    if shape not in _WINDOWS:
        _WINDOWS[shape] = np.asarray(cv2.createHanningWindow((shape[1], shape[0]), cv2.CV_32F))
    return _WINDOWS[shape]


PHASE_INPUTS = frozenset(ALL_INPUTS) - {"log_diff"}  # the inputs that need the phase correlation


def motion(prev: Thumb, cur: Thumb, inputs: tuple[str, ...] = ALL_INPUTS) -> dict[str, float]:
    """The temporal measurements ``inputs`` between two thumbnails of one size (see the module docstring).

    Differences and spreads are taken with OpenCV on the uint8 thumbnails (10-40x faster than numpy on
    float copies); only the phase correlation needs float32. It is most of the ~0.3 ms a camera costs, so it
    runs only when an input needs it (``log_diff`` alone costs one ``cv2.norm``)."""
    h, w = prev.shape
    diff = float(cv2.norm(prev, cur, cv2.NORM_L1)) / prev.size
    if PHASE_INPUTS.isdisjoint(inputs):
        return {"log_diff": float(np.log1p(diff))}
    spread = min(float(cv2.meanStdDev(prev)[1][0, 0]), float(cv2.meanStdDev(cur)[1][0, 0]))
    if spread < 1.0:  # a flat thumbnail (a blank wall, a covered lens): no shift to measure
        dx = dy = response = 0.0
    else:
        (dx, dy), response = cv2.phaseCorrelate(prev.astype(np.float32), cur.astype(np.float32), _window((h, w)))
        if not (np.isfinite(dx) and np.isfinite(dy) and np.isfinite(response)):
            dx = dy = response = 0.0
    ix, iy = round(max(-w + 1, min(w - 1, dx))), round(max(-h + 1, min(h - 1, dy)))
    a_part = prev[max(0, -iy):h - max(0, iy), max(0, -ix):w - max(0, ix)]
    b_part = cur[max(0, iy):h - max(0, -iy), max(0, ix):w - max(0, -ix)]
    residual = float(cv2.norm(np.ascontiguousarray(a_part), np.ascontiguousarray(b_part), cv2.NORM_L1)) / \
        a_part.size if a_part.size else diff
    overlap = max(0.0, 1.0 - abs(dx) / w) * max(0.0, 1.0 - abs(dy) / h)
    return {"log_diff": float(np.log1p(diff)), "shift": float(np.hypot(dx, dy) / np.hypot(w, h)),
            "response": float(np.clip(response, 0.0, 1.0)), "overlap": overlap,
            "log_residual": float(np.log1p(residual))}


def temporal_row(prev: Thumb | None, cur: Thumb, cfg: TemporalConfig) -> NDArray[np.float32]:
    """``(T,)`` float32 in :func:`temporal_names` order; ``prev=None`` is the fallback row (all zeros)."""
    row = np.zeros(len(cfg.inputs) + 1, dtype=np.float32)
    if prev is None:
        return row
    values = motion(prev, cur, cfg.inputs)
    row[0] = 1.0
    row[1:] = [values[name] for name in ALL_INPUTS if name in cfg.inputs]
    return row


class CameraHistory:
    """One camera's previous frame: :meth:`update` gives the temporal row of each new frame."""

    def __init__(self, cfg: TemporalConfig, periods: int = 15) -> None:
        self.cfg = cfg
        self._thumb: Thumb | None = None
        self._size: tuple[int, ...] = ()
        self._index: int | None = None
        self._stamp: int | None = None
        self._periods: deque[int] = deque(maxlen=periods)  # recent frame periods, ns

    def period_ns(self) -> float | None:
        """The camera's median frame period so far (None before its second frame)."""
        return float(np.median(self._periods)) if self._periods else None

    def periods_seen(self) -> int:
        """How many frame periods :meth:`period_ns` is the median of."""
        return len(self._periods)

    def check(self, size: tuple[int, ...], timestamp_ns: int | None, index: int | None) -> Fallback | None:
        """Why the previous frame cannot be used for a frame of ``size`` at ``timestamp_ns`` / ``index``."""
        if self._thumb is None:
            return Fallback.FIRST
        if size != self._size:
            return Fallback.SIZE
        if index is not None and self._index is not None and index != self._index + 1:
            return Fallback.RESTART if index <= self._index else Fallback.DROPPED
        if timestamp_ns is not None and self._stamp is not None:
            dt = timestamp_ns - self._stamp
            if dt <= 0:
                return Fallback.RESTART
            period = self.period_ns()
            if period is not None and dt > self.cfg.max_gap * period:
                return Fallback.GAP
        return None

    def update(self, image: Image, timestamp_ns: int | None = None, index: int | None = None,
               thumb: Thumb | None = None) -> tuple[NDArray[np.float32], Fallback | None]:
        """The temporal row of ``image`` (and why it fell back, or None); the frame becomes the previous one.
        ``thumb``: its :func:`thumbnail` when the caller has it already (:func:`thumbnail_from_level`)."""
        thumb = thumbnail(image, self.cfg) if thumb is None else thumb
        size = tuple(np.asarray(image).shape[:2])
        reason = self.check(size, timestamp_ns, index)
        row = temporal_row(None if reason is not None else self._thumb, thumb, self.cfg)
        if timestamp_ns is not None and self._stamp is not None and timestamp_ns > self._stamp \
                and reason is not Fallback.RESTART:
            self._periods.append(timestamp_ns - self._stamp)  # gaps too: a lasting rate change moves the median
        if reason is Fallback.RESTART or reason is Fallback.SIZE:
            self._periods.clear()
        self._thumb, self._size, self._index, self._stamp = thumb, size, index, timestamp_ns
        return row, reason


def temporal_to_jsonable(cfg: TemporalConfig, frame_period_s: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The sidecar's ``input.temporal``: the config, names, version and the frame periods trained at."""
    data: dict[str, Any] = to_jsonable(cfg)
    data.update(version=TEMPORAL_VERSION, names=list(temporal_names(cfg)))
    if frame_period_s:
        data["frame_period_s"] = dict(frame_period_s)
    return data


def temporal_from_jsonable(data: Mapping[str, Any]) -> TemporalConfig:
    """Rebuild the config; refuses another version or names that differ from what this code computes."""
    if int(data.get("version", -1)) != TEMPORAL_VERSION:
        raise ModelError(f"model temporal measurements version {data.get('version')} is not {TEMPORAL_VERSION}; "
                         "retrain it with this mucaslam")
    known = {"inputs", "thumb_width", "thumb_height", "max_gap"}
    try:
        cfg = build(TemporalConfig, {k: v for k, v in data.items() if k in known})
    except (TypeError, ValueError) as err:
        raise ModelError(f"model temporal section {dict(data)} is not valid: {err}") from err
    if "names" in data and tuple(data["names"]) != temporal_names(cfg):
        raise ModelError(f"model temporal names {data['names']} differ from {list(temporal_names(cfg))}; retrain it")
    return cfg
