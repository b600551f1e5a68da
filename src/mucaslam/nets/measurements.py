"""Cheap per-frame measurements a small network turns into a good-feature estimate (torch-free).

ORB's good features are FAST corners, found on an image pyramid, that survive matching with the next
frame. A FAST count on a small grey copy already ranks frames well; what it misses is *which* corners
ORB keeps and matches: how strong they are (counts at FAST scores 20/25/30/40 on a 320 px copy, the
finest level a selector can afford, without the border where ORB keeps no corner; ORB keeps its 1000
strongest), and whether the image is sharp or noisy (Laplacian energy at 320 px against gradient
energy at 160 px) and well exposed (contrast). :func:`frame_features` takes ~0.2-0.5 ms a frame on a
2-core Xeon; :class:`mucaslam.nets.features_mlp.FeatureNet` (a small MLP, exported to ONNX; the shipped
default averages five) maps the 7 numbers to ``log1p(n_good)``.

Kept small on purpose: an ablation on held-out data (docs/selector.md) showed that extra measurements
(coarser FAST counts, corner spread over a grid, exposure clipping) made the model fit the synthetic
training buildings better and rank unseen photos and the validation building no better.

``(H0, W0)`` grey or ``(H0, W0, 3)`` BGR uint8 -> ``(F,)`` float32 with ``F = len(feature_names(cfg))``.
The names and the config are stored in the model's sidecar (``"input": {"kind": "features", ...}``), so
a model is never fed features computed another way.
"""

from __future__ import annotations

import dataclasses
import enum
import itertools
import threading
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import build, opt, to_jsonable
from mucaslam.core.errors import ModelError
from mucaslam.core.types import Image
from mucaslam.nets.cheap_scores import fast_detector, inner
from mucaslam.nets.temporal import TemporalConfig, temporal_from_jsonable, temporal_names, temporal_to_jsonable
from mucaslam.sources.images import to_gray

FEATURES_KIND = "features"
# 7: optional temporal measurements (mucaslam.nets.temporal) after the single-frame ones, which are
# version 6's unchanged, so a version-6 sidecar (no temporal section) is still read.
# 6: the Laplacian energy is taken on the middle level by default (FeatureConfig.laplacian), one FAST
# detector per thread, raw values collected per batch and log1p'd once (5: colour frames grey before
# halving, no corners within fast_border of the edge). A model of another version is refused, never
# fed these measurements.
FEATURES_VERSION = 7
SINGLE_FRAME_VERSIONS = (6, 7)  # versions whose single-frame measurements these functions compute


class Level(enum.Enum):
    """A level of the measurement pyramid."""

    FINE = "fine"  # FeatureConfig.width (320 px)
    MID = "mid"  # half of it (160 px)


@dataclass(frozen=True)
class FeatureConfig:
    """How the per-frame measurements are taken (stored in the model sidecar under ``input``)."""

    width: int = opt(320, "width of the finest pyramid level (half of 640: the cheapest exact resize)")
    fast_threshold: int = opt(20, "FAST threshold, as ORB's (ORB-SLAM's iniThFAST is 20 too)")
    strengths: tuple[int, ...] = opt((20, 25, 30, 40), "corner strengths (FAST scores) counted on the finest level")
    laplacian: Level = opt(Level.MID, "level of the Laplacian energy (mid: width / 2, ~4x cheaper than fine)")
    fast_border: int = opt(16, "pixels at each edge of the fine level where corners are not counted (ORB's edge "
                               "threshold, 31 px at 640, scaled; 0 in models before it)")
    temporal: TemporalConfig | None = opt(None, "temporal measurements against the camera's previous frame "
                                                "(mucaslam.nets.temporal), after the single-frame ones; None: none")

    def __post_init__(self) -> None:
        if self.width < 32:
            raise ModelError(f"feature width {self.width} is too small; use at least 32 pixels")
        if not 1 <= self.fast_threshold <= 254:
            raise ModelError(f"fast_threshold {self.fast_threshold} must be in 1..254")
        if not 0 <= self.fast_border <= self.width // 4:
            raise ModelError(f"fast_border {self.fast_border} must be in 0..{self.width // 4} (a quarter of the width)")
        if not self.strengths or min(self.strengths) < self.fast_threshold:
            raise ModelError(
                f"strengths {self.strengths} must be non-empty and >= fast_threshold {self.fast_threshold}"
            )


def single_frame_names(cfg: FeatureConfig) -> tuple[str, ...]:
    """Names of the single-frame entries, in order (the first ``len(...)`` of :func:`feature_names`)."""
    return (
        *(f"log_fast_fine_ge{s}" for s in cfg.strengths),
        "log_grad_mid",
        f"log_lap_{cfg.laplacian.value}",
        "contrast",
    )


def feature_names(cfg: FeatureConfig) -> tuple[str, ...]:
    """Names of the ``(F,)`` entries, in order: single-frame, then temporal (when ``cfg.temporal``)."""
    return (*single_frame_names(cfg), *(temporal_names(cfg.temporal) if cfg.temporal is not None else ()))


def _levels(image: Image, width: int) -> tuple[NDArray[np.uint8], NDArray[np.uint8], bool]:
    """Fine (``width``) and middle (``width / 2``) grey levels, and whether the fine one came from INTER_AREA
    halvings alone (then the middle one is a step of any such halving chain, which the temporal thumbnail
    reuses: :func:`mucaslam.nets.temporal.thumbnail_from_level`)."""
    h0, w0 = image.shape[:2]
    h = max(4, round(h0 * width / w0))
    # Grey first, at full size: OpenCV's BGR->grey and single-channel halving are vectorised, colour
    # INTER_AREA is not (grey first: 0.55 against 0.89 ms for 6 colour frames warm, 1.0 against 2.1 ms
    # after an ORB pass has flushed the caches; the two orders differ by at most 1 grey level).
    # Halving with INTER_AREA is fast; an arbitrary INTER_AREA factor costs ~20x more, so only the last
    # step (if the frame is not width x 2^k) is an arbitrary one, done bilinearly.
    fine: NDArray[np.uint8] = to_gray(np.asarray(image))
    while fine.shape[1] >= 2 * width:
        fine = np.asarray(cv2.resize(fine, (fine.shape[1] // 2, fine.shape[0] // 2), interpolation=cv2.INTER_AREA))
    halved = fine.shape[1] == width
    if not halved:
        fine = np.asarray(cv2.resize(fine, (width, h), interpolation=cv2.INTER_LINEAR))
    mid: NDArray[np.uint8] = np.asarray(cv2.resize(fine, (width // 2, h // 2), interpolation=cv2.INTER_AREA))
    return fine, mid, halved


def _grad_energy(img: NDArray[np.uint8]) -> float:
    """Mean squared Sobel gradient (int16 Sobel and cv2.norm: 5x faster than float32 numpy)."""
    gx, gy = cv2.Sobel(img, cv2.CV_16S, 1, 0), cv2.Sobel(img, cv2.CV_16S, 0, 1)
    return float(cv2.norm(gx, cv2.NORM_L2SQR) + cv2.norm(gy, cv2.NORM_L2SQR)) / img.size


def _laplacian(img: NDArray[np.uint8]) -> float:
    """Mean absolute Laplacian: fine-scale energy, which blur removes and noise adds."""
    return float(cv2.norm(cv2.Laplacian(img, cv2.CV_16S), cv2.NORM_L1)) / img.size


def _check(image: Image) -> None:
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size == 0:
        raise ModelError(f"expected a non-empty uint8 grey or BGR image, got {image.dtype} {image.shape}")


def _measure_into(image: Image, cfg: FeatureConfig, strengths: NDArray[np.float32], row: NDArray[np.float32]
                  ) -> NDArray[np.uint8] | None:
    """Raw (not yet log1p) measurements of one frame into ``row``; returns the middle level when it came from
    halvings alone (else None)."""
    _check(image)
    fine, mid, halved = _levels(image, cfg.width)
    # ORB never keeps a corner within its edge threshold of a level's border (its descriptor patch would
    # leave the image); leaving the border out also ranks frames better (seq1 Spearman 0.937 vs 0.912).
    # FAST needs 3 px of context, so corners within fast_border + 3 px of the edge go uncounted.
    corners = fast_detector(cfg.fast_threshold).detect(inner(fine, cfg.fast_border))  # () on a blank wall
    # One detection at the lowest threshold; after non-maximum suppression a corner's response is its
    # FAST score, so counting responses gives the counts at the higher thresholds (~30 ns a corner).
    score = np.fromiter((k.response for k in corners), dtype=np.float32, count=len(corners))
    n = len(strengths)
    row[:n] = np.count_nonzero(score[:, None] >= strengths, axis=0)
    row[n] = _grad_energy(mid)
    row[n + 1] = _laplacian(fine if cfg.laplacian is Level.FINE else mid)
    row[n + 2] = float(cv2.meanStdDev(mid)[1][0, 0]) / 255.0
    return mid if halved else None


def _finish(out: NDArray[np.float32], n_strengths: int) -> NDArray[np.float32]:
    """log1p of the counts and energies, in place (contrast stays linear)."""
    np.log1p(out[..., :n_strengths + 2], out=out[..., :n_strengths + 2])
    return out


def frame_features(image: Image, cfg: FeatureConfig | None = None) -> NDArray[np.float32]:
    """One frame -> ``(F,)`` float32 measurements (see :func:`feature_names`); temporal entries are the
    no-history fallback (zeros): :class:`mucaslam.nets.temporal.CameraHistory` fills them in."""
    cfg = cfg or FeatureConfig()
    strengths = np.asarray(cfg.strengths, dtype=np.float32)
    out = np.zeros(len(feature_names(cfg)), dtype=np.float32)  # temporal entries: the no-history fallback
    _measure_into(image, cfg, strengths, out)
    return _finish(out, len(strengths))


def _pool(workers: int) -> ThreadPoolExecutor:
    """A process-wide pool of ``workers`` threads, made on first use (OpenCV releases the GIL)."""
    with _POOL_LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            pool = _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix="mucaslam-measure")
        return pool


_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOL_LOCK = threading.Lock()


def batch_features(images: Sequence[Image], cfg: FeatureConfig | None = None, workers: int = 1,
                   levels: list[NDArray[np.uint8] | None] | None = None) -> NDArray[np.float32]:
    """``N`` frames -> ``(N, F)`` float32; ``N = 0`` gives ``(0, F)``.

    ``workers > 1`` measures contiguous slices of the batch on that many threads (the numbers are the
    same; whether it is faster depends on free cores: see docs/results/selector-speed.md). ``levels`` (a
    list of ``N``) receives each frame's middle grey level where it came from halvings alone, else None:
    a temporal selector makes its thumbnails from them instead of converting every frame again.
    """
    cfg = cfg or FeatureConfig()
    strengths = np.asarray(cfg.strengths, dtype=np.float32)
    out = np.zeros((len(images), len(feature_names(cfg))), dtype=np.float32)  # temporal: no-history fallback
    if not images:
        return out

    def measure(lo: int, hi: int) -> None:
        for i in range(lo, hi):
            mid = _measure_into(images[i], cfg, strengths, out[i])
            if levels is not None:
                levels[i] = mid

    workers = max(1, min(workers, len(images) // 2))
    if workers == 1:
        measure(0, len(images))
    else:
        cuts = np.linspace(0, len(images), workers + 1).round().astype(int)
        jobs = [_pool(workers).submit(measure, int(lo), int(hi)) for lo, hi in itertools.pairwise(cuts)]
        for job in jobs:
            job.result()
    return _finish(out, len(strengths))


def features_to_jsonable(cfg: FeatureConfig, frame_period_s: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The sidecar's ``"input"`` section of a features model; ``frame_period_s``: the frame periods a
    temporal model was trained at (``min`` / ``median`` / ``max`` over its training streams)."""
    data: dict[str, Any] = to_jsonable(dataclasses.replace(cfg, temporal=None))
    del data["temporal"]
    if cfg.temporal is not None:
        data["temporal"] = temporal_to_jsonable(cfg.temporal, frame_period_s)
    data.update(kind=FEATURES_KIND, version=FEATURES_VERSION, names=list(feature_names(cfg)), layout="NF")
    return data


def is_features_input(data: Mapping[str, Any]) -> bool:
    return data.get("kind") == FEATURES_KIND


def features_from_jsonable(data: Mapping[str, Any]) -> FeatureConfig:
    """Rebuild the config; refuses a sidecar written by another feature version or naming other features."""
    version = int(data.get("version", -1))
    if version not in SINGLE_FRAME_VERSIONS or (version != FEATURES_VERSION and data.get("temporal") is not None):
        raise ModelError(
            f"model features version {data.get('version')} is not {FEATURES_VERSION}; retrain it with this mucaslam"
        )
    temporal = data.get("temporal")
    if temporal is not None and not isinstance(temporal, Mapping):
        raise ModelError(f"model input.temporal is a {type(temporal).__name__}, not an object; retrain it")
    known = {"width", "fast_threshold", "strengths", "laplacian", "fast_border"}
    cfg = build(FeatureConfig, {k: v for k, v in data.items() if k in known})
    if temporal is not None:
        cfg = dataclasses.replace(cfg, temporal=temporal_from_jsonable(temporal))
    if "names" in data and tuple(data["names"]) != feature_names(cfg):
        raise ModelError(f"model feature names {data['names']} differ from {list(feature_names(cfg))}; retrain it")
    return cfg
