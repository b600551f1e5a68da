"""ORB-SLAM3 on a camera stream of one sequence: a fixed camera, the selected, the oracle, or every camera.

A *plan* says which camera(s) feed the SLAM at each frame set:

* ``camN`` — that camera, always;
* ``selected`` — the selector's choice: a ``choices.parquet`` from ``mucaslam select`` (its ``chosen``
  column, or ``--rescore`` to run ``--policy`` over its scores) or a model scored here (``--model``);
* ``oracle`` — ``--policy`` (argmax by default) over the true ``n_good`` of the labels file;
* ``all`` — every camera, one SLAM each (6xSLAM).

Camera switching (``--switching``): ``per-camera`` (default) keeps one ORB-SLAM3 instance per camera and
feeds an instance only while its camera is selected; an instance coming back relocalises in its own
map or starts a new one, and its poses are mapped into the body frame through its ``T_body_cam``.
``single`` is the paper's way: one instance is fed whichever camera is chosen, so a switch looks like a
jump of the view and ORB-SLAM3 relocalises or starts a new Atlas map. Both are counted (new maps,
re-initialisations, relocalisations, map changes). Poses and metrics: :mod:`mucaslam.slam.evaluation`.

A run is not resumable mid-way (ORB-SLAM3's state lives in memory); a finished stream whose
``summary.json`` holds the same config is skipped.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from collections.abc import Sequence as Seq
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import SlamError
from mucaslam.core.sequence import Dataset, Sequence, SyncConfig
from mucaslam.core.stamps import Stamp, digest_file
from mucaslam.core.types import FrameSet, Image
from mucaslam.fusion import FusionConfig
from mucaslam.select.policy import PolicyConfig, sticky_order
from mucaslam.slam.config import SlamConfig, Switching, relevant, stream_label
from mucaslam.slam.diagnose import ExtractorOptions, body_poses_at, explain_initialisation
from mucaslam.slam.evaluation import StreamRow, evaluate_stream
from mucaslam.slam.keyframes import MAPS_DIR
from mucaslam.slam.outputs import convert_keyframes, frames_table, record_stream, write_camera_poses
from mucaslam.slam.plans import stream_plan
from mucaslam.slam.summary import merge_summary, read_summary, summary_path, write_summary
from mucaslam.slam.worker import NOT_FED, FrameResult, SlamWorker

log = logging.getLogger(__name__)


def pick_sequence(dataset: Dataset, name: str | None) -> Sequence:
    if name is not None:
        return dataset.sequence(name)
    if "seq1" in dataset.sequences:
        return dataset.sequences["seq1"]
    return dataset.sequences[sorted(dataset.sequences)[0]]


class _Instances:
    """SLAM workers by instance name, started on first use and restarted (new map) after a crash."""

    def __init__(self, dataset: Dataset, vocab: Path, work_dir: Path, config: SlamConfig,
                 trajectories: Path | None = None) -> None:
        """``trajectories``: the stream's folder of per-instance outputs; each worker writes its maps' keyframes
        into ``<trajectories>/<instance>/maps`` (:mod:`mucaslam.slam.keyframes`), emptied here for the new run."""
        import shutil

        self.rig = dataset.rig
        self.vocab = vocab
        self.work_dir = work_dir
        self.trajectories = trajectories or work_dir
        for stale in self.trajectories.glob(f"*/{MAPS_DIR}"):
            shutil.rmtree(stale)
        self.config = config
        self.workers: dict[str, SlamWorker] = {}
        self.crashes: list[str] = []
        self.resets = 0
        self.cpu_seconds = 0.0  # of the workers closed so far (a restarted instance adds its new worker)
        self.cpu_unknown = 0  # workers whose CPU time could not be read

    def get(self, instance: str, camera: str) -> SlamWorker:
        worker = self.workers.get(instance)
        if worker is not None and worker.crash is not None:
            self.crashes.append(worker.crash.describe())
            worker.close()
            self._count_cpu(worker)
            worker = None
        if worker is None:
            from mucaslam.slam.settings import orbslam3_settings

            cam = self.rig.camera(camera)
            worker = SlamWorker(
                cam,
                self.vocab,
                work_dir=self.work_dir / instance,
                maps_dir=self.trajectories / instance / MAPS_DIR,
                pace_ms=self.config.pace_ms,
                settings=orbslam3_settings(
                    cam,
                    n_features=self.config.n_features,
                    ini_th_fast=self.config.ini_th_fast,
                    min_th_fast=self.config.min_th_fast,
                ),
            )
            if not worker.start() and worker.crash is not None:
                self.crashes.append(worker.crash.describe())
            self.workers[instance] = worker
        return worker

    def close(self, save_to: Path | None = None) -> None:
        for name, worker in self.workers.items():
            if save_to is not None and worker.alive:
                worker.save(save_to / name)
            worker.close()
            self._count_cpu(worker)
            if worker.crash is not None and worker.crash.describe() not in self.crashes:
                self.crashes.append(worker.crash.describe())

    def _count_cpu(self, worker: SlamWorker) -> None:
        if worker.cpu_seconds is None:
            self.cpu_unknown += 1
        else:
            self.cpu_seconds += worker.cpu_seconds


def feed(
    plan: Seq[tuple[str, ...]],
    framesets: Seq[FrameSet],
    instances: _Instances,
    all_cameras: bool,
    switching: Switching,
    lost_reset_frames: int | None = None,
    sticky: bool = False,
    return_grace: int | None = 0,
) -> dict[str, list[StreamRow]]:
    """Run the SLAM instances over the frame sets; one list of rows per stream (per camera for ``all``).

    Every camera of a plan entry is fed (top-k policies feed k instances in parallel); the stream's row
    is the first of them that tracks, else the first. ``lost_reset_frames``: an instance that stays
    ``RECENTLY_LOST`` that many fed frames in a row gets its active map reset, so that it initialises
    again at once instead of after ORB-SLAM3's fixed 5 s. ``sticky``: the camera that gave the last
    tracked row leads the next frame set (the plan's cameras fill the remaining slots as standby), so
    the stream leaves a camera only when its SLAM stops tracking, and then for a standby that tracks.
    ``return_grace``: an instance fed again after frame sets without its camera is not reset for that many fed
    frames (None: never, until it tracks or starts a new map itself), so that it can relocalise in its own map.
    """
    from mucaslam.core.progress import progress_bar

    streams: dict[str, list[StreamRow]] = {}
    lost_run: dict[str, int] = {}
    last_fed: dict[str, int] = {}  # frame-set position each instance was last fed at
    grace: dict[str, float] = {}  # fed frames left in which a returning instance is not reset
    single = switching is Switching.SINGLE and not all_cameras
    sticky = sticky and not single and not all_cameras
    current: str | None = None
    for k, (fs, cams) in enumerate(progress_bar(list(zip(framesets, plan, strict=True)), desc="SLAM", unit="set")):
        wanted = cams[:1] if single else cams
        if sticky:
            wanted = sticky_order(current, cams, [c for c, ref in fs.frames.items() if ref is not None])
        fed = []
        for cam in wanted:
            ref = fs.frames.get(cam)
            if ref is None:
                continue
            instance = "slam" if single else cam
            worker = instances.get(instance, cam)
            worker.submit(ref.load(), fs.timestamp_ns, fs.index)
            fed.append((cam, instance, worker))
        results = {}
        for cam, instance, worker in fed:
            # one "single" instance sees several cameras: record the camera that was fed
            result = dataclasses.replace(worker.collect(), camera=cam)
            results[cam] = StreamRow(instance, result)
            if last_fed.get(instance, k - 1) < k - 1 and return_grace != 0:  # it comes back after a switch away
                grace[instance] = float("inf") if return_grace is None else float(return_grace)
            last_fed[instance] = k
            if result.state != "RECENTLY_LOST":  # tracking again, or a new map: the return is over
                grace.pop(instance, None)
            lost_run[instance] = lost_run.get(instance, 0) + 1 if result.state == "RECENTLY_LOST" else 0
            if grace.get(instance, 0.0) > 0:
                grace[instance] -= 1
                continue
            if lost_reset_frames is not None and lost_run[instance] >= lost_reset_frames:
                worker.reset_map()
                instances.resets += 1
                lost_run[instance] = 0
        if all_cameras:
            for cam in wanted:
                streams.setdefault(cam, []).append(results.get(cam) or _not_fed(fs, cam))
            continue
        tracking = [results[c] for c in wanted if c in results and results[c].result.tracked]
        first = wanted[0] if wanted else ""
        row = tracking[0] if tracking else (results.get(first) or _not_fed(fs, first))
        current = row.result.camera if tracking else None
        streams.setdefault("stream", []).append(row)
    return streams


def _not_fed(fs: FrameSet, camera: str) -> StreamRow:
    return StreamRow("", FrameResult(fs.index, fs.timestamp_ns, camera, NOT_FED, 0, None, 0.0))


def _fed_image(rows: Seq[StreamRow], framesets: Seq[FrameSet]) -> Callable[[int], Image | None]:
    """Loads the frame row ``k`` of a stream was fed (rows and frame sets share positions)."""
    def load(k: int) -> Image | None:
        ref = framesets[k].frames.get(rows[k].result.camera)
        return None if ref is None else ref.load()

    return load


def run_stream(
    config: SlamConfig,
    dataset: Dataset,
    out: Path,
    policy: PolicyConfig | None = None,
    fusion: FusionConfig | None = None,
    sync: SyncConfig | None = None,
) -> Path:
    """Run one stream into ``out/<label>/`` and merge its metrics into ``out/summary.json``; returns that file.

    Skipped when the stream folder's stamp shows the same options, the same frames and rig, vocabulary, choices,
    model, labels (the default ``DATASET/labels.parquet`` too), ground truth and odometry (by content) and
    unchanged outputs. With ``config.fuse`` and odometry on the sequence,
    the stream is fused with it (:mod:`mucaslam.slam.fusion_run`).
    """
    from mucaslam.core.atomic import write_text_atomic

    policy = policy or PolicyConfig()
    fusion = fusion or FusionConfig()
    out = Path(out)
    guessed = [c.name for c in dataset.rig.cameras if c.guessed]
    if guessed and not config.allow_guessed_intrinsics:
        raise SlamError(f"the intrinsics of {', '.join(guessed)} are guessed (fx = 0.8 * width, identity extrinsics): "
                        "pass --rig rig.yaml or a Kalibr camchain, or --allow-guessed-intrinsics to run anyway")
    if guessed:
        log.warning("GUESSED INTRINSICS for %s: SLAM poses, scales and the fused trajectory are unreliable",
                    ", ".join(guessed))
    sequence = pick_sequence(dataset, config.sequence)
    odometry = sequence.odometry() if config.fuse else None
    label = stream_label(config, policy)
    stream_dir = out / label
    kept, kept_policy = relevant(dataclasses.replace(config, rerun=None), policy)
    resolved = {
        "slam": to_jsonable(kept),
        "policy": to_jsonable(kept_policy),
        "sequence": sequence.name,
        "dataset": str(dataset.root) if dataset.root else None,
    }
    if sync is not None and sync != SyncConfig():  # frame sets formed another way are other frames
        resolved["sync"] = to_jsonable(sync)
    if odometry is not None:
        from mucaslam.slam.fusion_run import odometry_digest

        fusion_config = to_jsonable(fusion)
        fusion_config.pop("live_gate", None)  # the live (iSAM2) path's option: a run's batch fusion never reads it
        resolved["fusion"] = {"config": fusion_config, "odometry": odometry.origin,
                              "odometry_digest": odometry_digest(odometry)}
    summary_file = summary_path(stream_dir)
    vocab = config.vocab or (Path(dataset.root) / "voc.txt" if dataset.root else None)
    stamp = stream_stamp(resolved, dataset, sequence, kept, vocab)
    if stamp is not None and stamp.check(stream_dir, [summary_file]) is None:
        log.info("%s / %s is up to date (options, frames, vocabulary and inputs checked by content): %s "
                 "(record it with 'mucaslam view --slam')", sequence.name, label, summary_file)
        return merge_summary(out, label, read_summary(summary_file))
    if stream_dir.exists():
        Stamp.clear(stream_dir)
    if vocab is None or not Path(vocab).is_file():
        raise SlamError(
            f"vocabulary {vocab} not found: pass --vocab (ORBvoc.txt) or build one with "
            f"'mucaslam vocab build DATASET -o voc.txt'"
        )
    framesets = list(sequence.framesets(sync))
    if config.max_frames is not None:
        framesets = framesets[: config.max_frames]
    if not framesets:
        raise SlamError(f"sequence {sequence.name!r} has no frame sets")
    plan = stream_plan(config, policy, dataset, sequence, framesets)
    gt = _ground_truth(dataset, sequence, framesets)  # checked against the frame sets before any SLAM runs
    instances = _Instances(dataset, Path(vocab), stream_dir / "work", config, stream_dir / "trajectories")
    start = time.perf_counter()
    try:
        streams = feed(plan, framesets, instances, config.stream == "all", config.switching, config.lost_reset_frames,
                       config.sticky, config.return_grace_frames)
    finally:
        instances.close(save_to=stream_dir / "trajectories")
    elapsed = time.perf_counter() - start
    T_body_cam = {c.name: c.pose for c in dataset.rig.cameras}
    result: dict[str, Any] = {
        "config": resolved,
        "label": label,
        "frames": len(framesets),
        "seconds": round(elapsed, 2),
        # the ORB-SLAM3 processes' own CPU (every thread; pacing sleeps cost none): the cost of a stream
        "slam_cpu_s": round(instances.cpu_seconds, 2),
        "slam_cpu_unknown_workers": instances.cpu_unknown,
        "crashes": instances.crashes,
        "map_resets": instances.resets,
        "ground_truth": gt is not None,
        "streams": {},
    }
    aligned_by_key: dict[str, dict[int, NDArray[np.float64]]] = {}
    warnings: list[str] = result.setdefault("warnings", [])  # what the log warned about, in the summary too
    if guessed:
        warnings.append(f"guessed intrinsics for {', '.join(guessed)}: SLAM poses, scales and the fused trajectory "
                        "are unreliable")
    if instances.crashes:
        warnings.append(f"{len(instances.crashes)} ORB-SLAM3 worker crash(es): see 'crashes'")
    result["initialisation"] = {}
    stamps_ns = np.array([fs.timestamp_ns for fs in framesets], dtype=np.int64)
    body = body_poses_at(stamps_ns, odometry, gt)
    for key, rows in streams.items():
        metrics, aligned = evaluate_stream(rows, T_body_cam, gt, config.min_segment)
        aligned_by_key[key] = aligned
        result["streams"][key] = to_jsonable(metrics)
        name = "stream" if key == "stream" else key
        write_text_atomic(stream_dir / f"frames_{name}.csv", frames_table(rows, aligned))
        write_camera_poses(stream_dir / f"camera_poses_{name}.txt", rows)
        where = f"{sequence.name} / {label}" + ("" if key == "stream" else f" / {key}")
        init = explain_initialisation(rows, _fed_image(rows, framesets), guessed=guessed, body_poses=body,
                                      T_body_cam=T_body_cam, extractor=ExtractorOptions(
                                          config.n_features, config.ini_th_fast, config.min_th_fast))
        result["initialisation"][key] = to_jsonable(init)
        if init.initialised:
            log.info("%s: SLAM tracked %.0f %% of %d frame sets", where, 100 * metrics.coverage, len(rows))
        else:
            warnings.append(f"{where}: ORB-SLAM3 {init.describe()}")
            log.warning("%s: ORB-SLAM3 %s", where, init.describe())
    convert_keyframes(stream_dir / "trajectories", stamps_ns)
    if odometry is not None:
        from mucaslam.slam.fusion_run import fuse_stream, stream_revisits

        found = stream_revisits(framesets, odometry, dataset.rig.cameras) if config.revisits else []
        result["fusion"] = fuse_stream(streams, odometry, T_body_cam, gt, fusion, stream_dir, label,
                                       sequence=sequence.name, revisits=found)
        if result["fusion"]["slam_constrained"] == 0.0:
            warnings.append(f"{sequence.name} / {label}: SLAM constrains 0 % of the fused trajectory: "
                            "trajectory_body.txt is wheel odometry alone")
    elif config.fuse:
        log.info("%s / %s: no wheel odometry on the sequence: nothing fused (pass --odometry FILE)", sequence.name,
                 label)
    if config.stream == "all":
        tracked = np.array([[r.result.tracked for r in rows] for rows in streams.values()])
        result["any_camera_coverage"] = float(tracked.any(axis=0).mean())
    try:
        from mucaslam.slam.plots import plot_stream

        plot_stream(stream_dir, streams, gt, label)
    except ImportError as err:  # plots are a convenience; metrics are already written
        log.warning("no plots: %s", err)
    if "stream" in streams:  # the switched / fixed stream as a ROS 2 bag (not for the per-camera "all" runs)
        from mucaslam.slam.bags import write_stream_bag

        write_stream_bag(stream_dir, streams["stream"], stream_dir / "trajectory_body.txt")
    write_summary(summary_file, result)
    if stamp is not None:
        stamp.write(stream_dir, [summary_file])
    record_stream(config.rerun, dataset, sequence.name, label, streams, aligned_by_key, stream_dir)
    return merge_summary(out, label, result)


def stream_stamp(resolved: dict[str, Any], dataset: Dataset, sequence: Sequence, config: SlamConfig,
                 vocab: Path | None) -> Stamp | None:
    """What a stream's results depend on (``config`` is the :func:`relevant` one: a fixed camera's stream does not
    depend on a choices file); None while the vocabulary is missing (the run then fails clearly)."""
    if vocab is None or not Path(vocab).is_file():
        return None
    inputs = {"frames": dataset.digest([sequence.name]), "vocabulary": digest_file(Path(vocab))}
    labels = config.labels
    if config.stream == "oracle" and labels is None and dataset.root is not None:
        labels = Path(dataset.root) / "labels.parquet"  # the default the oracle plan reads
    for name, path in (("choices", config.choices), ("model", config.model), ("labels", labels),
                       ("ground_truth", ground_truth_path(dataset, sequence))):
        if path is not None and Path(path).is_file():
            inputs[name] = digest_file(Path(path))
    options = {k: v for k, v in resolved.items() if k != "dataset"}
    return Stamp("slam", options, inputs)


def ground_truth_path(dataset: Dataset, sequence: Sequence) -> Path | None:
    """The sequence's ``groundtruth_body.txt`` (the metrics depend on it), or None without a dataset folder."""
    return None if dataset.root is None else Path(dataset.root) / sequence.name / "groundtruth_body.txt"


def _ground_truth(dataset: Dataset, sequence: Sequence, framesets: list[FrameSet],
                 ) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
    """The sequence's ground truth; refused when it has no pose near most frame sets (another recording)."""
    path = ground_truth_path(dataset, sequence)
    if path is None:
        return None
    if not path.exists():
        log.warning("no ground truth at %s: ATE/RPE are left out", path)
        return None
    from mucaslam.core.coverage import check_coverage
    from mucaslam.core.poses import read_tum

    stamps, poses = read_tum(path)
    sets = np.array([fs.timestamp_ns for fs in framesets], dtype=np.int64)
    slack = 20_000_000  # the association tolerance of the metrics (slam/evaluation.py)
    inside = (len(stamps) > 0) & (sets >= stamps.min(initial=0) - slack) & (sets <= stamps.max(initial=0) + slack)
    check_coverage(int(np.sum(inside)), len(framesets), source=path,
                   what=f"frame sets of {sequence.name!r} (inside the ground truth's time span)", error=SlamError,
                   hint="give this recording's ground truth, in TUM seconds on the frames' clock")
    return stamps, poses
