"""Real-frame evaluation: selectors on real recordings, as the frame sets a rig would hand them.

No public recording has six synchronised real cameras, so the frame sets are built from labelled real
sequences (any dataset; each sequence/camera stream is one *source*):

* **pseudo-rig**: set ``i`` holds frame ``i`` of every source (each source plays one camera of a rig,
  index-aligned); sets with fewer than two sources are left out. Switch-to-best on these sets is the
  paper's use: the cameras see different scenes.
* **within-source**: ``within_sets`` seeded random sets of ``set_size`` frames of one source (a rig whose
  cameras see the same kind of scene, the harder ranking).

Metrics per scorer: Spearman with ``n_good`` per source and pooled; pairwise ranking accuracy across
sources (pairs of frames of different sources in one pseudo-rig set) and within a source (pairs in the
within-source sets), over the pairs whose counts differ by at least 20 and 10 % (closer pairs are a tie
for a SLAM); switch-to-best as % of the oracle's mean good features on either kind of set.

Scorers: selector models (anything :class:`mucaslam.select.selector.Selector` opens: a features model or an
image network as ``.onnx``, ``.safetensors`` + sidecar or a run folder; ``default`` = the shipped one), the
cheap baselines (FAST count at 320 px without ORB's 16 px border, gradient energy at 160 px) and the
references that cost ORB (:mod:`mucaslam.evaluation.references`; NaN where undefined, left out there).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt
from mucaslam.core.errors import EvaluateError
from mucaslam.core.metrics import grouped_pct_of_oracle, spearman
from mucaslam.core.threads import opencv_threads
from mucaslam.core.types import Image
from mucaslam.labels.table import FrameTable, read_frame_table
from mucaslam.nets.cheap_scores import fast_count, gradient_energy
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
Sets = list[NDArray[np.int64]]
BASELINES = ("fast-320", "gradient")
HISTORY_REMOVED = "history removed"  # a temporal model scored on its single-frame cue (every frame a first frame)
MIN_DIFF, MIN_REL = 20, 0.1


@dataclass(frozen=True)
class RealEvalConfig:
    """Which frames, which scorers, which sets."""

    dataset: Path = opt(Path("data/real"), "labelled dataset of real sequences", cli=False, was=("data",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    labels: Path | None = opt(None, "labels Parquet (default <data>/labels.parquet)")
    sequences: tuple[str, ...] = opt((), "sequences to evaluate (default: every labelled one)")
    models: tuple[str, ...] = opt(("default",), "selector models to score ('default': the shipped one)")
    set_size: int = opt(6, "frames per within-source set (the paper's rig: 6 cameras)")
    within_sets: int = opt(200, "within-source sets drawn per source (fewer when it has few frames)")
    seed: int = opt(0, "seed of the within-source sets")
    workers: int = opt(2, "threads decoding and measuring frames")
    batch: int = opt(32, "frames per selector batch")


def source_ids(table: FrameTable) -> tuple[tuple[str, ...], NDArray[np.int64]]:
    """Source names (``sequence/camera``, or the sequence when it has one camera) and ``(N,)`` ids."""
    keys = np.char.add(np.char.add(table.sequence.astype(str), "/"), table.camera.astype(str))
    names, ids = np.unique(keys, return_inverse=True)
    sequences = [str(n).split("/")[0] for n in names]
    short = tuple(q if sequences.count(q) == 1 else str(n) for q, n in zip(sequences, names, strict=True))
    return short, np.asarray(ids, dtype=np.int64)


def pseudo_rig_sets(table: FrameTable) -> Sets:
    """Row indices of each pseudo-rig set: the ``i``-th labelled frame of every source, for every ``i``."""
    _, ids = source_ids(table)
    position = np.zeros(len(table), dtype=np.int64)
    for s in np.unique(ids):
        rows = np.flatnonzero(ids == s)
        position[rows[np.argsort(table.frame[rows], kind="stable")]] = np.arange(len(rows))
    sets = [np.flatnonzero(position == i) for i in range(int(position.max()) + 1 if len(position) else 0)]
    return [s for s in sets if len(np.unique(ids[s])) >= 2]


def within_source_sets(table: FrameTable, size: int, per_source: int, seed: int) -> Sets:
    """``per_source`` seeded sets of ``size`` distinct frames of each source (at most ``rows // 2`` sets)."""
    _, ids = source_ids(table)
    rng = np.random.default_rng(seed)
    sets: Sets = []
    for s in np.unique(ids):
        rows = np.flatnonzero(ids == s)
        if len(rows) < 2:
            continue
        k = min(size, len(rows))
        sets.extend(np.sort(rng.choice(rows, k, replace=False)) for _ in range(min(per_source, len(rows) // 2)))
    return sets


def _tied(a: float, b: float) -> bool:
    hi, lo = max(a, b), min(a, b)
    return hi - lo < MIN_DIFF or hi - lo < MIN_REL * hi


def pairwise_accuracy(scores: FloatArray, n_good: NDArray[np.int64], sets: Sets,
                      same_source: NDArray[np.int64] | None = None, across: bool = True) -> tuple[float, int]:
    """Share of decisive pairs within the sets that the scores order like the counts, and the pair count.

    ``same_source`` (``(N,)`` source ids): count only pairs of different sources (``across``) or of one
    source (not ``across``). A NaN score loses its pairs (the scorer said nothing).
    """
    correct = total = 0
    for rows in sets:
        for a in range(len(rows)):
            for b in range(a + 1, len(rows)):
                i, j = int(rows[a]), int(rows[b])
                if same_source is not None and (same_source[i] != same_source[j]) != across:
                    continue
                if _tied(float(n_good[i]), float(n_good[j])):
                    continue
                if not (np.isfinite(scores[i]) and np.isfinite(scores[j])):
                    continue
                total += 1
                correct += int((scores[i] - scores[j]) * (n_good[i] - n_good[j]) > 0)
    return (correct / total if total else float("nan")), total


def pct_of_oracle(scores: FloatArray, n_good: NDArray[np.int64], sets: Sets) -> float:
    """Switch-to-best (argmax score per set; NaN scores never chosen) as % of the best camera's mean."""
    if not sets:
        return float("nan")
    rows = np.concatenate([np.asarray(r, dtype=np.int64) for r in sets])
    groups = np.repeat(np.arange(len(sets)), [len(r) for r in sets])
    return grouped_pct_of_oracle(scores[rows], n_good[rows], groups)


def _finite_spearman(scores: FloatArray, n_good: NDArray[np.int64]) -> float:
    keep = np.isfinite(scores)
    return spearman(scores[keep], n_good[keep]) if keep.sum() >= 2 else float("nan")


def summarise(scores: FloatArray, table: FrameTable, rig: Sets, within: Sets) -> dict[str, Any]:
    """Every metric of one scorer on the table's rows (see the module docstring)."""
    names, ids = source_ids(table)
    across_acc, across_n = pairwise_accuracy(scores, table.n_good, rig, ids, across=True)
    within_acc, within_n = pairwise_accuracy(scores, table.n_good, within, ids, across=False)
    per_source = {}
    for k, name in enumerate(names):
        rows = np.flatnonzero(ids == k)
        sets = [s for s in within if ids[s[0]] == k]
        acc, n = pairwise_accuracy(scores, table.n_good, sets)
        per_source[name] = {"frames": len(rows), "spearman": _finite_spearman(scores[rows], table.n_good[rows]),
                            "pairwise_within": acc, "pairs": n, "pct_of_oracle_within": pct_of_oracle(
                                scores, table.n_good, sets)}
    return {
        "spearman": _finite_spearman(scores, table.n_good),
        "pairwise_across": across_acc, "pairs_across": across_n,
        "pairwise_within": within_acc, "pairs_within": within_n,
        "pct_of_oracle_rig": pct_of_oracle(scores, table.n_good, rig),
        "pct_of_oracle_within": pct_of_oracle(scores, table.n_good, within),
        "sources": per_source,
    }


Scorer = Callable[[Sequence[Image]], list[float]]


def model_scorer(model: str) -> tuple[str, Scorer]:
    """``(name, score frames)`` of a selector model path or run folder (``default``: the shipped model);
    a temporal model's frames are unrelated here, so it scores them on its single-frame cue (see
    :func:`stream_scores`)."""
    from mucaslam.select.selector import Selector

    selector = Selector.load(model)
    name = model_name(model, selector.meta.preset)

    def score(images: Sequence[Image]) -> list[float]:
        return [float(v) for v in selector.score_images(list(images))]

    return name, score


def model_name(model: str, preset: str) -> str:
    from mucaslam.select.selector import DEFAULT_NAME, is_default_model

    return DEFAULT_NAME if is_default_model(model) else f"{model} ({preset})"


def stream_scores(selector: Any, dataset: Any, table: FrameTable) -> FloatArray:
    """``(N,)`` scores of the table's rows by a temporal selector fed every frame of each camera stream in
    order, as ``mucaslam select`` and the live nodes feed it (each stream a fresh history)."""
    from mucaslam.core.types import FrameSet

    out = np.full(len(table), np.nan)
    keys = np.char.add(np.char.add(table.sequence.astype(str), "/"), table.camera.astype(str))
    for key in np.unique(keys):
        seq, cam = str(key).split("/", 1)
        rows = {int(table.frame[i]): int(i) for i in np.flatnonzero(keys == key)}
        selector.reset()
        for ref in dataset.sequence(seq).frames(cam):
            score = selector.score(FrameSet(ref.index, ref.timestamp_ns, {cam: ref}))[0].score
            if (i := rows.get(ref.index)) is not None:
                out[i] = score
    return out


def baseline_scorers() -> dict[str, Scorer]:
    return {
        "fast-320": lambda images: [fast_count(im, 320, border=16) for im in images],
        "gradient": lambda images: [gradient_energy(im) for im in images],
    }


def score_frames(load: Callable[[int], Image], n: int, scorers: Mapping[str, Scorer], batch: int,
                 workers: int) -> dict[str, FloatArray]:
    """``{name: (n,)}``: every frame decoded once (in order, ``batch`` at a time) and scored by each scorer."""
    from mucaslam.core.progress import progress_bar

    out = {name: np.full(n, np.nan) for name in scorers}
    with opencv_threads(1), ThreadPoolExecutor(max(1, workers)) as pool:
        for lo in progress_bar(range(0, n, batch), desc="score real frames", unit="batch", disable=n <= batch):
            hi = min(n, lo + batch)
            images = list(pool.map(load, range(lo, hi)))
            for name, fn in scorers.items():
                out[name][lo:hi] = fn(images)
    return out


def run_evaluation(config: RealEvalConfig, table: FrameTable | None = None) -> dict[str, Any]:
    """Score the real frames with every scorer and summarise; ``table``: only these labelled rows (a
    held-out part of the labels) instead of ``config.sequences``."""
    from mucaslam.evaluation.references import reference_scores
    from mucaslam.labels import labels_file
    from mucaslam.train.dataset import frame_loader

    labels = Path(config.labels or labels_file(config.dataset))
    if not labels.exists():
        raise EvaluateError(f"labels {labels} do not exist; run `mucaslam label {config.dataset}` first")
    full = read_frame_table(labels)
    if table is None:
        table = full.only(config.sequences) if config.sequences else full
    if len(table) == 0:
        raise EvaluateError(f"{labels} holds no labelled frames of {list(config.sequences)}")
    from mucaslam.select.selector import Selector

    dataset = config.source.open(config.dataset)
    selectors = {m: Selector.load(m) for m in config.models}
    temporal = {m: s for m, s in selectors.items() if s.history is not None}
    scorers: dict[str, Scorer] = {}
    for m in config.models:  # a temporal model's unrelated frames: its single-frame cue, beside its stream scores
        name, fn = model_scorer(m)
        scorers[f"{name}, {HISTORY_REMOVED}" if m in temporal else name] = fn
    scorers.update(baseline_scorers())
    load = frame_loader(dataset, table)
    scores = score_frames(load, len(table), scorers, config.batch, config.workers)
    for m, sel in temporal.items():
        scores[model_name(m, sel.meta.preset)] = stream_scores(sel, dataset, table)
        if sel.history is not None:
            log.info("%s: %s", m, ", ".join(f"{k} {v}" for k, v in sel.history.counts.items() if v))
    scores.update(reference_scores(labels, table, full))
    rig = pseudo_rig_sets(table)
    within = within_source_sets(table, config.set_size, config.within_sets, config.seed)
    names, _ = source_ids(table)
    log.info("%d real frames of %d sources: %d pseudo-rig sets, %d within-source sets", len(table), len(names),
             len(rig), len(within))
    return {
        "frames": len(table), "sources": list(names), "pseudo_rig_sets": len(rig), "within_sets": len(within),
        "methods": {name: summarise(np.asarray(s, np.float64), table, rig, within) for name, s in scores.items()},
    }
