"""experiments/bench_slam_table2.py: Table II's five methods timed over the same frame sets, written as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slam


def test_table2_times_the_shipped_selector_by_default_and_says_so(
    room_with_vocab: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mucaslam.core.stamps import digest_file
    from mucaslam.select.selector import DEFAULT_MODEL, Selector

    out = tmp_path / "t2.json"
    argv = [str(room_with_vocab), "--sequence", "seq1", "--frames", "3", "--vocab", str(room_with_vocab / "voc.txt"),
            "--json", str(out)]
    assert script("bench_slam_table2").main(argv) == 0
    report = json.loads(out.read_text())
    assert report["iterations"] == 3 and report["machine"]["cpu_model"]
    methods = [m["method"] for m in report["methods"]]
    assert methods == ["1xSLAM", "6xSLAM", "1xSLAM + 6x ORB matcher", "1xSLAM + 6x selector", "2xSLAM + 6x selector"]
    for m in report["methods"]:
        assert 0 < m["median_ms"] <= m["p90_ms"] and m["iterations"] == 3
    assert report["methods"][0]["ratio_to_1xslam"] == 1.0 and report["methods"][2]["ratio_to_orb"] == 1.0
    shipped = Selector.load(None)  # what `mucaslam select` runs without --model
    timed = report["selector"]
    assert timed["source"] == "shipped default" and timed["model"] == str(DEFAULT_MODEL)
    assert timed["runs"] == str(shipped.weights_path) and timed["name"] == shipped.name
    assert timed["sha256"] == digest_file(Path(shipped.weights_path))[:16]
    assert f"selector: shipped default, {shipped.name}" in capsys.readouterr().out
