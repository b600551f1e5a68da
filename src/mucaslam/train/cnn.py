"""``mucaslam train``: the training loop, in plain sight.

Paper defaults: Adam (lr 1e-3, betas 0.9/0.999), 8 epochs, batch 128, cross-entropy, backbone and head
trained together, threshold 350, train on seq2+seq3, validate on seq1. One run folder holds
everything: ``train.json`` (resolved config, class balance, final metrics), ``metrics.csv`` (one row
per epoch), ``checkpoints/last.pt`` (written every epoch, resumed from), ``model.safetensors`` +
``model.json`` (the finished model), ``cache/`` (decoded frames). Several GPUs: ``torchrun
--nproc-per-node N -m mucaslam.cli train ...`` (DDP; rank 0 writes).
"""

from __future__ import annotations

import csv
import enum
import io
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import TrainError
from mucaslam.core.metrics import binary_metrics, spearman
from mucaslam.core.stamps import Stamp, digest_file, digest_json
from mucaslam.labels import labels_file
from mucaslam.labels.table import read_frame_table
from mucaslam.nets.checkpoint import load_checkpoint, save_checkpoint, save_safetensors
from mucaslam.nets.cnn import (
    FrameQualityNet,
    Head,
    ModelConfig,
    model_config,
    pick_device,
    score_threshold,
    scores,
)
from mucaslam.nets.preprocess import ColorMode
from mucaslam.sources.options import SourceConfig
from mucaslam.train.dataset import (
    AugmentConfig,
    FrameDataset,
    balance_lines,
    build_cache,
    class_balance,
    make_augment,
    split_by_sequence,
)

log = logging.getLogger(__name__)


class Schedule(enum.Enum):
    CONSTANT = "constant"  # the paper
    COSINE = "cosine"


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Fields in ``RUNTIME_FIELDS`` may change between a run and its resume."""

    dataset: Path = opt(Path("data/paper"), "dataset (folder layout, bag, EuRoC, video)", cli=False, was=("data",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    labels: Path | None = opt(None, "labels Parquet (default <data>/labels.parquet)")
    out: Path = opt(Path("runs/train"), "run folder (checkpoints, metrics, model)", flag=("-o", "--out"))
    preset: str = opt("resnet18-paper", "model preset (mucaslam.nets.cnn.PRESETS)")
    head: Head | None = opt(None, "override the preset's head: classify or regress")
    width: int | None = opt(None, "override the preset's input width")
    height: int | None = opt(None, "override the preset's input height")
    color: ColorMode | None = opt(None, "override the preset's colour: grey or rgb")
    pretrained: bool = opt(True, "ImageNet backbone weights when on this machine (never downloaded)")
    weights: Path | None = opt(None, "backbone weight file (torchvision state dict)")
    threshold: float = opt(350.0, "n_good at or above which a frame is good (paper: 350)")
    suggest_threshold: bool = opt(False, "use the median n_good of the training frames (balanced classes)")
    train_sequences: tuple[str, ...] = opt(("seq2", "seq3"), "training sequences (paper: 2 and 3)")
    val_sequences: tuple[str, ...] = opt(("seq1",), "validation sequences (paper: 1)")
    frame_stride: int = opt(1, "use every k-th training frame of each camera (quick runs)")
    val_stride: int = opt(1, "use every k-th validation frame during training (evaluate uses all)")
    epochs: int = opt(8, "epochs (paper: 8)")
    batch_size: int = opt(128, "batch size per process (paper: 128)")
    lr: float = opt(1e-3, "Adam learning rate (paper: 1e-3)")
    beta1: float = opt(0.9, "Adam beta1")
    beta2: float = opt(0.999, "Adam beta2")
    weight_decay: float = opt(0.0, "Adam weight decay")
    schedule: Schedule = opt(Schedule.CONSTANT, "learning-rate schedule: constant (paper) or cosine")
    warmup_steps: int = opt(0, "linear warm-up steps")
    augment_photometric: bool = opt(False, "photometric augmentation of training frames")
    augment_geometric: bool = opt(False, "geometric augmentation of training frames")
    seed: int = opt(0, "seed of init, shuffling and augmentation")
    device: str = opt("auto", "auto (CUDA when present), cpu, cuda, cuda:N")
    workers: int = opt(0, "DataLoader worker processes (0: load in the training process)")
    cache_workers: int = opt(2, "threads decoding frames into the cache")
    threads: int | None = opt(None, "torch CPU threads (default: torch's choice)")
    overwrite: bool = opt(False, "replace a finished or incompatible run in --out")
    progress: bool = opt(True, "show a progress bar (on a terminal)", cli=False)


RUNTIME_FIELDS = frozenset({"out", "device", "workers", "cache_workers", "threads", "overwrite", "epochs", "progress"})


def result_key(config: TrainConfig) -> dict[str, Any]:
    """The fields that decide the weights (``epochs`` is checked separately: a run may be extended)."""
    data: dict[str, Any] = to_jsonable(config)
    return {k: v for k, v in data.items() if k not in RUNTIME_FIELDS}


def learning_rate(step: int, total_steps: int, config: TrainConfig) -> float:
    """Pure LR schedule: linear warm-up, then constant or cosine to 0 at ``total_steps``."""
    if config.warmup_steps > 0 and step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    if config.schedule is Schedule.CONSTANT or total_steps <= config.warmup_steps:
        return config.lr
    progress = min(1.0, (step - config.warmup_steps) / max(1, total_steps - config.warmup_steps))
    return config.lr * 0.5 * (1.0 + math.cos(math.pi * progress))


def loss_fn(output: torch.Tensor, label: torch.Tensor, log_count: torch.Tensor, head: Head) -> torch.Tensor:
    """Cross-entropy on the 2 logits (classify) or mean squared error on ``log1p(n_good)`` (regress)."""
    if head is Head.CLASSIFY:
        return nn.functional.cross_entropy(output, label)
    return nn.functional.mse_loss(output[:, 0], log_count)


@torch.no_grad()
def predict(model: nn.Module, loader: Any, device: torch.device, head: Head) -> tuple[np.ndarray, float]:
    """``(N,)`` scores of every item in the loader, and the mean loss."""
    model.eval()
    out, total, n = [], 0.0, 0
    for x, label, log_count in loader:
        y = model(x.to(device))
        total += float(loss_fn(y, label.to(device), log_count.to(device), head)) * len(x)
        n += len(x)
        out.append(scores(y).float().cpu().numpy())
    return (np.concatenate(out) if out else np.zeros(0)), total / max(1, n)


def _stride(table: Any, k: int) -> Any:
    if k <= 1:
        return table
    keep = (table.frame % k) == 0
    return table.take(keep)


def _write_metrics_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    from mucaslam.core.atomic import write_text_atomic

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def run(config: TrainConfig) -> Path:
    """Train (or resume, or skip a finished identical run) and return the run folder; the folder is locked
    for the run and refused when another stage's run is there (unless ``overwrite``)."""
    from mucaslam.core.outputs import run_folder

    if int(os.environ.get("RANK", "0")) != 0:  # a distributed run's other ranks train under rank 0's lock
        return _run(config)
    with run_folder(Path(config.out), "train", config.overwrite):
        return _run(config)


def _run(config: TrainConfig) -> Path:
    from mucaslam.core.atomic import write_text_atomic
    from mucaslam.core.progress import progress_bar
    out = Path(config.out)
    summary_path = out / "train.json"
    last_path = out / "checkpoints" / "last.pt"
    labels_path = config.labels or labels_file(config.dataset)
    table = read_frame_table(labels_path)
    train_t, val_t = split_by_sequence(table, config.train_sequences, config.val_sequences)
    train_t, val_t = _stride(train_t, config.frame_stride), _stride(val_t, config.val_stride)
    if len(train_t) == 0 or len(val_t) == 0:
        raise TrainError(f"no frames left after --frame-stride {config.frame_stride}, --val-stride {config.val_stride}")
    dataset = config.source.open(config.dataset)
    content = dataset.digest(sorted(set(train_t.sequences()) | set(val_t.sequences())))
    stamp = Stamp("train", {**result_key(config), "epochs": config.epochs},
                  {"labels": digest_file(Path(labels_path)), "frames": content})
    outputs = [out / "model.safetensors", summary_path]
    if summary_path.exists() and not config.overwrite:
        done = json.loads(summary_path.read_text())
        if done.get("key") != result_key(config):
            raise TrainError(f"{out} holds a finished run with another config; choose another --out or --overwrite")
        reason = stamp.check(out, outputs)
        if reason is None:
            log.info("training already finished in %s (same config, labels and frames): skipping", out)
            return out
        log.info("%s is not up to date (%s)", out, reason)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = pick_device(config.device)
    if world > 1:
        import torch.distributed as dist

        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend)
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(device)
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed)

    threshold = float(np.median(train_t.n_good)) if config.suggest_threshold else config.threshold
    mcfg: ModelConfig = model_config(
        config.preset, head=config.head, width=config.width, height=config.height, color=config.color,
        pretrained=config.pretrained, weights=config.weights, threshold=threshold,
    )
    balance = {"train": class_balance(train_t, threshold), "val": class_balance(val_t, threshold)}
    if rank == 0:
        for name in ("train", "val"):
            seqs = ", ".join(getattr(config, name + "_sequences"))
            for line in balance_lines(f"{name} ({seqs})", balance[name]):
                log.info("%s", line)
    pre = mcfg.preprocess
    cache = out / "cache"
    tag = f"{pre.width}x{pre.height}{pre.color.value}"
    if rank == 0:
        cw = config.cache_workers
        train_imgs = build_cache(dataset, train_t, pre, cache / f"train_{tag}.npy", cw, "cache train", content)
        val_imgs = build_cache(dataset, val_t, pre, cache / f"val_{tag}.npy", cw, "cache val", content)
    if world > 1:
        dist.barrier()
        if rank != 0:
            train_imgs = build_cache(dataset, train_t, pre, cache / f"train_{tag}.npy", 1, "cache train", content)
            val_imgs = build_cache(dataset, val_t, pre, cache / f"val_{tag}.npy", 1, "cache val", content)

    augment = make_augment(
        AugmentConfig(photometric=config.augment_photometric, geometric=config.augment_geometric)
    )
    train_ds = FrameDataset(train_imgs, train_t.n_good, pre, threshold, augment, config.seed)
    val_ds = FrameDataset(val_imgs, val_t.n_good, pre, threshold)
    sampler: torch.utils.data.DistributedSampler[Any] | None = None
    if world > 1:
        sampler = torch.utils.data.DistributedSampler(train_ds, shuffle=True, seed=config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    train_loader = torch.utils.data.DataLoader(
        train_ds, batch_size=config.batch_size, shuffle=sampler is None, sampler=sampler, generator=gen,
        num_workers=config.workers, drop_last=False, persistent_workers=config.workers > 0,
    )
    val_loader = torch.utils.data.DataLoader(val_ds, batch_size=config.batch_size, num_workers=config.workers)

    model = FrameQualityNet(mcfg).to(device)
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.lr, betas=(config.beta1, config.beta2), weight_decay=config.weight_decay
    )
    start_epoch, step, rows = 0, 0, []
    # Which frames, with which labels and pixels: relabelled or replaced frames must not resume a checkpoint.
    data_key = digest_json([train_t.digest(), val_t.digest(), content])[:32]
    if last_path.exists() and not config.overwrite:
        ckpt = load_checkpoint(last_path, device)
        if {k: v for k, v in ckpt.train_config.items() if k not in RUNTIME_FIELDS} != result_key(config):
            raise TrainError(f"{last_path} was written by another config; choose another --out or pass --overwrite")
        if ckpt.metrics.get("data", data_key) != data_key:  # checkpoints before the key had none: trusted
            raise TrainError(f"{last_path} was trained on other frames or labels ({ckpt.metrics['data']} vs "
                             f"{data_key}); choose another --out or pass --overwrite")
        try:
            model.load_state_dict(dict(ckpt.model_state), strict=True)
            if ckpt.optimizer_state:
                optimizer.load_state_dict(dict(ckpt.optimizer_state))
        except (RuntimeError, ValueError) as err:
            msg = f"{last_path} does not fit this model ({err}); choose another --out or pass --overwrite"
            raise TrainError(msg) from err
        start_epoch, step = ckpt.epoch, ckpt.step
        rows = list(ckpt.metrics.get("history", []))
        log.info("resuming %s from epoch %d (step %d)", out, start_epoch, step)
    net: nn.Module = model
    if world > 1:
        ids = [device.index] if device.type == "cuda" else None
        net = nn.parallel.DistributedDataParallel(model, device_ids=ids)

    steps_per_epoch = len(train_loader)
    total_steps = steps_per_epoch * config.epochs
    t_threshold = score_threshold(mcfg)
    val_labels = (val_t.n_good >= threshold).astype(int)
    for epoch in range(start_epoch, config.epochs):
        t0 = time.time()
        net.train()
        train_ds.set_epoch(epoch)
        gen.manual_seed(config.seed * 100_003 + epoch)  # the order depends on (seed, epoch) only: resume == no stop
        if sampler is not None:
            sampler.set_epoch(epoch)
        bar = progress_bar(train_loader, desc=f"epoch {epoch + 1}/{config.epochs}", unit="batch",
                   disable=not config.progress or rank != 0)
        loss_sum, seen = 0.0, 0
        for x, label, log_count in bar:
            lr = learning_rate(step, total_steps, config)
            for group in optimizer.param_groups:
                group["lr"] = lr
            output = net(x.to(device))
            loss = loss_fn(output, label.to(device), log_count.to(device), mcfg.head)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]
            optimizer.step()
            step += 1
            loss_sum += loss.item() * len(x)
            seen += len(x)
            bar.set_postfix(loss=f"{loss_sum / seen:.4f}", lr=f"{lr:.2e}")
        if rank == 0:
            val_scores, val_loss = predict(model, val_loader, device, mcfg.head)
            m = binary_metrics(val_labels, val_scores, t_threshold)
            row = {
                "epoch": epoch + 1, "step": step, "lr": learning_rate(step - 1, total_steps, config),
                "train_loss": loss_sum / max(1, seen), "val_loss": val_loss, "val_accuracy": m.accuracy,
                "val_f1": m.f1, "val_roc_auc": m.roc_auc, "val_spearman": spearman(val_scores, val_t.n_good),
                "seconds": time.time() - t0,
            }
            rows.append(row)
            log.info("epoch %d: train loss %.4f, val loss %.4f, acc %.3f, F1 %.3f, AUC %.3f (%.0f s)",
                     epoch + 1, row["train_loss"], val_loss, m.accuracy, m.f1, m.roc_auc, row["seconds"])
            _write_metrics_csv(out / "metrics.csv", rows)
            _tensorboard(out, row)
            save_checkpoint(last_path, model, optimizer, epoch=epoch + 1, step=step, train_config=to_jsonable(config),
                            metrics={"history": rows, "data": data_key}, finished=epoch + 1 == config.epochs)
        if world > 1:
            dist.barrier()
    if rank == 0:
        training = {
            "data": str(config.dataset), "labels": str(labels_path), "train_sequences": list(config.train_sequences),
            "val_sequences": list(config.val_sequences), "epochs": config.epochs, "threshold": threshold,
            "final": rows[-1] if rows else {}, "config": to_jsonable(config),
        }
        save_safetensors(model, out / "model.safetensors", training)
        summary = {"key": result_key(config), "epochs": config.epochs, "config": to_jsonable(config),
                   "model_config": to_jsonable(mcfg), "class_balance": balance, "history": rows,
                   "device": str(device), "world_size": world}
        Stamp.clear(out)
        write_text_atomic(summary_path, json.dumps(summary, indent=2, sort_keys=True))
        stamp.write(out, outputs)
        log.info("model written to %s", out / "model.safetensors")
    if world > 1:
        dist.destroy_process_group()
    return out


def _tensorboard(out: Path, row: dict[str, Any]) -> None:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional; metrics.csv holds the same numbers
        return
    with SummaryWriter(str(out / "tensorboard")) as writer:
        for k, v in row.items():
            if k not in ("epoch", "step"):
                writer.add_scalar(k, v, row["epoch"])
