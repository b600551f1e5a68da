"""Frame folders for labelling tests: a smooth texture, frames cut from it with known motion."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mucaslam.core.types import Camera, Rig
from mucaslam.labels import read_labels
from mucaslam.sources.folder import FolderWriter

W, H = 240, 180
PERIOD_NS = 50_000_000


def texture(seed: int = 0, h: int = 600, w: int = 1200) -> np.ndarray:
    """Smooth random texture (corners everywhere), bigger than a frame so frames can be cut from it."""
    rng = np.random.default_rng(seed)
    small = (rng.random((h // 4, w // 4)) * 255).astype(np.uint8)
    return np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC), np.uint8)


TEX = texture()


def crop(x: int, y: int = 100, w: int = W, h: int = H) -> np.ndarray:
    return np.ascontiguousarray(TEX[y : y + h, x : x + w])


def write_dataset(root: Path, frames: int = 12) -> Path:
    """2 sequences x 2 cameras, moving 3 px per frame; seq1/cam1 drops frames 6-7 and frame 3 is blank."""
    cams = tuple(Camera(name=f"cam{i}", width=W, height=H, fx=200, fy=200, cx=W / 2, cy=H / 2) for i in range(2))
    writer = FolderWriter(root, Rig(cams))
    for s, seq in enumerate(("seq1", "seq2")):
        for c, cam in enumerate(cams):
            for k in range(frames):
                if seq == "seq1" and cam.name == "cam1" and k in (6, 7):
                    continue
                img = crop(20 + 3 * k + 200 * c + 400 * s)
                if seq == "seq1" and cam.name == "cam1" and k == 3:
                    img = np.full_like(img, 90)
                writer.write(seq, cam.name, 10**9 + k * PERIOD_NS, img)
    return root


def label_rows_of(path: Path) -> list[tuple[object, ...]]:
    df = read_labels(path)
    return list(df.itertuples(index=False, name=None))


