"""What a labelling run can skip: a finished file, part files of an interrupted run, rows of an older file.

A finished ``out`` with the same config and the same frames is returned as is. Part files in
``<out>.parts/`` (one per chunk, written atomically) are reused when their config and timestamps match
the plan. When the dataset grew since ``out`` was written (more frames or sequences), the chunks whose
rows are unchanged are taken from ``out`` and only the rest is counted.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from mucaslam.core.atomic import write_text_atomic
from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import LabelError, MucaslamError
from mucaslam.labels.orb import LabelConfig
from mucaslam.labels.table import (
    KEY_COLUMNS,
    NO_LABEL,
    read_config_json,
    read_labels_table,
    sort_rows,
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


def _plan_keys(jobs: list[ChunkJob]) -> list[tuple[str, str, int, int]]:
    keys = [(j.sequence, j.camera, j.start + k, t) for j in jobs for k, t in enumerate(j.timestamps)]
    return sorted(keys)


def finished(out: Path, config: LabelConfig, jobs: list[ChunkJob], overwrite: bool) -> bool:
    """True when ``out`` already holds these labels (its metadata refreshed if only runtime fields differ)."""
    if not out.exists() or overwrite:
        return False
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
    table = read_labels_table(out)
    keys = sorted(zip(*(table.column(c).to_pylist() for c in KEY_COLUMNS), strict=True))
    if keys != _plan_keys(jobs):
        log.info("%s does not cover the dataset's frames any more (data changed): labelling again", out)
        return False
    if stored != to_jsonable(config):
        write_table_atomic(with_config(pq.read_table(out), to_jsonable(config)), out)
    return True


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
            table = pq.read_table(path)
            ok = table.column("timestamp_ns").to_pylist() == list(job.timestamps)
        except (OSError, pa.ArrowInvalid, KeyError) as err:
            log.warning("part file %s is unreadable (%s): computing it again", path, err)
            ok = False
        if ok:
            done[job.name] = table
        else:
            path.unlink(missing_ok=True)
    return done


def reuse_previous(out: Path, jobs: list[ChunkJob], done: dict[str, pa.Table], config: LabelConfig) -> int:
    """Fill ``done`` with chunks whose rows an older ``out`` (same config) already holds; frames reused.

    A chunk is reused when its frames and timestamps are unchanged and its last row agrees with whether the
    frame now has a successor (frames appended after a run give the old last frame a label).
    """
    table = sort_rows(read_labels_table(out))
    by_stream: dict[tuple[str, str], pa.Table] = {}
    reused = 0
    for job in jobs:
        if job.name in done:
            continue
        key = (job.sequence, job.camera)
        if key not in by_stream:
            mask = pc.and_(pc.equal(table["sequence"], job.sequence), pc.equal(table["camera"], job.camera))
            by_stream[key] = table.filter(mask)
        stream = by_stream[key]
        rows = stream.filter(pc.and_(pc.greater_equal(stream["frame"], job.start), pc.less(stream["frame"], job.stop)))
        if rows.num_rows != len(job.timestamps) or rows["timestamp_ns"].to_pylist() != list(job.timestamps):
            continue
        last_kp, last_m = rows["n_keypoints"][-1].as_py(), rows["n_matches"][-1].as_py()
        if last_kp != NO_LABEL and (last_m == NO_LABEL) != (not job.has_successor[-1]):
            continue
        done[job.name] = with_config(rows.replace_schema_metadata(None), config.result_json())
        reused += len(job.timestamps)
    return reused
