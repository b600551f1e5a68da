"""Per-camera history of a temporal selector: one :class:`~mucaslam.nets.temporal.CameraHistory` per camera.

:class:`mucaslam.select.selector.Selector` owns one :class:`Histories` and fills the temporal columns of
each scored frame from it, so ``mucaslam select``, the bench and the ROS 1 / ROS 2 nodes (which all call
``Selector.choose``) keep history the same way. A frame scored without its camera's previous frame (first
frame, dropped frame, a gap past ``max_gap`` periods, a restart, a size change, or a camera absent from
the previous frame set) gets the single-frame fallback row and is counted in :attr:`Histories.counts`.
A camera whose frame period lies outside what the model was trained at (the sidecar's
``input.temporal.frame_period_s``, with a factor-2 margin) is warned about once.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.types import Image
from mucaslam.nets.temporal import CameraHistory, Fallback, TemporalConfig, Thumb

log = logging.getLogger(__name__)

ABSENT = "absent"  # the camera had no usable frame in the previous frame set: it comes back without history
RATE_MARGIN = 2.0  # a frame period within [min / 2, 2 max] of the trained ones is not warned about


class Histories:
    """The temporal state of every camera of one stream; :meth:`reset` starts a new stream."""

    def __init__(self, cfg: TemporalConfig, trained_period_s: Mapping[str, Any] | None = None,
                 origin: str = "model") -> None:
        self.cfg = cfg
        self.origin = origin
        self.trained = dict(trained_period_s or {})
        self.cameras: dict[str, CameraHistory] = {}
        self.absent: set[str] = set()
        self.warned: set[str] = set()
        self.counts: dict[str, int] = {"with_history": 0, **{f.value: 0 for f in Fallback}, ABSENT: 0}

    def reset(self) -> None:
        self.cameras.clear()
        self.absent.clear()

    def fallbacks(self) -> int:
        """Frames scored on the single-frame cue alone."""
        return sum(v for k, v in self.counts.items() if k != "with_history")

    def rows(self, images: Mapping[str, Image], stamps: Mapping[str, int | None],
             indices: Mapping[str, int | None], cameras: tuple[str, ...],
             thumbs: Mapping[str, Thumb] | None = None) -> dict[str, NDArray[np.float32]]:
        """The temporal row of every present camera; the cameras of ``cameras`` not in ``images`` are absent.
        ``thumbs``: thumbnails the caller made already (from the measurement pyramid), by camera."""
        out: dict[str, NDArray[np.float32]] = {}
        for cam, image in images.items():
            history = self.cameras.setdefault(cam, CameraHistory(self.cfg))
            row, reason = history.update(image, stamps.get(cam), indices.get(cam), (thumbs or {}).get(cam))
            if reason is None and cam in self.absent:  # its previous frame is older than the last set: not used
                row[:] = 0.0
                self.counts[ABSENT] += 1
            elif reason is None:
                self.counts["with_history"] += 1
            else:
                self.counts[reason.value] += 1
            self.absent.discard(cam)
            out[cam] = row
            self._check_rate(cam, history)
        self.absent.update(c for c in cameras if c not in images and c in self.cameras)
        return out

    def _check_rate(self, cam: str, history: CameraHistory) -> None:
        period_ns = history.period_ns()
        lo, hi = self.trained.get("min"), self.trained.get("max")
        if period_ns is None or cam in self.warned or lo is None or hi is None or history.periods_seen() < 5:
            return
        period = period_ns / 1e9
        if not float(lo) / RATE_MARGIN <= period <= float(hi) * RATE_MARGIN:
            self.warned.add(cam)
            log.warning("%s: camera %s runs at %.3g Hz, outside the %.3g-%.3g Hz the temporal model was trained "
                        "at; its motion measurements may mislead it", self.origin, cam, 1.0 / period,
                        1.0 / float(hi), 1.0 / float(lo))
