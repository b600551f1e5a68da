"""Why a SLAM stream never initialised, judged from what it was fed, without ORB-SLAM3's internals.

ORB-SLAM3 (in pyorbslam3's build) prints nothing about a failed monocular initialisation, so a run that never
tracks is explained from its inputs: how many frames (and seconds) the stream's SLAM was fed, how much texture
those frames hold (of the keypoints ORB-SLAM3's extractor picks with the run's ``--n-features``, ``--ini-th-fast``
and ``--min-th-fast``, :class:`mucaslam.labels.orbslam_extractor.OrbSlamExtractor`, those with a FAST score of
at least ``--ini-th-fast``, on a sample of them: the ``--min-th-fast`` fallback fills blank walls with noise
corners that never match), how far the fed cameras moved (from the wheel odometry or the ground truth, when
there is either) and whether the intrinsics were guessed. The thresholds are what a monocular ORB-SLAM3
initialisation needs at the least: its initialiser starts only on frames with more than 100 keypoints, and the
triangulation needs translation (a turn on the spot gives no parallax).
"""

from __future__ import annotations

import enum
import itertools
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SourceError
from mucaslam.core.odometry import Odometry
from mucaslam.core.poses import rotation_angle
from mucaslam.core.types import Image
from mucaslam.slam.evaluation import StreamRow
from mucaslam.slam.worker import CRASHED, NOT_FED

log = logging.getLogger(__name__)

MIN_FRAMES = 20  # fed frames a monocular initialisation takes at the least (~1 s at 20 Hz)
MIN_SECONDS = 1.0  # and the time they span
MIN_KEYPOINTS = 100  # ORB-SLAM3's monocular initialiser starts only on frames with more keypoints than this
MIN_PATH_M = 0.1  # camera translation below which there is too little parallax to triangulate a map
SAMPLES = 12  # fed frames whose keypoints are counted (evenly spaced)


class InitReason(enum.Enum):
    """Why a stream's SLAM never initialised (several may hold)."""

    TOO_SHORT = "too-short"
    TOO_LITTLE_TEXTURE = "too-little-texture"
    TOO_LITTLE_MOTION = "too-little-motion"
    GUESSED_INTRINSICS = "guessed-intrinsics"
    UNEXPLAINED = "unexplained"


@dataclass(frozen=True)
class Initialisation:
    """What a stream's SLAM was fed and, when it never tracked, why (the ``initialisation`` block of a summary)."""

    initialised: bool  # some row tracked
    fed_frames: int  # rows whose camera was fed to the SLAM (not NOT_FED, not CRASHED)
    fed_seconds: float  # time from the first fed frame to the last
    median_keypoints: int | None  # strong ORB-SLAM3 keypoints per sampled fed frame; None: none fed
    camera_path_m: float | None  # path of the fed cameras; None without odometry or ground truth
    camera_turn_deg: float | None  # their summed rotation; None without odometry or ground truth
    reasons: tuple[InitReason, ...]  # why it never tracked; empty when it did

    def describe(self) -> str:
        """One line for the log: what the stream was fed and each reason it did not initialise."""
        fed = f"{self.fed_frames} fed frames ({self.fed_seconds:.1f} s)"
        if self.initialised:
            return f"initialised ({fed})"
        why = []
        for reason in self.reasons:
            if reason is InitReason.TOO_SHORT:
                why.append(f"too short (a monocular map needs >= {MIN_FRAMES} frames and {MIN_SECONDS:.0f} s "
                           "of motion)")
            elif reason is InitReason.TOO_LITTLE_TEXTURE:
                why.append(f"too little texture (median {self.median_keypoints} strong ORB keypoints per frame, at "
                           f"most {MIN_KEYPOINTS}: blank, dark or blurred views)")
            elif reason is InitReason.TOO_LITTLE_MOTION:
                why.append(f"too little motion (the camera moved {self.camera_path_m:.2f} m and turned "
                           f"{self.camera_turn_deg:.0f} deg: a monocular map needs translation, a turn on the "
                           "spot gives no parallax)")
            elif reason is InitReason.GUESSED_INTRINSICS:
                why.append("guessed intrinsics (fx = 0.8 * width: pass the rig's calibration)")
            else:
                motion = ("no odometry or ground truth to judge the motion" if self.camera_path_m is None
                          else f"it moved {self.camera_path_m:.2f} m")
                why.append(f"no clear cause (median {self.median_keypoints} strong ORB keypoints per frame, {motion}): "
                           "ORB-SLAM3 found no two frames with enough matched points at enough parallax (far, "
                           "repetitive or fast-moving views?)")
        return f"never initialised in {fed}: " + "; ".join(why)


@dataclass(frozen=True)
class ExtractorOptions:
    """The ORB extractor settings of the run (ORB-SLAM3's ``ORBextractor.*``)."""

    n_features: int = 1000  # ORBextractor.nFeatures
    ini_th_fast: int = 20  # ORBextractor.iniThFAST
    min_th_fast: int = 7  # ORBextractor.minThFAST: the fallback in cells without a corner at iniThFAST


def count_keypoints(image: Image, options: ExtractorOptions) -> int:
    """Keypoints ORB-SLAM3's extractor picks in a grey or BGR image with a FAST score >= ``ini_th_fast``."""
    import cv2

    from mucaslam.labels.orbslam_extractor import OrbSlamExtractor

    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    extractor = OrbSlamExtractor(options.n_features, ini_th_fast=options.ini_th_fast,
                                 min_th_fast=options.min_th_fast)
    keypoints = extractor.detect(np.ascontiguousarray(grey, dtype=np.uint8))
    return int(np.sum(keypoints.response >= options.ini_th_fast))


def _camera_motion(rows: Sequence[StreamRow], fed: Sequence[int], body: NDArray[np.float64],
                   T_body_cam: Mapping[str, NDArray[np.float64]]) -> tuple[float, float]:
    """Path (m) and turn (deg) of the fed cameras between consecutive fed frames of the same camera."""
    path, turn = 0.0, 0.0
    for a, b in itertools.pairwise(fed):
        cam = rows[a].result.camera
        if rows[b].result.camera != cam or not (np.isfinite(body[a]).all() and np.isfinite(body[b]).all()):
            continue
        Ta, Tb = body[a] @ T_body_cam[cam], body[b] @ T_body_cam[cam]
        path += float(np.linalg.norm(Tb[:3, 3] - Ta[:3, 3]))
        R = Ta[:3, :3].T @ Tb[:3, :3]
        turn += math.degrees(rotation_angle(R))
    return path, turn


def explain_initialisation(
    rows: Sequence[StreamRow],
    image: Callable[[int], Image | None],
    *,
    guessed: Sequence[str] = (),
    body_poses: NDArray[np.float64] | None = None,
    T_body_cam: Mapping[str, NDArray[np.float64]] | None = None,
    extractor: ExtractorOptions | None = None,
) -> Initialisation:
    """What ``rows`` were fed and why they never tracked; ``image(k)`` loads row ``k``'s fed frame and
    ``body_poses`` holds ``T_world_body`` per row (NaN where unknown)."""
    fed = [k for k, r in enumerate(rows) if r.result.state not in (NOT_FED, CRASHED)]
    stamps = [rows[k].result.timestamp_ns for k in fed]
    seconds = (stamps[-1] - stamps[0]) / 1e9 if len(stamps) > 1 else 0.0
    counts = []
    for k in (fed[int(i)] for i in np.unique(np.linspace(0, len(fed) - 1, min(SAMPLES, len(fed))).astype(int))):
        frame = image(k)
        if frame is not None:
            counts.append(count_keypoints(frame, extractor or ExtractorOptions()))
    median = int(np.median(counts)) if counts else None
    path = turn = None
    if body_poses is not None and T_body_cam is not None and len(fed) > 1:
        path, turn = _camera_motion(rows, fed, body_poses, T_body_cam)
    initialised = any(r.result.tracked for r in rows)
    reasons: list[InitReason] = []
    if not initialised:
        if len(fed) < MIN_FRAMES or seconds < MIN_SECONDS:
            reasons.append(InitReason.TOO_SHORT)
        if median is not None and median <= MIN_KEYPOINTS:  # the initialiser wants more than MIN_KEYPOINTS
            reasons.append(InitReason.TOO_LITTLE_TEXTURE)
        if path is not None and path < MIN_PATH_M:
            reasons.append(InitReason.TOO_LITTLE_MOTION)
        if {rows[k].result.camera for k in fed} & set(guessed):
            reasons.append(InitReason.GUESSED_INTRINSICS)
        if not reasons:
            reasons.append(InitReason.UNEXPLAINED)
    return Initialisation(initialised, len(fed), round(seconds, 3), median,
                          None if path is None else round(path, 3), None if turn is None else round(turn, 1),
                          tuple(reasons))


def body_poses_at(stamps_ns: NDArray[np.int64], odometry: Odometry | None,
                  ground_truth: tuple[NDArray[np.int64], NDArray[np.float64]] | None) -> NDArray[np.float64] | None:
    """``T_world_body`` per stamp to judge the cameras' motion by: the ground truth where there is one, else the
    wheel odometry (NaN where neither has a pose); None with neither."""
    if ground_truth is not None:
        from mucaslam.slam.evaluation import ground_truth_at

        poses, ok = ground_truth_at(ground_truth[0], ground_truth[1], stamps_ns)
        poses = np.array(poses, dtype=np.float64)
        poses[~ok] = np.nan
        return poses
    if odometry is not None:
        try:
            return np.asarray(odometry.at(stamps_ns), dtype=np.float64)
        except SourceError:  # the fusion step reports odometry that does not cover the frame sets
            return None
    return None
