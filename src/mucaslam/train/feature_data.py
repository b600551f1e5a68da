"""Training data of the ``features-mlp`` selector: measured labelled frames and labelled photo sets.

:func:`measure` decodes each labelled frame once and caches its :mod:`mucaslam.nets.measurements` row per
sequence (``<cache>/<sequence>.npz`` with a :class:`~mucaslam.core.stamps.Stamp` of the measurement config,
the sequence's labels and the content of its frames, written atomically: an interrupted run keeps the
sequences it finished). :func:`photo_sets` makes groups of six
degraded photo views labelled with the labelling code. The table helpers (:func:`split_tail`,
:func:`concat_tables`), :func:`drop_history`, :func:`set_probabilities` and :func:`real_provenance` shape what the
fit sees and records. Torch-free; :mod:`mucaslam.train.features` fits on what these return.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.atomic import atomic_path
from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import TrainError
from mucaslam.core.sequence import Dataset
from mucaslam.core.stamps import Stamp
from mucaslam.core.threads import opencv_threads
from mucaslam.labels.table import FrameTable
from mucaslam.nets.measurements import (
    FEATURES_VERSION,
    FeatureConfig,
    feature_names,
    frame_features,
    single_frame_names,
)
from mucaslam.train.dataset import frame_loader


def sequence_stamp(table: FrameTable, fcfg: FeatureConfig, content: str) -> Stamp:
    """What a sequence's cached measurements were computed from: the measurement config and version, its
    rows and the content digest of its frames."""
    return Stamp("measure", {"features": to_jsonable(fcfg), "version": FEATURES_VERSION},
                 {"rows": table.digest(), "frames": content})


def measure(
    dataset: Dataset, table: FrameTable, fcfg: FeatureConfig, cache_dir: Path, workers: int,
    digests: Mapping[str, str] | None = None,
) -> NDArray[np.float32]:
    """``(N, F)`` measurements of the table's rows, per sequence from the cache when its stamp matches.

    ``digests`` are the sequences' frame digests (``Dataset.digest([seq])``) when the caller has them already."""
    from mucaslam.core.progress import progress_bar

    out: list[NDArray[np.float32]] = []
    order: list[NDArray[np.int64]] = []
    for seq in table.sequences():
        rows = np.flatnonzero(table.sequence == seq)
        part = table.take(rows)
        path = cache_dir / f"{seq}.npz"
        content = digests[seq] if digests is not None and seq in digests else dataset.digest([seq])
        stamp = sequence_stamp(part, fcfg, content)
        if stamp.check(path) is None:
            with np.load(path) as cached:
                out.append(cached["features"])
                order.append(rows)
                continue
        Stamp.clear(path)
        if fcfg.temporal is not None:
            arr = _measure_streams(dataset, part, fcfg, workers)
        else:
            load = frame_loader(dataset, part)

            def work(i: int, load: Any = load) -> NDArray[np.float32]:
                return frame_features(load(i), fcfg)

            with opencv_threads(1), ThreadPoolExecutor(max(1, workers)) as pool:
                feats = list(progress_bar(pool.map(work, range(len(part))), total=len(part),
                                          desc=f"measure {seq}", unit="frame"))
            arr = np.stack(feats).astype(np.float32)
        cache_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, features=arr)
        stamp.write(path)
        out.append(arr)
        order.append(rows)
    result = np.zeros((len(table), out[0].shape[1]), dtype=np.float32)
    for rows, arr in zip(order, out, strict=True):
        result[rows] = arr
    return result


def _measure_streams(dataset: Dataset, part: FrameTable, fcfg: FeatureConfig, workers: int) -> NDArray[np.float32]:
    """Measurements of one sequence's rows with their temporal entries: every frame of each camera stream,
    labelled or not, goes through one :class:`~mucaslam.nets.temporal.CameraHistory` in stream order (the
    selector's history), cameras in parallel."""
    from mucaslam.nets.temporal import CameraHistory

    if fcfg.temporal is None:
        raise ValueError("_measure_streams needs a temporal feature config")
    temporal = fcfg.temporal
    sequence = dataset.sequence(str(part.sequence[0]))
    arr = np.zeros((len(part), len(feature_names(fcfg))), dtype=np.float32)
    first = len(single_frame_names(fcfg))

    def stream(cam: str) -> None:
        rows = {int(part.frame[i]): i for i in np.flatnonzero(part.camera == cam)}
        history = CameraHistory(temporal)
        for ref in sequence.frames(cam):
            image = ref.load()
            row, _ = history.update(image, ref.timestamp_ns, ref.index)
            if (i := rows.get(ref.index)) is not None:
                arr[i] = frame_features(image, fcfg)
                arr[i, first:] = row

    with opencv_threads(1), ThreadPoolExecutor(max(1, workers)) as pool:
        list(pool.map(stream, part.cameras()))
    return arr


def frame_periods(table: FrameTable) -> dict[str, float]:
    """``min`` / ``median`` / ``max`` over the table's camera streams of their median frame period, seconds
    (what a temporal model's sidecar records as the rates it was trained at)."""
    keys = np.char.add(np.char.add(table.sequence.astype(str), "/"), table.camera.astype(str))
    periods = []
    for k in np.unique(keys):
        rows = np.flatnonzero(keys == k)
        order = rows[np.argsort(table.frame[rows])]
        steps = np.diff(table.timestamp_ns[order]) / np.maximum(1, np.diff(table.frame[order]))
        if len(steps):
            periods.append(float(np.median(steps)) / 1e9)
    if not periods:
        return {}
    return {"min": min(periods), "median": float(np.median(periods)), "max": max(periods)}


def photo_sets(n_sets: int, seed: int, strength: float, fcfg: FeatureConfig, cache_dir: Path, workers: int
               ) -> tuple[NDArray[np.float32], NDArray[np.int64], NDArray[np.int64]]:
    """``n_sets`` x 6 labelled photo views: ``(N, F)`` measurements, ``(N,)`` n_good, ``(N,)`` set ids.

    Only :data:`mucaslam.synth.photos.PHOTOS_SEEN` (the renderer's posters), so the unseen photos stay held out
    for :mod:`mucaslam.heldout`. Each view gets its own camera degradation (20 % stay clean), applied to
    both frames of its pair like a camera's settings; cached in ``cache_dir`` by the arguments.
    """
    from mucaslam.core.progress import progress_bar
    from mucaslam.labels import LabelConfig, count_good
    from mucaslam.synth.photos import PHOTOS_SEEN
    from mucaslam.train.degrade import PhotoPairJob, photo_pair_jobs

    stamp = Stamp("photo-sets", {"sets": n_sets, "seed": seed, "strength": strength, "features": to_jsonable(fcfg),
                                 "version": FEATURES_VERSION, "photos": list(PHOTOS_SEEN)})
    path = cache_dir / f"photos_{n_sets}_{seed}.npz"
    if stamp.check(path) is None:
        with np.load(path) as cached:
            return cached["features"], cached["n_good"], cached["groups"]
    Stamp.clear(path)
    label_cfg = LabelConfig(workers=1, progress=False)
    jobs = photo_pair_jobs(6 * n_sets, np.random.default_rng([seed, 11]), strength, clean_fraction=0.2)

    def work(job: PhotoPairJob) -> tuple[NDArray[np.float32], int]:
        a, b = job.degraded()
        return frame_features(a, fcfg), int(count_good(a, b, label_cfg)[2])

    with opencv_threads(1), ThreadPoolExecutor(max(1, workers)) as pool:
        done = list(progress_bar(pool.map(work, jobs), total=len(jobs), desc="photo sets", unit="view"))
    feats = np.stack([f for f, _ in done]).astype(np.float32)
    n_good = np.asarray([n for _, n in done], dtype=np.int64)
    groups = np.repeat(np.arange(n_sets, dtype=np.int64), 6)
    cache_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, features=feats, n_good=n_good, groups=groups)
    stamp.write(path)
    return feats, n_good, groups


def group_ids(table: FrameTable) -> NDArray[np.int64]:
    """``(N,)`` frame-set id per row: rows of one sequence with the same frame index."""
    keys = np.char.add(np.char.add(table.sequence.astype(str), "/"), table.frame.astype(str))
    _, ids = np.unique(keys, return_inverse=True)
    return np.asarray(ids, dtype=np.int64)


def real_sets(dataset: Dataset, table: FrameTable, n_sets: int, seed: int, strength: float, fcfg: FeatureConfig,
              cache_dir: Path, workers: int, size: int = 6, content: str = "") -> tuple[
                  NDArray[np.float32], NDArray[np.int64], NDArray[np.int64]]:
    """``n_sets`` x ``size`` labelled views cut from real frames: ``(N, F)``, ``(N,)`` n_good, ``(N,)`` set ids.

    Half the sets hold frames of one source (a sequence/camera stream), half frames of different sources
    (a pseudo-rig). Each view is a frame and the frame 1-4 frames later (a lower frame rate), both
    reframed (crop to 4:3 / 16:9 / 3:2, width 512-800, colour or grey) and degraded with one camera
    setting (:mod:`mucaslam.train.degrade`, 20 % clean, JPEG among them), labelled with the labelling code.
    ``content`` is the frames' digest when the caller has it already (else it is computed here).
    """
    from mucaslam.core.progress import progress_bar
    from mucaslam.labels.orb import LabelConfig, count_good
    from mucaslam.nets.temporal import temporal_row, thumbnail
    from mucaslam.train.degrade import GAPS, degrade, random_framing, random_params, reframe

    stamp = Stamp("real-sets", {"sets": n_sets, "seed": seed, "strength": strength, "size": size,
                                "features": to_jsonable(fcfg), "version": FEATURES_VERSION},
                  {"rows": table.digest(), "frames": content or dataset.digest(sorted(set(table.sequences())))})
    path = cache_dir / f"real_{n_sets}_{seed}.npz"
    if stamp.check(path) is None:
        with np.load(path) as cached:
            return cached["features"], cached["n_good"], cached["groups"]
    Stamp.clear(path)
    keys = np.char.add(np.char.add(table.sequence.astype(str), "/"), table.camera.astype(str))
    streams = [rows[np.argsort(table.frame[rows])] for k in np.unique(keys) if len(rows := np.flatnonzero(keys == k))
               > max(GAPS)]
    if not streams:
        raise ValueError(f"real sets need a source with more than {max(GAPS)} labelled frames")
    rng = np.random.default_rng([seed, 23])
    jobs: list[tuple[int, int, dict[str, float], int, int]] = []
    for k in range(n_sets):
        across = k % 2 == 1 and len(streams) > 1
        picks = rng.choice(len(streams), size, replace=len(streams) < size) if across else \
            np.full(size, rng.integers(len(streams)))
        for s in picks:
            gap = int(rng.choice(GAPS))
            pos = int(rng.integers(len(streams[s]) - gap))
            params = random_params(rng, 0.0 if rng.random() < 0.2 else strength)
            jobs.append((int(streams[s][pos]), int(streams[s][pos + gap]), params, int(rng.integers(1 << 30)),
                         int(streams[s][pos - gap]) if pos >= gap else -1))
    load = frame_loader(dataset, table)
    label_cfg = LabelConfig(workers=1, progress=False)

    def work(job: tuple[int, int, dict[str, float], int, int]) -> tuple[NDArray[np.float32], int]:
        first, second, params, noise, before = job
        a0 = load(first)
        framing = random_framing(np.random.default_rng(noise), (a0.shape[1], a0.shape[0]))
        a = degrade(reframe(a0, framing), params, noise)
        b = degrade(reframe(load(second), framing), params, noise + 1)
        feats = frame_features(a, fcfg)
        if fcfg.temporal is not None and before >= 0:  # the view's previous frame at its (lower) frame rate
            prev = degrade(reframe(load(before), framing), params, noise - 1)
            feats[len(single_frame_names(fcfg)):] = temporal_row(thumbnail(prev, fcfg.temporal),
                                                                 thumbnail(a, fcfg.temporal), fcfg.temporal)
        return feats, int(count_good(a, b, label_cfg)[2])

    with opencv_threads(1), ThreadPoolExecutor(max(1, workers)) as pool:
        done = list(progress_bar(pool.map(work, jobs), total=len(jobs), desc="real sets", unit="view"))
    feats = np.stack([f for f, _ in done]).astype(np.float32)
    n_good = np.asarray([n for _, n in done], dtype=np.int64)
    groups = np.repeat(np.arange(n_sets, dtype=np.int64), size)
    cache_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, features=feats, n_good=n_good, groups=groups)
    stamp.write(path)
    return feats, n_good, groups


def drop_history(x: NDArray[np.float32], fcfg: FeatureConfig, share: float, seed: int) -> NDArray[np.float32]:
    """``x`` with the temporal entries of a seeded ``share`` of its rows with history set to the fallback (0)."""
    if fcfg.temporal is None or share <= 0:
        return x
    first = len(single_frame_names(fcfg))
    rows = np.flatnonzero(x[:, first] > 0)
    picked = rows[np.random.default_rng([seed, 31]).random(len(rows)) < share]
    out = x.copy()
    out[picked, first:] = 0.0
    return out


def split_tail(table: FrameTable, fraction: float) -> tuple[FrameTable, FrameTable]:
    """Each ``sequence/camera`` stream's frames before and from its last ``fraction`` (by frame index)."""
    if not 0.0 < fraction < 1.0:
        raise TrainError(f"--val-tail {fraction} must be in (0, 1)")
    keys = np.char.add(np.char.add(table.sequence.astype(str), "/"), table.camera.astype(str))
    tail = np.zeros(len(table), dtype=bool)
    for k in np.unique(keys):
        rows = np.flatnonzero(keys == k)
        cut = np.sort(table.frame[rows])[int(len(rows) * (1.0 - fraction))] if len(rows) > 1 else np.inf
        tail[rows] = table.frame[rows] >= cut
    return table.take(~tail), table.take(tail)


def concat_tables(a: FrameTable, b: FrameTable) -> FrameTable:
    def cat(name: str) -> NDArray[Any]:
        return np.concatenate([getattr(a, name), getattr(b, name)])

    return FrameTable(cat("sequence"), cat("camera"), cat("frame"), cat("timestamp_ns"), cat("n_good"),
                      origin=a.origin or b.origin)


def real_provenance(real: Path, sequences: tuple[str, ...]) -> dict[str, Any]:
    """What the real training frames were and under which licence (from ``<real>/sources.json`` when there)."""
    info: dict[str, Any] = {"data": str(real), "sequences": list(sequences)}
    path = Path(real) / "sources.json"
    if path.exists():
        entries = {e.get("name"): e for e in json.loads(path.read_text()) if isinstance(e, dict)}
        info["sources"] = {q: {k: entries[q][k] for k in ("source", "licence", "scene") if k in entries[q]}
                           for q in sequences if q in entries}
    return info


def set_probabilities(photo_sets: NDArray[np.bool_], share: float) -> NDArray[np.float64] | None:
    """Sampling probability per frame set so that photo sets make ``share`` of the draws (None: uniform)."""
    n_photo = int(photo_sets.sum())
    if share <= 0 or n_photo == 0 or n_photo == len(photo_sets):
        return None
    return np.where(photo_sets, share / n_photo, (1.0 - share) / (len(photo_sets) - n_photo))
