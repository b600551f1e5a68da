"""experiments/bench_labels.py: labelling throughput rows for 1 and 2 workers and the keypoint spread, as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_bench_labels_json(synth_test_root: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "labels_bench.json"
    argv = [str(synth_test_root), "--frames", "3", "--extractors", "opencv", "--spread-frames", "3", "--json", str(out)]
    assert script("bench_labels").main(argv) == 0
    report = json.loads(out.read_text())
    assert report["frames_per_stream"] == 3 and report["machine"]["cores"] >= 1
    rows = report["results"]
    assert [(r["extractor"], r["workers"]) for r in rows] == [("opencv", 1), ("opencv", 2)]
    for r in rows:
        assert r["frames"] > 0 and r["frames_per_s"] > 0
        assert 0 <= r["mean_good"] <= r["mean_matches"] <= r["mean_keypoints"]
    assert rows[0]["mean_good"] == rows[1]["mean_good"]  # the worker count changes the speed, not the counts
    assert set(report["spread"]) == {"opencv"} and 0 < report["spread"]["opencv"]["cell_coverage"] <= 1
    assert "speed-up 2 vs 1 workers" in capsys.readouterr().out
