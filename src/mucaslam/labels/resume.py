"""What a labelling run can skip: a finished file, part files of an interrupted run, rows of an older file.

A finished ``out`` is returned as is when its :class:`~mucaslam.core.stamps.Stamp` matches: the same
config and the same dataset content (:meth:`~mucaslam.core.sequence.Dataset.digest`). Otherwise work is
reused per chunk, keyed by the content digest of the frames the chunk read (its frames and the successor
its last frame pairs with, :mod:`mucaslam.labels.content`): part files in ``<out>.parts/`` (one per chunk,
written atomically) and the chunks of an older ``out`` are reused only when their digest is the current
one, and every other chunk is counted again.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.compute as pc

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import LabelError, MucaslamError
from mucaslam.core.sequence import Dataset
from mucaslam.core.stamps import Stamp, digest_json
from mucaslam.labels.orb import LabelConfig
from mucaslam.labels.table import (
    read_chunks,
    read_config_json,
    read_file_chunks,
    read_labels_table,
    read_whole_table,
    sort_rows,
    with_chunks,
    with_config,
    write_table_atomic,
)

if TYPE_CHECKING:
    from mucaslam.labels.chunks import ChunkJob

log = logging.getLogger(__name__)

PARTS_CONFIG = "config.json"
LOCK_FILE = ".lock"
# Fields that may differ between a finished file and a rerun without relabelling (chunking is layout).
_FINAL_IGNORED = frozenset({"chunk_frames"})


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    return [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def label_stamp(config: LabelConfig, dataset: Dataset, jobs: Sequence[ChunkJob]) -> Stamp:
    """What a finished labels file was computed from: the counting config, the rig, and the content digests of
    its chunks (``jobs`` from :func:`~mucaslam.labels.content.with_content`: the frames are read once, for both)."""
    result = {k: v for k, v in config.result_json().items() if k not in _FINAL_IGNORED}
    content = digest_json({"rig": digest_json(to_jsonable(dataset.rig)), "chunks": [j.content for j in jobs]})
    return Stamp("label", result, {"dataset": content})


def check_config(out: Path, config: LabelConfig, overwrite: bool) -> None:
    """Refuse to relabel into ``out`` with a different counting config (unless ``overwrite``)."""
    if not out.exists() or overwrite:
        return
    try:
        stored = read_config_json(out)
    except MucaslamError as err:
        raise LabelError(f"{err}; or pass --overwrite to relabel into it") from err
    new = {k: v for k, v in config.result_json().items() if k not in _FINAL_IGNORED}
    old = {k: v for k, v in stored.items() if k in new}
    diff = _differences(old, new)
    if diff:
        raise LabelError(
            f"{out} was labelled with a different config ({'; '.join(diff)}); pass --overwrite to relabel, "
            "or -o another file"
        )


def finished(out: Path, config: LabelConfig, stamp: Stamp, overwrite: bool) -> bool:
    """True when ``out`` holds these labels for the dataset's current content (its stored runtime fields,
    such as the threshold, refreshed)."""
    if not out.exists() or overwrite:
        return False
    check_config(out, config, overwrite)
    reason = stamp.check(out)
    if reason is not None:
        log.info("%s is not up to date (%s): checking which chunks' frames changed", out, reason)
        return False
    refresh_runtime(out, config, stamp)
    return True


def refresh_runtime(out: Path, config: LabelConfig, stamp: Stamp) -> None:
    """Store the current runtime fields (the threshold) in ``out`` without relabelling, and restamp it."""
    if read_config_json(out) != to_jsonable(config):
        write_table_atomic(with_config(read_whole_table(out), to_jsonable(config)), out)
        stamp.write(out)


def load_parts(parts: Path, config: LabelConfig, jobs: list[ChunkJob], overwrite: bool) -> dict[str, pa.Table]:
    """Part tables of an interrupted run that match the plan, keyed by chunk name."""
    parts.mkdir(parents=True, exist_ok=True)
    if overwrite:  # keep the folder (and the run's lock file in it), drop what it holds
        for old_file in parts.iterdir():
            if old_file.name != LOCK_FILE and old_file.is_file():
                old_file.unlink()
    for stray in parts.glob(".*.tmp"):  # left by a writer killed mid-write
        stray.unlink(missing_ok=True)
    cfg_file = parts / PARTS_CONFIG
    wanted = config.result_json()
    if cfg_file.exists():
        try:
            old = json.loads(cfg_file.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise LabelError(f"{cfg_file} is unreadable ({err}); delete {parts} to start over") from err
        diff = _differences(old, wanted)
        if diff:
            raise LabelError(
                f"{parts} holds an interrupted run with a different config ({'; '.join(diff)}); rerun with "
                f"the same options to resume it, or pass --overwrite (or delete {parts}) to start over"
            )
    else:
        write_text_atomic(cfg_file, json.dumps(wanted, sort_keys=True))
    done: dict[str, pa.Table] = {}
    for job in jobs:
        path = parts / job.name
        if not path.exists():
            continue
        try:
            table = read_whole_table(path)
            ok = read_chunks(table.schema).get(job.name) == job.content
            ok = ok and table.column("timestamp_ns").to_pylist() == list(job.timestamps)
        except (OSError, pa.ArrowInvalid, KeyError) as err:
            log.warning("part file %s is unreadable (%s): computing it again", path, err)
            ok = False
        if ok:
            done[job.name] = table
        else:
            path.unlink(missing_ok=True)
    return done


def reuse_previous(out: Path, jobs: list[ChunkJob], done: dict[str, pa.Table], config: LabelConfig) -> int:
    """Fill ``done`` with chunks an older ``out`` (same config) holds for the same frame content; frames reused."""
    table = sort_rows(read_labels_table(out))
    stored = read_file_chunks(out)
    by_stream: dict[tuple[str, str], pa.Table] = {}
    reused = 0
    for job in jobs:
        if job.name in done or stored.get(job.name) != job.content:
            continue
        key = (job.sequence, job.camera)
        if key not in by_stream:
            mask = pc.and_(pc.equal(table["sequence"], job.sequence), pc.equal(table["camera"], job.camera))
            by_stream[key] = table.filter(mask)
        stream = by_stream[key]
        rows = stream.filter(pc.and_(pc.greater_equal(stream["frame"], job.start), pc.less(stream["frame"], job.stop)))
        if rows.num_rows != len(job.timestamps) or rows["timestamp_ns"].to_pylist() != list(job.timestamps):
            continue
        part = with_config(rows.replace_schema_metadata(None), config.result_json())
        done[job.name] = with_chunks(part, {job.name: job.content})
        reused += len(job.timestamps)
    return reused
