"""The choices file owner: what it writes it reads back, and bad files fail with ChoicesError."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mucaslam.core.choices import (
    COLUMNS,
    policy_name,
    read_choices,
    read_choices_table,
    read_metadata,
    write_choices,
)
from mucaslam.core.errors import ChoicesError


def _columns() -> dict[str, list]:
    return {
        "sequence": ["s", "s"], "timestamp_ns": [10, 10], "index": [0, 0], "camera": ["a", "b"],
        "present": [True, False], "score": [0.5, math.nan], "probability": [0.7, None], "chosen": [True, False],
        "rank": [1, 0],
    }


def test_round_trip(tmp_path: Path) -> None:
    meta = {"config": {"k": 2}, "policy": {"name": "argmax"}, "model": {"preset": "x"}, "columns": ", ".join(COLUMNS)}
    path = write_choices(_columns(), meta, tmp_path / "c.parquet")
    df, back = read_choices(path)
    assert list(df.columns) == list(COLUMNS)
    assert back == meta and policy_name(back) == "argmax"
    assert df["camera"].tolist() == ["a", "b"] and df["chosen"].tolist() == [True, False]
    assert math.isnan(df["score"][1]) and math.isnan(df["probability"][1])
    assert read_choices_table(path, ["camera"], optional=["sequence", "nope"]).column_names == ["camera", "sequence"]


def test_missing_and_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ChoicesError, match="mucaslam select"):
        read_choices(tmp_path / "none.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet")
    with pytest.raises(ChoicesError, match="cannot read"):
        read_choices(bad)
    with pytest.raises(ChoicesError, match="cannot read"):
        read_metadata(bad)
    path = write_choices(_columns(), {}, tmp_path / "c.parquet")
    with pytest.raises(ChoicesError, match="lacks column"):
        read_choices(path, ["camera", "nope"])
    with pytest.raises(ChoicesError, match="lack column"):
        write_choices({"sequence": []}, {}, tmp_path / "d.parquet")
