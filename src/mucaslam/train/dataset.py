"""Training data: labelled frames, split by sequence, decoded and resized once into a uint8 cache.

Labels come from ``labels.parquet`` (one row per sequence/camera/frame, see ``docs/formats.md``); a row
whose ``n_good`` is null or negative (e.g. a camera's last frame, which has no next frame to match) is
not a training example. Splits are by sequence, never by frame: neighbouring frames are near copies.
The cache is one ``(N, H, W, C)`` uint8 ``.npy`` memmap per split (output of
:func:`mucaslam.nets.preprocess.resize_frame`), filled by a thread pool with a progress bar and resumable;
its :class:`~mucaslam.core.stamps.Stamp` holds the content digest of the frames, so replaced pixels rebuild it.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from mucaslam.core.atomic import atomic_path, write_text_atomic
from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import DatasetError
from mucaslam.core.sequence import Dataset
from mucaslam.core.stamps import Stamp
from mucaslam.core.threads import opencv_threads
from mucaslam.core.types import Image
from mucaslam.labels.table import FrameTable
from mucaslam.nets.preprocess import PreprocessConfig, normalise, resize_frame

log = logging.getLogger(__name__)

def split_by_sequence(
    table: FrameTable, train: tuple[str, ...], val: tuple[str, ...]
) -> tuple[FrameTable, FrameTable]:
    """Train and validation frames; a sequence in both, or one the labels lack, is an error."""
    overlap = set(train) & set(val)
    if overlap:
        raise DatasetError(f"sequences {sorted(overlap)} are in both train and validation; a split is by sequence")
    have = set(table.sequences())
    for role, names in (("train", train), ("validation", val)):
        absent = [s for s in names if s not in have]
        if absent or not names:
            raise DatasetError(f"{role} sequence(s) {absent or list(names)} have no labels; labelled: {sorted(have)}")
    return table.only(train), table.only(val)


def class_balance(table: FrameTable, threshold: float) -> dict[str, dict[str, float]]:
    """Per camera and ``all``: frames, good (``n_good >= threshold``), bad, fraction good."""
    out: dict[str, dict[str, float]] = {}
    for cam in (*table.cameras(), "all"):
        sel = table.n_good if cam == "all" else table.n_good[table.camera == cam]
        good = int((sel >= threshold).sum())
        out[cam] = {"frames": len(sel), "good": good, "bad": len(sel) - good, "frac_good": good / max(1, len(sel))}
    return out


def balance_lines(name: str, balance: dict[str, dict[str, float]]) -> list[str]:
    a = balance["all"]
    lines = [f"{name}: {a['frames']:.0f} frames, {a['good']:.0f} good / {a['bad']:.0f} bad ({a['frac_good']:.0%} good)"]
    for cam, b in balance.items():
        if cam != "all":
            lines.append(f"  {cam}: {b['frames']:.0f} frames, {b['frac_good']:.0%} good")
    if a["frac_good"] < 0.1 or a["frac_good"] > 0.9:
        lines.append(f"  WARNING: {name} is strongly unbalanced; accuracy alone will flatter the model")
    return lines


# --- decode + resize cache -----------------------------------------------------------------------


def frame_loader(dataset: Dataset, table: FrameTable) -> Callable[[int], Image]:
    """``load(i)`` decodes row ``i`` of the table, by random access when the source offers it. The rows join
    the frames by index; their stamps are checked first (labels of another recording are refused)."""
    from mucaslam.core.coverage import check_frames

    check_frames(dataset, zip(table.sequence, table.camera, table.frame, table.timestamp_ns, strict=True),
                 source=table.origin or "the labels", error=DatasetError)
    refs: dict[tuple[str, str], dict[int, Any]] = {}
    lock = threading.Lock()

    def load(i: int) -> Image:
        seq_name, cam, idx = str(table.sequence[i]), str(table.camera[i]), int(table.frame[i])
        seq = dataset.sequence(seq_name)
        direct = getattr(seq, "frame", None)
        if callable(direct):
            return direct(cam, idx).load()  # type: ignore[no-any-return]
        with lock:
            if (seq_name, cam) not in refs:
                refs[(seq_name, cam)] = {f.index: f for f in seq.frames(cam)}
        ref = refs[(seq_name, cam)].get(idx)
        if ref is None:
            raise DatasetError(f"labels name frame {idx} of {seq_name}/{cam}, which the source does not have")
        return ref.load()  # type: ignore[no-any-return]

    return load


def frames_digest(dataset: Dataset, table: FrameTable) -> str:
    """Content digest of the frames of the table's sequences (what caches and checkpoints are keyed by)."""
    return dataset.digest(table.sequences())


def build_cache(
    dataset: Dataset, table: FrameTable, pre: PreprocessConfig, path: Path, workers: int = 2, desc: str = "cache",
    content: str | None = None,
) -> NDArray[np.uint8]:
    """``(N, H, W, C)`` uint8 memmap of the table's frames at network size; reused when its stamp matches
    (the preprocessing, the table's rows and the content of the frames, ``content`` when the caller has it).

    A killed build resumes: filled rows are recorded in ``<path>.filled.npy`` every few hundred frames.
    """
    from mucaslam.core.progress import progress_bar

    path = Path(path)
    content = content if content is not None else frames_digest(dataset, table)
    stamp = Stamp("train-cache", {"input": to_jsonable(pre), "n": len(table)},
                  {"rows": table.digest(), "frames": content})
    key = {"stage": stamp.stage, "config": stamp.config, "inputs": dict(stamp.inputs)}
    filled_path = path.with_suffix(".filled.npy")
    shape = (len(table), pre.height, pre.width, pre.channels)
    if stamp.check(path) is None:
        return np.load(path, mmap_mode="r")  # type: ignore[no-any-return]
    Stamp.clear(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial_key = path.with_suffix(".partial.json")
    resume = (
        path.exists() and filled_path.exists() and partial_key.exists()
        and json.loads(partial_key.read_text()) == json.loads(json.dumps(key, default=str))
    )
    if resume:
        images = np.load(path, mmap_mode="r+")
        filled = np.load(filled_path)
    else:
        images = np.lib.format.open_memmap(path, mode="w+", dtype=np.uint8, shape=shape)
        filled = np.zeros(len(table), dtype=bool)
        write_text_atomic(partial_key, json.dumps(key, default=str))
    todo = np.nonzero(~filled)[0]
    load = frame_loader(dataset, table)

    def work(i: int) -> int:
        images[i] = resize_frame(load(int(i)), pre)
        return int(i)

    with opencv_threads(1), ThreadPoolExecutor(max_workers=max(1, workers)) as pool, progress_bar(
        total=len(table), initial=len(table) - len(todo), desc=desc, unit="frame"
    ) as bar:
        for n, i in enumerate(pool.map(work, todo), 1):
            filled[i] = True
            bar.update()
            if n % 500 == 0:
                images.flush()
                with atomic_path(filled_path) as tmp, open(tmp, "wb") as fh:
                    np.save(fh, filled)
    images.flush()
    stamp.write(path)
    filled_path.unlink(missing_ok=True)
    partial_key.unlink(missing_ok=True)
    return np.load(path, mmap_mode="r")  # type: ignore[no-any-return]


# --- augmentation hooks --------------------------------------------------------------------------

Augment = Callable[[NDArray[np.uint8], np.random.Generator], NDArray[np.uint8]]
"""``(H, W, C)`` uint8 in, same shape out; randomness only from the generator (reproducible)."""


@dataclass(frozen=True)
class AugmentConfig:
    """Strengths of the built-in augmentations (off unless ``photometric`` / ``geometric``)."""

    photometric: bool = opt(False, "random brightness, contrast, gamma, noise and blur")
    geometric: bool = opt(False, "random horizontal flip, shift, rotation and scale")
    brightness: float = opt(0.25, "max brightness change, fraction of 255")
    contrast: float = opt(0.3, "max contrast change (factor 1 +- this)")
    gamma: float = opt(0.3, "max gamma change (exponent 1 +- this)")
    noise_std: float = opt(4.0, "max Gaussian noise std in grey levels")
    blur_prob: float = opt(0.2, "probability of a small Gaussian blur")
    max_shift: float = opt(0.06, "max translation, fraction of the size")
    max_rotate_deg: float = opt(6.0, "max rotation in degrees")
    max_scale: float = opt(0.1, "max zoom (factor 1 +- this)")


def photometric(cfg: AugmentConfig) -> Augment:
    def apply(img: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        x = img.astype(np.float32) / 255.0
        x = np.clip(x, 0, 1) ** float(np.exp(rng.uniform(-cfg.gamma, cfg.gamma)))
        gain = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)
        x = (x - 0.5) * gain + 0.5 + rng.uniform(-cfg.brightness, cfg.brightness)
        x = x * 255.0 + rng.normal(0, rng.uniform(0, cfg.noise_std), x.shape)
        out: NDArray[np.uint8] = np.clip(x, 0, 255).astype(np.uint8)
        if rng.random() < cfg.blur_prob:
            out = np.asarray(cv2.GaussianBlur(out, (0, 0), rng.uniform(0.5, 1.5)), dtype=np.uint8).reshape(img.shape)
        return out

    return apply


def geometric(cfg: AugmentConfig) -> Augment:
    def apply(img: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        h, w = img.shape[:2]
        if rng.random() < 0.5:
            img = img[:, ::-1]
        m = cv2.getRotationMatrix2D((w / 2, h / 2), rng.uniform(-cfg.max_rotate_deg, cfg.max_rotate_deg),
                                    rng.uniform(1 - cfg.max_scale, 1 + cfg.max_scale))
        m[:, 2] = m[:, 2] + rng.uniform(-cfg.max_shift, cfg.max_shift, 2) * np.array([w, h])
        out = cv2.warpAffine(np.ascontiguousarray(img), m, (w, h), borderMode=cv2.BORDER_REFLECT_101)
        return np.asarray(out, dtype=np.uint8).reshape(img.shape)

    return apply


def make_augment(cfg: AugmentConfig, extra: Iterable[Augment] = ()) -> Augment | None:
    """Chain geometric, then photometric, then any ``extra`` hooks; ``None`` when nothing is on."""
    steps = [*([geometric(cfg)] if cfg.geometric else []), *([photometric(cfg)] if cfg.photometric else []), *extra]
    if not steps:
        return None

    def apply(img: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        for step in steps:
            img = step(img, rng)
        return img

    return apply


# --- torch dataset -------------------------------------------------------------------------------


class FrameDataset(torch.utils.data.Dataset[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]):
    """Item ``i``: ``x`` float32 ``(C, H, W)``, ``label`` int64 (``n_good >= threshold``), ``log_count`` float32.

    ``images`` is ``(N, H, W, C)`` uint8 (the cache). Augmentation draws from a generator seeded by
    ``(seed, epoch, i)``, so a run is reproducible whatever the worker count; call :meth:`set_epoch`.
    """

    def __init__(
        self, images: NDArray[np.uint8], n_good: NDArray[np.int64], pre: PreprocessConfig, threshold: float,
        augment: Augment | None = None, seed: int = 0,
    ) -> None:
        if len(images) != len(n_good):
            raise DatasetError(f"{len(images)} images but {len(n_good)} labels")
        self.images, self.n_good, self.pre = images, np.asarray(n_good), pre
        self.threshold, self.augment, self.seed, self.epoch = threshold, augment, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.n_good)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        img = np.asarray(self.images[i])
        if self.augment is not None:
            img = self.augment(img, np.random.default_rng((self.seed, self.epoch, int(i))))
        x = normalise(img[None], self.pre)[0]
        n = int(self.n_good[i])
        label = torch.tensor(int(n >= self.threshold))
        return torch.from_numpy(x), label, torch.tensor(math.log1p(n), dtype=torch.float32)
