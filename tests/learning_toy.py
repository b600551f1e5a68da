"""A small, learnable folder dataset with labels for the learning-stage tests (no ORB, no renderer).

"Good" frames are sharp high-contrast noise, "bad" frames are blurred and dim; ``n_good`` follows
(good: 450-900, bad: 0-250), the last frame of every camera is unlabelled (-1) as in real label files.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mucaslam.core.types import Camera, Rig
from mucaslam.sources.folder import FolderWriter

PERIOD_NS = 50_000_000


def toy_frame(rng: np.random.Generator, good: bool, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    base = rng.random((h // 4, w // 4)).astype(np.float32)
    img = cv2.resize(base, (w, h), interpolation=cv2.INTER_NEAREST if good else cv2.INTER_LINEAR)
    sharp = img * 200 + rng.normal(0, 20, img.shape) + 20
    img = sharp if good else cv2.GaussianBlur(img, (0, 0), 6) * 40 + 90
    grey = np.clip(img, 0, 255).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def make_toy_dataset(
    root: Path, sequences: tuple[str, ...] = ("seq1", "seq2", "seq3"),
    cameras: tuple[str, ...] = ("cam0", "cam1", "cam2"), frames: int = 12,
    size: tuple[int, int] = (96, 72), seed: int = 0, p_good: float = 0.5,
) -> Path:
    rng = np.random.default_rng(seed)
    rig = Rig(cameras=tuple(Camera(c, size[0], size[1], 60.0, 60.0, size[0] / 2, size[1] / 2) for c in cameras))
    writer = FolderWriter(root, rig)
    names = ("sequence", "camera", "frame", "timestamp_ns", "n_keypoints", "n_matches", "n_good")
    cols: dict[str, list] = {k: [] for k in names}
    for seq in sequences:
        for cam in cameras:
            for i in range(frames):
                t = 1_000_000_000 + i * PERIOD_NS + int(rng.integers(0, 1_000_000))
                good = bool(rng.random() < p_good)
                writer.write(seq, cam, t, toy_frame(rng, good, size))
                n = int(rng.integers(450, 900) if good else rng.integers(0, 250))
                last = i == frames - 1
                cols["sequence"].append(seq)
                cols["camera"].append(cam)
                cols["frame"].append(i)
                cols["timestamp_ns"].append(t)
                cols["n_keypoints"].append(1000)
                cols["n_matches"].append(-1 if last else n + 50)
                cols["n_good"].append(-1 if last else n)
    pq.write_table(pa.table(cols), root / "labels.parquet")
    return root
