"""Degraded copies of sequences, relabelled: augmentation that keeps the labels true.

Ordinary photometric augmentation changes a frame but not its label, which teaches a network to *ignore*
blur, noise and under-exposure — the very things that make ORB lose features on a real camera. Here a
camera's imaging chain (exposure gain, gamma, sensor noise, motion blur, defocus, JPEG) is changed in
segments of consecutive frames, written as new sequences ``<seq>_d<k>`` of a folder dataset, and labelled
with the labelling code, so every degraded frame carries its own good-feature count.

``run(DegradeConfig(dataset=..., out=...)) -> Path`` writes ``<out>/`` with the original sequences (copies,
reflinks where the filesystem offers them) plus the degraded ones, and ``<out>/labels.parquet`` = the
original labels + labels of the degraded frames (computed in ``<out>.degraded/``, copied into ``<out>``).
Windows of ``window`` frames every ``period`` frames keep the copy small; each window's last frame has no
successor and no label. Rerunning resumes: existing frames and label parts are kept.
"""

from __future__ import annotations

import logging
import shutil
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import DatasetError
from mucaslam.core.outputs import holds_output_lock
from mucaslam.core.types import Image

log = logging.getLogger(__name__)


def random_params(rng: np.random.Generator, strength: float = 1.0) -> dict[str, float]:
    """One camera setting: exposure 0.3-1.8x, gamma, noise std, motion blur length/angle, defocus, JPEG."""
    s = strength
    return {
        "gain": float(np.exp(rng.uniform(-1.2, 0.6) * s)),
        "gamma": float(np.exp(rng.uniform(-0.4, 0.4) * s)),
        "noise": float(rng.uniform(0, 10) * s),
        "motion": float(rng.choice([0, 0, 3, 6, 10, 16]) * s),
        "angle": float(rng.uniform(0, 180)),
        "defocus": float(rng.choice([0.0, 0.0, 1.0, 2.0, 3.5]) * s),
        "jpeg": float(100 - rng.uniform(0, 70) * s),
    }


def degrade(img: Image, p: dict[str, float], seed: int) -> Image:
    """One camera's imaging chain applied to a clean frame (grey or BGR uint8, same shape out).

    Works in uint8 with OpenCV (LUT, filters, ``randn``): a few ms a frame, so it can run over whole
    sequences.
    """
    levels = np.arange(256, dtype=np.float64) / 255.0
    lut = np.clip(np.clip(levels * p["gain"], 0, 1) ** p["gamma"] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    u8 = np.asarray(cv2.LUT(img, lut), dtype=np.uint8)
    if p["motion"] >= 2:
        k = int(p["motion"])
        kern = np.zeros((k, k), np.float32)
        kern[k // 2, :] = 1.0 / k
        rot = cv2.getRotationMatrix2D(((k - 1) / 2, (k - 1) / 2), p["angle"], 1.0)
        kern = np.asarray(cv2.warpAffine(kern, rot, (k, k)), dtype=np.float32)
        kern /= max(float(kern.sum()), 1e-6)
        u8 = np.asarray(cv2.filter2D(u8, -1, kern), dtype=np.uint8)
    if p["defocus"] > 0.3:
        u8 = np.asarray(cv2.GaussianBlur(u8, (0, 0), p["defocus"]), dtype=np.uint8)
    if p["noise"] > 0:
        noise = np.empty(u8.shape, dtype=np.int16)
        cv2.setRNGSeed(int(seed) & 0x7FFFFFFF)
        cv2.randn(noise, 0.0, float(p["noise"]))  # type: ignore[call-overload]
        u8 = np.clip(u8.astype(np.int16) + noise, 0, 255).astype(np.uint8)
    if p["jpeg"] < 95:
        ok, buf = cv2.imencode(".jpg", u8, [cv2.IMWRITE_JPEG_QUALITY, int(p["jpeg"])])
        if ok:
            u8 = np.asarray(cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), dtype=np.uint8).reshape(u8.shape)
    return u8


@dataclass(frozen=True)
class DegradeConfig:
    """Which sequences to degrade and how much."""

    dataset: Path = opt(Path("data/paper"), "source dataset (folder layout, labelled)", cli=False, was=("data",))
    out: Path = opt(Path("data/paper_degraded"), "dataset to write (copies of the originals + degraded ones)",
                    flag=("-o", "--out"))
    sequences: tuple[str, ...] = opt(("seq2", "seq3"), "sequences to degrade (the training ones)")
    copies: int = opt(1, "degraded copies per sequence")
    window: int = opt(40, "consecutive frames per degraded window")
    period: int = opt(120, "a window starts every this many frames")
    segment: int = opt(20, "frames per camera setting inside a window (settings change between segments)")
    strength: float = opt(1.0, "scale of the degradations")
    clean_fraction: float = opt(0.2, "fraction of segments left clean (keeps good frames among the copies)")
    seed: int = opt(0, "seed of the settings and the noise")
    workers: int = opt(2, "threads degrading and writing frames")
    photo_pairs: int = opt(0, "also add this many labelled frame pairs cut from photos (sequence 'photos')")


PHOTO_SEQUENCE = "photos"


@dataclass(frozen=True)
class PhotoPairJob:
    """One clean photo pair (a view and its small-motion next view) and the camera setting to degrade it with."""

    first: Image
    second: Image
    params: dict[str, float]
    noise_seed: int

    def degraded(self) -> tuple[Image, Image]:
        """Both frames, grey, through the same camera setting (the noise differs frame to frame)."""
        from mucaslam.sources.images import to_gray

        return (degrade(to_gray(self.first), self.params, self.noise_seed),
                degrade(to_gray(self.second), self.params, self.noise_seed + 1))


def photo_pair_jobs(n: int, rng: np.random.Generator, strength: float, clean_fraction: float) -> list[PhotoPairJob]:
    """``n`` pairs from the photos the renderer also uses (:data:`mucaslam.synth.photos.PHOTOS_SEEN`; the unseen
    ones stay held out), each with a random camera setting; ``clean_fraction`` of them undegraded."""
    from mucaslam.synth.photos import PHOTOS_SEEN, photo_pairs

    jobs = []
    for _ in range(n):
        (a, b), = photo_pairs(PHOTOS_SEEN, 1, rng)
        params = random_params(rng, 0.0 if rng.random() < clean_fraction else strength)
        jobs.append(PhotoPairJob(a, b, params, int(rng.integers(1 << 30))))
    return jobs


def write_photo_pairs(config: DegradeConfig, root: Path, cameras: tuple[str, ...]) -> list[Any]:
    """Degraded photo pairs as sequence ``photos`` (camera ``k`` gets pairs ``k, k+C, ...``), labelled here.

    Pairs are 1 s apart, so only the first frame of a pair has a successor; its label comes from
    :func:`mucaslam.labels.orb.count_good`, the second frame carries ``NO_LABEL``. Grey, like the renderer.
    """
    from mucaslam.core.progress import progress_bar
    from mucaslam.labels import NO_LABEL, LabelConfig, count_good
    from mucaslam.labels.table import rows_table
    from mucaslam.sources.images import write_png

    rng = np.random.default_rng([config.seed, 7])
    cfg = LabelConfig(workers=1, progress=False)
    rows: dict[str, list[list[int]]] = {c: [[], [], [], [], []] for c in cameras}
    jobs = photo_pair_jobs(config.photo_pairs, rng, config.strength, config.clean_fraction)
    for i, job in enumerate(progress_bar(jobs, desc="photo pairs", unit="pair")):
        a, b = job.degraded()
        cam = cameras[i % len(cameras)]
        j = i // len(cameras)
        t0 = 1_000_000_000_000 + j * 1_000_000_000
        write_png(root / PHOTO_SEQUENCE / cam / f"{t0}.png", a)
        write_png(root / PHOTO_SEQUENCE / cam / f"{t0 + 50_000_000}.png", b)
        n_kp, n_match, n_good = count_good(a, b, cfg)
        for col, v in zip(rows[cam], (2 * j, t0, n_kp, n_match, n_good), strict=True):
            col.append(v)
        for col, v in zip(rows[cam], (2 * j + 1, t0 + 50_000_000, n_kp, NO_LABEL, NO_LABEL), strict=True):
            col.append(v)
    return [rows_table(PHOTO_SEQUENCE, cam, *cols[:5]) for cam, cols in rows.items() if cols[0]]


def _copy(src: Path, dst: Path) -> None:
    """An independent copy (a reflink where the filesystem offers one), never a hard link: a tool editing a
    frame of ``<out>`` in place must not reach the original dataset."""
    from mucaslam.core.atomic import copy_file_atomic

    if not dst.exists():
        copy_file_atomic(src, dst)


def _copy_tree(src: Path, dst: Path) -> None:
    for path in src.rglob("*"):
        if path.is_file():
            _copy(path, dst / path.relative_to(src))


def write_degraded(config: DegradeConfig, stage: Path) -> list[str]:
    """Write the degraded sequences into ``stage`` (folder layout); returns their names."""
    from mucaslam.core.progress import progress_bar
    from mucaslam.core.rig import load_rig, save_rig
    from mucaslam.sources.folder import open_folder
    from mucaslam.sources.images import write_png

    ds = open_folder(config.dataset)
    stage.mkdir(parents=True, exist_ok=True)
    save_rig(load_rig(config.dataset / "rig.yaml"), stage / "rig.yaml")
    jobs: list[tuple[Path, Path, dict[str, float], int]] = []
    names = []
    for s_idx, name in enumerate(config.sequences):
        seq = ds.sequence(name)
        for copy in range(config.copies):
            new = f"{name}_d{copy}"
            names.append(new)
            for c_idx, cam in enumerate(seq.rig.names):
                rng = np.random.default_rng([config.seed, s_idx, copy, c_idx])
                params = random_params(rng, config.strength)
                for i, ref in enumerate(seq.frames(cam)):
                    if (i % config.period) >= config.window:
                        continue
                    if i % config.segment == 0:
                        clean = rng.random() < config.clean_fraction
                        params = random_params(rng, 0.0 if clean else config.strength)
                    dst = stage / new / cam / f"{ref.timestamp_ns}.png"
                    jobs.append((Path(ref.origin), dst, params, int(rng.integers(1 << 30))))

    def work(job: tuple[Path, Path, dict[str, float], int]) -> None:
        src, dst, params, seed = job
        if dst.exists():
            return
        from mucaslam.sources.images import read_image

        write_png(dst, degrade(read_image(src), params, seed))

    cv2.setNumThreads(1)
    with ThreadPoolExecutor(max(1, config.workers)) as pool:
        list(progress_bar(pool.map(work, jobs), total=len(jobs), desc="degrade", unit="frame"))
    return names


@holds_output_lock
def run(config: DegradeConfig) -> Path:
    """Degrade, label and merge; returns ``config.out`` (a labelled folder dataset)."""
    import pyarrow as pa

    from mucaslam import labels
    from mucaslam.core.rig import load_rig
    from mucaslam.labels.table import read_config_json, read_labels_table, write_table_atomic

    src_labels = config.dataset / "labels.parquet"
    if not src_labels.exists():
        raise DatasetError(f"{config.dataset} has no labels.parquet; run `mucaslam label {config.dataset}` first")
    out = Path(config.out)
    stage = out.with_name(out.name + ".degraded")
    names = write_degraded(config, stage)
    label_cfg = labels.labels_config(src_labels)
    stage_labels = labels.run(labels.LabelRun(dataset=stage, labels=label_cfg))
    for path in sorted(p for p in config.dataset.iterdir() if p.is_dir() and not p.name.startswith(".")):
        _copy_tree(path, out / path.name)
    for name in names:
        _copy_tree(stage / name, out / name)
    shutil.copyfile(config.dataset / "rig.yaml", out / "rig.yaml")
    tables = [read_labels_table(src_labels), read_labels_table(stage_labels)]
    if config.photo_pairs > 0:
        shutil.rmtree(out / PHOTO_SEQUENCE, ignore_errors=True)  # regenerated whole: labels stay consistent
        tables += write_photo_pairs(config, out, load_rig(config.dataset / "rig.yaml").names)
        names.append(PHOTO_SEQUENCE)
    merged = pa.concat_tables([t.cast(tables[0].schema) for t in tables])
    meta = {**read_config_json(src_labels), "degraded": to_jsonable(config), "degraded_sequences": names}
    from mucaslam.labels.table import with_config

    write_table_atomic(with_config(merged, meta), out / "labels.parquet")
    log.info("wrote %s: the sequences of %s + degraded %s", out, config.dataset, names)
    return out


# What real cameras deliver besides their imaging chain: frame shapes (4:3, 16:9, 3:2 crops at several
# widths), colour or grey, and frame rates (the next frame 1-4 frames later).
ASPECTS = (4 / 3, 16 / 9, 3 / 2)
WIDTHS = (512, 640, 800)
GAPS = (1, 1, 1, 2, 4)


def random_framing(rng: np.random.Generator, size: tuple[int, int]) -> dict[str, float]:
    """A crop (aspect from :data:`ASPECTS`, 70-100 % of the frame's width) and an output width."""
    w, h = size
    aspect = float(rng.choice(ASPECTS))
    cw = min(w, round(h * aspect))
    cw = int(cw * rng.uniform(0.7, 1.0))
    ch = min(h, round(cw / aspect))
    return {"x": float(rng.integers(0, w - cw + 1)), "y": float(rng.integers(0, h - ch + 1)), "w": float(cw),
            "h": float(ch), "out_w": float(rng.choice(WIDTHS)), "grey": float(rng.random() < 0.5)}


def reframe(img: Image, f: dict[str, float]) -> Image:
    """The crop of :func:`random_framing` resized to its width, grey when asked (grey input stays grey)."""
    from mucaslam.sources.images import to_gray

    x, y, w, h = int(f["x"]), int(f["y"]), int(f["w"]), int(f["h"])
    crop = img[y:y + h, x:x + w]
    out_w = int(f["out_w"])
    out = np.asarray(cv2.resize(crop, (out_w, max(8, round(h * out_w / w))),
                                interpolation=cv2.INTER_AREA if out_w < w else cv2.INTER_LINEAR), np.uint8)
    return to_gray(out) if f["grey"] else out


if __name__ == "__main__":  # a library module, not an entry point: say which command runs it
    raise SystemExit("mucaslam.train.degrade has no command line of its own; run 'mucaslam augment DATASET --out DIR'")
