"""Cheap per-frame measurements a small network turns into a good-feature estimate (torch-free).

ORB's good features are FAST corners, found on an image pyramid, that survive matching with the next
frame. A FAST count on a small grey copy already ranks frames well (Spearman ~0.9 against the true
count on our data) and costs ~0.1 ms; what it misses is *which* corners survive: blur and noise (fine
scale vs coarse scale energy), contrast and exposure (corner strength, clipped pixels), and how the
corners spread over the image. :func:`frame_features` measures those on a 3-level pyramid of one grey
frame, in ~0.3 ms; :class:`mucaslam.feature_model.FeatureNet` (a small MLP, exported to ONNX) maps them
to ``log1p(n_good)``.

``(H0, W0)`` grey or ``(H0, W0, 3)`` BGR uint8 -> ``(F,)`` float32 with ``F = len(feature_names(cfg))``.
The names and the config are stored in the model's sidecar (``"input": {"kind": "features", ...}``), so
a model is never fed features computed another way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.config import build, opt, to_jsonable
from mucaslam.errors import ModelError
from mucaslam.sources.images import to_gray
from mucaslam.types import Image

FEATURES_KIND = "features"
FEATURES_VERSION = 2


@dataclass(frozen=True)
class FeatureConfig:
    """How the per-frame measurements are taken (stored in the model sidecar under ``input``)."""

    width: int = opt(320, "width of the finest pyramid level (half of 640: the cheapest exact resize)")
    fast_threshold: int = opt(20, "FAST threshold, as ORB's (ORB-SLAM's iniThFAST is 20 too)")
    grid: tuple[int, int] = opt((8, 6), "columns, rows of the cells the corner spread is measured on")

    def __post_init__(self) -> None:
        if self.width < 32:
            raise ModelError(f"feature width {self.width} is too small; use at least 32 pixels")
        if not 1 <= self.fast_threshold <= 254:
            raise ModelError(f"fast_threshold {self.fast_threshold} must be in 1..254")
        if min(self.grid) < 1:
            raise ModelError(f"grid {self.grid} needs at least one column and one row")


def feature_names(cfg: FeatureConfig) -> tuple[str, ...]:
    """Names of the ``(F,)`` entries, in order (``cfg`` is there for future variants)."""
    return (
        "log_fast_fine",
        "cells_occupied",
        "log_fast_mid",
        "log_fast_coarse",
        "log_grad_fine",
        "log_grad_mid",
        "log_lap_fine",
        "log_lap_mid",
        "contrast",
    )


def _levels(image: Image, width: int) -> tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.uint8]]:
    """Fine (``width``), middle (``width / 2``) and coarse (``width / 4``) grey levels."""
    grey = to_gray(image)
    h0, w0 = grey.shape
    h = max(4, round(h0 * width / w0))
    # Halving with INTER_AREA is fast; an arbitrary INTER_AREA factor costs ~20x more, so only the last
    # step (if the frame is not width x 2^k) is an arbitrary one, done bilinearly.
    fine: NDArray[np.uint8] = grey
    while fine.shape[1] >= 2 * width:
        fine = np.asarray(cv2.resize(fine, (fine.shape[1] // 2, fine.shape[0] // 2), interpolation=cv2.INTER_AREA))
    if fine.shape[1] != width:
        fine = np.asarray(cv2.resize(fine, (width, h), interpolation=cv2.INTER_LINEAR))
    mid: NDArray[np.uint8] = np.asarray(cv2.resize(fine, (width // 2, h // 2), interpolation=cv2.INTER_AREA))
    coarse: NDArray[np.uint8] = np.asarray(cv2.resize(mid, (width // 4, h // 4), interpolation=cv2.INTER_AREA))
    return fine, mid, coarse


def _grad_energy(img: NDArray[np.uint8]) -> float:
    """Mean squared Sobel gradient (int16 Sobel and cv2.norm: 5x faster than float32 numpy)."""
    gx, gy = cv2.Sobel(img, cv2.CV_16S, 1, 0), cv2.Sobel(img, cv2.CV_16S, 0, 1)
    return float(cv2.norm(gx, cv2.NORM_L2SQR) + cv2.norm(gy, cv2.NORM_L2SQR)) / img.size


def _laplacian(img: NDArray[np.uint8]) -> float:
    """Mean absolute Laplacian: fine-scale energy, which blur removes and noise adds."""
    return float(cv2.norm(cv2.Laplacian(img, cv2.CV_16S), cv2.NORM_L1)) / img.size


def _occupied(keypoints: Sequence[Any], shape: tuple[int, ...], grid: tuple[int, int]) -> float:
    """Fraction of grid cells holding at least one corner (ORB-SLAM spreads its features over a grid)."""
    if not keypoints:
        return 0.0
    convert = cv2.KeyPoint_convert  # type: ignore[attr-defined]
    pts = np.asarray(convert(keypoints), dtype=np.float32).reshape(-1, 2)
    cols, rows = grid
    h, w = shape[:2]
    cx = np.minimum((pts[:, 0] * cols / w).astype(np.int64), cols - 1)
    cy = np.minimum((pts[:, 1] * rows / h).astype(np.int64), rows - 1)
    return float(np.unique(cy * cols + cx).size) / (cols * rows)


def frame_features(image: Image, cfg: FeatureConfig | None = None) -> NDArray[np.float32]:
    """One frame -> ``(F,)`` float32 measurements (see :func:`feature_names`)."""
    cfg = cfg or FeatureConfig()
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size == 0:
        raise ModelError(f"expected a non-empty uint8 grey or BGR image, got {image.dtype} {image.shape}")
    fine, mid, coarse = _levels(image, cfg.width)
    fast = cv2.FastFeatureDetector_create(threshold=cfg.fast_threshold)  # type: ignore[attr-defined]
    corners = fast.detect(fine)  # an empty tuple on a blank wall: every count below is then 0
    _, std = cv2.meanStdDev(mid)
    values = (
        math.log1p(len(corners)),
        _occupied(corners, fine.shape, cfg.grid),
        math.log1p(len(fast.detect(mid))),
        math.log1p(len(fast.detect(coarse))),
        math.log1p(_grad_energy(fine)),
        math.log1p(_grad_energy(mid)),
        math.log1p(_laplacian(fine)),
        math.log1p(_laplacian(mid)),
        float(std[0, 0]) / 255.0,
    )
    return np.asarray(values, dtype=np.float32)


def batch_features(images: Sequence[Image], cfg: FeatureConfig | None = None) -> NDArray[np.float32]:
    """``N`` frames -> ``(N, F)`` float32; ``N = 0`` gives ``(0, F)``."""
    cfg = cfg or FeatureConfig()
    if not images:
        return np.zeros((0, len(feature_names(cfg))), dtype=np.float32)
    return np.stack([frame_features(img, cfg) for img in images])


def features_to_jsonable(cfg: FeatureConfig) -> dict[str, Any]:
    """The sidecar's ``"input"`` section of a features model."""
    data: dict[str, Any] = to_jsonable(cfg)
    data.update(kind=FEATURES_KIND, version=FEATURES_VERSION, names=list(feature_names(cfg)), layout="NF")
    return data


def is_features_input(data: Mapping[str, Any]) -> bool:
    return data.get("kind") == FEATURES_KIND


def features_from_jsonable(data: Mapping[str, Any]) -> FeatureConfig:
    """Rebuild the config; refuses a sidecar written by another feature version or naming other features."""
    if int(data.get("version", -1)) != FEATURES_VERSION:
        raise ModelError(
            f"model features version {data.get('version')} is not {FEATURES_VERSION}; retrain it with this mucaslam"
        )
    known = {"width", "fast_threshold", "grid"}
    cfg = build(FeatureConfig, {k: v for k, v in data.items() if k in known})
    if "names" in data and tuple(data["names"]) != feature_names(cfg):
        raise ModelError(f"model feature names {data['names']} differ from {list(feature_names(cfg))}; retrain it")
    return cfg
