"""What a recording shows besides the frames, read from the stages' outputs: choices, labels, SLAM runs."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import RecorderError

log = logging.getLogger(__name__)

Trajectory = tuple[NDArray[np.int64], NDArray[np.float64]]  # stamps (N,), poses (N, 4, 4)


@dataclass(frozen=True)
class SetChoice:
    """The selector's verdict on one frame set, as the choices file holds it."""

    scores: Mapping[str, float]
    chosen: tuple[str, ...]


def read_choice_sets(path: Path, sequence: str) -> dict[int, SetChoice]:
    """Per frame-set index of ``sequence``: every camera's score and the chosen cameras (best first)."""
    from mucaslam.core.choices import read_choices

    df, _ = read_choices(path, ("sequence", "index", "camera", "score", "chosen", "rank"))
    out: dict[int, SetChoice] = {}
    part = df[df["sequence"] == sequence]
    for index, group in part.groupby("index", sort=True):
        picked = group[group["chosen"]].sort_values("rank")
        out[int(index)] = SetChoice(
            scores={str(c): float(s) for c, s in zip(group["camera"], group["score"], strict=True)},
            chosen=tuple(str(c) for c in picked["camera"]),
        )
    return out


def read_good_features(path: Path, sequence: str) -> dict[tuple[str, int], int]:
    """``(camera, frame timestamp_ns) -> n_good`` of ``sequence`` from a labels file."""
    from mucaslam.labels import read_labels_table

    table = read_labels_table(path, ("sequence", "camera", "timestamp_ns", "n_good"))
    cols = {c: table.column(c).to_pylist() for c in ("sequence", "camera", "timestamp_ns", "n_good")}
    return {(cam, int(t)): int(n) for seq, cam, t, n in
            zip(cols["sequence"], cols["camera"], cols["timestamp_ns"], cols["n_good"], strict=True) if seq == sequence}


def _stream_poses(csv: Path) -> Trajectory:
    """The body poses a SLAM stream's ``frames_*.csv`` holds (aligned to ground truth; untracked rows left out)."""
    import pandas as pd

    from mucaslam.core.poses import pose_matrix

    df = pd.read_csv(csv)
    cols = ["x", "y", "z", "qx", "qy", "qz", "qw"]
    if not {"timestamp_ns", *cols} <= set(df.columns):
        raise RecorderError(f"{csv} is not a SLAM frames table (needs timestamp_ns and {', '.join(cols)})")
    df = df.dropna(subset=cols)
    poses = np.array([pose_matrix(r[:3], r[3:]) for r in df[cols].to_numpy(np.float64)]).reshape(-1, 4, 4)
    return df["timestamp_ns"].to_numpy(np.int64), poses


def read_slam_runs(root: Path, sequence: str) -> dict[str, Trajectory]:
    """Trajectories of every stream run on ``sequence`` in a ``mucaslam slam --out`` folder, by entity name:
    ``slam/<stream>`` (``slam/<stream>/<camera>`` for ``all``), and ``fused/<stream>`` from ``trajectory_body.txt``."""
    from mucaslam.core.poses import read_tum

    if not root.is_dir():
        raise RecorderError(f"--slam {root}: not a folder; give the --out folder of 'mucaslam slam'")
    out: dict[str, Trajectory] = {}
    from mucaslam.core.errors import SlamError
    from mucaslam.slam.summary import SUMMARY_NAME, read_summary

    for summary in sorted(root.glob(f"*/{SUMMARY_NAME}")):
        stream_dir = summary.parent
        try:
            meta: dict[str, Any] = read_summary(summary)
        except SlamError as err:
            log.warning("skipping %s: %s", stream_dir, err)
            continue
        if meta.get("config", {}).get("sequence") not in (None, sequence):
            continue
        for csv in sorted(stream_dir.glob("frames_*.csv")):
            key = csv.stem.removeprefix("frames_")
            name = f"slam/{stream_dir.name}" if key == "stream" else f"slam/{stream_dir.name}/{key}"
            stamps, poses = _stream_poses(csv)
            if len(poses):
                out[name] = (stamps, poses)
        fused = stream_dir / "trajectory_body.txt"
        if fused.is_file():
            out[f"fused/{stream_dir.name}"] = read_tum(fused)
    if not out:
        log.warning("no SLAM stream of %s with poses in %s", sequence, root)
    return out
