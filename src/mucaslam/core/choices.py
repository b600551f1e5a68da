"""The choices file (``mucaslam select -o choices.parquet``): its one reader and writer.

Parquet in long form, one row per (sequence, timestamp_ns, camera), columns :data:`COLUMNS`: ``index``
(frame set), ``present`` (the camera had a fresh, decodable frame), ``score`` (higher is better; NaN when not
present), ``probability`` (P(good) for a classify head, else null), ``chosen`` (bool), ``rank`` (1 = best
present camera, 0 = not present). The key-value metadata key :data:`CONFIG_KEY` holds the resolved config,
the policy and the model as one JSON object.

It sits in ``core`` because stages on both sides of ``select`` read it: ``select`` writes it, ``sources``
(selected-stream bags), ``slam`` (``--stream choices``) and ``view`` read it. Every error is a
:class:`~mucaslam.core.errors.ChoicesError`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mucaslam.core.atomic import atomic_path
from mucaslam.core.errors import ChoicesError

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

CONFIG_KEY = b"mucaslam.select.config"
COLUMNS = ("sequence", "timestamp_ns", "index", "camera", "present", "score", "probability", "chosen", "rank")
METADATA_KEYS = ("config", "policy", "model", "columns")
"""The top-level keys of the JSON object under :data:`CONFIG_KEY`."""


def schema(meta: Mapping[str, Any]) -> pa.Schema:
    """The choices schema (:data:`COLUMNS`) carrying ``meta`` under :data:`CONFIG_KEY`."""
    import pyarrow as pa

    types = {
        "sequence": pa.string(), "timestamp_ns": pa.int64(), "index": pa.int64(), "camera": pa.string(),
        "present": pa.bool_(), "score": pa.float64(), "probability": pa.float64(), "chosen": pa.bool_(),
        "rank": pa.int16(),
    }
    fields = [pa.field(name, types[name], nullable=name == "probability") for name in COLUMNS]
    return pa.schema(fields, metadata={CONFIG_KEY: json.dumps(dict(meta), sort_keys=True).encode()})


def write_choices(columns: Mapping[str, Sequence[Any]], meta: Mapping[str, Any], path: Path) -> Path:
    """Write the choices file atomically from one list per column of :data:`COLUMNS`; returns ``path``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    missing = [c for c in COLUMNS if c not in columns]
    if missing:
        raise ChoicesError(f"choices for {path} lack column(s) {missing}; this is a bug")
    table = pa.Table.from_pydict({c: list(columns[c]) for c in COLUMNS}, schema=schema(meta))
    with atomic_path(Path(path)) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_choices_table(
    path: Path, columns: Sequence[str] | None = None, optional: Sequence[str] = ()
) -> pa.Table:
    """The choices file as a pyarrow table (metadata in ``schema.metadata``). ``columns`` narrows what is
    required and read (default: every column the file has); ``optional`` columns are read when present."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise ChoicesError(f"no choices file at {path}; create one with 'mucaslam select DATASET -o {path}'")
    try:
        names = pq.read_schema(path).names
        if columns is None:
            return pq.read_table(path)
        missing = [c for c in columns if c not in names]
        if missing:
            raise ChoicesError(f"choices file {path} lacks column(s) {missing} (expected 'mucaslam select' output)")
        return pq.read_table(path, columns=[*columns, *(c for c in optional if c in names and c not in columns)])
    except (OSError, ValueError, pa.ArrowException) as err:
        raise ChoicesError(f"cannot read choices file {path}: {err}") from err


def read_metadata(path: Path) -> dict[str, Any]:
    """The JSON object under :data:`CONFIG_KEY` (config, policy, model); empty when the file has none."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        raw = (pq.read_schema(Path(path)).metadata or {}).get(CONFIG_KEY, b"{}")
    except (OSError, ValueError, pa.ArrowException) as err:
        raise ChoicesError(f"cannot read choices file {path}: {err}") from err
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as err:
        raise ChoicesError(f"{path}: the '{CONFIG_KEY.decode()}' metadata is not valid JSON ({err})") from err
    if not isinstance(meta, dict):
        raise ChoicesError(f"{path}: the '{CONFIG_KEY.decode()}' metadata is not a JSON object")
    return meta


def read_choices(
    path: Path, columns: Sequence[str] | None = None, optional: Sequence[str] = ()
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The choices table as a pandas DataFrame, and its metadata (config, policy, model); ``columns`` and
    ``optional`` as for :func:`read_choices_table`."""
    table = read_choices_table(path, columns, optional)
    return table.to_pandas(), read_metadata(path)


def policy_name(meta: Mapping[str, Any]) -> str:
    """The policy name stored in a choices file's metadata ("" when absent)."""
    named = meta.get("policy", "")
    return str(named.get("name", "")) if isinstance(named, dict) else str(named)
