"""What one ORB-SLAM3 stream run is: the stream, its switching and ORB-SLAM3 options (:class:`SlamConfig`).

It sits apart from :mod:`mucaslam.slam.runs` so that the plans, which need the config but are used by the runs,
import it without a cycle.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from pathlib import Path

from mucaslam.core.config import opt
from mucaslam.select.policy import PolicyConfig


class Switching(enum.Enum):
    PER_CAMERA = "per-camera"
    SINGLE = "single"


@dataclass(frozen=True)
class SlamConfig:
    """What to run ORB-SLAM3 on and how."""

    stream: str = opt("cam0", "camN (fixed camera), selected, oracle or all")
    sequence: str | None = opt(None, "sequence to run (default: seq1 if present, else the first)")
    switching: Switching = opt(
        Switching.PER_CAMERA, "per-camera: one SLAM per camera fed while selected; single: one SLAM"
    )
    vocab: Path | None = opt(
        None, "DBoW2 text vocabulary (ORBvoc.txt or 'mucaslam vocab build'); default DATASET/voc.txt"
    )
    choices: Path | None = opt(None, "selected stream: choices.parquet from 'mucaslam select'")
    rescore: bool = opt(False, "selected stream: apply --policy to the choices file's scores instead of its 'chosen'")
    model: Path | None = opt(None, "selected stream: score frames with this model (ONNX / checkpoint) here")
    labels: Path | None = opt(None, "oracle stream: labels Parquet (default: the one `mucaslam label DATASET` wrote)")
    oracle_log: bool = opt(False, "oracle stream: score log1p(n_good), so hysteresis margins are relative")
    pace_ms: float = opt(40.0, "least time per frame and instance, so ORB-SLAM3's local mapping keeps up")
    max_frames: int | None = opt(None, "only the first N frame sets")
    n_features: int = opt(1000, "ORB-SLAM3 ORBextractor.nFeatures")
    ini_th_fast: int = opt(20, "ORB-SLAM3 ORBextractor.iniThFAST (lower finds corners on weak texture)")
    min_th_fast: int = opt(7, "ORB-SLAM3 ORBextractor.minThFAST (fallback threshold per grid cell)")
    min_segment: int = opt(10, "map segments shorter than this are left out of ATE/RPE")
    lost_reset_frames: int | None = opt(
        10, "reset an instance's map after this many RECENTLY_LOST frames in a row (none: ORB-SLAM3's 5 s)"
    )
    return_grace_frames: int | None = opt(
        0, "per-camera switching: a camera that comes back after a switch away is not reset by "
        "--lost-reset-frames for this many fed frames, so it can relocalise in its own map (none: never; ORB-SLAM3 "
        "then starts a new map itself after its timeout and keeps the old one in its atlas)"
    )
    standby: int = opt(0, "selected/oracle: also feed this many next-best cameras (warm standby SLAM instances)")
    standby_hold: int = opt(20, "keep a standby camera at least this many frame sets")
    sticky: bool = opt(
        False, "selected/oracle: stay on the camera whose SLAM tracks (the plan's cameras become its standby); "
        "switch when it stops tracking, to a tracking standby if there is one"
    )
    fuse: bool = opt(
        True, "fuse the sequence's wheel odometry (its odometry.txt, a bag topic or --odometry FILE) with the SLAM "
        "into one metric body trajectory (extra gtsam); without odometry nothing is fused"
    )
    revisits: bool = opt(
        True, "fusion: close loops where the odometry comes back to a place (the body's yaw between the two visits "
        "from two images, slam/revisits.py)"
    )
    rerun: str | None = opt(None, "log each stream's poses to Rerun: FILE.rrd, spawn, serve or a rerun+http:// URL")
    allow_guessed_intrinsics: bool = opt(
        False, "run even when the cameras' intrinsics are guessed (no rig file or CameraInfo: fx = 0.8 * width, "
        "identity extrinsics); the poses and the fusion are then unreliable"
    )


def stream_label(config: SlamConfig, policy: PolicyConfig) -> str:
    """Folder name of a stream: ``cam0``, ``all``, ``oracle``, ``oracle-hysteresis``, ``selected-top-k-single`` ..."""
    label = config.stream
    if config.stream == "selected":
        if config.choices is None:
            label = f"model-{policy.policy.value}"  # scored here with --model
        else:
            label = "selected" if not config.rescore else f"selected-{policy.policy.value}"
    elif config.stream == "oracle" and policy.policy.value != "argmax":
        label = f"oracle-{policy.policy.value}" + ("-log" if config.oracle_log else "")
    switched = config.stream in ("selected", "oracle")
    if switched and config.standby > 0:
        label = f"{label}-standby{config.standby}"
    if switched and config.sticky:
        label = f"{label}-sticky"
    return f"{label}-single" if switched and config.switching is Switching.SINGLE else label


def relevant(config: SlamConfig, policy: PolicyConfig) -> tuple[SlamConfig, PolicyConfig | None]:
    """The config with options that cannot change this stream's result cleared (so reruns are skipped)."""
    config = dataclasses.replace(config, rerun=None)  # where it is logged never changes a result
    if not config.fuse:  # loop closures only enter the fusion
        config = dataclasses.replace(config, revisits=True)
    if config.stream not in ("selected", "oracle"):
        return dataclasses.replace(config, choices=None, rescore=False, model=None, labels=None, standby=0,
                                   standby_hold=20, sticky=False, oracle_log=False, return_grace_frames=0), None
    if config.stream == "oracle":
        return dataclasses.replace(config, choices=None, rescore=False, model=None), policy
    uses_policy = config.choices is None or config.rescore
    return dataclasses.replace(config, labels=None, oracle_log=False), (policy if uses_policy else None)
