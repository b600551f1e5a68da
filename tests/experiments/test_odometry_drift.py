"""experiments/odometry_drift.py: the odometry error budget switches the named error terms off, and only those."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from mucaslam.core.rig import default_rig
from mucaslam.synth.odometry import OdometryNoise
from mucaslam.synth.presets import Preset, SynthConfig


def test_budget_rows_match_plain_drift_and_an_error_free_odometry_is_exact(
    script: Callable[[str], ModuleType], tmp_path: Path
) -> None:
    drift = script("odometry_drift")
    config = SynthConfig(out=tmp_path, preset=Preset.ROUTE, frames=200, seed=3, sequences=("seq1",))
    rows = drift.budget(tmp_path / "budget", config, default_rig())
    assert len(rows) == 1 and rows[0]["sequence"] == "seq1"
    plain = drift.measure(tmp_path / "plain", config, default_rig(), evo=False)
    assert rows[0]["ate_m[default]"] == pytest.approx(plain[0]["ate_rmse_m"])
    ates = {key: value for key, value in rows[0].items() if key.startswith("ate_m[")}
    assert set(ates) == {f"ate_m[{variant}]" for variant in drift.BUDGET}
    assert len(set(ates.values())) == len(ates)  # every variant changes the odometry
    # every term of the model off: the odometry is the ground truth (up to the 100 Hz interpolation)
    off = {f.name: 0.0 for f in dataclasses.fields(OdometryNoise) if f.name not in ("rate_hz", "track_width_m")}
    exact = dataclasses.replace(config, odometry=OdometryNoise(**off))
    assert drift.measure(tmp_path / "exact", exact, default_rig(), evo=False)[0]["ate_rmse_m"] < 1e-3
    table = drift.budget_table(rows)
    assert len(table["columns"]) == 2 + len(drift.BUDGET) and len(table["rows"]) == 3
    assert table["rows"][-1][0] == "drives at <= 0.5 x"
