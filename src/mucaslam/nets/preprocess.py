"""Frame preprocessing shared by training and every inference backend (PyTorch, ONNX Runtime).

Torch-free on purpose: the ONNX selector imports it without torch. One pipeline, two steps, so the
training cache can store the first step:

1. :func:`resize_frame`: any uint8 ``(H0, W0)`` grey or ``(H0, W0, 3)`` BGR frame to uint8
   ``(H, W, C)`` in the model's colour order (``C`` = 1 grey, 3 RGB), OpenCV ``INTER_AREA``.
2. :func:`normalise`: uint8 ``(B, H, W, C)`` to float32 ``(B, C, H, W)``, ``(x / 255 - mean) / std``.

:func:`preprocess` is both. The model's JSON sidecar (see ``docs/training.md``) stores the
:class:`PreprocessConfig` under ``"input"``; :func:`mucaslam.nets.sidecar.read_sidecar` reads it without torch.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import build, opt, to_jsonable
from mucaslam.core.errors import ModelError
from mucaslam.core.types import Image

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)
GREY_MEAN: tuple[float] = (0.449,)
GREY_STD: tuple[float] = (0.226,)


class ColorMode(enum.Enum):
    """What the network sees: one grey channel or three RGB channels (the paper: RGB)."""

    GREY = "grey"
    RGB = "rgb"

    @property
    def channels(self) -> int:
        return 1 if self is ColorMode.GREY else 3


@dataclass(frozen=True)
class PreprocessConfig:
    """Network input: size, colour and normalisation (``mean``/``std`` per channel, on ``x / 255``)."""

    width: int = opt(224, "network input width in pixels")
    height: int = opt(224, "network input height in pixels")
    color: ColorMode = opt(ColorMode.RGB, "grey (1 channel) or rgb (3 channels)")
    mean: tuple[float, ...] = opt(IMAGENET_MEAN, "per-channel mean subtracted after scaling to [0, 1]")
    std: tuple[float, ...] = opt(IMAGENET_STD, "per-channel std divided by after the mean")

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ModelError(f"input size {self.width}x{self.height} is too small; use at least 8x8")
        c = self.color.channels
        if len(self.mean) != c or len(self.std) != c:
            raise ModelError(
                f"{self.color.value} input needs {c} mean/std values, got mean={self.mean} std={self.std}"
            )
        if any(s <= 0 for s in self.std):
            raise ModelError(f"std values must be positive, got {self.std}")

    @property
    def channels(self) -> int:
        return self.color.channels

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(C, H, W)`` of one network input."""
        return (self.channels, self.height, self.width)


def resize_frame(image: Image, cfg: PreprocessConfig) -> NDArray[np.uint8]:
    """uint8 ``(H0, W0)`` grey or ``(H0, W0, 3)`` BGR -> uint8 ``(H, W, C)`` in the model's colour order."""
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise ModelError(
            f"expected a uint8 (H, W) grey or (H, W, 3) BGR image, got {image.dtype} {image.shape}"
        )
    if image.size == 0:
        raise ModelError(f"empty image {image.shape}")
    h0, w0 = image.shape[:2]
    interp = cv2.INTER_AREA if (w0 >= cfg.width and h0 >= cfg.height) else cv2.INTER_LINEAR
    if cfg.color is ColorMode.GREY:
        # Grey first: resizing one channel instead of three is most of the selector's preprocessing time.
        full = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        grey = cv2.resize(full, (cfg.width, cfg.height), interpolation=interp)
        return np.ascontiguousarray(grey[:, :, None], dtype=np.uint8)
    small = cv2.resize(image, (cfg.width, cfg.height), interpolation=interp)
    rgb = cv2.cvtColor(small, cv2.COLOR_GRAY2RGB) if small.ndim == 2 else cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def normalise(batch: NDArray[np.uint8], cfg: PreprocessConfig) -> NDArray[np.float32]:
    """uint8 ``(B, H, W, C)`` (output of :func:`resize_frame`, stacked) -> float32 ``(B, C, H, W)``."""
    if batch.ndim != 4 or batch.shape[1:] != (cfg.height, cfg.width, cfg.channels):
        raise ModelError(
            f"expected a (B, {cfg.height}, {cfg.width}, {cfg.channels}) uint8 batch, got {batch.shape}"
        )
    scale = (1.0 / (255.0 * np.asarray(cfg.std, dtype=np.float32))).reshape(1, 1, 1, -1)
    shift = (np.asarray(cfg.mean, dtype=np.float32) / np.asarray(cfg.std, dtype=np.float32)).reshape(1, 1, 1, -1)
    out = batch.astype(np.float32) * scale - shift
    return np.ascontiguousarray(out.transpose(0, 3, 1, 2))


def preprocess(images: Sequence[Image], cfg: PreprocessConfig) -> NDArray[np.float32]:
    """Frames (any size, grey or BGR) -> float32 ``(B, C, H, W)`` network input; ``B = 0`` for no frames."""
    if len(images) == 0:
        return np.zeros((0, *cfg.shape), dtype=np.float32)
    return normalise(np.stack([resize_frame(img, cfg) for img in images]), cfg)


def input_to_jsonable(cfg: PreprocessConfig) -> dict[str, Any]:
    """The sidecar's ``"input"`` section (``layout`` says what the graph expects)."""
    data: dict[str, Any] = to_jsonable(cfg)
    data["layout"] = "NCHW"
    data["channel_order"] = "RGB" if cfg.color is ColorMode.RGB else "GREY"
    data["scale"] = "x / 255, then (x - mean) / std"
    return data


def input_from_jsonable(data: Mapping[str, Any]) -> PreprocessConfig:
    known = {"width", "height", "color", "mean", "std"}
    return build(PreprocessConfig, {k: v for k, v in data.items() if k in known})




