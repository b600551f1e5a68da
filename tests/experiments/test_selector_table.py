"""experiments/selector_table.py: an evaluated run and a bench JSON that timed its model.onnx give one table row."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_selector_table_row(features_run: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mucaslam.evaluation.bench import BenchConfig
    from mucaslam.evaluation.bench import run as bench

    bench_json = tmp_path / "bench.json"
    bench(BenchConfig(builtin=True, presets=("none",), default_model=False, models=(str(features_run / "model.onnx"),),
                      repeats=3, warmup=1, threads=1, out=bench_json))
    assert script("selector_table").main(["--bench", str(bench_json), str(features_run)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ORB extract+match+F-RANSAC, 6 frames:")
    row = next(line for line in out.splitlines() if line.startswith(f"| {features_run.name} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    ev = json.loads((features_run / "eval" / "evaluation.json").read_text())
    assert cells[1] == "features-mlp / regress"
    assert float(cells[3]) == pytest.approx(ev["table1"]["mean"]["accuracy"], abs=1e-3)
    assert cells[8] != "-" and float(cells[8]) > 0  # the bench row of this run's model.onnx was found
