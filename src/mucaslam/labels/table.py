"""The labels Parquet file: schema, metadata, atomic part files and their merge.

One row per (sequence, camera, frame) with ``timestamp_ns, n_keypoints, n_matches, n_good``. A row whose
frame has no label (last frame of a camera, a frame before a gap, an unreadable image) carries
``NO_LABEL`` (-1) in ``n_matches`` and ``n_good``: keep labelled rows with ``n_good >= 0``. The resolved
labelling config is stored as JSON under the key ``mucaslam.labels.orb.config`` of the file's key-value
metadata; the content digest of the frames each chunk read goes under ``mucaslam.labels.chunks`` (a JSON
object, chunk name -> digest, see :mod:`mucaslam.labels.content`). This module knows nothing about ORB;
:mod:`mucaslam.labels.orb` computes the rows.

Readers refuse a column of the wrong type with one line naming the column and the file. Rows repeated
with the same identity (sequence, camera, frame) and the same counts are dropped with a warning (a file
concatenated twice); repeated rows whose counts differ are refused, since there is no way to tell which
one is right.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Iterable
from collections.abc import Sequence as Seq
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mucaslam.core.atomic import atomic_path
from mucaslam.core.errors import LabelError
from mucaslam.core.types import LabelRow

if TYPE_CHECKING:
    import pandas as pd
    from numpy.typing import NDArray

log = logging.getLogger(__name__)

NO_LABEL = -1
"""``n_matches``/``n_good`` (and ``n_keypoints`` for an unreadable image) of a frame without a label."""

CONFIG_KEY = b"mucaslam.labels.orb.config"
FORMAT_KEY = b"mucaslam.labels.orb.format"
FORMAT_VERSION = b"1"
CHUNKS_KEY = b"mucaslam.labels.chunks"

SCHEMA = pa.schema(
    [
        pa.field("sequence", pa.string(), nullable=False),
        pa.field("camera", pa.string(), nullable=False),
        pa.field("frame", pa.int64(), nullable=False),  # index in the camera's own stream, 0-based
        pa.field("timestamp_ns", pa.int64(), nullable=False),
        pa.field("n_keypoints", pa.int32(), nullable=False),
        pa.field("n_matches", pa.int32(), nullable=False),
        pa.field("n_good", pa.int32(), nullable=False),
    ]
)
COLUMNS = tuple(SCHEMA.names)
KEY_COLUMNS = ("sequence", "camera", "frame", "timestamp_ns")


def rows_table(
    sequence: str,
    camera: str,
    frames: Seq[int],
    timestamps: Seq[int],
    n_keypoints: Seq[int],
    n_matches: Seq[int],
    n_good: Seq[int],
) -> pa.Table:
    """Rows of one camera stream as a table with :data:`SCHEMA`."""
    n = len(frames)
    if not (len(timestamps) == len(n_keypoints) == len(n_matches) == len(n_good) == n):
        raise LabelError(f"label columns of {sequence}/{camera} differ in length; this is a bug")
    return pa.Table.from_arrays(
        [
            pa.array([sequence] * n, pa.string()),
            pa.array([camera] * n, pa.string()),
            pa.array(frames, pa.int64()),
            pa.array(timestamps, pa.int64()),
            pa.array(n_keypoints, pa.int32()),
            pa.array(n_matches, pa.int32()),
            pa.array(n_good, pa.int32()),
        ],
        schema=SCHEMA,
    )


def with_config(table: pa.Table, config_json: dict[str, Any]) -> pa.Table:
    meta = dict(table.schema.metadata or {})
    meta[CONFIG_KEY] = json.dumps(config_json, sort_keys=True).encode()
    meta[FORMAT_KEY] = FORMAT_VERSION
    return table.replace_schema_metadata(meta)


def with_chunks(table: pa.Table, chunks: dict[str, str]) -> pa.Table:
    """``table`` with the content digests of the chunks its rows were computed from."""
    meta = dict(table.schema.metadata or {})
    meta[CHUNKS_KEY] = json.dumps(chunks, sort_keys=True).encode()
    return table.replace_schema_metadata(meta)


def read_chunks(schema: pa.Schema) -> dict[str, str]:
    """The chunk digests stored in a labels table's schema (empty when it has none)."""
    raw = (schema.metadata or {}).get(CHUNKS_KEY)
    try:
        data = json.loads(raw) if raw else {}
    except json.JSONDecodeError:
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def read_file_chunks(path: Path) -> dict[str, str]:
    """The chunk digests stored in the labels (or part) file at ``path``, read from its schema alone."""
    return read_chunks(pq.read_schema(Path(path)))


def read_whole_table(path: Path) -> pa.Table:
    """A labels or part file as written, every column and its metadata, unchecked (for resuming and rewriting
    it; readers of labels use :func:`read_labels_table`). Raises what pyarrow raises."""
    return pq.read_table(Path(path))


def write_table_atomic(table: pa.Table, path: Path) -> None:
    """Write a Parquet file that appears under ``path`` only once complete (survives ``kill -9``)."""
    with atomic_path(Path(path)) as tmp:
        pq.write_table(table, tmp)


def sort_rows(table: pa.Table) -> pa.Table:
    return table.sort_by([("sequence", "ascending"), ("camera", "ascending"), ("frame", "ascending")])


def merge_tables(tables: Seq[pa.Table], config_json: dict[str, Any]) -> pa.Table:
    """Concatenate part tables, sorted by (sequence, camera, frame), with the config in the metadata."""
    if tables:
        merged = pa.concat_tables([t.select(list(COLUMNS)).cast(SCHEMA) for t in tables])
    else:
        merged = SCHEMA.empty_table()
    return with_config(sort_rows(merged.replace_schema_metadata(None)), config_json)


def _open(path: Path) -> pq.ParquetFile:
    path = Path(path)
    if not path.exists():
        raise LabelError(f"no labels file at {path}; create one with 'mucaslam label DATASET -o {path}'")
    try:
        return pq.ParquetFile(path)
    except (OSError, pa.ArrowInvalid) as err:
        raise LabelError(
            f"{path} is not a readable Parquet file ({err}); delete it and rerun 'mucaslam label'"
        ) from err


def read_config_json(path: Path) -> dict[str, Any]:
    """The labelling config stored in a labels file, as plain JSON values."""
    meta = _open(path).schema_arrow.metadata or {}
    if CONFIG_KEY not in meta:
        raise LabelError(f"{path} has no '{CONFIG_KEY.decode()}' metadata: not a mucaslam labels file")
    try:
        data = json.loads(meta[CONFIG_KEY])
    except json.JSONDecodeError as err:
        raise LabelError(f"{path}: the stored labels config is not valid JSON ({err})") from err
    if not isinstance(data, dict):
        raise LabelError(f"{path}: the stored labels config is not a JSON object")
    return data


def label_columns(path: Path) -> tuple[str, ...]:
    """The column names a labels file holds (older files may lack ``n_keypoints``)."""
    return tuple(_open(path).schema_arrow.names)


def read_labels_table(path: Path, columns: Seq[str] = COLUMNS) -> pa.Table:
    """The labels file as a pyarrow table (:data:`SCHEMA`, config in ``schema.metadata``).

    ``columns`` narrows what is required and read (training needs only the frame's identity and ``n_good``).
    """
    pf = _open(path)
    missing = [c for c in columns if c not in pf.schema_arrow.names]
    if missing:
        raise LabelError(f"{path} lacks label column(s) {missing}; it was not written by 'mucaslam label'")
    for name in columns:
        wanted = SCHEMA.field(name).type if name in SCHEMA.names else None
        found = pf.schema_arrow.field(name).type
        if wanted is not None and not _compatible(found, wanted):
            raise LabelError(
                f"{path}: column {name!r} holds {found} values where {wanted} is expected; it was not written "
                "by 'mucaslam label': relabel, or convert the column"
            )
    try:
        table = pf.read(columns=list(columns))
    except (OSError, pa.ArrowInvalid) as err:
        raise LabelError(f"{path} is corrupt ({err}); delete it and rerun 'mucaslam label'") from err
    return _without_duplicates(table, path)


def _compatible(found: pa.DataType, wanted: pa.DataType) -> bool:
    if pa.types.is_integer(wanted):
        return bool(pa.types.is_integer(found))
    if pa.types.is_string(wanted):
        return bool(pa.types.is_string(found) or pa.types.is_large_string(found) or pa.types.is_dictionary(found))
    return bool(found == wanted)


def _without_duplicates(table: pa.Table, path: Path) -> pa.Table:
    identity = [c for c in ("sequence", "camera", "frame") if c in table.column_names]
    if len(identity) < 3 or table.num_rows == 0:
        return table
    if table.group_by(identity).aggregate([]).num_rows == table.num_rows:  # the common case, without Python rows
        return table
    keys = list(zip(*(table.column(c).to_pylist() for c in identity), strict=True))
    rows = list(zip(*(table.column(c).to_pylist() for c in table.column_names), strict=True))
    first: dict[tuple[Any, ...], int] = {}
    for i, key in enumerate(keys):
        if key not in first:
            first[key] = i
        elif rows[i] != rows[first[key]]:
            seq, cam, frame = key
            raise LabelError(
                f"{path}: {seq}/{cam} frame {frame} appears twice with different counts; keep one row per "
                "frame (relabel with 'mucaslam label')"
            )
    dropped = len(keys) - len(first)
    log.warning("%s: %d duplicated row(s) dropped (same frame and counts listed twice)", path, dropped)
    return table.take(pa.array(sorted(first.values()), pa.int64()))


def read_labels(path: Path, labelled_only: bool = False) -> pd.DataFrame:
    """The labels file as a pandas DataFrame; ``labelled_only`` drops rows with ``n_good == NO_LABEL``."""
    df = read_labels_table(path).to_pandas()
    if labelled_only:
        df = df[df["n_good"] >= 0].reset_index(drop=True)
    return df


def label_rows(path: Path) -> list[LabelRow]:
    """Every row of a labels file as :class:`~mucaslam.core.types.LabelRow` records."""
    table = read_labels_table(path)
    cols = [table.column(c).to_pylist() for c in COLUMNS]
    return [LabelRow(*values) for values in zip(*cols, strict=True)]


@dataclass(frozen=True)
class FrameTable:
    """Labelled frames as columns, each ``(N,)``; ``path`` is the first thing to look at when one is wrong."""

    sequence: NDArray[np.str_]
    camera: NDArray[np.str_]
    frame: NDArray[np.int64]
    timestamp_ns: NDArray[np.int64]
    n_good: NDArray[np.int64]
    origin: str = ""  # the labels file the rows were read from, for messages

    def __len__(self) -> int:
        return len(self.frame)

    def take(self, mask_or_index: NDArray[Any]) -> FrameTable:
        return FrameTable(self.sequence[mask_or_index], self.camera[mask_or_index], self.frame[mask_or_index],
                          self.timestamp_ns[mask_or_index], self.n_good[mask_or_index], origin=self.origin)

    def sequences(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.sequence.tolist())))

    def cameras(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.camera.tolist())))

    def only(self, sequences: Iterable[str]) -> FrameTable:
        return self.take(np.isin(self.sequence, list(sequences)))

    def digest(self) -> str:
        """Hash of which frames (and labels) the table holds: the cache key."""
        h = hashlib.sha256()
        for col in (self.sequence, self.camera):
            h.update("\n".join(col.tolist()).encode())
        for arr in (self.frame, self.timestamp_ns, self.n_good):  # stamps too: rows of a shifted clock differ
            h.update(np.ascontiguousarray(arr, dtype=np.int64).tobytes())
        return h.hexdigest()[:16]


def read_frame_table(path: Path) -> FrameTable:
    """The labelled frames of a labels file; unlabelled rows (``n_good`` null or < 0) are dropped and counted."""
    path = Path(path)
    table = read_labels_table(path, columns=("sequence", "camera", "frame", "timestamp_ns", "n_good"))
    good_col = table.column("n_good")
    valid = np.asarray(good_col.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
    n_good = np.asarray(good_col.fill_null(-1).to_numpy(zero_copy_only=False), dtype=np.int64)
    keep = valid & (n_good >= 0)
    if (~keep).any():
        log.info("%s: %d of %d rows have no label (a camera's last frame, or unreadable) and are skipped",
                 path.name, int((~keep).sum()), len(keep))
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in ("sequence", "camera", "frame", "timestamp_ns")}
    out = FrameTable(
        sequence=np.asarray(cols["sequence"], dtype=str)[keep],
        camera=np.asarray(cols["camera"], dtype=str)[keep],
        frame=np.asarray(cols["frame"], dtype=np.int64)[keep],
        timestamp_ns=np.asarray(cols["timestamp_ns"], dtype=np.int64)[keep],
        n_good=n_good[keep],
        origin=str(path),
    )
    if len(out) == 0:
        raise LabelError(f"{path} holds no labelled frames; label the dataset again ('mucaslam label')")
    return out
