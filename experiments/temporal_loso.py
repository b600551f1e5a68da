#!/usr/bin/env python
"""Leave-one-sequence-out ablation of the temporal measurements (:mod:`mucaslam.nets.temporal`) on real frames.

    python experiments/temporal_loso.py data/real --photo-sets 200 --epochs 30 --json loso.json

Every labelled real stream is walked in frame order through :class:`mucaslam.nets.temporal.CameraHistory`
(the class the selector uses), so each frame gets its single-frame measurements (version 6) and its
temporal row. Per fold one sequence is held out whole; each variant (a subset of the temporal inputs, or
none) is fitted with :func:`mucaslam.train.features.fit` on the other sequences' frames (6-frame sets
within a source and pseudo-rig sets across sources; 15 % of the rows have their history removed, so the
model also learns the single-frame fallback) plus labelled photo sets (no history: all fallback rows),
and scored on the held-out sequence, which no fit and no choice saw (the last epoch is kept). Across-source
pairwise and pseudo-rig % of oracle pool the out-of-fold scores (every frame scored by the model of the
fold that held its sequence out). Baselines: FAST at 320 px, gradient energy, the shipped v6 default.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mucaslam.core.config import to_jsonable
from mucaslam.core.metrics import spearman
from mucaslam.evaluation.real import pairwise_accuracy, pct_of_oracle, pseudo_rig_sets, source_ids, within_source_sets
from mucaslam.labels.table import FrameTable, read_frame_table
from mucaslam.nets.cheap_scores import fast_count, gradient_energy
from mucaslam.nets.measurements import FeatureConfig, feature_names, frame_features
from mucaslam.nets.temporal import ALL_INPUTS, CameraHistory, TemporalConfig, temporal_names
from mucaslam.select.selector import Selector
from mucaslam.sources.options import SourceConfig
from mucaslam.train.feature_data import photo_sets
from mucaslam.train.features import FeatureTrainConfig, KeepEpoch, fit

VARIANTS: dict[str, tuple[str, ...]] = {
    "single-frame (v6 measurements)": (),
    "+ diff": ("log_diff",),
    "+ phase (shift, response, overlap)": ("shift", "response", "overlap"),
    "+ diff + phase": ("log_diff", "shift", "response", "overlap"),
    "+ all temporal": ALL_INPUTS,
}


def measure_streams(data: Path, table: FrameTable, cache: Path) -> dict[str, np.ndarray]:
    """Per labelled row: v6 measurements, the full temporal row, FAST-320, gradient (cached in ``cache``)."""
    if cache.exists():
        with np.load(cache) as z:
            return {k: z[k] for k in z.files}
    dataset = SourceConfig().open(data)
    fcfg, tcfg = FeatureConfig(), TemporalConfig()
    n = len(table)
    out: dict[str, np.ndarray] = {"single": np.zeros((n, len(feature_names(fcfg))), np.float32),
           "temporal": np.zeros((n, len(temporal_names(tcfg))), np.float32),
           "fast-320": np.zeros(n), "gradient": np.zeros(n)}
    row_of = {(str(s), str(c), int(f)): i for i, (s, c, f) in enumerate(zip(table.sequence, table.camera,
                                                                            table.frame, strict=True))}
    for seq in table.sequences():
        sequence = dataset.sequence(seq)
        for cam in sorted(set(table.camera[table.sequence == seq].tolist())):
            history = CameraHistory(tcfg)
            for ref in sequence.frames(cam):
                image = ref.load()
                trow, _ = history.update(image, ref.timestamp_ns, ref.index)
                i = row_of.get((seq, cam, ref.index))
                if i is None:
                    continue
                out["single"][i] = frame_features(image, fcfg)
                out["temporal"][i] = trow
                out["fast-320"][i] = fast_count(image, 320, border=16)
                out["gradient"][i] = gradient_energy(image)
    np.savez(cache, **out)  # type: ignore[arg-type]  # numpy's stub reads any key as allow_pickle
    return out


def columns(variant: tuple[str, ...]) -> list[int]:
    """Temporal columns of a variant (t_has_prev first when any)."""
    names = temporal_names(TemporalConfig())
    return [0, *(names.index(f"t_{v}") for v in variant)] if variant else []


def build_x(meas: dict[str, np.ndarray], variant: tuple[str, ...]) -> np.ndarray:
    return np.concatenate([meas["single"], meas["temporal"][:, columns(variant)]], axis=1).astype(np.float32)


def training_rows(table: FrameTable, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row indices, set ids and a history-drop mask of the training sets (within-source and pseudo-rig)."""
    sets = within_source_sets(table, 6, 200, seed) + pseudo_rig_sets(table)
    rows = np.concatenate(sets)
    groups = np.concatenate([np.full(len(s), k) for k, s in enumerate(sets)])
    drop = np.random.default_rng([seed, 5]).random(len(rows)) < 0.15
    return rows, groups.astype(np.int64), drop


def metrics(scores: np.ndarray, table: FrameTable) -> dict[str, float]:
    within = within_source_sets(table, 6, 200, 0)  # the same evaluation sets whatever the fit's seed
    acc, pairs = pairwise_accuracy(scores, table.n_good, within)
    return {"spearman": spearman(scores, table.n_good), "pairwise_within": acc, "pairs_within": pairs,
            "pct_of_oracle_within": pct_of_oracle(scores, table.n_good, within)}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path)
    parser.add_argument("--photo-sets", type=int, default=200)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=Path, default=None, help="folder of the measurement caches and fits")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    table = read_frame_table(args.data / "labels.parquet")
    work = args.work or Path(tempfile.mkdtemp(prefix="loso-"))
    work.mkdir(parents=True, exist_ok=True)
    meas = measure_streams(args.data, table, work / "measurements.npz")
    xp, yp, _ = photo_sets(args.photo_sets, 0, 1.0, FeatureConfig(), work / "photos", 2)
    default = Selector.load(None)
    oof: dict[str, np.ndarray] = {name: np.full(len(table), np.nan) for name in VARIANTS}
    oof["fast-320"], oof["gradient"] = meas["fast-320"].astype(float), meas["gradient"].astype(float)
    oof["shipped default (v6)"] = default.score_prepared(meas["single"]).astype(float)
    oof.update({f"{name}, history removed": np.full(len(table), np.nan) for name in VARIANTS if VARIANTS[name]})
    folds: dict[str, dict[str, Any]] = {}
    for held in table.sequences():
        test = np.flatnonzero(table.sequence == held)
        train_idx = np.flatnonzero(table.sequence != held)
        train_t = table.take(train_idx)
        rows, groups, drop = training_rows(train_t, args.seed)
        for name, variant in VARIANTS.items():
            x_all = build_x(meas, variant)
            x_train = x_all[train_idx][rows].copy()
            if variant:
                x_train[drop, meas["single"].shape[1]:] = 0.0
            xph = np.concatenate([xp, np.zeros((len(xp), x_all.shape[1] - xp.shape[1]), np.float32)], axis=1)
            x = np.concatenate([x_train, xph])
            y = np.concatenate([train_t.n_good[rows], yp])
            g = np.concatenate([groups, np.repeat(np.arange(args.photo_sets), 6) + groups.max() + 1])
            photo = np.concatenate([np.zeros(len(rows), bool), np.ones(len(yp), bool)])
            names = (*feature_names(FeatureConfig()), *[temporal_names(TemporalConfig())[c] for c in columns(variant)])
            cfg = FeatureTrainConfig(epochs=args.epochs, seed=args.seed, photo_share=0.0, out=work / "fit",
                                     keep_epoch=KeepEpoch.LAST)  # the held-out fold chooses nothing
            test_t = table.take(test)
            net, _ = fit(dataclasses.replace(cfg, overwrite=True), (x, y, g, photo), x_all[test], test_t, 350.0,
                         work / f"{held}-{len(variant)}-{hash(variant) & 0xffff}", names)
            with torch.inference_mode():
                oof[name][test] = net(torch.from_numpy(x_all[test])).numpy()
                if variant:
                    x_fb = x_all[test].copy()
                    x_fb[:, meas["single"].shape[1]:] = 0.0
                    oof[f"{name}, history removed"][test] = net(torch.from_numpy(x_fb)).numpy()
        test_t = table.take(test)
        folds[held] = {"frames": len(test), "methods": {m: metrics(s[test], test_t) for m, s in oof.items()}}
        print(held, " | ".join(f"{m}: {v['spearman']:.3f}/{v['pairwise_within']:.3f}/{v['pct_of_oracle_within']:.1f}"
                               for m, v in folds[held]["methods"].items()), flush=True)
    rig = pseudo_rig_sets(table)
    _, ids = source_ids(table)
    pooled = {}
    for m, s in oof.items():
        across, n_across = pairwise_accuracy(s, table.n_good, rig, ids, across=True)
        pooled[m] = {"pairwise_across": across, "pairs_across": n_across,
                     "pct_of_oracle_rig": pct_of_oracle(s, table.n_good, rig)}
        print(f"{m:45s} across {across:.3f} rig {pooled[m]['pct_of_oracle_rig']:.1f}")
    result = {"folds": folds, "pooled_out_of_fold": pooled, "pseudo_rig_sets": len(rig),
              "config": {"photo_sets": args.photo_sets, "epochs": args.epochs, "seed": args.seed,
                         "temporal": to_jsonable(TemporalConfig()), "history_drop": 0.15}}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
