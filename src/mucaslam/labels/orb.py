"""Training labels: how many ORB features of a frame survive matching to the next frame of its camera.

The paper's definition: ORB keypoints and descriptors of frame ``t`` are matched (Hamming, ratio test or
cross-check) with those of frame ``t + 1`` of the *same* camera; the matches a fundamental-matrix RANSAC
keeps are the frame's "good" features. ``n_good`` is the label; ``threshold`` (paper: 350) splits
good from bad frames downstream.

Defined cases (every frame gets a row, see :mod:`mucaslam.labels.table`):

* last frame of a camera, or a frame whose successor is more than ``max_gap_periods`` median frame
  periods later (dropped frames): no successor, ``n_matches = n_good = NO_LABEL (-1)``;
* a frame (or its successor) with zero keypoints: ``n_matches = n_good = 0`` (a real, bad label);
* fewer than 8 matches: no fundamental matrix can be fitted, ``n_good = 0``;
* an unreadable image: all three counts ``NO_LABEL`` (and its predecessor has no successor).

RANSAC is reseeded (``cv2.setRNGSeed(seed)``) before every pair, so counts do not depend on chunking,
worker count or scheduler. :func:`run` labels a whole dataset in parallel and resumably
(:mod:`mucaslam.labels.stage`).
"""

from __future__ import annotations

import enum
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import build, opt, to_jsonable
from mucaslam.core.errors import ConfigError
from mucaslam.core.threads import available_cores
from mucaslam.core.types import Image
from mucaslam.labels.table import read_config_json
from mucaslam.sources.images import to_gray

if TYPE_CHECKING:
    pass

log = logging.getLogger(__name__)

MIN_MATCHES_FOR_F = 8
"""The 8-point algorithm inside RANSAC needs at least this many matches."""


class Extractor(enum.Enum):
    OPENCV = "opencv"  # cv2.ORB: globally strongest Harris-ranked FAST corners
    ORBSLAM = "orbslam"  # ORB-SLAM's grid + quadtree spread (mucaslam.labels.orbslam_extractor)


class Matcher(enum.Enum):
    RATIO = "ratio"  # nearest neighbour whose distance is < ratio x the second nearest
    CROSSCHECK = "crosscheck"  # mutual nearest neighbours


# Fields that change how a run goes but not a single count: they may differ when resuming.
RUNTIME_FIELDS = frozenset({"workers", "scheduler", "progress", "threshold"})


@dataclass(frozen=True)
class LabelConfig:
    """How frames are labelled. Defaults follow ORB-SLAM2's ORB settings and the paper."""

    n_features: int = opt(1000, "ORB features per frame (ORB-SLAM2: 1000)")
    scale_factor: float = opt(1.2, "pyramid scale between levels")
    n_levels: int = opt(8, "pyramid levels")
    ini_th_fast: int = opt(20, "FAST threshold (both extractors)")
    min_th_fast: int = opt(7, "FAST fallback threshold in cells with no corner (orbslam extractor only)")
    extractor: Extractor = opt(Extractor.OPENCV, "keypoint selection: opencv (cv2.ORB) or orbslam (grid + quadtree)")
    matcher: Matcher = opt(Matcher.RATIO, "descriptor matching: ratio test or cross-check")
    ratio: float = opt(0.8, "ratio-test bound: best < ratio x second best (Lowe's 0.8; ORB-SLAM uses 0.6-0.9)")
    max_hamming: int = opt(100, "reject matches with a larger Hamming distance (ORB-SLAM's TH_HIGH = 100)")
    ransac_px: float = opt(
        2.0, "RANSAC inlier bound: distance to the epipolar line, px (ORB-SLAM: sqrt(3.84) x 1 px = 1.96)"
    )
    ransac_confidence: float = opt(0.99, "RANSAC confidence")
    ransac_iters: int = opt(1000, "RANSAC iteration cap")
    seed: int = opt(0, "RANSAC seed, set before every pair so counts are reproducible")
    max_gap_periods: float = opt(
        1.5, "a successor more than this many median frame periods later counts as none (a dropped frame)"
    )
    threshold: int = opt(350, "n_good at or above which a frame is good (paper: 350); only stored")
    chunk_frames: int = opt(100, "frames per work unit (one camera, contiguous); also the resume granularity")
    workers: int | None = opt(None, "worker processes (default: every core); 1 runs in this process")
    scheduler: str | None = opt(None, "Dask scheduler address tcp://HOST:PORT (needs mucaslam[dask])")
    progress: bool = opt(True, "show a progress bar")

    def __post_init__(self) -> None:
        checks = [
            (self.n_features >= 0, "n_features", "0 or more"),
            (self.scale_factor > 1.0, "scale_factor", "above 1"),
            (self.n_levels >= 1, "n_levels", "1 or more"),
            (0 < self.min_th_fast <= self.ini_th_fast, "min_th_fast", "in 1..ini_th_fast"),
            (0.0 < self.ratio <= 1.0, "ratio", "in (0, 1]"),
            (0 <= self.max_hamming <= 256, "max_hamming", "in 0..256"),
            (self.ransac_px > 0, "ransac_px", "above 0"),
            (0.0 < self.ransac_confidence < 1.0, "ransac_confidence", "in (0, 1)"),
            (self.ransac_iters >= 1, "ransac_iters", "1 or more"),
            (self.max_gap_periods >= 1.0, "max_gap_periods", "1 or more"),
            (self.chunk_frames >= 1, "chunk_frames", "1 or more"),
            (self.workers is None or self.workers >= 1, "workers", "1 or more"),
        ]
        for ok, name, wanted in checks:
            if not ok:
                raise ConfigError(f"LabelConfig.{name} = {getattr(self, name)!r} must be {wanted}")

    def resolved_workers(self) -> int:
        if self.workers is not None:
            return self.workers
        return available_cores()

    def result_json(self) -> dict[str, Any]:
        """The fields that determine the counts (what must match to resume)."""
        data: dict[str, Any] = to_jsonable(self)
        return {k: v for k, v in data.items() if k not in RUNTIME_FIELDS}


@dataclass(frozen=True)
class Features:
    """``points (N, 2)`` float32 pixel coordinates and ``descriptors (N, 32)`` uint8 of one frame."""

    points: NDArray[np.float32]
    descriptors: NDArray[np.uint8]

    def __len__(self) -> int:
        return len(self.points)


_local = threading.local()
# ORB's pyramid shrinks a frame by scale_factor per level and OpenCV asserts on a 0-pixel level; its
# 31-pixel patches find nothing in a frame this small anyway. Smaller frames have no features (and get
# no label: labels/chunks.py counts them).
MIN_FRAME_SIDE = 16


def _detector(config: LabelConfig) -> Any:
    """One extractor per thread and config (OpenCV objects are not shared across threads)."""
    cache: dict[LabelConfig, Any] = getattr(_local, "detectors", None) or {}
    _local.detectors = cache
    key = config
    if key not in cache:
        if config.extractor is Extractor.ORBSLAM:
            from mucaslam.labels.orbslam_extractor import OrbSlamExtractor

            cache[key] = OrbSlamExtractor(
                config.n_features, config.scale_factor, config.n_levels, config.ini_th_fast, config.min_th_fast
            )
        else:
            cache[key] = cv2.ORB.create(
                max(config.n_features, 1), config.scale_factor, config.n_levels, 31, 0, 2,
                cv2.ORB_HARRIS_SCORE, 31, config.ini_th_fast,
            )
    return cache[key]


def extract(image: Image, config: LabelConfig) -> Features:
    """ORB features of one ``(H, W)`` grey or ``(H, W, 3)`` BGR uint8 image (possibly none)."""
    gray = to_gray(image)
    empty = Features(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8))
    if config.n_features == 0 or min(gray.shape[:2], default=0) < MIN_FRAME_SIDE:
        return empty
    det = _detector(config)
    if config.extractor is Extractor.ORBSLAM:
        points, desc = det.detect_and_compute(gray)
        return Features(points, desc) if len(points) else empty
    kps, desc = det.detectAndCompute(gray, None)
    if desc is None or not kps:
        return empty
    points = np.asarray(cv2.KeyPoint.convert(kps), dtype=np.float32).reshape(-1, 2)
    return Features(points, np.asarray(desc, dtype=np.uint8))


def match(f0: Features, f1: Features, config: LabelConfig) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices ``(i0 (M,), i1 (M,))`` of matched features, ``M`` possibly 0."""
    none = (np.zeros(0, np.intp), np.zeros(0, np.intp))
    if len(f0) == 0 or len(f1) == 0:
        return none
    if config.matcher is Matcher.CROSSCHECK:
        pairs = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(f0.descriptors, f1.descriptors)
        kept = [(m.queryIdx, m.trainIdx) for m in pairs if m.distance <= config.max_hamming]
    else:
        knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(f0.descriptors, f1.descriptors, k=2)
        kept = []
        for cand in knn:
            if not cand or cand[0].distance > config.max_hamming:
                continue
            # A lone candidate (the next frame has one feature) has no rival, so the ratio test passes.
            if len(cand) == 1 or cand[0].distance < config.ratio * cand[1].distance:
                kept.append((cand[0].queryIdx, cand[0].trainIdx))
    if not kept:
        return none
    arr = np.asarray(kept, dtype=np.intp)
    return arr[:, 0], arr[:, 1]


def ransac_inliers(p0: NDArray[np.float32], p1: NDArray[np.float32], config: LabelConfig) -> int:
    """How many of the ``(M, 2)`` correspondences a seeded fundamental-matrix RANSAC keeps."""
    if len(p0) < MIN_MATCHES_FOR_F:
        return 0
    cv2.setRNGSeed(config.seed)
    try:
        F, mask = cv2.findFundamentalMat(
            p0, p1, cv2.FM_RANSAC, config.ransac_px, config.ransac_confidence, config.ransac_iters
        )
    except cv2.error as err:  # degenerate point sets (all collinear, ...) mean no consistent motion
        log.debug("findFundamentalMat failed on %d matches: %s", len(p0), err)
        return 0
    if F is None or mask is None:
        return 0
    return int(np.count_nonzero(mask))


def count_pair(f0: Features, f1: Features, config: LabelConfig) -> tuple[int, int]:
    """``(n_matches, n_good)`` of frame features ``f0`` against its successor's ``f1``."""
    if len(f0) == 0 or len(f1) == 0:
        return 0, 0
    i0, i1 = match(f0, f1, config)
    if len(i0) < MIN_MATCHES_FOR_F:
        return len(i0), 0
    return len(i0), ransac_inliers(f0.points[i0], f1.points[i1], config)


def count_good(img0: Image, img1: Image, config: LabelConfig | None = None) -> tuple[int, int, int]:
    """``(n_keypoints, n_matches, n_good)`` of frame ``img0`` against the next frame ``img1``."""
    config = config or LabelConfig()
    f0 = extract(img0, config)
    if len(f0) == 0:
        return 0, 0, 0
    n_matches, n_good = count_pair(f0, extract(img1, config), config)
    return len(f0), n_matches, n_good


def labels_config(path: Path) -> LabelConfig:
    """The :class:`LabelConfig` a labels file was made with."""
    return build(LabelConfig, read_config_json(path))
