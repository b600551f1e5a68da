#!/usr/bin/env python
"""Leave-one-sequence-out ablation of the temporal measurements (:mod:`mucaslam.nets.temporal`) on real and
synthetic sequences, and the fit of the chosen variant on all of them (``--final``).

    python experiments/temporal_loso.py data/real data/synth41 --photo-sets 200 --epochs 30 --json loso.json
    python experiments/temporal_loso.py data/real data/synth41 --final runs/temporal-final --variant "+ diff"

Every labelled stream of every dataset is walked in frame order through
:class:`mucaslam.nets.temporal.CameraHistory` (the class the selector uses), so each frame gets its single-frame
measurements (version 6) and its temporal row. Each sequence is one fold, held out whole: a real recording (one
camera: scored on 6-frame sets drawn within it) or a synthetic one (six cameras: scored on its own frame sets).
Each variant (a subset of the temporal inputs, or none; optionally without real training frames) is fitted with
:func:`mucaslam.train.features.fit` on the other sequences: real ones as 6-frame sets within a sequence and
pseudo-rig sets across them, synthetic ones as their rig frame sets (15 % of the rows with their history removed,
so the model also learns the single-frame fallback) plus labelled photo sets (no history: fallback rows). The
last epoch is kept: the held-out fold chooses nothing. Across-sequence pairwise and pseudo-rig % of oracle pool
the out-of-fold scores of the real sequences. Baselines: FAST at 320 px, gradient energy, the shipped model.

``--final`` fits one variant on every sequence with the same recipe (``--members`` seeds on the same training
rows, so they fuse into one MLP) and writes ``model.safetensors`` + ``model.onnx`` + sidecars into the folder.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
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
from mucaslam.nets.features_mlp import FeatureNet
from mucaslam.nets.measurements import FeatureConfig, feature_names, frame_features
from mucaslam.nets.temporal import ALL_INPUTS, CameraHistory, TemporalConfig, temporal_names
from mucaslam.select.selector import Selector
from mucaslam.sources.options import SourceConfig
from mucaslam.train.feature_data import concat_tables, frame_periods, group_ids, photo_sets, real_provenance
from mucaslam.train.features import FeatureTrainConfig, KeepEpoch, fit

# name -> (temporal inputs, whether real frames are trained on)
VARIANTS: dict[str, tuple[tuple[str, ...], bool]] = {
    "single-frame (v6 measurements)": ((), True),
    "+ diff": (("log_diff",), True),
    "+ phase (shift, response, overlap)": (("shift", "response", "overlap"), True),
    "+ diff + phase": (("log_diff", "shift", "response", "overlap"), True),
    "+ all temporal": (ALL_INPUTS, True),
    "single-frame, no real training frames": ((), False),
    "+ diff, no real training frames": (("log_diff",), False),
}
HISTORY_DROP = 0.15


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
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **out)  # type: ignore[arg-type]  # numpy's stub reads any key as allow_pickle
    return out


def load_all(datasets: Sequence[Path], work: Path) -> tuple[FrameTable, dict[str, np.ndarray], dict[str, Path]]:
    """One table over every dataset (sequences of the second and later datasets named ``<dataset>/<seq>``),
    its measurements, and the dataset each sequence came from."""
    table: FrameTable | None = None
    meas: dict[str, list[np.ndarray]] = {}
    origin: dict[str, Path] = {}
    for k, data in enumerate(datasets):
        part = read_frame_table(data / "labels.parquet")
        got = measure_streams(data, part, work / f"measurements_{k}_{data.name}.npz")
        names = part.sequence.astype(str) if k == 0 else np.char.add(f"{data.name}/", part.sequence.astype(str))
        origin.update({str(q): data for q in np.unique(names)})
        part = FrameTable(np.asarray(names, dtype=str), part.camera, part.frame, part.timestamp_ns, part.n_good,
                          origin=part.origin)
        table = part if table is None else concat_tables(table, part)
        for key, value in got.items():
            meas.setdefault(key, []).append(value)
    if table is None:
        raise SystemExit("give at least one labelled dataset")
    return table, {k: np.concatenate(v) for k, v in meas.items()}, origin


def is_rig(table: FrameTable, seq: str) -> bool:
    """A sequence with several cameras (synthetic): its frame sets are the rig's."""
    return len(set(table.camera[table.sequence == seq].tolist())) > 1


def columns(inputs: tuple[str, ...]) -> list[int]:
    """Temporal columns of a variant (t_has_prev first when any)."""
    names = temporal_names(TemporalConfig())
    return [0, *(names.index(f"t_{v}") for v in inputs)] if inputs else []


def build_x(meas: dict[str, np.ndarray], inputs: tuple[str, ...]) -> np.ndarray:
    return np.concatenate([meas["single"], meas["temporal"][:, columns(inputs)]], axis=1).astype(np.float32)


def sets_of(table: FrameTable, rows: np.ndarray, seed: int) -> list[np.ndarray]:
    """Training sets over ``rows`` of ``table`` (global indices): rig frame sets of multi-camera sequences,
    6-frame sets within and pseudo-rig sets across the single-camera ones."""
    sub = table.take(rows)
    rig = np.asarray([is_rig(table, str(q)) for q in sub.sequence])
    out: list[np.ndarray] = []
    if rig.any():
        ids = group_ids(sub.take(rig))
        local = np.flatnonzero(rig)
        out += [rows[local[ids == g]] for g in np.unique(ids)]
    if (~rig).any():
        local = np.flatnonzero(~rig)
        stream = sub.take(~rig)
        out += [rows[local[s]] for s in within_source_sets(stream, 6, 200, seed) + pseudo_rig_sets(stream)]
    return out


def training_arrays(table: FrameTable, meas: dict[str, np.ndarray], train: np.ndarray, inputs: tuple[str, ...],
                    photos: tuple[np.ndarray, np.ndarray], seed: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x, n_good, set ids, photo flags)`` of the training sets over global rows ``train`` + the photo sets."""
    sets = sets_of(table, train, seed)
    rows = np.concatenate(sets)
    groups = np.concatenate([np.full(len(s), k) for k, s in enumerate(sets)]).astype(np.int64)
    x_all = build_x(meas, inputs)
    x = x_all[rows].copy()
    if inputs:
        drop = np.random.default_rng([seed, 5]).random(len(rows)) < HISTORY_DROP
        x[drop, meas["single"].shape[1]:] = 0.0
    xp, yp = photos
    xph = np.concatenate([xp, np.zeros((len(xp), x.shape[1] - xp.shape[1]), np.float32)], axis=1)
    n_photo_sets = len(yp) // 6
    g = np.concatenate([groups, np.repeat(np.arange(n_photo_sets), 6) + groups.max() + 1])
    photo = np.concatenate([np.zeros(len(rows), bool), np.ones(len(yp), bool)])
    return np.concatenate([x, xph]), np.concatenate([table.n_good[rows], yp]), g, photo


def eval_sets(table: FrameTable, seq: str) -> list[np.ndarray]:
    """Evaluation sets of one held-out sequence (indices into ``table.only([seq])`` order)."""
    test_t = table.only([seq])
    if is_rig(table, seq):
        ids = group_ids(test_t)
        return [np.flatnonzero(ids == g) for g in np.unique(ids) if (ids == g).sum() > 1]
    return within_source_sets(test_t, 6, 200, 0)  # the same sets whatever the fit's seed


def metrics(scores: np.ndarray, test_t: FrameTable, sets: list[np.ndarray]) -> dict[str, float]:
    acc, pairs = pairwise_accuracy(scores, test_t.n_good, sets)
    return {"spearman": spearman(scores, test_t.n_good), "pairwise": acc, "pairs": pairs,
            "pct_of_oracle": pct_of_oracle(scores, test_t.n_good, sets)}


def fit_variant(x: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], inputs: tuple[str, ...], seed: int,
                epochs: int, work: Path) -> FeatureNet:
    names = (*feature_names(FeatureConfig()), *[temporal_names(TemporalConfig())[c] for c in columns(inputs)])
    cfg = FeatureTrainConfig(epochs=epochs, seed=seed, photo_share=0.0, out=work, keep_epoch=KeepEpoch.LAST,
                             overwrite=True)
    empty = FrameTable(np.zeros(0, str), np.zeros(0, str), np.zeros(0, np.int64), np.zeros(0, np.int64),
                       np.zeros(0, np.int64))
    net, _ = fit(cfg, x, np.zeros((0, x[0].shape[1]), np.float32), empty, 350.0, work, names)
    return net


def shipped_scores(selector: Selector, meas: dict[str, np.ndarray]) -> np.ndarray:
    """A shipped model's scores of every row (a temporal one reads the rows' temporal columns it was trained on)."""
    fcfg = selector.meta.input
    temporal = fcfg.temporal if isinstance(fcfg, FeatureConfig) else None
    inputs = tuple(temporal.inputs) if temporal is not None else ()
    return selector.score_prepared(build_x(meas, inputs)).astype(float)


def loso(table: FrameTable, meas: dict[str, np.ndarray], photos: tuple[np.ndarray, np.ndarray], args: Any,
         work: Path) -> dict[str, Any]:
    oof: dict[str, np.ndarray] = {m: np.full(len(table), np.nan) for m in VARIANTS}
    oof["fast-320"], oof["gradient"] = meas["fast-320"].astype(float), meas["gradient"].astype(float)
    oof[args.shipped_label] = shipped_scores(Selector.load(args.shipped), meas)
    oof.update({f"{m}, history removed": np.full(len(table), np.nan) for m, (v, _) in VARIANTS.items() if v})
    stream = np.asarray([not is_rig(table, str(q)) for q in table.sequence])
    folds: dict[str, dict[str, Any]] = {}
    every_set: list[np.ndarray] = []  # the held-out sets of every fold, as rows of the whole table
    for held in table.sequences():
        test = np.flatnonzero(table.sequence == held)
        for name, (inputs, real) in VARIANTS.items():
            train = np.flatnonzero((table.sequence != held) & (stream <= real))  # real=False: rig sequences only
            arrays = training_arrays(table, meas, train, inputs, photos, args.seed)
            net = fit_variant(arrays, inputs, args.seed, args.epochs, work / "fit")
            x_test = build_x(meas, inputs)[test]
            with torch.inference_mode():
                oof[name][test] = net(torch.from_numpy(x_test)).numpy()
                if inputs:
                    x_test[:, meas["single"].shape[1]:] = 0.0
                    oof[f"{name}, history removed"][test] = net(torch.from_numpy(x_test)).numpy()
        test_t, sets = table.take(test), eval_sets(table, held)
        every_set += [test[s] for s in sets]
        folds[held] = {"frames": len(test), "sets": len(sets), "kind": "rig" if is_rig(table, held) else "stream",
                       "methods": {m: metrics(s[test], test_t, sets) for m, s in oof.items()}}
        print(held, " | ".join(f"{m}: {v['spearman']:.3f}/{v['pairwise']:.3f}/{v['pct_of_oracle']:.1f}"
                               for m, v in folds[held]["methods"].items()), flush=True)
    real_t = table.take(stream)
    rig = pseudo_rig_sets(real_t)
    _, ids = source_ids(real_t)
    pooled = {}
    for m, s in oof.items():
        across, n_across = pairwise_accuracy(s[stream], real_t.n_good, rig, ids, across=True)
        within, n_within = pairwise_accuracy(s, table.n_good, every_set)
        pooled[m] = {"pairwise_across": across, "pairs_across": n_across,
                     "pct_of_oracle_rig": pct_of_oracle(s[stream], real_t.n_good, rig),
                     "pooled_pairwise": within, "pooled_pairs": n_within,
                     "pooled_pct_of_oracle": pct_of_oracle(s, table.n_good, every_set),
                     **{f"mean_{k}": float(np.mean([f["methods"][m][k] for f in folds.values()]))
                        for k in ("spearman", "pairwise", "pct_of_oracle")}}
        print(f"{m:45s} across {across:.3f} rig {pooled[m]['pct_of_oracle_rig']:.1f} "
              f"mean {pooled[m]['mean_pairwise']:.3f} / {pooled[m]['mean_pct_of_oracle']:.1f}")
    return {"folds": folds, "pooled_out_of_fold": pooled, "pseudo_rig_sets": len(rig)}


def final_fit(table: FrameTable, meas: dict[str, np.ndarray], photos: tuple[np.ndarray, np.ndarray], args: Any,
              origin: dict[str, Path]) -> Path:
    """The chosen variant fitted on every sequence (``--members`` seeds, the same rows), exported."""
    from mucaslam.nets.export import save_feature_model
    from mucaslam.nets.features_mlp import FeatureEnsemble, FeatureModel

    if args.variant not in VARIANTS:
        raise SystemExit(f"--variant {args.variant!r}: choose one of {list(VARIANTS)}")
    inputs, real = VARIANTS[args.variant]
    stream = np.asarray([not is_rig(table, str(q)) for q in table.sequence])
    train = np.flatnonzero(stream <= real)
    arrays = training_arrays(table, meas, train, inputs, photos, 0)
    out = Path(args.final)
    nets = [fit_variant(arrays, inputs, args.seed + k, args.epochs, out / f"member{k}") for k in range(args.members)]
    net: FeatureModel = nets[0] if len(nets) == 1 else FeatureEnsemble(nets).eval()
    fcfg = FeatureConfig(temporal=TemporalConfig(inputs=inputs) if inputs else None)
    used = table.take(train)
    seqs = used.sequences()
    real_seqs = [q for q in seqs if not is_rig(table, q)]
    training = {
        "data": str(origin[seqs[0]]), "datasets": sorted({str(origin[q]) for q in seqs}), "sequences": list(seqs),
        "train_sequences": list(seqs), "val_sequences": [],
        "recipe": {"variant": args.variant, "epochs": args.epochs, "photo_sets": args.photo_sets,
                   "history_drop": HISTORY_DROP, "members": args.members, "seeds": list(range(args.seed,
                   args.seed + args.members)), "kept_epoch": "last (leave-one-sequence-out chose the variant)"},
        "command": "python experiments/temporal_loso.py " + shlex.join(sys.argv[1:]),
        "held_out": "docs/results/temporal.md (leave-one-sequence-out: every sequence held out whole in turn)",
        "frames": {"train": len(train), "photo_views": 6 * args.photo_sets},
        "threshold": 350.0,
        "real": real_provenance(origin[real_seqs[0]], tuple(real_seqs)) if real_seqs else None,
        "synthetic": {str(d): {k: c.get(k) for k in ("preset", "seed", "frames")}
                      for d in sorted({origin[q] for q in seqs if is_rig(table, q)})
                      if (c := synth_config(d)) is not None},
    }
    onnx_path = save_feature_model(net, out, fcfg, 350.0, training,
                                   frame_periods(used) if fcfg.temporal is not None else None, arrays[0],
                                   "training features")
    print(onnx_path)
    return onnx_path


def synth_config(data: Path) -> dict[str, Any] | None:
    """The ``mucaslam synth`` config a dataset was rendered with (None for a dataset not rendered here)."""
    path = data / "synth.json"
    return json.loads(path.read_text()).get("config") if path.is_file() else None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path, nargs="+", help="labelled datasets (the first: real recordings)")
    parser.add_argument("--photo-sets", type=int, default=200)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=Path, default=None, help="folder of the measurement caches and fits")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--shipped", default=None, help="the model of the shipped-model row (default: shipped)")
    parser.add_argument("--shipped-label", default="shipped default", help="that row's name")
    parser.add_argument("--final", type=Path, default=None, help="fit --variant on every sequence into this folder")
    parser.add_argument("--variant", default="+ diff", help="the variant --final fits")
    parser.add_argument("--members", type=int, default=3, help="seeds --final averages")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    work = args.work or Path(tempfile.mkdtemp(prefix="loso-"))
    work.mkdir(parents=True, exist_ok=True)
    table, meas, origin = load_all(args.data, work)
    xp, yp, _ = photo_sets(args.photo_sets, 0, 1.0, FeatureConfig(), work / "photos", 2)
    if args.final is not None:
        final_fit(table, meas, photos=(xp, yp), args=args, origin=origin)
        return 0
    result = loso(table, meas, (xp, yp), args, work)
    result["config"] = {"photo_sets": args.photo_sets, "epochs": args.epochs, "seed": args.seed,
                        "data": [str(d) for d in args.data], "temporal": to_jsonable(TemporalConfig()),
                        "history_drop": HISTORY_DROP}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
