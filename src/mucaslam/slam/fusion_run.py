"""The fusion step of ``mucaslam slam --odometry FILE``: fuse a finished stream, write and evaluate it.

Writes into the stream folder ``trajectory_body.txt`` (TUM ``T_odom_body``, one pose per frame set),
``trajectory_source.csv`` (``timestamp_ns,source``: ``both`` = constrained by SLAM and odometry,
``odometry`` = bridged by odometry alone), ``odometry_body.txt`` (the odometry at the frame sets) and
``trajectory_fused.png`` (top view of fused, odometry and ground truth after one SE(3) alignment each);
returns the ``fusion`` block of the stream's ``summary.json``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import FusionError, SlamError, SourceError
from mucaslam.core.odometry import Odometry
from mucaslam.fusion import FusedTrajectory, FusionConfig, Observation, Revisit, fuse
from mucaslam.slam.evaluation import StreamRow, ground_truth_at, map_ids

if TYPE_CHECKING:
    from mucaslam.core.types import Camera, FrameSet

log = logging.getLogger(__name__)


def odometry_digest(odometry: Odometry) -> str:
    """Content digest of the odometry samples (a file's or a bag topic's alike)."""
    import hashlib

    h = hashlib.sha256(np.ascontiguousarray(odometry.stamps_ns).tobytes())
    h.update(np.ascontiguousarray(odometry.poses).tobytes())
    return h.hexdigest()[:32]


def odometry_at_frames(odometry: Odometry, stamps_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """Odometry body poses at the frame-set stamps; a clear error where it does not cover them."""
    try:
        return np.asarray(odometry.at(stamps_ns), dtype=np.float64)
    except SourceError as err:
        raise SlamError(f"the odometry does not cover the frame sets ({err}); pass the odometry of this sequence "
                        "or --no-fuse") from err


def stream_revisits(framesets: Sequence[FrameSet], odometry: Odometry, cameras: Sequence[Camera]) -> list[Revisit]:
    """The drive's revisits (:mod:`mucaslam.slam.revisits`) from its frame sets' images and the odometry."""
    from mucaslam.slam.revisits import find_revisits

    stamps = np.array([fs.timestamp_ns for fs in framesets], dtype=np.int64)

    def frame(k: int, camera: str) -> Any:
        ref = framesets[k].frames.get(camera)
        return None if ref is None else ref.load()

    return find_revisits(stamps, odometry_at_frames(odometry, stamps), cameras, frame)


def revisits_to_json(revisits: Sequence[Revisit]) -> list[dict[str, Any]]:
    """The ``revisits`` list of a summary's ``fusion`` block: frame sets, the body's yaw between them, camera
    pairs and their spread (degrees)."""
    return [{"first": r.first, "second": r.second, "yaw_deg": round(math.degrees(r.yaw_rad), 4), "views": r.views,
             "spread_deg": round(math.degrees(r.spread_rad), 4)} for r in revisits]


def revisits_from_json(block: Mapping[str, Any]) -> list[Revisit]:
    """The revisits of a summary's ``fusion`` block (none in a block fused before revisits existed)."""
    return [Revisit(r["first"], r["second"], math.radians(r["yaw_deg"]), r["views"],
                    math.radians(r.get("spread_deg", 0.0))) for r in block.get("revisits", [])]


def write_sources(path: Path, stamps_ns: NDArray[np.int64], sources: Sequence[str]) -> None:
    from mucaslam.core.atomic import write_text_atomic

    lines = ["timestamp_ns,source"] + [f"{int(t)},{s}" for t, s in zip(stamps_ns, sources, strict=True)]
    write_text_atomic(path, "\n".join(lines) + "\n")


ROW_HEAD = "stream,index,timestamp_ns,instance,camera,state,n_tracked," + \
    ",".join(f"p{i}{j}" for i in range(4) for j in range(4))


def write_rows(path: Path, streams: Mapping[str, Sequence[StreamRow]]) -> None:
    """The SLAM rows with their raw map-frame poses, so a stream can be fused again (:func:`refuse`)."""
    from mucaslam.core.atomic import write_text_atomic

    lines = [ROW_HEAD]
    for key, rows in streams.items():
        for row in rows:
            r = row.result
            pose = ",".join(f"{v:.9g}" for v in r.pose_wc) if r.pose_wc is not None else "," * 15
            lines.append(f"{key},{r.index},{r.timestamp_ns},{row.instance},{r.camera},{r.state},{r.n_tracked},{pose}")
    write_text_atomic(path, "\n".join(lines) + "\n")


def read_rows(path: Path) -> dict[str, list[StreamRow]]:
    import csv

    from mucaslam.slam.worker import FrameResult

    streams: dict[str, list[StreamRow]] = {}
    with Path(path).open() as fh:
        for rec in csv.DictReader(fh):
            values = [rec[f"p{i}{j}"] for i in range(4) for j in range(4)]
            pose = tuple(float(v) for v in values) if all(values) else None
            tracked = int(rec.get("n_tracked") or 0)  # files written before the column carry no count
            result = FrameResult(int(rec["index"]), int(rec["timestamp_ns"]), rec["camera"], rec["state"], tracked,
                                 pose, 0.0)
            streams.setdefault(rec["stream"], []).append(StreamRow(rec["instance"], result))
    return streams


@dataclass(frozen=True)
class FusionInputs:
    """What fusing a finished stream again needs, read from its folder."""

    streams: dict[str, list[StreamRow]]  # the SLAM rows by stream (one, or one per camera for ``all``)
    odometry: Odometry
    T_body_cam: dict[str, NDArray[np.float64]]
    ground_truth: tuple[NDArray[np.int64], NDArray[np.float64]] | None  # None: the sequence has none
    label: str
    sequence: str | None


def fusion_inputs(
    stream_dir: Path, odometry: Odometry | None = None, run_config: Mapping[str, Any] | None = None
) -> FusionInputs:
    """The SLAM rows, odometry, rig and ground truth of a finished stream (``slam_rows.csv`` + ``summary.json``).

    ``odometry`` defaults to the TUM file the run used (a bag topic's odometry must be passed); ``run_config``
    (its ``dataset`` and ``sequence``) to the summary's ``config``."""
    from mucaslam.core.odometry import read_odometry_file
    from mucaslam.core.rig import load_rig
    from mucaslam.slam.summary import read_summary, summary_path

    summary = read_summary(summary_path(Path(stream_dir)))
    if odometry is None:
        origin = Path(summary["fusion"]["odometry"])
        if not origin.is_file():
            raise SlamError(f"the run's odometry {origin} is not a file: pass odometry= to refuse()")
        odometry = read_odometry_file(origin)
    config = summary["config"] if run_config is None else run_config
    dataset = config["dataset"]
    gt = None
    gt_path = Path(dataset) / config["sequence"] / "groundtruth_body.txt" if dataset else None
    if gt_path is not None and gt_path.exists():
        from mucaslam.core.poses import read_tum

        gt = read_tum(gt_path)
    rig = load_rig(Path(dataset) / "rig.yaml")
    return FusionInputs(read_rows(Path(stream_dir) / "slam_rows.csv"), odometry,
                        {c.name: c.pose for c in rig.cameras}, gt, summary["label"], config.get("sequence"))


def refuse(
    stream_dir: Path, config: FusionConfig, out_dir: Path | None = None, odometry: Odometry | None = None,
    revisits: bool = True,
) -> dict[str, Any]:
    """Fuse a finished stream again (another noise model or scale check) from its ``slam_rows.csv``.

    ``odometry`` defaults to the TUM file the run used (a bag topic's odometry must be passed); ``revisits``
    finds the loop closures again in the run's dataset folder (its frames are needed).
    """
    inputs = fusion_inputs(stream_dir, odometry)
    out = Path(out_dir or stream_dir)
    out.mkdir(parents=True, exist_ok=True)
    found = dataset_revisits(stream_dir, inputs) if revisits else []
    return fuse_stream(inputs.streams, inputs.odometry, inputs.T_body_cam, inputs.ground_truth, config, out,
                       inputs.label, sequence=inputs.sequence, revisits=found)


def dataset_revisits(stream_dir: Path, inputs: FusionInputs, run_config: Mapping[str, Any] | None = None
                     ) -> list[Revisit]:
    """The revisits of a finished stream's drive, from the frames of its dataset folder (matched by stamp)."""
    from mucaslam.slam.summary import read_summary, summary_path
    from mucaslam.sources.folder import open_folder

    config = run_config or read_summary(summary_path(Path(stream_dir)))["config"]
    dataset = open_folder(Path(config["dataset"]))
    sequence = inputs.sequence
    if sequence is None or sequence not in dataset.sequences:
        raise SlamError(f"{config['dataset']} has no sequence {sequence!r}: cannot find the revisits")
    by_stamp = {fs.timestamp_ns: fs for fs in dataset.sequences[sequence].framesets()}
    rows = next(iter(inputs.streams.values()))
    missing = [r.result.timestamp_ns for r in rows if r.result.timestamp_ns not in by_stamp]
    if missing:
        raise SlamError(f"{len(missing)} frame sets of {stream_dir} are not among {config['dataset']}'s frame sets "
                        f"with the default sync (first {missing[0]}): pass the run's dataset, or revisits=False for a "
                        "run made with another sync")
    framesets = [by_stamp[r.result.timestamp_ns] for r in rows]
    return stream_revisits(framesets, inputs.odometry, dataset.rig.cameras)


def fuse_stream(
    streams: Mapping[str, Sequence[StreamRow]],
    odometry: Odometry,
    T_body_cam: Mapping[str, NDArray[np.float64]],
    ground_truth: tuple[NDArray[np.int64], NDArray[np.float64]] | None,
    config: FusionConfig,
    stream_dir: Path,
    label: str,
    sequence: str | None = None,
    revisits: Sequence[Revisit] = (),
) -> dict[str, Any]:
    """Fuse the stream(s) of one run with the odometry; write the outputs; the summary's ``fusion`` block.

    ``sequence`` only names the run in the log lines (``seq1 / selected``); ``revisits`` are loop closures
    (:func:`stream_revisits`)."""
    from mucaslam.core.poses import write_tum

    write_rows(stream_dir / "slam_rows.csv", streams)
    rows = next(iter(streams.values()))
    stamps = np.array([r.result.timestamp_ns for r in rows], dtype=np.int64)
    odom = odometry_at_frames(odometry, stamps)
    fused = fuse(stamps, odom, observations_from_rows(streams), T_body_cam, config, revisits)
    write_tum(stream_dir / "trajectory_body.txt", stamps, fused.poses)
    write_tum(stream_dir / "odometry_body.txt", stamps, odom)
    write_sources(stream_dir / "trajectory_source.csv", stamps, fused.sources)
    block: dict[str, Any] = {
        "config": to_jsonable(config),
        # a file as an absolute path, so refuse() finds it from anywhere; a bag topic as its origin
        "odometry": str(Path(odometry.origin).resolve()) if Path(odometry.origin).is_file() else odometry.origin,
        "frames": len(stamps),
        "slam_constrained": round(fused.slam_share, 4),
        "segments": fused.segments,
        "segment_scales": [round(s, 4) for s in fused.segment_scales],
        "scale_breaks": len(fused.breaks),
        "breaks": [to_jsonable(b) for b in fused.breaks],
        "gate": to_jsonable(fused.gate) if fused.gate is not None else None,
        "revisits": revisits_to_json(revisits),  # loop closures at the odometry's revisits
        "revisits_used": fused.revisits,
    }
    gate = fused.gate
    where = label if sequence is None else f"{sequence} / {label}"
    if gate is not None and (gate.dropped or gate.fallback):
        log.warning("%s: the fusion gate dropped %d of %d SLAM segment(s) that disagree with odometry%s", where,
                    gate.dropped, len(gate.segments), "; the result is odometry alone" if gate.fallback else "")
    if fused.slam_share == 0.0:
        tracked = any(r.result.tracked for rows in streams.values() for r in rows)
        log.warning("%s: SLAM CONSTRAINS 0 %% OF THE FUSED TRAJECTORY: %s is wheel odometry alone (%s)", where,
                    stream_dir / "trajectory_body.txt",
                    "every SLAM segment was dropped" if gate is not None and gate.dropped else
                    "no SLAM segment moved far enough to enter the fusion" if tracked
                    else "ORB-SLAM3 never tracked")
    else:
        log.info("%s: SLAM constrains %.0f %% of the %d fused frame sets (the rest is odometry alone)", where,
                 100 * fused.slam_share, len(stamps))
    if ground_truth is not None:
        block.update(evaluate_fused(fused, odom, ground_truth, stream_dir, label))
    return block


def evaluate_fused(
    fused: FusedTrajectory,
    odom: NDArray[np.float64],
    ground_truth: tuple[NDArray[np.int64], NDArray[np.float64]],
    stream_dir: Path,
    label: str,
) -> dict[str, Any]:
    """Metrics of the fused trajectory and of odometry alone (one SE(3) alignment each) and the plot."""
    from mucaslam.fusion import se3_aligned, trajectory_metrics

    gt, ok = ground_truth_at(ground_truth[0], ground_truth[1], fused.stamps_ns)
    if ok.sum() < 3:
        log.warning("ground truth matches %d frame sets: no fusion metrics", int(ok.sum()))
        return {}
    stamps = fused.stamps_ns[ok]
    try:
        out = {
            "fused": to_jsonable(trajectory_metrics(fused.poses[ok], gt[ok], stamps)),
            "odometry_alone": to_jsonable(trajectory_metrics(odom[ok], gt[ok], stamps)),
        }
    except FusionError as err:  # a drive too short or straight to align (a few frame sets)
        log.warning("%s: no fusion metrics: %s", label, err)
        return {}
    try:
        plot_fused(stream_dir / "trajectory_fused.png", se3_aligned(fused.poses[ok], gt[ok], stamps),
                   se3_aligned(odom[ok], gt[ok], stamps), gt[ok], np.array(fused.sources)[ok], label)
    except ImportError as err:
        log.warning("no fusion plot: %s", err)
    return out


def plot_fused(
    path: Path,
    fused: NDArray[np.float64],
    odom: NDArray[np.float64],
    gt: NDArray[np.float64],
    sources: NDArray[np.str_],
    title: str,
) -> Path:
    """Top view (x, y) of the fused, odometry and ground-truth body positions; SLAM-constrained dots."""
    from mucaslam.core.plotting import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(gt[:, 0, 3], gt[:, 1, 3], color="black", lw=2, label="ground truth")
    ax.plot(odom[:, 0, 3], odom[:, 1, 3], color="#d62728", lw=1.2, ls="--", label="odometry alone")
    ax.plot(fused[:, 0, 3], fused[:, 1, 3], color="#1f77b4", lw=1.2, label="fused")
    slam = sources != "odometry"
    ax.scatter(fused[slam, 0, 3], fused[slam, 1, 3], s=3, color="#2ca02c", label="constrained by SLAM", zorder=3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{title}: top view, one SE(3) alignment each")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def observations_from_rows(streams: Mapping[str, Sequence[StreamRow]]) -> list[list[Observation]]:
    """Observations per frame set of a run's streams (``stream``, or one per camera for ``all``)."""
    lengths = {len(rows) for rows in streams.values()}
    if len(lengths) > 1:
        raise SlamError(f"streams have different lengths {sorted(lengths)}")
    n = lengths.pop() if lengths else 0
    out: list[list[Observation]] = [[] for _ in range(n)]
    for key, rows in streams.items():
        ids, _, _ = map_ids(rows)
        for k, (row, map_id) in enumerate(zip(rows, ids, strict=True)):
            if map_id is None or row.result.pose_wc is None:
                continue
            pose = np.asarray(row.result.pose_wc, dtype=np.float64).reshape(4, 4)
            out[k].append(Observation(f"{key}/{row.instance}:{map_id}", row.result.camera, pose, row.result.n_tracked))
    return out
