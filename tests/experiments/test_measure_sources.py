"""experiments/measure_sources.py: each bag-reading step in its own process, on a small bag it writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_measure_sources_steps(script, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("rosbags", reason="the bag readers need rosbags")
    assert script("measure_sources").main([str(tmp_path), "--seconds", "0.5", "--storage", "ros1"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["storage"] == "ros1" and result["frames_per_camera"] == 10 and result["bag_mb"] > 0
    assert (tmp_path / "paper_ros1.bag").is_file()
    assert result["index"]["frames"] == result["deserialise_all"]["frames"] == result["stream_raw"]["frames"] == 60
    assert result["stream_framesets"]["sets"] == 10
    assert result["random_access"]["frames"] == 10 and result["random_access"]["ms_per_frame"] > 0
    for step in ("index", "deserialise_all", "stream_raw", "stream_framesets", "random_access"):
        assert result[step]["seconds"] >= 0 and result[step]["peak_rss_mb"] > 10
