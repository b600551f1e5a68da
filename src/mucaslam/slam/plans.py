"""Stream plans: which camera(s) feed the SLAM at each frame set (see :mod:`mucaslam.slam.runs`).

Scores are ``(T, C)`` arrays over the frame sets and the rig's cameras (NaN: missing); a policy of
:mod:`mucaslam.select.policy` turns them into the chosen cameras, best first.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.coverage import check_coverage
from mucaslam.core.errors import SlamError
from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.core.types import FrameSet
from mucaslam.select.policy import PolicyConfig, apply_policy, make_policy, with_standby

if TYPE_CHECKING:
    from mucaslam.slam.config import SlamConfig

SPECIAL_STREAMS = ("selected", "oracle", "all")


def _scores_to_plan(scores: NDArray[np.float64], cameras: Seq[str], policy: PolicyConfig) -> list[tuple[str, ...]]:
    chosen = apply_policy(make_policy(policy), scores, cameras)
    plan = []
    for t in range(len(scores)):
        picked = [cameras[int(j)] for j in np.flatnonzero(chosen[t])]
        picked.sort(key=lambda c: -scores[t, cameras.index(c)])
        plan.append(tuple(picked))
    return plan


def oracle_scores(labels: Path, sequence: str, framesets: Seq[FrameSet], cameras: Seq[str]) -> NDArray[np.float64]:
    """``(T, C)`` true ``n_good`` of each frame set's frames (NaN: missing or unlabelled)."""
    from mucaslam.labels.table import read_labels

    if not Path(labels).exists():
        raise SlamError(f"oracle stream needs labels: {labels} does not exist (run 'mucaslam label' first)")
    df = read_labels(Path(labels))
    df = df[df["sequence"] == sequence]
    if not (df["n_good"] >= 0).any():
        raise SlamError(f"{labels} has no labelled frames of sequence {sequence!r}")
    rows = {(str(c), int(f)): (int(ts), float(g))
            for c, f, ts, g in zip(df["camera"], df["frame"], df["timestamp_ns"], df["n_good"], strict=True)}
    out = np.full((len(framesets), len(cameras)), np.nan)
    frames = matched = 0
    for t, fs in enumerate(framesets):
        for j, cam in enumerate(cameras):
            ref = fs.frames.get(cam)
            if ref is None:
                continue
            frames += 1
            row = rows.get((cam, ref.index))
            if row is None or row[0] != ref.timestamp_ns:  # a row of another recording, or a shifted clock
                continue
            matched += 1
            if row[1] >= 0:  # -1: the frame has no label (a camera's last frame)
                out[t, j] = row[1]
    check_coverage(matched, frames, source=labels, what=f"frames of {sequence!r} by (camera, frame, timestamp_ns)",
                   error=SlamError, hint="label this recording: mucaslam label DATASET")
    return out


def choice_scores(
    path: Path, sequence: str, framesets: Seq[FrameSet], cameras: Seq[str]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``(T, C)`` scores and chosen mask of a choices file, matched to frame sets by timestamp."""
    from mucaslam.core.choices import read_choices

    table, _ = read_choices(Path(path), ("timestamp_ns", "camera", "score", "chosen"), optional=("sequence",))
    if "sequence" in table.columns:
        table = table[table["sequence"] == sequence]
    stamp_index = {fs.timestamp_ns: t for t, fs in enumerate(framesets)}
    col = {c: j for j, c in enumerate(cameras)}
    scores = np.full((len(framesets), len(cameras)), np.nan)
    chosen = np.zeros(scores.shape, dtype=bool)
    has_row = np.zeros(scores.shape, dtype=bool)
    for ts, cam, score, ch in zip(table["timestamp_ns"], table["camera"], table["score"], table["chosen"], strict=True):
        t = stamp_index.get(int(ts))
        if t is not None and cam in col:
            scores[t, col[cam]] = float(score)
            chosen[t, col[cam]] = bool(ch)
            has_row[t, col[cam]] = True
    if not chosen.any():
        raise SlamError(f"choices file {path} matches no frame set of {sequence!r} by timestamp_ns")
    present = np.array([[c in fs.frames for c in cameras] for fs in framesets], dtype=bool).reshape(scores.shape)
    covered = (has_row | ~present).all(axis=1)  # a row for every camera with a frame in the set
    check_coverage(int(covered.sum()), len(framesets), source=path,
                   what=f"frame sets of {sequence!r} (a row for each camera with a frame)", error=SlamError,
                   hint="run 'mucaslam select' on this recording with every camera of its rig")
    return scores, chosen


def model_scores(model: Path, framesets: Seq[FrameSet], cameras: Seq[str]) -> NDArray[np.float64]:
    """``(T, C)`` selector scores computed here, one batch per frame set."""
    from mucaslam.core.progress import progress_bar
    from mucaslam.select.selector import Selector

    selector = Selector.load(model)
    out = np.full((len(framesets), len(cameras)), np.nan)
    for t, fs in enumerate(progress_bar(framesets, desc="scoring", unit="set")):
        by_cam = {s.camera: s.score for s in selector.score(fs)}
        out[t] = [by_cam.get(c, np.nan) for c in cameras]
    return out


def stream_plan(
    config: SlamConfig, policy: PolicyConfig, dataset: Dataset, sequence: Sequence, framesets: Seq[FrameSet]
) -> list[tuple[str, ...]]:
    """Cameras to feed at each frame set, best first, then ``config.standby`` warm-standby cameras."""
    plan, scores = _policy_plan(config, policy, dataset, sequence, framesets)
    if config.standby > 0 and scores is not None:
        return with_standby(plan, scores, list(sequence.rig.names), config.standby, config.standby_hold)
    return plan


def _policy_plan(
    config: SlamConfig, policy: PolicyConfig, dataset: Dataset, sequence: Sequence, framesets: Seq[FrameSet]
) -> tuple[list[tuple[str, ...]], NDArray[np.float64] | None]:
    cameras = list(sequence.rig.names)
    if config.stream == "all":
        return [tuple(cameras)] * len(framesets), None
    if config.stream in cameras:
        return [(config.stream,)] * len(framesets), None
    if config.stream == "oracle":
        from mucaslam.labels import labels_file

        labels = config.labels or (labels_file(dataset.root) if dataset.root else None)
        if labels is None:
            raise SlamError("oracle stream needs --labels (the dataset has no root folder)")
        scores = oracle_scores(labels, sequence.name, framesets, cameras)
        if config.oracle_log:  # relative margins: 0.5 = 65 % more good features, at 40 as at 400
            scores = np.log1p(scores)
        return _scores_to_plan(scores, cameras, policy), scores
    if config.stream == "selected":
        if config.choices is not None:
            scores, chosen = choice_scores(config.choices, sequence.name, framesets, cameras)
            if config.rescore:
                return _scores_to_plan(scores, cameras, policy), scores
            return [
                tuple(sorted((cameras[j] for j in np.flatnonzero(row)), key=lambda c: -scores[t, cameras.index(c)]))
                for t, row in enumerate(chosen)
            ], scores
        if config.model is not None:
            scores = model_scores(config.model, framesets, cameras)
            return _scores_to_plan(scores, cameras, policy), scores
        raise SlamError("selected stream needs --choices choices.parquet (from 'mucaslam select') or --model MODEL")
    raise SlamError(f"unknown stream {config.stream!r}; use one of {cameras} or {list(SPECIAL_STREAMS)}")
