"""experiments/policy_table.py on an evaluation's frame_scores.parquet: one row per policy, the oracle at 100 %."""

from __future__ import annotations

import re
from pathlib import Path

import pytest


def synchronised_scores(features_run: Path, out: Path) -> Path:
    """The evaluation's frame scores with each frame set on one timestamp, as the hardware-synchronised synthetic
    rig writes them (the toy dataset jitters every camera's stamps by up to 1 ms)."""
    import pandas as pd

    df = pd.read_parquet(features_run / "eval" / "frame_scores.parquet")
    df["timestamp_ns"] = 1_000_000_000 + df["frame"] * 50_000_000
    df.to_parquet(out)
    return out


def test_policy_table_rows(features_run: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scores = synchronised_scores(features_run, tmp_path / "frame_scores.parquet")
    assert script("policy_table").main([str(scores)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("seq1: 13 frame sets, 3 cameras")
    rows = [line for line in out.splitlines() if line.startswith("| ") and not line.startswith("| scores")]
    methods = [r.split("|")[1].strip() for r in rows]
    assert methods[:3] == ["network", "fast", "fast-fine"] and "true count (oracle)" in methods
    assert sum("hysteresis" in r for r in rows) == 3  # the three hysteresis settings
    pcts = [float(r.split("|")[4]) for r in rows if re.match(r"\| (network|fast|gradient)", r)]
    assert pcts and all(0 < p <= 100 for p in pcts)
    oracle = next(r for r in rows if "oracle" in r)
    assert oracle.split("|")[4].strip() == "100.0"
