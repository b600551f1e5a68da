"""``mucaslam select DATASET [--model M] [--policy ...] -o choices.parquet``: score, choose, write.

Outputs (all atomic):

* ``choices.parquet`` in long form, one row per (sequence, timestamp_ns, camera): ``index`` (frame set),
  ``present`` (the camera had a fresh, decodable frame), ``score`` (higher is better; NaN when not
  present), ``probability`` (P(good) for a classify head, else null), ``chosen`` (bool), ``rank``
  (1 = best among present cameras, 0 = not present). Key-value metadata ``mucaslam.select.config``
  holds the resolved config, the policy, and the model (the file that runs, its sha256, preset, sidecar).
* the selected stream as a folder dataset (``--stream-dir``, default ``<output stem>_stream/``):
  ``<stream>/<sequence>/selected/<timestamp_ns>.png`` (the first choice of each frame set; frame sets with
  no camera present are skipped), ``<stream>/<sequence>/selected.csv`` (``timestamp_ns,camera`` of each
  frame) and ``<stream>/rig.yaml`` with one camera ``selected`` (intrinsics of the rig's first camera,
  so a monocular SLAM can run on it; the per-frame camera in ``selected.csv`` gives the extrinsics).
* with ``--bag-out``, the selected stream as a bag per sequence (rewritten whenever the choices are).

Up to date: ``choices.parquet.stamp.json`` (:class:`mucaslam.core.stamps.Stamp`) records the content digest
of every source frame file and the rig, of the model file the backend runs and its sidecar, the config, and
every output above. A rerun skips the work only when all of them are unchanged; otherwise it selects again
and rewrites every output, so the Parquet file, the stream and the bag always agree.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mucaslam.core.choices import COLUMNS as CHOICES_COLUMNS
from mucaslam.core.choices import write_choices
from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import RecorderError, SelectorError
from mucaslam.core.outputs import inside, output_lock, refuse_aliases, refuse_folder_aliases
from mucaslam.core.recorder import Recorder, open_optional
from mucaslam.core.sequence import Dataset, SyncConfig, iter_framesets
from mucaslam.core.stamps import Stamp, digest_file
from mucaslam.core.types import FrameRef
from mucaslam.select.policy import PolicyConfig, ranks
from mucaslam.select.selector import Backend, Selector, SelectorConfig, resolve_model
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)

STREAM_CAMERA = "selected"
STAMP_STAGE = "select"
_NOT_RESULT = ("threads", "rerun")  # config fields that do not change what select writes


@dataclass(frozen=True)
class SelectConfig:
    """Which data, model and policy; where the choices and the selected stream go."""

    dataset: Path = opt(Path("."), "dataset (any source open_dataset reads)", cli=False)
    out: Path = opt(Path("choices.parquet"), "Parquet file of scores and choices", cli=False, was=("output",))
    model: Path | None = opt(None, "model: .onnx (+ .json), checkpoint or .safetensors; default the shipped one")
    backend: Backend = opt(Backend.AUTO, "auto (numpy for features models with .safetensors), onnx, torch or numpy")
    threads: int | None = opt(None, "inference threads; default all available cores")
    stale_ms: float | None = opt(None, "treat frames older than their set's stamp by more than this as missing")
    sequences: tuple[str, ...] = opt((), "sequences to process; default all")
    policy: PolicyConfig = opt(PolicyConfig(), "switching policy and its knobs (--policy, --k, ...)", cli=False)
    stream: bool = opt(True, "write the selected stream as a folder dataset")
    stream_dir: Path | None = opt(None, "folder of the selected stream; default <out stem>_stream")
    bag_out: Path | None = opt(None, "also write the selected stream as a bag (NAME.bag: ROS 1; NAME.mcap, DIR: ROS 2)")
    bag_format: str | None = opt(None, "bag format: ros1, sqlite3 or mcap (default: from --bag-out's name)")
    rerun: str | None = opt(None, "log a Rerun recording as it runs: FILE.rrd, spawn, serve or a rerun+http:// URL")
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, --fps)", cli=False)
    sync: SyncConfig = opt(SyncConfig(), "how frame sets are formed (--mode, --tolerance-ms, ...)", cli=False)

    @property
    def stream_root(self) -> Path:
        return self.stream_dir or self.out.with_name(self.out.stem + "_stream")


def _metadata(config: SelectConfig, selector: Selector, model_digest: str) -> dict[str, Any]:
    return {
        "config": to_jsonable(config),
        "policy": {"name": config.policy.describe(), **to_jsonable(config.policy)},
        "model": {
            "path": str(selector.weights_path),
            "sha256": model_digest,
            "preset": selector.meta.preset,
            "head": selector.meta.head,
            "backend": selector.backend.name,
            "sidecar": dict(selector.meta.sidecar),
        },
        "columns": ", ".join(CHOICES_COLUMNS),
    }


def check_outputs(config: SelectConfig) -> None:
    """Refuse output paths that cannot be written, before any frame is scored."""
    out = Path(config.out)
    if out.is_dir():
        raise SelectorError(f"output {out} is a folder; -o takes the Parquet file to write "
                            f"(e.g. {out}/choices.parquet)")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise SelectorError(f"output {out}: {parent} is a file, not a folder; choose another -o")
            break
    if config.stream and config.stream_root.exists() and not config.stream_root.is_dir():
        raise SelectorError(f"stream folder {config.stream_root} is a file; choose another --stream-dir or --no-stream")
    if config.bag_out is not None:
        bag = Path(config.bag_out)
        if bag.parent.exists() and not bag.parent.is_dir():
            raise SelectorError(f"--bag-out {bag}: {bag.parent} is a file, not a folder")
        if bag.resolve() == out.resolve():
            raise SelectorError(f"--bag-out {bag} is the choices file; give the bag another name")
    if config.stale_ms is not None and not (math.isfinite(config.stale_ms) and config.stale_ms >= 0):
        raise SelectorError(f"--stale-ms must be a finite number >= 0 (milliseconds), got {config.stale_ms}")


def _bag_paths(config: SelectConfig, names: list[str]) -> list[Path]:
    if config.bag_out is None:
        return []
    from mucaslam.sources.bagwriter import selection_bag_paths

    return selection_bag_paths(Path(config.bag_out), names)


def _output_files(config: SelectConfig, names: list[str]) -> list[Path]:
    """Every output beside the Parquet file that the stamp fingerprints (a ROS 2 bag folder by its files)."""
    files: list[Path] = []
    if config.stream:  # every stream frame too: a deleted or truncated one is noticed
        files.append(config.stream_root / "rig.yaml")
        for name in names:
            files.append(config.stream_root / name / "selected.csv")
            files += sorted((config.stream_root / name / STREAM_CAMERA).glob("*.png"))
    for bag in _bag_paths(config, names):
        files += sorted(p for p in bag.rglob("*") if p.is_file()) if bag.is_dir() else [bag]
    return files


def _write_bags(config: SelectConfig, dataset: Dataset) -> None:
    if config.bag_out is not None:
        from mucaslam.sources.bagwriter import write_selection_bags

        for path in write_selection_bags(dataset, config.out, config.bag_out, config.bag_format,
                                         sync=config.sync, overwrite=True):
            print(path)


def _write_frame(ref: FrameRef, path: Path) -> None:
    """Copy the source PNG when there is one (no re-encoding), else decode and write a PNG; atomically either
    way. A copy (a reflink where the filesystem offers one), never a hard link: a tool that edits a stream
    frame in place, or a second run writing the same name, must not reach the source frame."""
    from mucaslam.core.atomic import copy_file_atomic

    src = Path(ref.origin)
    if src.suffix.lower() == ".png" and src.is_file():
        copy_file_atomic(src, path, clean=False)  # the folder was scanned for stale temporaries once
        return
    from mucaslam.sources.images import write_png

    write_png(path, ref.load())


def _fresh_stream_folder(root: Path, name: str) -> Path:
    """Empty ``<root>/<name>/selected`` for a new stream, refusing a sequence folder that resolves outside
    ``root``; a ``selected`` that is a symlink is removed (the link, never what it points to)."""
    from mucaslam.core.atomic import clean_stale_temps

    seq_dir = inside(root, root / name)
    folder = seq_dir / STREAM_CAMERA
    if folder.is_symlink() or folder.is_file():
        folder.unlink()
    elif folder.is_dir():
        shutil.rmtree(folder)  # a stale stream from another model or policy must not survive in part
    clean_stale_temps(seq_dir)
    folder.mkdir(parents=True)
    return inside(root, folder)


def _refuse_aliases(config: SelectConfig, dataset: Dataset, names: list[str]) -> None:
    """No output may be an input, hold one, or lie in a folder read as input (a stream dir on the dataset
    would replace its rig.yaml; ``-o DATA/rig.yaml`` would overwrite the rig with Parquet)."""
    files, folders = dataset.inputs(names)
    if config.source.rig is not None:
        files.append(Path(config.source.rig))
    if config.model is not None:
        files.append(Path(config.model))
    refuse_aliases({"output": config.out, "--bag-out": config.bag_out}, files, folders)
    if config.stream:
        refuse_folder_aliases("--stream-dir", config.stream_root, ["rig.yaml", *names], files, folders)


def _drop_old_outputs(config: SelectConfig, dataset: Dataset, old: dict[str, Any] | None, names: list[str]) -> None:
    """Remove what the previous run wrote that this one does not (its stream after ``--no-stream``, a bag no
    longer asked for), so no output disagrees with the new choices. Only files the old stamp lists are
    touched, then their folders if that left them empty."""
    if old is None or not isinstance(old.get("outputs"), dict):
        return
    base = config.out.parent
    keep = {os.path.realpath(p) for p in (config.out, *_output_files(config, names))}
    inputs = {os.path.realpath(p) for p in dataset.inputs(names)[0]}
    folders: set[Path] = set()
    for rel in old["outputs"]:
        path = Path(rel) if Path(rel).is_absolute() else base / rel
        real = os.path.realpath(path)
        if real in keep or real in inputs or not path.is_file() or path.is_symlink():
            continue
        path.unlink()
        folders.update(p for p in path.parents if p != base and base in p.parents)
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            folder.rmdir()  # only when empty


def _stream_rig(dataset: Dataset, root: Path) -> None:
    from mucaslam.core.rig import save_rig
    from mucaslam.core.types import IDENTITY_4X4, Rig

    if not dataset.rig.cameras:
        raise SelectorError("the dataset's rig has no cameras; nothing to select from")
    first = dataset.rig.cameras[0]
    cam = replace(first, name=STREAM_CAMERA, T_body_cam=IDENTITY_4X4, topic=None)
    root.mkdir(parents=True, exist_ok=True)
    save_rig(Rig(cameras=(cam,), name=f"{dataset.rig.name}-selected"), root / "rig.yaml")


def _stamp(config: SelectConfig, dataset: Dataset, names: list[str], selector: Selector) -> tuple[Stamp, str]:
    """The stamp of this run (frames, model files, config) and the sha256 of the model file that runs."""
    digests = {name: digest_file(path) for name, path in selector.model_files().items()}
    settings = {k: v for k, v in to_jsonable(config).items() if k not in _NOT_RESULT}
    stamp = Stamp(STAMP_STAGE, settings, {"frames": dataset.digest(names), **digests})
    return stamp, digests.get("model", "")


def _empty_columns() -> dict[str, list[Any]]:
    return {k: [] for k in ("sequence", "timestamp_ns", "index", "camera", "present", "score", "probability",
                            "chosen", "rank")}


def _select_sequence(config: SelectConfig, dataset: Dataset, name: str, selector: Selector,
                     cols: dict[str, list[Any]], recorder: Recorder | None = None) -> int:
    """Score and choose one sequence into ``cols`` (and its stream); returns the frame sets with a choice."""
    from mucaslam.core.atomic import write_text_atomic
    from mucaslam.core.progress import progress_bar

    seq = dataset.sequence(name)
    plan = seq.sync(config.sync)
    selector.reset()
    folder = _fresh_stream_folder(config.stream_root, name) if config.stream else None
    picked: list[str] = []
    n_chosen = 0
    if recorder is not None:
        recorder.log_dataset_context(dataset, name)
    for fs in progress_bar(iter_framesets(seq, plan=plan), desc=f"select {name}", unit="set",
                           total=len(plan.timestamps)):
        choice = selector.choose(fs)
        if recorder is not None:
            recorder.log_choice(name, fs.timestamp_ns, fs.images(), choice)
        order = ranks({s.camera: s.score for s in choice.scores})
        for s in choice.scores:
            cols["sequence"].append(name)
            cols["timestamp_ns"].append(fs.timestamp_ns)
            cols["index"].append(fs.index)
            cols["camera"].append(s.camera)
            cols["present"].append(math.isfinite(s.score))
            cols["score"].append(s.score)
            cols["probability"].append(s.probability)
            cols["chosen"].append(s.camera in choice.chosen)
            cols["rank"].append(order[s.camera])
        n_chosen += bool(choice.chosen)
        best = choice.best
        ref = fs.frames.get(best) if best is not None else None
        if folder is not None and ref is not None:
            _write_frame(ref, folder / f"{fs.timestamp_ns}.png")
            picked.append(f"{fs.timestamp_ns},{best}")
    if folder is not None:
        write_text_atomic(folder.parent / "selected.csv", "timestamp_ns,camera\n" + "".join(
            line + "\n" for line in picked))
    log.info("%s: %d frame sets, %d with a chosen camera, %d frames in the selected stream", name,
             len(plan.timestamps), n_chosen, len(picked))
    if n_chosen == 0:
        log.warning("%s: no frame set had a camera to choose (every frame missing, stale or undecodable)", name)
    return n_chosen


def _nothing_chosen(config: SelectConfig, names: list[str], n_sets: int, selector: Selector) -> SelectorError:
    if n_sets == 0:
        return SelectorError(f"{config.dataset}: sequences {names} hold no frame sets; nothing to select from")
    skipped = selector.skipped
    return SelectorError(
        f"{config.dataset}: no camera chosen in any of {n_sets} frame sets ({skipped['undecodable']} undecodable, "
        f"{skipped['stale']} stale frames); check the frames (mucaslam inspect) and --stale-ms"
    )


def run(config: SelectConfig) -> Path:
    """Score every frame set of every (chosen) sequence, apply the policy, write Parquet (+ the stream, bags).
    One run at a time writes these outputs (a second waits briefly, then refuses naming the first)."""
    check_outputs(config)
    dataset = config.source.open(config.dataset)
    names = list(config.sequences) or sorted(dataset.sequences)
    if not names:
        raise SelectorError(f"{config.dataset}: the dataset holds no sequences; nothing to select from")
    _refuse_aliases(config, dataset, names)  # before the lock: nothing at all is written beside an input
    with output_lock(config.out, config.stream_root if config.stream else None, config.bag_out):
        return _run(config, dataset, names)


def _run(config: SelectConfig, dataset: Dataset, names: list[str]) -> Path:
    model = resolve_model(config.model)
    selector = Selector.load(
        model, backend=config.backend, policy=config.policy,
        config=SelectorConfig(backend=config.backend, threads=config.threads, stale_ms=config.stale_ms),
    )
    stamp, model_digest = _stamp(config, dataset, names, selector)
    log.info("scoring with %s (%s backend, sha256 %s)%s", selector.weights_path, selector.backend.name,
             model_digest[:12], "" if selector.weights_path == Path(model) else f"; {model} itself does not run")
    outputs = _output_files(config, names)
    reason = stamp.check(config.out, outputs)
    if reason is None and config.rerun is None:
        log.info("%s is up to date: the frames and rig of %s, the model (%s), the config and the outputs are "
                 "unchanged; delete it to select again", config.out, ", ".join(names), selector.weights_path)
        for bag in _bag_paths(config, names):
            print(bag)
        return config.out
    if config.out.exists():
        log.info("selecting again: %s", reason)
    old = Stamp.read(config.out)
    recorder = open_optional(config.rerun, names, dataset.rig.names)  # a target that cannot open fails here
    Stamp.clear(config.out)
    meta = _metadata(config, selector, model_digest)
    cols = _empty_columns()
    if config.stream:
        _stream_rig(dataset, config.stream_root)
    n_chosen = sum(_select_sequence(config, dataset, name, selector, cols, recorder) for name in names)
    if recorder is not None:
        try:
            recorder.close()
        except RecorderError as err:  # the choices are computed: keep them, lose only the live view
            log.warning("%s; the choices are written all the same", err)
    if n_chosen == 0:
        raise _nothing_chosen(config, names, len(set(zip(cols["sequence"], cols["index"], strict=True))), selector)
    if selector.history is not None:  # a temporal model: how often it had each camera's previous frame
        meta["history"] = dict(selector.history.counts)
        log.info("temporal model: %s", ", ".join(f"{k} {v}" for k, v in selector.history.counts.items() if v))
    write_choices(cols, meta, config.out)
    _write_bags(config, dataset)
    _drop_old_outputs(config, dataset, old, names)
    stamp.write(config.out, _output_files(config, names))
    return config.out
