#!/usr/bin/env python
"""Ablations of the features-mlp selector over a train-features run's cached measurements.

    python experiments/features_ablation.py runs/feat7 [--sets 80] [--epochs 30]

Refits the MLP (``mucaslam.train.features.fit``, same loop) for each variant below on the run's cached
training measurements (its ``features/*.npz``: labelled sequences and photo sets) and scores it on

* the run's validation sequence (Spearman, switch-to-best % of oracle),
* "dev" photo sets: fresh draws from the photos training also uses (another seed),
* "unseen" photo sets: fresh draws from the photos neither training nor the renderer uses,

both labelled with the labelling code (Spearman / pairwise accuracy / % of oracle, as ``experiments/heldout.py``).
Variants: the shipped config; pairwise instead of listwise loss; no residual prior; no photo share; and
each measurement left out in turn. ``--capacity``: wider and deeper MLPs and twice the epochs instead;
``--seeds N``: the run's own config with seeds 0..N-1.
Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from heldout import rank_stats  # experiments/heldout.py, next to this script

from mucaslam.core.config import build, to_jsonable
from mucaslam.core.metrics import grouped_pct_of_oracle, spearman
from mucaslam.core.stamps import stamp_path
from mucaslam.labels import LabelConfig, count_good
from mucaslam.labels.table import FrameTable, read_frame_table
from mucaslam.nets.measurements import FeatureConfig, feature_names, features_from_jsonable, frame_features
from mucaslam.sources import open_dataset
from mucaslam.synth.photos import PHOTOS_UNSEEN, photo_pairs
from mucaslam.train.dataset import split_by_sequence
from mucaslam.train.degrade import photo_pair_jobs
from mucaslam.train.feature_data import group_ids, sequence_stamp
from mucaslam.train.feature_loss import RankLoss
from mucaslam.train.features import FeatureTrainConfig, fit


def photo_check_sets(n_sets: int, unseen: bool, seed: int, features: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(6 n, F)`` measurements and ``(6 n,)`` labels of degraded photo views (strength 0.7, as heldout)."""
    from mucaslam.train.degrade import PhotoPairJob, random_params

    rng = np.random.default_rng(seed)
    if unseen:
        jobs = []
        for a, b in photo_pairs(PHOTOS_UNSEEN, 6 * n_sets, rng):
            jobs.append(PhotoPairJob(a, b, random_params(rng, 0.7), int(rng.integers(1 << 30))))
    else:
        jobs = photo_pair_jobs(6 * n_sets, rng, 0.7, clean_fraction=0.0)
    cfg = LabelConfig(workers=1, progress=False)
    x, y = [], []
    for job in jobs:
        a, b = job.degraded()
        x.append(frame_features(a, features))
        y.append(count_good(a, b, cfg)[2])
    return np.stack(x), np.asarray(y, dtype=np.float64)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a mucaslam train-features run folder")
    parser.add_argument("--sets", type=int, default=80, help="photo sets of 6 per check")
    parser.add_argument("--epochs", type=int, default=None, help="override the run's epochs")
    parser.add_argument("--seeds", type=int, default=0, help="refit the run's own config with seeds 0..N-1 instead")
    parser.add_argument("--capacity", action="store_true",
                        help="vary the MLP's size and training length instead of the loss and the measurements")
    args = parser.parse_args(argv)
    if args.seeds and args.capacity:
        parser.error("--seeds and --capacity are separate tables; give one")
    torch.set_num_threads(1)
    side = json.loads((args.run / "model.json").read_text())
    base = build(FeatureTrainConfig, side["training"]["key"]["config"])
    if args.epochs:
        base = dataclasses.replace(base, epochs=args.epochs)
    table = read_frame_table(Path(side["training"]["labels"]))
    train_t, val_t = split_by_sequence(table, tuple(side["training"]["train_sequences"]), base.val_sequences)
    cache = args.run / "features"
    features = features_from_jsonable(side["input"])  # the run's measurements, not today's defaults

    dataset = open_dataset(Path(side["training"]["data"]))

    def cached(seq: str, part: FrameTable) -> np.ndarray:
        reason = sequence_stamp(part, features, dataset.digest([seq])).check(cache / f"{seq}.npz")
        if reason is not None:
            raise SystemExit(f"{cache / seq}.npz is not what {args.run}/model.json was fitted on ({reason}); "
                             "rerun mucaslam train-features on this run first")
        with np.load(cache / f"{seq}.npz") as data:
            return np.asarray(data["features"])

    x_parts, y_parts, g_parts, p_parts, offset = [], [], [], [], 0
    for seq in train_t.sequences():
        part = train_t.only([seq])
        x_parts.append(cached(seq, part))
        y_parts.append(part.n_good)
        g_parts.append(group_ids(part) + offset)
        p_parts.append(np.zeros(len(part), bool))
        offset = int(g_parts[-1].max()) + 1
    for photo in sorted(cache.glob("photos_*.npz")):
        with np.load(photo) as ph:
            if json.loads(stamp_path(photo).read_text())["config"].get("features") != to_jsonable(features):
                raise SystemExit(f"{photo} was measured another way than {args.run}/model.json says")
            x_parts.append(ph["features"])
            y_parts.append(ph["n_good"])
            g_parts.append(ph["groups"] + offset)
            p_parts.append(np.ones(len(ph["n_good"]), bool))
            offset = int(g_parts[-1].max()) + 1
    # typed one by one: a generator over the four would give all of them one dtype (mypy >= 2.5 says so)
    x_all = np.concatenate(x_parts).astype(np.float32, copy=False)
    y_all = np.concatenate(y_parts).astype(np.int64, copy=False)
    g_all = np.concatenate(g_parts).astype(np.int64, copy=False)
    p_all = np.concatenate(p_parts).astype(bool, copy=False)
    x_val = np.zeros((len(val_t), len(feature_names(features))), np.float32)
    for seq in val_t.sequences():  # the cache holds each sequence's rows in table order
        x_val[np.flatnonzero(val_t.sequence == seq)] = cached(seq, val_t.only([seq]))
    checks = {"dev": photo_check_sets(args.sets, False, 101, features),
              "unseen": photo_check_sets(args.sets, True, 202, features)}
    names = feature_names(features)
    one = " (one seed)" if base.members > 1 else ""
    variants: list[tuple[str, FeatureTrainConfig, list[int]]] = [
        (f"run config{one}", base, list(range(len(names)))),
        ("pairwise loss", dataclasses.replace(base, rank_loss=RankLoss.PAIRWISE), list(range(len(names)))),
        ("no residual prior", dataclasses.replace(base, prior_feature=""), list(range(len(names)))),
        ("no photo share", dataclasses.replace(base, photo_share=0.0), list(range(len(names)))),
    ]
    every = list(range(len(names)))
    if args.capacity:
        variants = [
            (f"run config{one}", base, every),
            ("hidden 64x64", dataclasses.replace(base, hidden=(64, 64)), every),
            ("hidden 128x128", dataclasses.replace(base, hidden=(128, 128)), every),
            ("hidden 32x32x32", dataclasses.replace(base, hidden=(32, 32, 32)), every),
            (f"{2 * base.epochs} epochs", dataclasses.replace(base, epochs=2 * base.epochs), every),
        ]
    if args.seeds:
        variants = [(f"seed {k}", dataclasses.replace(base, seed=k), every) for k in range(args.seeds)]
    for i, n in enumerate(names):
        if n != base.prior_feature and not (args.capacity or args.seeds):
            variants.append((f"without {n}", base, [j for j in range(len(names)) if j != i]))
    print("| variant | val Spearman / % oracle | dev photos Spearman / pairwise / % oracle | unseen photos |")
    print("|---|---|---|---|")
    preds: list[list[np.ndarray]] = []  # per variant: validation, then each check's predictions

    def row_of(label: str, val_pred: np.ndarray, check_preds: list[np.ndarray]) -> str:
        row = [f"{spearman(val_pred, val_t.n_good):.3f} / "
               f"{grouped_pct_of_oracle(val_pred, val_t.n_good, group_ids(val_t)):.1f}"]
        for pred, (_, y) in zip(check_preds, checks.values(), strict=True):
            st = rank_stats(pred.reshape(-1, 6), y.reshape(-1, 6))
            row.append(f"{st.spearman:.3f} / {st.pairwise_accuracy:.3f} / {st.pct_of_oracle:.1f}")
        return f"| {label} | " + " | ".join(row) + " |"

    for label, cfg, cols in variants:
        kept = tuple(names[j] for j in cols)
        cfg = dataclasses.replace(cfg, prior_feature=cfg.prior_feature if cfg.prior_feature in kept else "")
        with tempfile.TemporaryDirectory() as tmp:
            net, _ = fit(cfg, (x_all[:, cols], y_all, g_all, p_all), x_val[:, cols], val_t,
                         float(side["threshold"]), Path(tmp), names=kept)
        with torch.inference_mode():
            got = [net(torch.from_numpy(x[:, cols])).numpy().astype(np.float64)
                   for x in (x_val, *(c[0] for c in checks.values()))]
        preds.append(got)
        print(row_of(label, got[0], got[1:]), flush=True)
    if args.seeds > 1:  # the mean prediction of the seeds: an ensemble, chosen without looking at any score
        mean = [np.mean([p[k] for p in preds], axis=0) for k in range(len(preds[0]))]
        print(row_of(f"ensemble of the {args.seeds} seeds (mean log count)", mean[0], mean[1:]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
