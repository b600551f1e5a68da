"""``mucaslam evaluate``: the paper's Table I and switch-to-best, beside cheap hand-made baselines.

One pass over the labelled frames of the evaluated sequences (default: the model's validation
sequences) decodes each frame once and scores it three ways: the network (through the
:class:`~mucaslam.select.selector.Selector`, so with the same preprocessing and backend as ``select``), a
FAST corner count on a downscaled grey image, and the gradient energy of that image; a seeded random
score is the floor.
Results: ``frame_scores.parquet`` (one row per frame), ``evaluation.json``, PNG plots and
``report.md`` / ``report.html`` in the output folder. The switch logic is the policy module's
(:func:`mucaslam.select.policy.switch_to_best`), so other policies are scored the same way.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import EvaluateError
from mucaslam.core.metrics import binary_metrics, roc_auc, spearman
from mucaslam.core.sequence import Dataset
from mucaslam.core.stamps import Stamp, digest_file, digest_files, digest_json
from mucaslam.core.threads import opencv_threads
from mucaslam.core.types import Image
from mucaslam.evaluation.references import best_f1, reference_scores
from mucaslam.labels import labels_file
from mucaslam.labels.table import FrameTable, read_frame_table
from mucaslam.nets.cheap_scores import fast_count, gradient_energy
from mucaslam.select.policy import SwitchStats, switch_stats, switch_to_best
from mucaslam.select.selector import Selector, SelectorConfig, is_default_model, resolve_model
from mucaslam.sources.options import SourceConfig
from mucaslam.train.dataset import frame_loader

log = logging.getLogger(__name__)

METHODS = ("network", "fast", "fast-fine", "gradient", "random")  # always there; a temporal network adds SINGLE
SINGLE = "network, history removed"  # a temporal network on its single-frame cue (a camera's first or dropped frame)
CHEAP = ("fast", "fast-fine", "gradient")  # the hand-made scores a network must beat


@dataclass(frozen=True)
class EvaluateConfig:
    model: Path = opt(Path("runs/train"), "run folder or model file (.safetensors / .pt)", cli=False)
    dataset: Path | None = opt(None, "dataset (default: the one the model was trained on)", flag="--dataset",
                               aliases=("--data",), was=("data",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    labels: Path | None = opt(None, "labels Parquet (default <data>/labels.parquet)")
    sequences: tuple[str, ...] = opt((), "sequences to evaluate (default: the model's validation sequences)")
    out: Path | None = opt(None, "output folder (default <run folder>/eval)", flag=("-o", "--out"))
    frame_stride: int = opt(1, "evaluate every k-th frame of each camera (frame index % k == 0); 1 = all")
    batch_size: int = opt(64, "frames per network batch")
    device: str = opt("auto", "auto, cpu or cuda")
    cheap_width: int = opt(160, "width of the downscaled grey image the cheap scores use")
    fine_width: int = opt(320, "width of the second FAST count (fast-fine: the finest level features-mlp sees)")
    fine_border: int = opt(16, "border of fast-fine left out, as ORB and features-mlp leave it out (0: none)")
    fast_threshold: int = opt(20, "FAST threshold of the corner-count baseline")
    seed: int = opt(0, "seed of the random baseline")
    workers: int = opt(2, "threads decoding frames")
    overwrite: bool = opt(False, "recompute even if results with the same inputs exist")
    recording: Path | None = opt(None, "link this Rerun recording from the report (default: any .rrd in the output)")
    compare: tuple[str, ...] = opt((), "other models scored beside the network, each as select runs it (with its "
                                       "history when temporal; 'default': the shipped one), e.g. a previous default")


@dataclass(frozen=True)
class NetworkScorer:
    """How ``evaluate`` scores frames with one model: per-frame preparation (run in the decoding threads),
    then one call per batch of prepared frames -> ``(B,)`` scores; plus what the report says about it."""

    preset: str
    input_note: str
    threshold: float
    score_threshold: float
    prepare: Callable[[Image], NDArray[Any]]
    run_batch: Callable[[NDArray[Any]], NDArray[np.float64]]
    # a temporal model: (dataset, table) -> (N,) scores from whole camera streams fed through its history
    streams: Callable[[Dataset, FrameTable], NDArray[np.float64]] | None = None


def selector_scorer(selector: Selector) -> NetworkScorer:
    """Any model the Selector opens (features-mlp on numpy, an exported ``.onnx``, an image network on
    PyTorch): frames are prepared in the decoding threads and scored in batches, as ``select`` scores them."""
    from mucaslam.evaluation.real import stream_scores

    meta = selector.meta
    streams = None if selector.history is None else partial(stream_scores, selector)
    return NetworkScorer(meta.preset, meta.input_note, meta.threshold, meta.score_threshold, selector.prepare,
                         lambda batch: np.asarray(selector.score_prepared(batch), dtype=np.float64), streams)


def score_frames(
    scorer: NetworkScorer, dataset: Dataset, table: FrameTable, cfg: EvaluateConfig
) -> dict[str, NDArray[np.float64]]:
    """``(N,)`` scores of every table row for each of :data:`METHODS`; each frame is decoded once."""
    from mucaslam.core.progress import progress_bar

    load = frame_loader(dataset, table)

    def work(i: int) -> tuple[NDArray[Any], float, float, float]:
        img = load(i)
        fast_score = fast_count(img, cfg.cheap_width, cfg.fast_threshold)
        fine = fast_count(img, cfg.fine_width, cfg.fast_threshold, cfg.fine_border)
        return scorer.prepare(img), fast_score, fine, gradient_energy(img, cfg.cheap_width)

    net: list[NDArray[np.float64]] = []
    fast, fast_fine, grad = [], [], []
    pending: list[NDArray[Any]] = []

    def flush() -> None:
        if pending:
            net.append(scorer.run_batch(np.stack(pending)))
            pending.clear()

    with opencv_threads(1), ThreadPoolExecutor(max(1, cfg.workers)) as pool:
        for small, f, ff, g in progress_bar(pool.map(work, range(len(table))), total=len(table), desc="evaluate",
                                    unit="frame"):
            pending.append(small)
            fast.append(f)
            fast_fine.append(ff)
            grad.append(g)
            if len(pending) >= cfg.batch_size:
                flush()
        flush()
    rng = np.random.default_rng(cfg.seed)
    network = np.concatenate(net).astype(np.float64) if net else np.zeros(0)
    single: dict[str, NDArray[np.float64]] = {}
    if scorer.streams is not None:  # the temporal model reads each camera's previous frame, as select does
        single = {SINGLE: network}  # the batch above had no history: every frame on its single-frame cue
        network = scorer.streams(dataset, table)
    return {
        "network": network,
        **single,
        "fast": np.asarray(fast, np.float64),
        "fast-fine": np.asarray(fast_fine, np.float64),
        "gradient": np.asarray(grad, np.float64),
        "random": rng.random(len(table)),
    }


def compare_name(model: str) -> str:
    """A compared model's row name: ``default`` for the shipped one, else its folder and file name."""
    return "compare: shipped default" if is_default_model(model) else f"compare: {Path(model).parent.name}/" \
        f"{Path(model).name}"


def compare_scores(model: str, dataset: Dataset, table: FrameTable, cfg: EvaluateConfig) -> NDArray[np.float64]:
    """``(N,)`` scores of another model, as ``select`` runs it: a temporal one over whole camera streams through
    its history, a single-frame one frame by frame in batches."""
    from mucaslam.evaluation.real import stream_scores

    selector = Selector.load(resolve_model(model))
    if selector.history is not None:
        return np.asarray(stream_scores(selector, dataset, table), dtype=np.float64)
    load = frame_loader(dataset, table)
    with opencv_threads(1), ThreadPoolExecutor(max(1, cfg.workers)) as pool:
        prepared = list(pool.map(lambda i: selector.prepare(load(i)), range(len(table))))
    out = [selector.score_prepared(np.stack(prepared[k:k + cfg.batch_size]))
           for k in range(0, len(prepared), cfg.batch_size)]
    return np.concatenate(out).astype(np.float64) if out else np.zeros(0)


def grids(
    dataset: Dataset, table: FrameTable, values: dict[str, NDArray[np.float64]], sequence: str
) -> tuple[NDArray[np.int64], tuple[str, ...], NDArray[np.bool_], dict[str, NDArray[np.float64]]]:
    """Synchronise one sequence: timestamps ``(T,)``, cameras, present ``(T, C)`` and ``(T, C)`` grids.

    Only frame sets with at least one labelled frame are kept.
    """
    seq = dataset.sequence(sequence)
    plan = seq.sync()
    cols = zip(table.sequence, table.camera, table.frame, strict=True)
    rows = {(str(c), int(f)): i for i, (s, c, f) in enumerate(cols) if s == sequence}
    idx = np.full(plan.indices.shape, -1, dtype=np.int64)
    for k, cam in enumerate(plan.cameras):
        for t, frame in enumerate(plan.indices[:, k]):
            if frame >= 0:
                idx[t, k] = rows.get((cam, int(frame)), -1)
    keep = (idx >= 0).any(axis=1)  # frame sets with no labelled frame (e.g. skipped by a stride) are left out
    idx = idx[keep]
    present = idx >= 0
    out = {name: np.where(present, v[np.clip(idx, 0, None)], np.nan) for name, v in values.items()}
    return plan.timestamps[keep], plan.cameras, present, out


def table_one(
    table: FrameTable, net_scores: NDArray[np.float64], threshold: float, s_threshold: float
) -> dict[str, Any]:
    """Accuracy, F1, ROC-AUC per camera, their mean, and the pooled confusion matrix."""
    labels = table.n_good >= threshold
    per_camera = {}
    for cam in table.cameras():
        sel = table.camera == cam
        per_camera[cam] = asdict(binary_metrics(labels[sel], net_scores[sel], s_threshold))
    pooled = asdict(binary_metrics(labels, net_scores, s_threshold))
    mean = {k: _nanmean([m[k] for m in per_camera.values()]) for k in ("accuracy", "f1", "roc_auc")}
    return {"per_camera": per_camera, "mean": mean, "pooled": pooled}


def _nanmean(values: list[float]) -> float:
    """Mean over the cameras where a metric is defined (ROC-AUC is not for a one-class camera)."""
    finite = [v for v in values if not np.isnan(v)]
    return float(np.mean(finite)) if finite else float("nan")


def out_folder(config: EvaluateConfig) -> Path:
    """Where the report goes: ``--out``, else ``<run folder>/eval`` (the shipped model lives inside the installed
    package: its report goes to ``runs/eval_default`` in the working directory)."""
    if config.out:
        return Path(config.out)
    model_path = resolve_model(config.model)
    run_dir = model_path if model_path.is_dir() else model_path.parent
    return Path("runs/eval_default") if is_default_model(config.model) else run_dir / "eval"


def run(config: EvaluateConfig) -> Path:
    """As :func:`_run`, holding the report folder's write lock (:func:`mucaslam.core.outputs.output_lock`): one
    run at a time writes it; a second waits briefly, then refuses naming the first."""
    from mucaslam.core.outputs import output_lock

    with output_lock(out_folder(config)):
        return _run(config)


def _run(config: EvaluateConfig) -> Path:
    """Evaluate and write the report; returns the output folder (skips when already done)."""
    from mucaslam.core.atomic import write_text_atomic
    from mucaslam.evaluation.report import recordings, write_report
    from mucaslam.nets.cnn import pick_device
    from mucaslam.nets.sidecar import read_sidecar, sidecar_path

    if config.fine_border < 0 or config.cheap_width < 8 or config.fine_width < 8:
        raise EvaluateError(f"--fine-border {config.fine_border} must be >= 0 and --cheap-width {config.cheap_width} / "
                            f"--fine-width {config.fine_width} >= 8 pixels")
    model_path = resolve_model(config.model)
    run_dir = model_path if model_path.is_dir() else model_path.parent
    out = out_folder(config)
    weights = run_dir / "model.safetensors" if model_path.is_dir() else model_path
    training: dict[str, Any] = {}
    if weights.suffix in (".safetensors", ".onnx") and sidecar_path(weights).exists():
        training = read_sidecar(weights).get("training", {})
    data = config.dataset or (Path(training["data"]) if "data" in training else None)
    if data is None:
        raise EvaluateError(f"no dataset given and {weights} does not name one; pass --dataset")
    sequences = config.sequences or tuple(training.get("val_sequences", ()))
    if not sequences:
        raise EvaluateError("no sequences to evaluate; pass --sequences")
    labels_path = Path(config.labels or labels_file(data))
    if not labels_path.is_file():
        raise EvaluateError(f"no labels file at {labels_path}; run 'mucaslam label {data}' or pass --labels")
    model_files = [p for p in (weights, sidecar_path(weights)) if p.is_file()]
    model_files = model_files or sorted(f for f in run_dir.iterdir() if f.is_file())
    dataset = config.source.open(Path(data))
    # Content digests, never timestamps: a retrained model, relabelled data or replaced frames recompute.
    inputs = {"model": digest_files(model_files), "labels": digest_file(labels_path),
              "frames": dataset.digest(sequences)}
    names = [compare_name(other) for other in config.compare]
    if len(set(names)) < len(names):  # one row per name: a second model of that name would replace the first
        same = next(n for n in names if names.count(n) > 1)
        raise EvaluateError(f"--compare {' '.join(config.compare)}: two models get the row {same!r}; copy one "
                            "into a folder of another name")
    for other in config.compare:  # a retrained compared model recomputes too
        path = resolve_model(other)
        if not path.exists():
            raise EvaluateError(f"--compare {other}: {path} does not exist; pass a model file or 'default'")
        files = sorted(f for f in path.iterdir() if f.is_file()) if path.is_dir() else \
            [p for p in (path, sidecar_path(path), path.with_suffix(".safetensors")) if p.is_file()]
        inputs[f"compare {other}"] = digest_files(files)
    key = {"config": to_jsonable(config), "weights": str(weights), "sequences": list(sequences),
           "labels": str(labels_path), "inputs": inputs}
    settings = {k: v for k, v in key["config"].items() if k not in ("out", "overwrite", "device", "recording")}
    stamp = Stamp("evaluate", settings,
                  {**inputs, "sequences": digest_json(list(sequences))})
    result_path = out / "evaluation.json"
    outputs = [result_path, out / "frame_scores.parquet"]
    if not config.overwrite and (reason := stamp.check(out, outputs)) is None:
        log.info("evaluation already done in %s (same config, model, labels and frames): skipping", out)
        return out
    if result_path.exists():
        log.info("%s is not up to date (%s): evaluating", out, reason if not config.overwrite else "--overwrite")
    if out.is_dir():
        Stamp.clear(out)
    selector = Selector.load(weights if weights.exists() else model_path,
                             config=SelectorConfig(device=str(pick_device(config.device))))
    scorer = selector_scorer(selector)
    threshold = float(training.get("threshold", scorer.threshold))
    every_frame = read_frame_table(labels_path).only(sequences)
    table = every_frame
    if config.frame_stride > 1:
        table = table.take(table.frame % config.frame_stride == 0)
    if len(table) == 0:
        raise EvaluateError(f"no labelled frames in sequences {list(sequences)}")
    values = score_frames(scorer, dataset, table, config)
    for other in config.compare:
        values[compare_name(other)] = compare_scores(other, dataset, table, config)
    _write_frame_scores(out / "frame_scores.parquet", table, values, key)
    labels = table.n_good >= threshold
    result: dict[str, Any] = {
        "key": key, "model": str(weights), "preset": scorer.preset, "input": scorer.input_note,
        "threshold": threshold, "sequences": list(sequences), "frames": len(table), "training": training,
        "frame_stride": config.frame_stride,
        "table1": table_one(table, values["network"], threshold, scorer.score_threshold),
        "ranking": {m: ranking_entry(values[m], table.n_good, labels) for m in values},
        "switch": {},
    }
    refs = reference_scores(labels_path, table, every_frame)
    result["references"] = {m: ranking_entry(v, table.n_good, labels) for m, v in refs.items()}
    plots: list[Path] = []
    from mucaslam.evaluation.report import plot_roc, plot_switch

    for seq_name in sequences:
        ts, cams, present, grid = grids(dataset, table, {**values, **refs, "n_good": table.n_good.astype(np.float64)},
                                        seq_name)
        per_method: dict[str, SwitchStats] = {}
        chosen_net = switch_to_best(grid["network"], present)
        for m in (*values, *refs):
            per_method[m] = switch_stats(switch_to_best(grid[m], present), grid["n_good"], present, ts, cams)
        result["switch"][seq_name] = {m: asdict(s) for m, s in per_method.items()}
        title = f"{seq_name}: good features per camera, mean and switch-to-best ({scorer.preset})"
        plots.append(plot_switch(out / f"switch_{seq_name}.png", ts, cams, grid["n_good"], present, chosen_net, title))
    plots.append(plot_roc(out / "roc.png", labels, {m: values[m] for m in METHODS}))
    result["verdict"] = verdict(result)
    write_text_atomic(result_path, json.dumps(to_jsonable(result), indent=2, sort_keys=True, default=float))
    report = write_report(out, result, plots, recordings(out, config.recording))
    stamp.write(out, outputs)
    log.info("report: %s", report)
    return out


def ranking_entry(score: NDArray[np.float64], n_good: NDArray[np.int64], labels: NDArray[np.bool_]) -> dict[str, float]:
    """Spearman, ROC-AUC and the best-cut F1 (:func:`mucaslam.evaluation.references.best_f1`) over the finite scores."""
    ok = np.isfinite(score)
    f1, cut = best_f1(labels[ok], score[ok])
    return {"spearman": spearman(score[ok], n_good[ok]), "roc_auc": roc_auc(labels[ok], score[ok]),
            "best_f1": f1, "best_f1_cut": cut}


def verdict(result: dict[str, Any]) -> list[str]:
    """Plain sentences: does the network beat the cheap scores on ranking and on switch-to-best?"""
    rank = result["ranking"]
    lines = []
    cheap = max(CHEAP, key=lambda m: np.nan_to_num(rank[m]["spearman"], nan=-1))
    net_rho, cheap_rho = rank["network"]["spearman"], rank[cheap]["spearman"]
    if not net_rho > cheap_rho:
        lines.append(f"The network does NOT beat the cheap {cheap} score on ranking frames by good features "
                     f"(Spearman {net_rho:.3f} vs {cheap_rho:.3f}).")
    else:
        lines.append(f"The network ranks frames better than the best cheap score ({cheap}): Spearman {net_rho:.3f} vs "
                     f"{cheap_rho:.3f}.")
    for seq, stats in result["switch"].items():
        net = stats["network"]["pct_of_oracle"]
        best_cheap = max(stats[m]["pct_of_oracle"] for m in CHEAP)
        word = "beats" if net > best_cheap else "does NOT beat"
        lines.append(f"{seq}: switch-to-best with the network reaches {net:.1f}% of the oracle and {word} the cheap "
                     f"scores ({best_cheap:.1f}%); random choice reaches {stats['random']['pct_of_oracle']:.1f}%.")
    return lines


def _write_frame_scores(
    path: Path, table: FrameTable, values: dict[str, NDArray[np.float64]], key: dict[str, Any]
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from mucaslam.core.atomic import atomic_path

    cols = {"sequence": table.sequence, "camera": table.camera, "frame": table.frame,
            "timestamp_ns": table.timestamp_ns, "n_good": table.n_good, **values}
    frame = pa.table({k: np.asarray(v) for k, v in cols.items()})
    frame = frame.replace_schema_metadata({"mucaslam.evaluation.evaluate.config": json.dumps(key, sort_keys=True)})
    with atomic_path(path) as tmp:
        pq.write_table(frame, tmp)
