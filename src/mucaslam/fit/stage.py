"""``mucaslam fit DATA -o MODEL_DIR``: a selector fitted to a user's own recording, in one resumable command.

Three steps, each skipped when its stamp (:class:`mucaslam.core.stamps.Stamp`: config + content digests of
its inputs and outputs) says it is up to date, each resumable on its own after a kill:

1. **label** every frame with the labelling code (:mod:`mucaslam.labels.stage`, its part files resume)
   into ``MODEL_DIR/labels.parquet``;
2. **measure and train** the features-mlp selector (:mod:`mucaslam.train.features`: the recording's frame
   sets, sets of reframed/degraded/relabelled views cut from its own training frames, and photo sets),
   holding out the validation part: the last sequence when there are several, else the last
   ``val_tail`` of every camera stream;
3. **evaluate** the new model against the shipped default, the FAST and gradient baselines and the
   ORB-cost references on the held-out frames (:mod:`mucaslam.evaluation.real`): ``report.json`` and
   ``report.md``.

``mucaslam select --model MODEL_DIR`` then runs the fitted model.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import TrainError
from mucaslam.core.stamps import Stamp, digest_file
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)

METRICS = (("spearman", "Spearman"), ("pairwise_across", "pairwise across cameras"),
           ("pairwise_within", "pairwise within a camera"), ("pct_of_oracle_rig", "switch-to-best % of oracle"),
           ("pct_of_oracle_within", "% of oracle, sets within a camera"))


@dataclass(frozen=True)
class FitConfig:
    """What to fit on and how; the report and the model's sidecar store it resolved."""

    dataset: Path = opt(Path("data"), "the recording: a folder dataset, EuRoC folder or bag", cli=False, was=("data",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    out: Path = opt(Path("runs/fit"), "model folder to write (labels, model, report)", cli=False)
    val_sequences: tuple[str, ...] = opt((), "sequences held out for the report (default: the last one when there "
                                              "are several, else the last --val-tail of each camera)")
    val_tail: float = opt(0.2, "held-out fraction at the end of each camera stream of a single recording")
    epochs: int = opt(30, "training passes")
    members: int = opt(3, "models fitted with consecutive seeds and averaged")
    photo_sets: int = opt(200, "sets of six degraded photo views added to training (generic texture)")
    real_sets: int = opt(200, "sets of six views cut from the recording's own training frames (reframed, degraded, "
                              "at lower frame rates, relabelled)")
    threshold: int = opt(350, "good-feature count at or above which a frame is good (paper: 350)")
    temporal: tuple[str, ...] = opt((), "temporal measurements the model also reads (mucaslam.nets.temporal, e.g. "
                                        "shift response overlap); none: a single-frame model")
    seed: int = opt(0, "seed of training and of the drawn sets")
    workers: int = opt(2, "worker processes / threads")
    overwrite: bool = opt(False, "replace another stage's run (e.g. a 'train' run) in the model folder")


def _split(config: FitConfig, sequences: tuple[str, ...]) -> tuple[tuple[str, ...], float]:
    """Validation sequences and tail fraction: explicit sequences, else the last of several, else a tail."""
    if config.val_sequences:
        missing = sorted(set(config.val_sequences) - set(sequences))
        if missing:
            raise TrainError(f"--val-sequences {missing} are not in the recording; it has {list(sequences)}")
        return config.val_sequences, 0.0
    if len(sequences) > 1:
        return (sequences[-1],), 0.0
    return (), config.val_tail


def label_step(config: FitConfig, data_digest: str) -> Path:
    from mucaslam.labels.orb import LabelConfig
    from mucaslam.labels.stage import LabelRun
    from mucaslam.labels.stage import run as label

    labels = Path(config.out) / "labels.parquet"
    label_cfg = LabelConfig(threshold=config.threshold, workers=config.workers)  # its progress shows: labelling is long
    stamp = Stamp("fit-label", label_cfg.result_json(), {"data": data_digest})
    if (why := stamp.check(labels)) is None:
        log.info("labels up to date: %s", labels)
        return labels
    log.info("labelling %s (%s)", config.dataset, why)
    label(LabelRun(dataset=Path(config.dataset), out=labels, labels=label_cfg, source=config.source, overwrite=True))
    stamp.write(labels)
    return labels


def train_step(config: FitConfig, labels: Path, data_digest: str) -> Path:
    from mucaslam.labels.table import read_frame_table
    from mucaslam.train.features import FeatureTrainConfig
    from mucaslam.train.features import run as train

    out = Path(config.out)
    table = read_frame_table(labels)
    good = int((table.n_good >= config.threshold).sum())
    if len(np.unique(table.n_good)) < 2:  # one count everywhere (all-black frames: 0): nothing to rank frames by
        raise TrainError(
            f"{labels}: all {len(table)} labelled frames have n_good {int(table.n_good[0])} ({good} good, n_good >= "
            f"{config.threshold}); a selector needs frames that differ to learn from: check the frames (all black, "
            "blank, covered?)")
    if good in (0, len(table)):  # the regression head still learns the counts; the good/bad cut is untested
        log.warning("%s: %d of %d labelled frames are good (n_good >= %d); the model's good/bad threshold is not "
                    "checked by any frame on the other side", labels, good, len(table), config.threshold)
    val, tail = _split(config, table.sequences())
    train_cfg = FeatureTrainConfig(
        dataset=Path(config.dataset), labels=labels, out=out, val_sequences=val, val_tail=tail,
        threshold=float(config.threshold), epochs=config.epochs, members=config.members,
        photo_sets=config.photo_sets, real=Path(config.dataset), real_sets=config.real_sets, seed=config.seed,
        temporal=config.temporal, workers=config.workers, overwrite=True, source=config.source)
    model = out / "model.onnx"
    outputs = [out / "model.safetensors", out / "model.json"]
    stamp = Stamp("fit-train", to_jsonable(train_cfg), {"labels": digest_file(labels), "data": data_digest})
    if (why := stamp.check(model, outputs)) is None:
        log.info("model up to date: %s", model)
        return model
    log.info("training %s (%s)", model, why)
    train(train_cfg)
    stamp.write(model, outputs)
    return model


def evaluate_step(config: FitConfig, labels: Path, model: Path) -> Path:
    from mucaslam.evaluation.real import RealEvalConfig, run_evaluation
    from mucaslam.labels.table import read_frame_table
    from mucaslam.select.selector import DEFAULT_MODEL, DEFAULT_NAME
    from mucaslam.train.feature_data import split_tail

    out = Path(config.out)
    report = out / "report.json"
    table = read_frame_table(labels)
    val, tail = _split(config, table.sequences())
    held = table.only(val) if val else split_tail(table, tail)[1]
    models = (DEFAULT_NAME, str(model)) if DEFAULT_MODEL.exists() else (str(model),)
    eval_cfg = RealEvalConfig(dataset=Path(config.dataset), labels=labels, models=models, seed=config.seed,
                              workers=config.workers, source=config.source)
    inputs = {"labels": digest_file(labels), "model": digest_file(model.with_suffix(".safetensors"))}
    if DEFAULT_MODEL.exists():
        inputs["default"] = digest_file(DEFAULT_MODEL.with_suffix(".safetensors"))
    stamp = Stamp("fit-evaluate", {**to_jsonable(eval_cfg), "held_out": [list(val), tail]}, inputs)
    if stamp.check(report, [out / "report.md"]) is None:
        log.info("report up to date: %s", report)
        return report
    result = run_evaluation(eval_cfg, held)
    result["methods"] = {("fitted" if k.startswith(str(model)) else k): v for k, v in result["methods"].items()}
    result["held_out"] = {"sequences": list(val), "tail": tail, "frames": len(held)}
    result["config"] = to_jsonable(config)
    result["verdict"] = verdict(result["methods"])
    log.log(logging.INFO if result["verdict"]["better"] else logging.WARNING, "fit verdict: %s",
            result["verdict"]["summary"])
    write_text_atomic(report, json.dumps(result, indent=2, sort_keys=True) + "\n")
    write_text_atomic(out / "report.md", report_markdown(result))
    stamp.write(report, [out / "report.md"])
    return report


VERDICT_METRICS = ("pct_of_oracle_rig", "pct_of_oracle_within", "pairwise_within", "spearman")
VERDICT_AGAINST = ("default", "fast-320")


def verdict(methods: dict[str, Any]) -> dict[str, Any]:
    """The fitted model against the shipped default and FAST-320 on the held-out frames: per metric the
    difference (fitted minus the other; NaN metrics left out) and a one-line summary."""
    import math

    fitted = methods.get("fitted", {})
    against: dict[str, dict[str, float]] = {}
    worse: list[str] = []
    for other in VERDICT_AGAINST:
        if other not in methods:
            continue
        diffs = {k: float(fitted[k]) - float(methods[other][k]) for k in VERDICT_METRICS
                 if math.isfinite(float(fitted.get(k, math.nan))) and math.isfinite(float(methods[other].get(k,
                                                                                                        math.nan)))}
        against[other] = diffs
        worse += [f"{k} {fitted[k]:.3g} < {other} {methods[other][k]:.3g}" for k, d in diffs.items() if d < 0]
    better = bool(against) and not worse
    summary = ("better than or equal to " + " and ".join(against) + " on every held-out metric" if better else
               "NOT better: " + "; ".join(worse) if worse else "nothing to compare against")
    return {"better": better, "against": against, "summary": summary}


def report_markdown(result: dict[str, Any]) -> str:
    held = result["held_out"]
    what = f"sequences {', '.join(held['sequences'])}" if held["sequences"] else f"the last {held['tail']:.0%} of " \
        "every camera stream"
    lines = [f"# Fitted selector against the shipped default\n\nHeld out: {what} ({held['frames']} labelled frames,"
             f" {result['pseudo_rig_sets']} frame sets across cameras, {result['within_sets']} within one).\n",
             "| scorer | " + " | ".join(title for _, title in METRICS) + " |",
             "|---|" + "---:|" * len(METRICS)]
    for name, m in result["methods"].items():
        cells = [f"{m[key]:.1f}" if key.startswith("pct") else f"{m[key]:.3f}" for key, _ in METRICS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if "verdict" in result:
        lines.append(f"\nVerdict: the fitted model is {result['verdict']['summary']}.")
    return "\n".join(lines) + "\n"


def run(config: FitConfig) -> Path:
    """Label, train and evaluate; returns the model folder (``select --model`` takes it)."""
    from mucaslam.core.outputs import run_folder

    data = Path(config.dataset)
    if not data.exists():
        raise TrainError(f"recording {data} does not exist; pass a folder dataset, EuRoC folder or bag")
    with run_folder(Path(config.out), "fit", config.overwrite):
        digest = config.source.open(data).digest()
        labels = label_step(config, digest)
        model = train_step(config, labels, digest)
        report = evaluate_step(config, labels, model)
    log.info("fitted model %s; report %s", model, report.with_suffix(".md"))
    return Path(config.out)
