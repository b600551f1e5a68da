"""experiments/bench_slam_table2.py: Table II's five methods timed over the same frame sets, written as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slam


def test_table2_methods_json(room_with_vocab: Path, script, tmp_path: Path) -> None:
    from mucaslam.select.selector import DEFAULT_MODEL

    out = tmp_path / "t2.json"
    argv = [str(room_with_vocab), "--sequence", "seq1", "--frames", "3", "--vocab", str(room_with_vocab / "voc.txt"),
            "--model", str(DEFAULT_MODEL), "--json", str(out)]
    assert script("bench_slam_table2").main(argv) == 0
    report = json.loads(out.read_text())
    assert report["iterations"] == 3 and report["machine"]["cpu_model"]
    methods = [m["method"] for m in report["methods"]]
    assert methods == ["1xSLAM", "6xSLAM", "1xSLAM + 6x ORB matcher", "1xSLAM + 6x selector", "2xSLAM + 6x selector"]
    for m in report["methods"]:
        assert 0 < m["median_ms"] <= m["p90_ms"] and m["iterations"] == 3
    assert report["methods"][0]["ratio_to_1xslam"] == 1.0 and report["methods"][2]["ratio_to_orb"] == 1.0
