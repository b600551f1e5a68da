"""Labelling a whole dataset: a chunk plan, workers that count, atomic part files, resume, one merge.

Work is cut per camera stream into contiguous frame ranges (``chunk_frames``), so every image is
decoded once (plus one successor frame per chunk). Each finished chunk is written atomically to
``<out>.parts/<chunk>.parquet``; a killed run (even ``kill -9``) leaves only complete part files,
and the next run with the same config skips them. When every chunk is done the parts are merged into
``out`` in one atomic rename and the part folder is removed.

Workers open the dataset themselves (once per process), so any source works and nothing but the
small :class:`ChunkJob` records crosses process (or Dask) boundaries.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import LabelError
from mucaslam.core.outputs import output_lock, refuse_aliases
from mucaslam.core.progress import progress_bar
from mucaslam.core.stamps import Stamp
from mucaslam.labels.chunks import ChunkJob, Mapper, map_local, open_source, plan_chunks
from mucaslam.labels.content import with_content
from mucaslam.labels.orb import LabelConfig
from mucaslam.labels.resume import (
    LOCK_FILE,
    check_config,
    finished,
    label_stamp,
    load_parts,
    refresh_runtime,
    reuse_previous,
)
from mucaslam.labels.table import (
    merge_tables,
    read_labels_table,
    with_chunks,
    with_config,
    write_table_atomic,
)
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)


def labels_file(dataset_path: Path | str) -> Path:
    """Where the labels of a dataset live unless a stage is given another file: ``DATASET/labels.parquet`` for
    a folder, ``BAG.labels.parquet`` beside a file source (a bag, an .mcap). Every stage uses this rule."""
    path = Path(dataset_path)
    if path.is_dir():
        return path / "labels.parquet"
    return path.with_name(path.name + ".labels.parquet")


@dataclass(frozen=True)
class LabelRun:
    """The ``label`` stage: which dataset, how its frames are labelled, and where the labels go."""

    dataset: Path = opt(Path("."), "dataset folder, bag, EuRoC or video source", cli=False)
    out: Path | None = opt(None, "labels file (default: labels_file(DATASET))", cli=False)
    labels: LabelConfig = opt(LabelConfig(), "how each frame is labelled (recorded in the labels file)", cli=False)
    source: SourceConfig | None = opt(None, "how the source is opened (--rig, --topics, --fps)", cli=False)
    overwrite: bool = opt(False, "relabel even if OUT exists with another labelling config", cli=False)


def run(run_config: LabelRun) -> Path:
    """Label every frame of ``dataset`` into ``out`` (default ``<dataset>/labels.parquet``) and return it.

    Work already done is skipped: a finished file whose stamp matches (same config, same frame content)
    is returned as is; otherwise chunks whose frames are unchanged (content digests) are taken from an
    interrupted run's part files in ``<out>.parts/`` or from the older ``out``, and the rest is counted.
    A different config raises :class:`~mucaslam.core.errors.LabelError` unless ``overwrite``.
    """
    config, source, overwrite = run_config.labels, run_config.source, run_config.overwrite
    dataset_path = Path(run_config.dataset).resolve()
    out = Path(run_config.out) if run_config.out is not None else labels_file(dataset_path)
    dataset = open_source(str(dataset_path), source, fresh=True)
    jobs = plan_chunks(dataset, config)
    if not jobs:
        raise LabelError(f"{dataset_path} holds no frames of cameras {list(dataset.rig.names)}: nothing to label")
    refuse_aliases({"labels file": out, "part folder": out.with_name(out.name + ".parts")}, *dataset.inputs())
    parts = out.with_name(out.name + ".parts")
    with output_lock(out), _exclusive(parts, out):
        check_config(out, config, overwrite)
        jobs = with_content(dataset, jobs)
        stamp = label_stamp(config, dataset, jobs)
        if finished(out, config, stamp, overwrite):
            shutil.rmtree(parts, ignore_errors=True)
            log.info("labels already complete, frames unchanged (content checked): %s", out)
            return out
        return _label_pending(config, dataset_path, out, parts, jobs, source, overwrite, stamp)


@contextlib.contextmanager
def _exclusive(parts: Path, out: Path) -> Iterator[None]:
    """Hold an advisory lock on ``<out>.parts/.lock`` (released by the OS even on ``kill -9``)."""
    parts.mkdir(parents=True, exist_ok=True)
    with open(parts / LOCK_FILE, "a") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            raise LabelError(
                f"another 'mucaslam label' run is writing {out} (it holds {parts / LOCK_FILE}); wait for it "
                "to finish, or stop it and rerun to resume"
            ) from err
        yield


def _label_pending(
    config: LabelConfig, dataset_path: Path, out: Path, parts: Path, jobs: list[ChunkJob],
    source: SourceConfig | None, overwrite: bool, stamp: Stamp,
) -> Path:
    done = load_parts(parts, config, jobs, overwrite)
    total = sum(len(j.timestamps) for j in jobs)
    resumed = sum(len(j.timestamps) for j in jobs if j.name in done)
    if resumed:
        log.info("resuming: %d of %d frames already labelled in %s", resumed, total, parts)
    if out.exists() and not overwrite:
        kept = reuse_previous(out, jobs, done, config)
        resumed += kept
        log.info("%d of %d frames unchanged since %s was written: reused", kept, total, out)
        if kept == total and read_labels_table(out).num_rows == total:
            # Every chunk's content matches (an unstamped copy of a finished file): stamp it, keep its bytes.
            refresh_runtime(out, config, stamp)
            stamp.write(out)
            shutil.rmtree(parts, ignore_errors=True)
            log.info("labels already complete, frames unchanged (content checked): %s", out)
            return out
    pending = [j for j in jobs if j.name not in done]
    mapper: Mapper = map_local
    if config.scheduler:
        from mucaslam.labels.dask_map import map_dask

        mapper = map_dask
    with progress_bar(total=total, initial=resumed, unit="frame", desc="labels", disable=not config.progress) as bar:
        for result in mapper(pending, str(dataset_path), source, config):
            table = with_config(result.table(), config.result_json())
            table = with_chunks(table, {result.job.name: result.job.content})
            write_table_atomic(table, parts / result.job.name)
            done[result.job.name] = table
            bar.update(len(result.job.timestamps))
    merged = merge_tables([done[j.name] for j in jobs], to_jsonable(config))
    Stamp.clear(out)
    write_table_atomic(with_chunks(merged, {j.name: j.content for j in jobs}), out)
    stamp.write(out)
    shutil.rmtree(parts, ignore_errors=True)
    good = np.asarray(merged.column("n_good").to_numpy())
    labelled = good[good >= 0]
    log.info(
        "%d frames, %d labelled: median n_good %s, %.0f%% >= threshold %d -> %s",
        len(good), len(labelled), int(np.median(labelled)) if len(labelled) else "-",
        100.0 * float(np.mean(labelled >= config.threshold)) if len(labelled) else 0.0, config.threshold, out,
    )
    return out
