"""``mucaslam train-features DATA``: fit the ``features-mlp`` selector (measurements -> log1p(n_good)).

Two steps, both resumable:

1. Measure every labelled frame (and optional photo sets) with :mod:`mucaslam.train.feature_data`, cached per
   sequence in ``<out>/features/``; an interrupted run keeps the sequences already measured.
2. Train :class:`mucaslam.nets.features_mlp.FeatureNet` with a visible loop: mini-batches of whole frame sets,
   loss = Huber on ``log1p(n_good)`` + ``rank_weight`` x a ranking loss between the cameras of one frame
   set (listwise by default: the selector picks the best camera; a count error that keeps the order costs
   nothing there).
   Adam, cosine learning rate (:func:`learning_rate`, pure), fixed seed; ``checkpoints/last.pt`` holds
   model, optimizer, epoch, step and config. By default the epoch with the best validation switch-to-best is
   kept (``--keep-epoch last``: the final one) and a fall of validation after it is warned about.

Writes ``model.safetensors`` + ``model.json`` (sidecar with the resolved config and per-epoch validation
metrics), ``model.onnx`` (parity-checked against PyTorch on the validation features) and ``metrics.csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import enum
import hashlib
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from mucaslam.core.atomic import atomic_path
from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import ModelError, TrainError
from mucaslam.core.metrics import binary_metrics, grouped_pct_of_oracle, spearman
from mucaslam.core.stamps import Stamp, digest_file, digest_json
from mucaslam.labels import labels_file
from mucaslam.labels.table import FrameTable, read_frame_table
from mucaslam.nets.export import save_feature_model
from mucaslam.nets.features_mlp import FeatureEnsemble, FeatureModel, FeatureNet
from mucaslam.nets.measurements import FeatureConfig, Level, feature_names
from mucaslam.nets.temporal import TemporalConfig
from mucaslam.sources.options import SourceConfig
from mucaslam.train.dataset import split_by_sequence
from mucaslam.train.feature_data import (
    concat_tables,
    drop_history,
    frame_periods,
    group_ids,
    measure,
    photo_sets,
    real_provenance,
    real_sets,
    set_probabilities,
    split_tail,
)
from mucaslam.train.feature_loss import RankLoss, learning_rate, loss_terms

log = logging.getLogger(__name__)


class KeepEpoch(enum.Enum):
    """Which epoch's weights a fit keeps."""

    BEST = "best"  # the epoch with the best validation switch-to-best (the last one without validation frames)
    LAST = "last"  # the final epoch (nothing chosen on validation: for reporting on the validation frames)


@dataclass(frozen=True)
class FeatureTrainConfig:
    """What to fit and how; ``model.json`` stores it resolved."""

    dataset: Path = opt(Path("data/paper"), "labelled dataset (folder, bag, EuRoC, video)", cli=False, was=("data",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    labels: Path | None = opt(None, "labels Parquet (default <data>/labels.parquet)")
    train_sequences: tuple[str, ...] = opt((), "training sequences (default: every labelled one not in validation)")
    val_sequences: tuple[str, ...] = opt(("seq1",), "validation sequences (reported, never used to fit or select)")
    val_tail: float = opt(0.0, "also hold out the last fraction of every training stream's frames for validation "
                               "(a single recording: 0.2 keeps its last fifth unseen)")
    out: Path = opt(Path("runs/features"), "run folder", flag=("-o", "--out"))
    threshold: float | None = opt(None, "good/bad split in good features (default: the labels file's, else 350)")
    feature_width: int = opt(320, "finest level of the measurement pyramid (see mucaslam.nets.measurements)")
    feature_laplacian: Level = opt(Level.MID, "pyramid level of the Laplacian energy (mid or fine)")
    feature_border: int = opt(16, "border of the fine level where FAST corners are not counted (0: none)")
    temporal: tuple[str, ...] = opt((), "temporal measurements against each camera's previous frame "
                                        "(mucaslam.nets.temporal: log_diff shift response overlap log_residual); "
                                        "none: a single-frame model")
    history_drop: float = opt(0.15, "share of training frames with history whose temporal entries are removed, so "
                                    "the model learns the single-frame fallback (a camera's first or dropped frame)")
    hidden: tuple[int, ...] = opt((32, 32), "hidden layer widths of the MLP")
    prior_feature: str = opt("log_fast_fine_ge25", "measurement the MLP corrects (a linear skip; '' for none)")
    epochs: int = opt(30, "passes over the training frame sets (the shipped default: 30)")
    batch_sets: int = opt(64, "frame sets per mini-batch")
    lr: float = opt(3e-3, "peak Adam learning rate (cosine decay to 0)")
    weight_decay: float = opt(1e-4, "Adam weight decay")
    rank_loss: RankLoss = opt(RankLoss.LISTWISE, "listwise (the best cameras weigh most) or pairwise ranking loss")
    rank_weight: float = opt(1.0, "weight of the within-frame-set ranking loss")
    rank_margin: float = opt(0.2, "pairwise: pairs closer than this in log1p(n_good) carry no loss")
    rank_temperature: float = opt(0.6, "listwise: softmax temperature in log1p(n_good) units")
    photo_sets: int = opt(0, "extra training frame sets of 6 views cut from photos (mucaslam.synth.photos, seen set; "
                             "the shipped default used 1000), "
                             "degraded per camera and labelled with the labelling code")
    photo_strength: float = opt(1.0, "scale of the photo views' degradations (mucaslam.train.degrade)")
    photo_share: float = opt(0.5, "share of each mini-batch's frame sets drawn from the photo sets (they are "
                                  "the only real-image texture in training; 0 = in proportion to their count)")
    real: Path | None = opt(None, "labelled dataset of real recordings to draw training sets from (--real-sets)")
    real_sequences: tuple[str, ...] = opt((), "sequences of --real to train on (default: all of them); hold whole "
                                              "ones out for validation")
    real_sets: int = opt(0, "training sets of 6 views cut from --real's frames: half of one source, half across "
                            "sources; reframed, degraded, at lower frame rates, relabelled (train.feature_data)")
    real_tail: float = opt(0.0, "leave the last fraction of every --real stream out of the real sets (unseen frames "
                                "for a real-frame evaluation)")
    seed: int = opt(0, "seed of initialisation and batch order")
    keep_epoch: KeepEpoch = opt(KeepEpoch.BEST, "best: keep the epoch with the best validation % of oracle (warns when "
                                               "validation fell after it); last: the final epoch")
    members: int = opt(1, "models fitted with seeds seed, seed+1, ...; the score is their mean log count (an "
                          "ensemble: no seed is picked by a validation score)")
    workers: int = opt(2, "threads decoding and measuring frames")
    overwrite: bool = opt(False, "refit even if a run with the same config exists")


def validation_metrics(pred: NDArray[np.float64], table: FrameTable, threshold: float) -> dict[str, float]:
    m = binary_metrics(table.n_good >= threshold, pred, math.log1p(threshold))
    return {"spearman": spearman(pred, table.n_good), "accuracy": m.accuracy, "f1": m.f1,
            "pct_of_oracle": grouped_pct_of_oracle(pred, table.n_good, group_ids(table))}


def _labels_threshold(path: Path) -> float:
    """The threshold the labels were made with; 350 (the paper's) for a file without mucaslam metadata."""
    from mucaslam.core.errors import LabelError
    from mucaslam.labels.table import read_config_json

    try:
        return float(read_config_json(path).get("threshold", 350.0))
    except LabelError:
        log.info("%s carries no labelling config: using the paper's threshold 350", path)
        return 350.0


def feature_config(config: FeatureTrainConfig) -> FeatureConfig:
    try:
        temporal = TemporalConfig(inputs=config.temporal) if config.temporal else None
    except ModelError as err:
        raise TrainError(f"--temporal {list(config.temporal)}: {err}") from err
    return FeatureConfig(width=config.feature_width, laplacian=config.feature_laplacian,
                         fast_border=config.feature_border, temporal=temporal)


def _outputs(out: Path) -> list[Path]:
    return [out / name for name in ("model.safetensors", "model.json", "model.onnx")]


def _real_table(config: FeatureTrainConfig, train_t: FrameTable) -> FrameTable | None:
    """The labelled real frames the real sets are drawn from (None without --real or --real-sets); the
    training frames themselves when --real is --data (a user's recording, validation rows kept out)."""
    if config.real is None or config.real_sets <= 0:
        return None
    if Path(config.real).resolve() == Path(config.dataset).resolve():
        return train_t
    path = Path(config.real) / "labels.parquet"
    if not path.exists():
        raise TrainError(f"--real {config.real} has no labels.parquet; run `mucaslam label {config.real}` first")
    table = read_frame_table(path)
    if config.real_sequences:
        missing = sorted(set(config.real_sequences) - set(table.sequences()))
        if missing:
            raise TrainError(f"--real-sequences {missing} are not labelled in {path}; choose from {table.sequences()}")
        table = table.only(config.real_sequences)
    return split_tail(table, config.real_tail)[0] if config.real_tail > 0 else table


def run(config: FeatureTrainConfig) -> Path:
    """Measure, fit, save and export; returns the run folder (skipped when the same fit exists). The folder is
    locked for the run and refused when another stage's run is there (unless ``overwrite``)."""
    from mucaslam.core.outputs import run_folder

    with run_folder(Path(config.out), "train-features", config.overwrite):
        return _run(config)


def _run(config: FeatureTrainConfig) -> Path:
    if config.members < 1:
        raise TrainError(f"--members {config.members}: fit at least one model")
    out = Path(config.out)
    labels_path = Path(config.labels or labels_file(config.dataset))
    if not labels_path.exists():
        raise TrainError(f"labels {labels_path} do not exist; run `mucaslam label {config.dataset}` first")
    table = read_frame_table(labels_path)
    train_seqs = config.train_sequences or tuple(s for s in table.sequences() if s not in config.val_sequences)
    if config.val_sequences:
        train_t, val_t = split_by_sequence(table, train_seqs, config.val_sequences)
    else:  # a single recording: validation is its tail (val_tail) or nothing
        train_t, val_t = table.only(train_seqs), table.take(np.zeros(len(table), dtype=bool))
    if config.val_tail > 0:
        train_t, tail = split_tail(train_t, config.val_tail)
        val_t = concat_tables(val_t, tail)
    if len(train_t) == 0:
        raise TrainError(f"no training frames left in {labels_path} (validation: {list(config.val_sequences)}, "
                         f"tail {config.val_tail}); label more frames or hold out less")
    threshold = config.threshold if config.threshold is not None else _labels_threshold(labels_path)
    fcfg = feature_config(config)
    real_t = _real_table(config, train_t)
    key = {"config": to_jsonable(config), "train_rows": train_t.digest(), "val_rows": val_t.digest(),
           "threshold": threshold, "real_rows": real_t.digest() if real_t is not None else None}
    dataset = config.source.open(config.dataset)
    # Each sequence's frames are read once: the stamp and the measurement caches share these digests.
    seq_digests = {s: dataset.digest([s]) for s in sorted(set(train_t.sequences()) | set(val_t.sequences()))}
    result = {k: v for k, v in key["config"].items() if k not in ("out", "overwrite", "workers")}
    inputs = {"labels": digest_file(labels_path), "frames": digest_json(seq_digests), "threshold": str(threshold)}
    real, real_content = dataset, ""
    if real_t is not None:
        if Path(config.real or "").resolve() == Path(config.dataset).resolve():
            real_content = digest_json({s: seq_digests[s] for s in sorted(set(real_t.sequences()))})
        else:
            real = SourceConfig().open(Path(str(config.real)))  # another dataset: the source options are not its
            real_content = real.digest(sorted(set(real_t.sequences())))
            inputs["real_labels"] = digest_file(Path(str(config.real)) / "labels.parquet")
            inputs["real_frames"] = real_content
    stamp = Stamp("train-features", result, inputs)
    if not config.overwrite and (reason := stamp.check(out, _outputs(out))) is None:
        log.info("%s already holds this fit (same config, labels and frames): skipping", out)
        return out
    if (out / "model.json").exists():
        log.info("%s is not up to date (%s): fitting", out, reason if not config.overwrite else "--overwrite")
    if out.is_dir():
        Stamp.clear(out)
    x_train = measure(dataset, train_t, fcfg, out / "features", config.workers, seq_digests)
    y_train, g_train = train_t.n_good, group_ids(train_t)
    photo = np.zeros(len(y_train), dtype=bool)
    if config.photo_sets > 0:
        xp, yp, gp = photo_sets(config.photo_sets, config.seed, config.photo_strength, fcfg, out / "features",
                                config.workers)
        x_train = np.concatenate([x_train, xp])
        y_train = np.concatenate([y_train, yp])
        g_train = np.concatenate([g_train, gp + g_train.max() + 1])
        photo = np.concatenate([photo, np.ones(len(yp), dtype=bool)])
    if real_t is not None and config.real is not None:
        xr, yr, gr = real_sets(real, real_t, config.real_sets, config.seed, config.photo_strength, fcfg,
                               out / "features", config.workers, content=real_content)
        x_train = np.concatenate([x_train, xr])
        y_train = np.concatenate([y_train, yr])
        g_train = np.concatenate([g_train, gr + g_train.max() + 1])
        photo = np.concatenate([photo, np.ones(len(yr), dtype=bool)])  # real texture, drawn like the photo sets
    x_train = drop_history(x_train, fcfg, config.history_drop, config.seed)
    x_val = measure(dataset, val_t, fcfg, out / "features", config.workers, seq_digests)
    nets, histories = [], []
    for k in range(config.members):  # each member resumes from its own checkpoint folder
        member_cfg = dataclasses.replace(config, seed=config.seed + k)
        folder = out if config.members == 1 else out / f"member{k}"
        member, member_history = fit(member_cfg, (x_train, y_train, g_train, photo), x_val, val_t, threshold, folder)
        nets.append(member)
        histories.append(member_history)
    net: FeatureModel = nets[0] if len(nets) == 1 else FeatureEnsemble(nets).eval()
    history = histories[0]
    with torch.inference_mode():
        final = validation_metrics(net(torch.from_numpy(x_val)).numpy().astype(np.float64), val_t, threshold) \
            if len(x_val) else {}
    training = {"key": key, "data": str(config.dataset), "labels": str(labels_path),
                "train_sequences": list(train_seqs),
                "val_sequences": list(config.val_sequences), "threshold": threshold, "history": history,
                "validation": final,
                "members": [{"seed": config.seed + k, "kept_epoch": kept_epoch(h, config.keep_epoch),
                             "validation": h[kept_epoch(h, config.keep_epoch) - 1] if h else {}}
                            for k, h in enumerate(histories)],
                "frames": {"train": len(train_t), "photo_views": 6 * config.photo_sets, "val": len(val_t),
                           "real_views": 6 * config.real_sets if real_t is not None else 0},
                "real": None if real_t is None or config.real is None else real_provenance(
                    Path(config.real), real_t.sequences())}
    save_feature_model(net, out, fcfg, threshold, training,
                       frame_periods(train_t) if fcfg.temporal is not None else None, x_val, "validation features")
    stamp.write(out, _outputs(out))
    nan = float("nan")
    log.info("features-mlp (%d member(s)): val Spearman %.3f, accuracy %.3f, F1 %.3f, switch-to-best %.1f%% of oracle",
             config.members, final.get("spearman", nan), final.get("accuracy", nan), final.get("f1", nan),
             final.get("pct_of_oracle", nan))
    return out


TrainArrays = tuple[NDArray[np.float32], NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]


def fit(config: FeatureTrainConfig, train: TrainArrays, x_val: NDArray[np.float32], val_t: FrameTable,
        threshold: float, out: Path, names: tuple[str, ...] | None = None) -> tuple[FeatureNet, list[dict[str, float]]]:
    """The training loop over ``train`` = ``(N, F)`` measurements, ``(N,)`` n_good, ``(N,)`` frame-set ids,
    ``(N,)`` photo-view flags. ``names`` name the ``F`` columns (default: every measurement of the feature
    config; an ablation passes a subset). Resumes from ``out/checkpoints/last.pt`` when its config matches.
    """
    x_train, y_train, groups, photo_rows = train
    torch.manual_seed(config.seed)
    names = names or feature_names(feature_config(config))
    if config.prior_feature and config.prior_feature not in names:
        raise TrainError(f"--prior-feature {config.prior_feature!r} is not a measurement; choose one of {list(names)}")
    prior = names.index(config.prior_feature) if config.prior_feature else None
    net = FeatureNet(x_train.shape[1], config.hidden, prior)
    xt = torch.from_numpy(x_train)
    net.set_standardisation(xt.mean(0), xt.std(0))
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    target = torch.from_numpy(np.log1p(y_train).astype(np.float32))
    members = np.split(np.argsort(groups, kind="stable"), np.cumsum(np.bincount(groups))[:-1])
    probs = set_probabilities(np.asarray([bool(photo_rows[m[0]]) for m in members]), config.photo_share)
    n_batches = max(1, math.ceil(len(members) / config.batch_sets))
    total = n_batches * config.epochs
    ckpt_path = out / "checkpoints" / "last.pt"
    cfg_json = json.dumps(to_jsonable(config), sort_keys=True)
    data_key = _digest(x_train, y_train, groups, photo_rows, x_val)  # relabelled data must not resume a fit
    step, start, history = 0, 0, []
    best: dict[str, torch.Tensor] | None = None
    if ckpt_path.exists() and not config.overwrite:
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        if ckpt.get("config") == cfg_json and ckpt.get("data") == data_key:
            net.load_state_dict(ckpt["model"], strict=True)
            optimizer.load_state_dict(ckpt["optimizer"])
            step, start, history = int(ckpt["step"]), int(ckpt["epoch"]), json.loads(ckpt["history"])
            best = ckpt.get("best")
            log.info("resuming %s at epoch %d", out, start)
    xv = torch.from_numpy(x_val)
    for epoch in range(start, config.epochs):
        net.train()
        sums = np.zeros(2)
        rng = np.random.default_rng([config.seed, epoch])  # the draws depend on (seed, epoch): resume == no stop
        perm = rng.permutation(len(members))
        for b in range(n_batches):
            if probs is None:
                pick = perm[b * config.batch_sets:(b + 1) * config.batch_sets]
            else:  # weighted draws: an "epoch" is as many sets as the training data has
                pick = rng.choice(len(members), size=min(config.batch_sets, len(members)), replace=False, p=probs)
            rows = torch.from_numpy(np.concatenate([members[g] for g in pick]))
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(step, total, config.lr)
            pred = net(xt[rows])
            fit_loss, rank_loss = loss_terms(pred, target[rows], torch.from_numpy(groups[rows.numpy()]),
                                             config.rank_loss, config.rank_margin, config.rank_temperature)
            loss = fit_loss + config.rank_weight * rank_loss
            optimizer.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            optimizer.step()
            step += 1
            sums += (float(fit_loss.detach()), float(rank_loss.detach()))
        net.eval()
        with torch.inference_mode():
            val_pred = net(xv).numpy().astype(np.float64)
        row = {"epoch": epoch + 1, "step": step, "fit_loss": sums[0] / n_batches, "rank_loss": sums[1] / n_batches,
               **validation_metrics(val_pred, val_t, threshold)}
        history.append(row)
        if _best_epoch(history) == len(history) - 1:
            best = {k: v.detach().clone() for k, v in net.state_dict().items()}
        log.info("epoch %d: fit %.3f rank %.3f | val Spearman %.3f acc %.3f F1 %.3f oracle %.1f%%", row["epoch"],
                 row["fit_loss"], row["rank_loss"], row["spearman"], row["accuracy"], row["f1"], row["pct_of_oracle"])
        ckpt_path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(ckpt_path) as tmp:
            torch.save({"format": "mucaslam-features-checkpoint/1", "model": net.state_dict(),
                        "optimizer": optimizer.state_dict(), "step": step, "epoch": epoch + 1,
                        "config": cfg_json, "data": data_key, "history": json.dumps(history),
                        "best": best}, tmp)
        _write_csv(out / "metrics.csv", history)
    return _keep(net, best, history, config.keep_epoch, out), history


def kept_epoch(history: list[dict[str, float]], keep: KeepEpoch) -> int:
    """The 1-based epoch a fit with ``history`` keeps."""
    return (_best_epoch(history) if keep is KeepEpoch.BEST else len(history) - 1) + 1


def _best_epoch(history: list[dict[str, float]]) -> int:
    """Position of the epoch with the best validation % of oracle, Spearman breaking ties (the first of equals;
    the last epoch when validation has no score). A single-camera recording's validation sets hold one frame
    each, so its % of oracle is 100 every epoch and Spearman decides."""
    def key(i: int) -> tuple[float, float, int]:
        pct, rho = history[i].get("pct_of_oracle", math.nan), history[i].get("spearman", math.nan)
        return (pct if math.isfinite(pct) else -math.inf, rho if math.isfinite(rho) else -math.inf, -i)

    scored = [i for i in range(len(history)) if key(i)[:2] != (-math.inf, -math.inf)]
    return max(scored, key=key) if scored else len(history) - 1


def _fell(best: dict[str, float], last: dict[str, float]) -> bool:
    """Whether validation fell after its best epoch: > 1 point of % of oracle, or > 0.02 Spearman at equal %."""
    pct = best.get("pct_of_oracle", math.nan) - last.get("pct_of_oracle", math.nan)
    rho = best.get("spearman", math.nan) - last.get("spearman", math.nan)
    return (math.isfinite(pct) and pct > 1.0) or ((not math.isfinite(pct) or pct == 0.0) and math.isfinite(rho)
                                                   and rho > 0.02)


def _keep(net: FeatureNet, best: dict[str, torch.Tensor] | None, history: list[dict[str, float]],
          keep: KeepEpoch, out: Path) -> FeatureNet:
    """The weights to keep, with a warning when validation fell after its best epoch."""
    if not history:
        return net.eval()
    at = _best_epoch(history)
    top, last = history[at], history[-1]
    if _fell(top, last):
        kept = f"keeping epoch {at + 1}" if keep is KeepEpoch.BEST else "keeping the last epoch (--keep-epoch last)"
        log.warning("%s: validation fell from %.1f %% of the oracle, Spearman %.3f (epoch %d) to %.1f %%, %.3f "
                    "(epoch %d); %s", out, top.get("pct_of_oracle", math.nan), top.get("spearman", math.nan),
                    at + 1, last.get("pct_of_oracle", math.nan), last.get("spearman", math.nan), len(history), kept)
    if keep is KeepEpoch.BEST and best is not None and at != len(history) - 1:
        net.load_state_dict(best, strict=True)
    return net.eval()


def _digest(*arrays: NDArray[Any]) -> str:
    """A short hash of the arrays' shapes and bytes."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
