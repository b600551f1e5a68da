"""experiments/soak_ros1.py: a short soak of the live ROS 1 node, its JSON report and its plot."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ros_support import make_dataset, ros_missing_reason

REASON = ros_missing_reason()
pytestmark = [pytest.mark.ros, pytest.mark.skipif(REASON is not None, reason=REASON or "")]


def test_soak_report(script, tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "data", n_sets=20)
    out, plot = tmp_path / "soak.json", tmp_path / "soak.png"
    argv = ["--duration", "3", "--data", str(data), "--json", str(out), "--plot", str(plot)]
    assert script("soak_ros1").main(argv) == 0
    report = json.loads(out.read_text())
    assert report["cameras"] == 6 and report["duration_s"] == 3.0
    assert report["published_sets"] > 20 and report["answered_sets"] + report["dropped_sets"] == report[
        "published_sets"]
    assert report["answered_sets"] > 0.5 * report["published_sets"]
    assert set(report["latency_e2e_ms"]) == {"p50", "p95", "p99"} and report["latency_in_node_ms"]["p50"] > 0
    assert report["memory_samples"] and report["rss_mb"]["max"] >= report["rss_mb"]["start"]
    assert plot.stat().st_size > 1000
