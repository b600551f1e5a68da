"""Frame pairs cut from real photographs (scikit-image's CC0 photos): a view, and the view a small motion later.

Used for training data beyond the synthetic buildings (:mod:`mucaslam.train.degrade`, photos the renderer also
uses as posters) and for the held-out ranking check (:mod:`mucaslam.heldout`, photos it never uses).
Each view is a random perspective crop at 640x480 with, often, part of it covered by a plain wall, so the
good-feature counts spread from none to many.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.types import Image

W, H = 640, 480
# Photos shipped with scikit-image; the synthetic renderer uses some as posters (see synth.textures).
PHOTOS_UNSEEN = ("brick.png", "grass.png", "text.png", "page.png", "ihc.png", "cell.png")
PHOTOS_SEEN = ("astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "camera.png",
               "motorcycle_left.png", "motorcycle_right.png", "coins.png", "moon.png", "hubble_deep_field.jpg",
               "gravel.png")

Pair = tuple[Image, Image]


@functools.cache
def load_photo(name: str) -> Image:
    """A bundled photo in colour (BGR), read once per process."""
    from mucaslam.synth.textures import bundled_photo

    return bundled_photo(name, colour=True)


def _view(photo: Image, rng: np.random.Generator) -> tuple[Image, NDArray[np.float64]]:
    """A 640x480 perspective view of ``photo``, part of it a plain wall; and the homography used."""
    h, w = photo.shape[:2]
    zoom = rng.uniform(0.5, 1.0)
    cw, ch = w * zoom, h * zoom
    x0, y0 = rng.uniform(0, w - cw), rng.uniform(0, h - ch)
    jitter = rng.uniform(-0.08, 0.08, (4, 2)) * [cw, ch]
    corners = np.asarray([[x0, y0], [x0 + cw, y0], [x0 + cw, y0 + ch], [x0, y0 + ch]], dtype=np.float64)
    src = (corners + jitter).astype(np.float32)
    dst = np.asarray([[0, 0], [W, 0], [W, H], [0, H]], dtype=np.float32)
    hom = cv2.getPerspectiveTransform(src, dst).astype(np.float64)
    return np.asarray(cv2.warpPerspective(photo, hom, (W, H), borderMode=cv2.BORDER_REFLECT), np.uint8), hom


def _wall(img: Image, rng: np.random.Generator) -> Image:
    """Cover a random fraction of the view with a plain, faintly shaded wall (feature-poor)."""
    frac = float(rng.choice([0.0, 0.0, rng.uniform(0.2, 0.95)]))
    if frac == 0.0:
        return img
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    ang = rng.uniform(0, 2 * np.pi)
    proj = np.cos(ang) * (xx - W / 2) + np.sin(ang) * (yy - H / 2)
    mask = proj < np.quantile(proj, frac)
    shade = 90 + 80 * rng.random() + 0.05 * (xx - W / 2)
    wall = np.repeat(shade[:, :, None], 3, axis=2)
    return np.where(mask[:, :, None], np.clip(wall, 0, 255), img).astype(np.uint8)


def photo_pairs(names: Sequence[str], n: int, rng: np.random.Generator) -> list[Pair]:
    """``n`` (frame, next frame) pairs from photos, with a wall part and a small camera motion."""
    photos = [load_photo(p) for p in names]
    pairs: list[Pair] = []
    for _ in range(n):
        photo = photos[int(rng.integers(len(photos)))]
        view = _wall(_view(photo, rng)[0], rng)
        motion = cv2.getRotationMatrix2D((W / 2, H / 2), rng.uniform(-1.5, 1.5), rng.uniform(0.98, 1.03))
        motion[:, 2] = motion[:, 2] + rng.uniform(-8, 8, 2)
        a, b = view, np.asarray(cv2.warpAffine(view, motion, (W, H), borderMode=cv2.BORDER_REFLECT), np.uint8)
        pairs.append((a, b))
    return pairs
