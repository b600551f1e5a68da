"""Grey texture library: procedural surfaces made in numpy plus CC0 photos shipped inside scikit-image.

Every texture is a ``(S, S)`` uint8 layer of one texture array. Feature-poor materials (paint, floor,
ceiling, glass) carry only faint scuffs and dust, so ORB finds a handful of weak corners there rather than
exactly none; feature-rich ones (books, brick, posters, tiles, clutter) give hundreds.
"""

from __future__ import annotations

import enum
import functools
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SynthError
from mucaslam.core.extras import require

SIZE = 512
U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


class Tex(enum.IntEnum):
    """Layer index of each material in the texture array."""

    PAINT = 0
    PAINT_DUST = 1
    FLOOR = 2
    CEILING = 3
    GLASS = 4
    BRICK = 5
    BOOKS = 6
    TILES = 7
    DOOR = 8
    FRAME = 9
    BOX = 10
    CLUTTER = 11
    GRAVEL = 12
    CLOTHES = 13
    WOOD = 14
    WINDOW = 15
    POSTER0 = 16  # posters follow: one layer per photo


PHOTOS = ("astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "camera.png", "horse.png",
          "motorcycle_left.png", "hubble_deep_field.jpg", "coins.png", "moon.png", "clock_motion.png", "logo.png")
FEATURE_POOR = frozenset({Tex.PAINT, Tex.PAINT_DUST, Tex.FLOOR, Tex.CEILING, Tex.GLASS, Tex.WINDOW})


def skimage_data_dir() -> Path:
    """The folder of photos bundled in scikit-image's wheel (read directly: no pooch, no downloads)."""
    data = require("skimage.data", "synth", "synthetic textures")
    return Path(os.path.dirname(str(data.__file__)))


def bundled_photo(name: str, colour: bool = False) -> U8:
    """One photo of scikit-image's wheel, grey ``(H, W)`` or BGR ``(H, W, 3)`` uint8."""
    path = skimage_data_dir() / name
    img = cv2.imread(str(path), cv2.IMREAD_COLOR if colour else cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SynthError(f"cannot read the bundled photo {path}; reinstall scikit-image: pip install 'mucaslam[synth]'")
    return np.asarray(img, dtype=np.uint8)


def _u8(img: NDArray[Any]) -> U8:
    return np.asarray(np.clip(img, 0, 255), dtype=np.uint8)


def _fit(img: U8, size: int = SIZE) -> U8:
    h, w = img.shape
    s = min(h, w)
    crop = img[(h - s) // 2:(h - s) // 2 + s, (w - s) // 2:(w - s) // 2 + s]
    return np.asarray(cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA), dtype=np.uint8)


def _smooth_noise(rng: np.random.Generator, size: int, scale: int, amp: float) -> F32:
    """Low-frequency noise: random grid upsampled (tileable enough for walls)."""
    grid = rng.normal(0, 1, (max(2, size // scale), max(2, size // scale))).astype(np.float32)
    return cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC) * amp


def _scuffs(rng: np.random.Generator, img: F32, n: int, strength: float) -> None:
    """Faint marks and dust specks (added to ``img``): the few weak corners a real painted wall has."""
    size = img.shape[0]
    marks = np.zeros_like(img)
    for _ in range(n):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        val = float(rng.uniform(-strength, strength * 0.5))
        if rng.random() < 0.5:
            cv2.circle(marks, (x, y), int(rng.integers(1, 4)), val, -1, lineType=cv2.LINE_AA)
        else:
            dx, dy = (int(v) for v in rng.integers(-12, 12, 2))
            cv2.line(marks, (x, y), (x + dx, y + dy), val, int(rng.integers(1, 3)), lineType=cv2.LINE_AA)
    img += marks


def _plain(rng: np.random.Generator, base: float, scuffs: int, strength: float) -> U8:
    img = np.full((SIZE, SIZE), base, np.float32) + _smooth_noise(rng, SIZE, 64, 3.0)
    _scuffs(rng, img, scuffs, strength)
    return _u8(cv2.GaussianBlur(img, (0, 0), 0.8))


def _brick_pattern(rng: np.random.Generator) -> U8:
    return bundled_photo("brick.png")


def _books(rng: np.random.Generator) -> U8:
    """A bookshelf front: 4 shelves of spines with random widths, shades and titles."""
    img = np.full((SIZE, SIZE), 60, np.float32)
    shelf_h = SIZE // 4
    for row in range(4):
        y0 = row * shelf_h
        x = 0
        while x < SIZE:
            w = int(rng.integers(8, 30))
            h = int(rng.integers(int(shelf_h * 0.55), shelf_h - 10))
            shade = float(rng.uniform(30, 230))
            cv2.rectangle(img, (x, y0 + shelf_h - 8 - h), (x + w - 2, y0 + shelf_h - 8), shade, -1)
            for _ in range(int(rng.integers(0, 3))):
                ty = int(rng.integers(y0 + shelf_h - h, y0 + shelf_h - 14))
                cv2.line(img, (x + 2, ty), (x + w - 4, ty), 255 - shade, 2)
            x += w
        cv2.rectangle(img, (0, y0 + shelf_h - 8), (SIZE, y0 + shelf_h), 120, -1)
    return _u8(img)


def _tiles(rng: np.random.Generator) -> U8:
    img = np.zeros((SIZE, SIZE), np.float32)
    n = 8
    step = SIZE // n
    for i in range(n):
        for j in range(n):
            img[i * step:(i + 1) * step, j * step:(j + 1) * step] = rng.uniform(150, 230)
    img[::step, :] = 70
    img[:, ::step] = 70
    img[1::step, :] = 90
    img[:, 1::step] = 90
    img += _smooth_noise(rng, SIZE, 16, 6.0)
    return _u8(img)


def _wood(rng: np.random.Generator, base: float) -> F32:
    y = np.arange(SIZE, dtype=np.float32)[:, None]
    x = np.arange(SIZE, dtype=np.float32)[None, :]
    warp = _smooth_noise(rng, SIZE, 32, 6.0)
    grain = np.sin((x + warp * 3) * 0.35) * 10 + _smooth_noise(rng, SIZE, 8, 4.0)
    return np.asarray(base + grain + 0 * y, np.float32)


def _door(rng: np.random.Generator) -> U8:
    img = _wood(rng, 120)
    for x0, y0, x1, y1 in ((60, 40, 452, 230), (60, 280, 452, 470)):
        cv2.rectangle(img, (x0, y0), (x1, y1), 80, 6)
    cv2.circle(img, (440, 256), 14, 220, -1)
    cv2.rectangle(img, (380, 250), (445, 262), 200, -1)
    return _u8(img)


def _box(rng: np.random.Generator) -> U8:
    img = np.full((SIZE, SIZE), 150, np.float32) + _smooth_noise(rng, SIZE, 32, 8.0)
    cv2.rectangle(img, (0, 230), (SIZE, 282), 200, -1)
    text = cv2.resize(bundled_photo("text.png"), (300, 120)).astype(np.float32)
    img[330:450, 100:400] = img[330:450, 100:400] * 0.5 + text * 0.5
    out = _u8(img)
    cv2.putText(out, "FRAGILE", (60, 140), cv2.FONT_HERSHEY_SIMPLEX, 2.5, 40, 8)
    return out


def _clutter(rng: np.random.Generator) -> U8:
    """Table top seen from the side: a collage of objects (coins, page, text)."""
    img = _wood(rng, 100)
    for name in ("coins.png", "page.png", "text.png", "clock_motion.png"):
        src = bundled_photo(name)
        s = int(rng.integers(140, 260))
        patch = cv2.resize(src, (s, max(40, int(s * src.shape[0] / src.shape[1]))))
        y, x = int(rng.integers(0, SIZE - patch.shape[0])), int(rng.integers(0, SIZE - s))
        img[y:y + patch.shape[0], x:x + s] = patch
    return _u8(img)


def _clothes(rng: np.random.Generator) -> U8:
    img = np.full((SIZE, SIZE), 90, np.float32)
    img[: SIZE // 3] = 170
    img[SIZE // 3:] = rng.uniform(40, 120)
    for _ in range(20):
        x, y = (int(v) for v in rng.integers(0, SIZE, 2))
        cv2.ellipse(img, (x, y), (int(rng.integers(10, 60)), int(rng.integers(5, 30))), float(rng.uniform(0, 180)),
                    0, 360, float(rng.uniform(30, 200)), -1)
    return _u8(img + _smooth_noise(rng, SIZE, 8, 5.0))


def _window() -> U8:
    """Bright pane with mullions; the renderer makes it emissive (it saturates the exposure)."""
    img = np.full((SIZE, SIZE), 250, np.uint8)
    for k in (0, SIZE // 2, SIZE - 14):
        img[k:k + 14, :] = 60
        img[:, k:k + 14] = 60
    return img


def _poster(name: str) -> U8:
    img = _fit(bundled_photo(name)).copy()
    img[:12] = img[-12:] = 245
    img[:, :12] = img[:, -12:] = 245
    return img


@functools.cache
def texture_array(seed: int = 0) -> U8:
    """``(L, SIZE, SIZE)`` uint8 texture layers in :class:`Tex` order, then one poster per photo."""
    rng = np.random.default_rng(seed + 7919)
    layers: dict[int, U8] = {
        Tex.PAINT: _plain(rng, 185, 25, 5.0),
        Tex.PAINT_DUST: _plain(rng, 160, 60, 8.0),
        Tex.FLOOR: _plain(rng, 120, 40, 6.0),
        Tex.CEILING: _plain(rng, 200, 10, 4.0),
        Tex.GLASS: _plain(rng, 25, 15, 8.0),
        Tex.BRICK: _brick_pattern(rng),
        Tex.BOOKS: _books(rng),
        Tex.TILES: _tiles(rng),
        Tex.DOOR: _door(rng),
        Tex.FRAME: _u8(_wood(rng, 70)),
        Tex.BOX: _box(rng),
        Tex.CLUTTER: _clutter(rng),
        Tex.GRAVEL: bundled_photo("gravel.png"),
        Tex.CLOTHES: _clothes(rng),
        Tex.WOOD: _u8(_wood(rng, 140)),
        Tex.WINDOW: _window(),
    }
    stack = [layers[i] for i in range(len(layers))] + [_poster(p) for p in PHOTOS]
    # appended last, from its own generator: the layers above stay as they were
    stack.append(_plain(np.random.default_rng(seed + 104729), 185, 0, 0.0))
    return np.ascontiguousarray(np.stack(stack))


N_POSTERS = len(PHOTOS)
CLEAN_PAINT = Tex.POSTER0 + N_POSTERS
"""Layer of freshly painted walls: no scuffs or dust, so even ORB-SLAM3's FAST threshold 7 finds no corners."""
