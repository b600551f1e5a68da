"""The camera model applied to rendered radiance: auto-exposure, vignetting, noise, gamma, 8-bit output.

Auto-exposure meters each frame on a small render (bright windows are clipped at ``METER_CLIP``, so a
window still darkens the rest of the view) and follows an exponentially weighted average of the last
``AE_WINDOW`` frames (a finite window, so any frame's exposure depends only on frames just before it and
rendering can start anywhere: chunks and workers give identical images). Exposure is limited: in a room
with the lights off the image stays dark and the gain (hence the noise) is high.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]
AE_WINDOW = 12
AE_DECAY = 0.75
METER_CLIP = 4.0
KEY = 0.32  # mean linear sensor value auto-exposure aims at
EXPOSURE_RANGE = (0.08, 1.6)  # product of exposure time and gain the sensor can reach
T_REF_MS = 12.0  # exposure time at exposure 1.0 (before the gain kicks in)
T_MAX_MS = 20.0
N_NOISE_BANK = 6


@dataclass(frozen=True)
class Exposure:
    """One frame's exposure: ``value`` = time x gain (linear scale applied to radiance)."""

    value: float
    time_ms: float
    gain: float


def meter_value(meter: F32) -> float:
    """Log-average of the clipped metering render (what the auto-exposure sees)."""
    clipped = np.clip(meter, 1e-3, METER_CLIP)
    return float(np.exp(np.mean(np.log(clipped))) * 0.6 + 0.4 * np.mean(clipped))


def auto_exposure(meters: list[float]) -> Exposure:
    """Exposure for the last frame of ``meters`` (oldest first, at most ``AE_WINDOW`` used)."""
    recent = meters[-AE_WINDOW:][::-1]
    w = AE_DECAY ** np.arange(len(recent))
    level = float(np.exp(np.sum(w * np.log(np.maximum(recent, 1e-4))) / np.sum(w)))
    value = float(np.clip(KEY / level, *EXPOSURE_RANGE))
    time_ms = min(T_MAX_MS, max(1.0, value * T_REF_MS))
    return Exposure(value, time_ms, value * T_REF_MS / time_ms)


@functools.cache
def vignette(width: int, height: int, strength: float = 0.35) -> F32:
    """``(H, W)`` gain: 1 at the centre, ``1 - strength`` in the corners."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2) / (((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2)
    return np.asarray(1.0 - strength * r2, np.float32)


@functools.cache
def noise_bank(width: int, height: int, seed: int) -> F32:
    """``(N, H, W)`` standard normal fields; frames draw one with a random shift (cheaper than fresh noise)."""
    rng = np.random.default_rng(seed + 104729)
    return rng.standard_normal((N_NOISE_BANK, height, width), dtype=np.float32)


def develop(radiance: F32, exposure: Exposure, rng: np.random.Generator, noise: F32, lens_blur: float = 0.6,
            read_noise: float = 0.004, shot_noise: float = 0.012, gamma: float = 2.2) -> NDArray[np.uint8]:
    """Radiance ``(H, W)`` -> uint8 grey ``(H, W)``: lens blur, exposure, vignetting, shot + read noise, gamma."""
    h, w = radiance.shape
    if not np.isfinite(radiance).all():  # a broken render must not turn into NaN casts and blur around
        radiance = np.nan_to_num(radiance, nan=0.0, posinf=METER_CLIP, neginf=0.0)
    if lens_blur > 0:
        radiance = np.asarray(cv2.GaussianBlur(radiance, (0, 0), lens_blur), dtype=np.float32)
    signal = radiance * np.float32(exposure.value) * vignette(w, h)
    field = noise[int(rng.integers(0, noise.shape[0]))]
    field = np.roll(field, (int(rng.integers(0, h)), int(rng.integers(0, w))), axis=(0, 1))
    sigma = np.sqrt(np.float32(read_noise * read_noise) + np.float32(shot_noise * shot_noise) * np.clip(signal, 0, 1))
    signal = signal + field * sigma * np.float32(math.sqrt(exposure.gain))
    np.clip(signal, 0.0, 1.0, out=signal)
    out = np.power(signal, np.float32(1.0 / gamma)) * np.float32(255.0) + np.float32(0.5)
    return np.asarray(out, dtype=np.uint8)
