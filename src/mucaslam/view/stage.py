"""``mucaslam view DATASET [--choices C] [--labels [L]] [--slam DIR] -o out.rrd``: a Rerun recording of a dataset.

Logs every frame set of the chosen sequences through :class:`mucaslam.core.recorder.Recorder` (the same
entities ``select --rerun``, ``slam --rerun`` and the ROS node's ``--rerun`` log while they run): each
camera's thumbnail, its score (from ``--choices``) and good features (from ``--labels``), the chosen camera,
switches, ground truth, the SLAM streams' poses and fused trajectory (from ``--slam``), the rig's frustums.
A file output is stamped (:class:`mucaslam.core.stamps.Stamp`): a rerun with the same inputs is skipped.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import RecorderError
from mucaslam.core.progress import progress_bar
from mucaslam.core.recorder import Recorder, open_recorder
from mucaslam.core.sequence import Dataset, SyncConfig
from mucaslam.sources.options import SourceConfig
from mucaslam.view.inputs import read_choice_sets, read_good_features, read_slam_runs

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ViewConfig:
    """Which dataset and stage outputs to record, and where the recording goes."""

    dataset: Path = opt(Path("."), "dataset (any source open_dataset reads)", cli=False)
    out: Path | None = opt(None, "recording file (.rrd)", cli=False, was=("output",))
    spawn: bool = opt(False, "log to a newly started local Rerun viewer instead of a file")
    serve: bool = opt(False, "serve a web viewer at http://localhost:9090 instead of writing a file")
    choices: Path | None = opt(None, "choices.parquet of 'mucaslam select': scores and the chosen camera")
    labels: Path | None = opt(None, "labels.parquet: good features per frame", cli=False)
    slam: Path | None = opt(None, "--out folder of 'mucaslam slam': each stream's poses and fused trajectory")
    sequences: tuple[str, ...] = opt((), "sequences to record; default all")
    max_frames: int | None = opt(None, "only the first N frame sets of each sequence")
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    sync: SyncConfig = opt(SyncConfig(), "how frame sets are formed (as for the choices: --mode, ...)", cli=False)

    @property
    def target(self) -> str:
        if self.spawn and self.serve:
            raise RecorderError("--spawn and --serve: choose one viewer")
        if self.spawn:
            return "spawn"
        if self.serve:
            return "serve"
        if self.out is None:
            raise RecorderError("no output: give -o FILE.rrd, --spawn or --serve")
        if self.out.suffix != ".rrd":
            raise RecorderError(f"-o {self.out}: a Rerun recording file ends in .rrd")
        return str(self.out)


def record_sequence(recorder: Recorder, dataset: Dataset, name: str, config: ViewConfig) -> int:
    """Log one sequence; returns the number of frame sets logged."""
    recorder.log_dataset_context(dataset, name)
    if config.slam is not None:
        for entity, (stamps, poses) in read_slam_runs(config.slam, name).items():
            recorder.log_trajectory(name, entity, poses, stamps)
    choices = read_choice_sets(config.choices, name) if config.choices is not None else {}
    good = read_good_features(config.labels, name) if config.labels is not None else {}
    if config.choices is not None and not choices:
        log.warning("%s has no frame sets of sequence %s: no scores or choices logged", config.choices, name)
    seq = dataset.sequence(name)
    count = 0
    for fs in progress_bar(seq.framesets(config.sync), desc=f"view {name}", unit="set", total=len(seq)):
        if config.max_frames is not None and count >= config.max_frames:
            break
        choice = choices.get(fs.index)
        frame_good = {c: good[(c, ref.timestamp_ns)] for c, ref in fs.frames.items()
                      if ref is not None and (c, ref.timestamp_ns) in good}
        recorder.log_frameset(name, fs.timestamp_ns, fs.images(), choice.scores if choice else None,
                              choice.chosen if choice else (), frame_good)
        count += 1
    return count


def run(config: ViewConfig) -> Path:
    """As :func:`_run`, holding the output's write lock (:func:`mucaslam.core.outputs.output_lock`): one run
    at a time writes it; a second waits briefly, then refuses naming the first."""
    from mucaslam.core.outputs import output_lock

    with output_lock(config.out):
        return _run(config)


def _run(config: ViewConfig) -> Path:
    """Write (or stream) the recording; returns the file (or ``spawn`` / ``serve`` as a path)."""
    from mucaslam.core.stamps import Stamp, digest_file, digest_files
    target = config.target
    dataset = config.source.open(config.dataset)
    names = list(config.sequences) or sorted(dataset.sequences)
    for name in names:
        dataset.sequence(name)  # an unknown name fails before anything is written
    if sum(len(dataset.sequence(name)) for name in names) == 0:
        raise RecorderError(f"{config.dataset} holds no frame sets in {names or 'any sequence'}: nothing to record "
                            "(is it the dataset folder, with rig.yaml and <sequence>/<camera>/<stamp>.png?)")
    stamp = None
    if config.out is not None and target == str(config.out):
        inputs = {"dataset": dataset.digest(names)}
        if dataset.root is not None:  # the recording shows each sequence's ground truth (log_dataset_context)
            truths = [Path(dataset.root) / n / "groundtruth_body.txt" for n in names]
            inputs["ground_truth"] = digest_files([p for p in truths if p.is_file()], Path(dataset.root))
        if config.choices is not None:
            inputs["choices"] = digest_file(config.choices)
        if config.labels is not None:
            inputs["labels"] = digest_file(config.labels)
        if config.slam is not None:
            inputs["slam"] = digest_files(sorted(p for p in Path(config.slam).rglob("*")
                                                 if p.suffix in (".csv", ".txt", ".json") and p.is_file()),
                                          Path(config.slam))
        settings = {k: v for k, v in to_jsonable(config).items() if k not in ("out", "spawn", "serve")}
        stamp = Stamp("view", settings, inputs)
        reason = stamp.check(config.out)
        if reason is None:
            log.info("%s is up to date (same dataset, inputs and config); delete it to record again", config.out)
            return config.out
        log.info("recording %s: %s", config.out, reason)
        Stamp.clear(config.out)
    recording = dataset.root.name if dataset.root else "view"
    with open_recorder(target, names, dataset.rig.names, recording=recording) as rec:
        for name in names:
            n = record_sequence(rec, dataset, name, config)
            log.info("%s: %d frame sets recorded", name, n)
    if stamp is not None and config.out is not None:
        stamp.write(config.out)
        return config.out
    return Path(target)
