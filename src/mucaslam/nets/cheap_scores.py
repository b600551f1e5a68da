"""Hand-made frame scores, the baselines every network is measured against (torch-free).

Both work on a grey copy downscaled to ``width`` pixels (160 by default, as a selector would see it).
"""

from __future__ import annotations

import threading
from typing import Any

import cv2
import numpy as np

from mucaslam.core.types import Image
from mucaslam.sources.images import to_gray


def small_grey(image: Image, width: int = 160) -> Image:
    """``(h, width)`` grey copy, aspect ratio kept."""
    grey = to_gray(image)
    h, w = grey.shape
    return np.asarray(cv2.resize(grey, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA))


def fast_count(image: Image, width: int = 160, threshold: int = 20, border: int = 0) -> float:
    """Number of FAST corners on the grey image downscaled to ``width`` (a cheap texture score).

    ``border`` pixels at each edge are left out, as ORB leaves out corners within its edge threshold
    (31 px at 640, so 16 at 320); the count then ranks frames better (paper2 seq1 Spearman 0.937 vs 0.912).
    """
    if border < 0:
        raise ValueError(f"fast_count border {border} must be >= 0 pixels")
    return float(len(fast_detector(threshold).detect(inner(small_grey(image, width), border))))


_DETECTORS = threading.local()


def fast_detector(threshold: int) -> Any:
    """This thread's FAST detector of ``threshold`` (made once: creating one costs more than a 160 px level);
    the FAST count here and the features-mlp measurements share it."""
    cache: dict[int, Any] = _DETECTORS.__dict__.setdefault("by_threshold", {})
    if threshold not in cache:
        cache[threshold] = cv2.FastFeatureDetector_create(threshold=threshold)  # type: ignore[attr-defined]
    return cache[threshold]


def inner(image: Image, border: int) -> Image:
    """A view of ``image`` without ``border`` pixels at each edge; a sliver of a frame keeps 8 px."""
    b = min(border, max(0, (min(image.shape[:2]) - 8) // 2))
    return image[b:image.shape[0] - b, b:image.shape[1] - b]


def gradient_energy(image: Image, width: int = 160) -> float:
    """Mean squared Sobel gradient magnitude of the downscaled grey image."""
    small = small_grey(image, width).astype(np.float32)
    gx, gy = cv2.Sobel(small, cv2.CV_32F, 1, 0), cv2.Sobel(small, cv2.CV_32F, 0, 1)
    return float(np.mean(gx * gx + gy * gy))
