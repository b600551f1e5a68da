"""Held-out ranking check of a selector model against cheap hand-made scores, on harder data than training.

There are no real camera recordings on this machine, so two stand-ins, both labelled afresh with the
labelling code (:func:`mucaslam.labels.orb.count_good` on the frame and its next frame):

* ``photo``: frames cut from real photographs shipped in scikit-image (CC0), viewed through a random
  perspective, part of the view replaced by a plain wall, the next frame a small camera motion
  later, each camera with its own degradation (exposure, gamma, sensor noise, motion blur, defocus,
  JPEG). ``photo-unseen`` restricts this to photos the synthetic renderer never uses as textures.
* ``sequence``: real frame pairs of a (validation) sequence of a dataset, every camera of every frame
  set given its own random degradation (the same on both frames of the pair, like a camera's settings).

Each group of 6 frames plays one frame set. Reported per scorer (the model, gradient energy, FAST count,
random): Spearman correlation with the true good-feature count (pooled), pairwise ranking accuracy within
groups (pairs whose counts differ by at least 20 and 10 %), and switch-to-best as % of the oracle.
Run: ``python experiments/heldout.py [--model M] [--data DATASET --sequence seq1] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import add_arguments, from_namespace, opt, to_jsonable
from mucaslam.core.types import Image
from mucaslam.synth.photos import PHOTOS_SEEN, PHOTOS_UNSEEN, Pair, photo_pairs
from mucaslam.train.degrade import degrade, random_params

log = logging.getLogger(__name__)

Scorer = Callable[[Sequence[Image]], NDArray[np.float64]]


@dataclass(frozen=True)
class HeldoutConfig:
    model: Path | None = opt(None, "selector model (.onnx + .json or checkpoint); default the shipped one")
    data: Path | None = opt(None, "dataset for the degraded-sequence check (skipped when absent)")
    sequence: str = opt("seq1", "sequence of --data (the validation sequence)")
    groups: int = opt(60, "groups of 6 frames per check")
    seed: int = opt(0, "seed of views, motions and degradations")
    strength: float = opt(1.0, "scale of the degradations (0 = none)")
    json_path: Path | None = opt(None, "write the results here", flag="--json")


def sequence_pairs(data: Path, sequence: str, groups: int, rng: np.random.Generator) -> list[list[Pair]]:
    """Frame sets of ``sequence`` whose every camera also has its next frame: ``groups`` of them, evenly spread."""
    from mucaslam.sources import open_dataset

    seq = open_dataset(data).sequence(sequence)
    plan = seq.sync()
    refs = {cam: list(seq.frames(cam)) for cam in plan.cameras}
    ok = [t for t in range(len(plan.timestamps))
          if all(0 <= plan.indices[t, k] < len(refs[c]) - 1 for k, c in enumerate(plan.cameras))]
    picks = [ok[i] for i in np.linspace(0, len(ok) - 1, min(groups, len(ok))).astype(int)] if ok else []
    out = []
    for t in picks:
        out.append([(refs[c][int(plan.indices[t, k])].load(), refs[c][int(plan.indices[t, k]) + 1].load())
                    for k, c in enumerate(plan.cameras)])
    return out


def _degrade_groups(groups: list[list[Pair]], rng: np.random.Generator, strength: float) -> list[list[Pair]]:
    out = []
    for g in groups:
        row = []
        for a, b in g:
            p = random_params(rng, strength)
            s = int(rng.integers(1 << 30))
            row.append((degrade(a, p, s), degrade(b, p, s + 1)))
        out.append(row)
    return out


@dataclass(frozen=True)
class RankStats:
    spearman: float
    pairwise_accuracy: float
    pct_of_oracle: float
    chosen_mean_good: float
    oracle_mean_good: float
    mean_camera_good: float


def rank_stats(scores: NDArray[np.float64], n_good: NDArray[np.float64]) -> RankStats:
    """``scores`` and ``n_good`` are ``(G, 6)``: groups x cameras."""
    from mucaslam.core.metrics import spearman

    correct = total = 0
    for s, n in zip(scores, n_good, strict=True):
        for i in range(len(n)):
            for j in range(i + 1, len(n)):
                hi, lo = max(n[i], n[j]), min(n[i], n[j])
                if hi - lo >= 20 and hi - lo >= 0.1 * hi:
                    total += 1
                    correct += int((s[i] - s[j]) * (n[i] - n[j]) > 0)
    chosen = n_good[np.arange(len(n_good)), np.argmax(scores, axis=1)]
    oracle = n_good.max(axis=1)
    return RankStats(
        spearman=spearman(scores.ravel(), n_good.ravel()),
        pairwise_accuracy=correct / total if total else float("nan"),
        pct_of_oracle=100.0 * float(chosen.mean()) / float(oracle.mean()) if oracle.mean() > 0 else float("nan"),
        chosen_mean_good=float(chosen.mean()),
        oracle_mean_good=float(oracle.mean()),
        mean_camera_good=float(n_good.mean()),
    )


def evaluate_groups(groups: list[list[Pair]], scorers: dict[str, Scorer]) -> dict[str, Any]:
    from tqdm import tqdm

    from mucaslam.labels import LabelConfig, count_good

    cfg = LabelConfig(workers=1, progress=False)
    shown = tqdm(groups, desc="label", unit="set", disable=None)  # a bar only on a terminal
    n_good = np.asarray([[count_good(a, b, cfg)[2] for a, b in g] for g in shown], dtype=np.float64)
    firsts = [[a for a, _ in g] for g in groups]
    out: dict[str, Any] = {"groups": len(groups), "cameras": len(groups[0]) if groups else 0,
                           "n_good_mean": float(n_good.mean()), "n_good_std": float(n_good.std())}
    for name, fn in scorers.items():
        s = np.asarray([fn(f) for f in firsts], dtype=np.float64)
        out[name] = asdict(rank_stats(s, n_good))
    return out


def scorers(model: Path | None, seed: int) -> dict[str, Scorer]:
    from mucaslam.nets.cheap_scores import fast_count, gradient_energy
    from mucaslam.select.selector import Selector

    sel = Selector.load(model)
    rng = np.random.default_rng(seed)
    return {
        f"model ({sel.meta.preset}, {sel.meta.head})": lambda imgs: sel.score_images(list(imgs)).astype(np.float64),
        "gradient energy": lambda imgs: np.asarray([gradient_energy(i) for i in imgs]),
        "FAST count": lambda imgs: np.asarray([fast_count(i) for i in imgs]),
        # the finest level features-mlp measures, without ORB's border: a model must also beat its own input
        "FAST count 320 px": lambda imgs: np.asarray([fast_count(i, width=320, border=16) for i in imgs]),
        "random": lambda imgs: rng.random(len(imgs)),
    }


def run(config: HeldoutConfig) -> dict[str, Any]:
    rng = np.random.default_rng(config.seed)
    score = scorers(config.model, config.seed)
    result: dict[str, Any] = {"config": to_jsonable(config)}
    for name, photos in (("photo", PHOTOS_SEEN + PHOTOS_UNSEEN), ("photo-unseen", PHOTOS_UNSEEN)):
        pairs = photo_pairs(photos, 6 * config.groups, rng)
        groups = [pairs[i:i + 6] for i in range(0, len(pairs), 6)]
        result[name] = evaluate_groups(_degrade_groups(groups, rng, config.strength), score)
    if config.data is not None:
        groups = sequence_pairs(config.data, config.sequence, config.groups, rng)
        result[f"{config.sequence} as rendered"] = evaluate_groups(groups, score)
        result[f"{config.sequence} degraded"] = evaluate_groups(_degrade_groups(groups, rng, config.strength), score)
    if config.json_path is not None:
        from mucaslam.core.atomic import write_text_atomic

        write_text_atomic(config.json_path, json.dumps(result, indent=2, default=float) + "\n")
    return result


def table(result: dict[str, Any]) -> str:
    lines = ["| data | scorer | Spearman | pairwise acc. | switch-to-best % of oracle |", "|---|---|---:|---:|---:|"]
    for data, res in result.items():
        if data == "config":
            continue
        for name, st in res.items():
            if isinstance(st, dict):
                lines.append(f"| {data} ({res['groups']} sets, mean n_good {res['n_good_mean']:.0f}) | {name} | "
                             f"{st['spearman']:.3f} | {st['pairwise_accuracy']:.3f} | {st['pct_of_oracle']:.1f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from mucaslam.core.logs import configure_logging

    configure_logging(debug=False, quiet=False)
    parser = argparse.ArgumentParser(prog="python experiments/heldout.py", description=__doc__.splitlines()[0])
    add_arguments(parser, HeldoutConfig)
    config = from_namespace(HeldoutConfig, parser.parse_args(argv))
    print(table(run(config)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
