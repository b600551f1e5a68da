import json
import shutil
from pathlib import Path

import pytest

from mucaslam.demo import DemoConfig, run, write_report


def test_demo_report_shows_selection_slam_and_the_fused_trajectory(tmp_path: Path) -> None:
    cams = {"cam0": 300.0, "cam1": 250.0}
    evaluation = {"switch": {"seq1": {
        "network": {"chosen": 420.0, "oracle": 500.0, "pct_of_oracle": 84.0, "per_camera": cams},
        "fast": {"chosen": 380.0, "oracle": 500.0, "pct_of_oracle": 76.0, "per_camera": cams},
        "random": {"chosen": 275.0, "oracle": 500.0, "pct_of_oracle": 55.0, "per_camera": cams},
    }}}
    summary = {"runs": {
        "selected": {"streams": {"stream": {"coverage": 0.9}}, "fusion": {
            "fused": {"ate_rmse_m": 0.02}, "odometry_alone": {"ate_rmse_m": 0.04}, "slam_constrained": 0.88,
            "gate": {"dropped": 1, "segments": [{}, {}, {}]}}},
        "cam1": {"streams": {"stream": {"coverage": 0.0}}, "fusion": {"slam_constrained": 0.0},
                 "warnings": ["seq1 / cam1: ORB-SLAM3 never initialised in 10 fed frames (0.5 s): too short"]},
    }}
    plot = tmp_path / "trajectory_selected.png"
    plot.write_bytes(b"png")
    recording = tmp_path / "demo.rrd"
    recording.write_bytes(b"rrd")
    html = write_report(tmp_path, summary, evaluation, [plot], recording)
    md = (tmp_path / "report.md").read_text()
    assert html.read_text().startswith("<!doctype html>")
    assert "| seq1 | shipped selector | 84.0 | 420 |" in md
    assert "| seq1 | fast | 76.0 | 380 |" in md and "| seq1 | random | 55.0 | 275 |" in md
    assert "| seq1 | fixed cam0 | 60.0 | 300 |" in md
    assert "| selected | 90 % | 0.020 | 0.040 | 0.50 | 88 % | 1 of 3 |" in md
    assert "| cam1 | 0 % | — | — | — | 0 % | 0 of 0 |" in md
    assert "| cam1 | seq1 / cam1: ORB-SLAM3 never initialised in 10 fed frames (0.5 s): too short |" in md
    assert "![trajectory_selected](trajectory_selected.png)" in md and "(demo.rrd)" in md
    assert 'src="trajectory_selected.png"' in html.read_text()


def test_demo_runs_every_stage_in_process(tmp_path: Path, synth_test_root: Path,
                                          caplog: pytest.LogCaptureFixture) -> None:
    """The product on the test render (10 frame sets: too short for ORB-SLAM3 to initialise, so the fused
    trajectory is odometry alone, and the report, the log and the summary say so)."""
    pytest.importorskip("pyorbslam3", reason="slam extra not installed")
    pytest.importorskip("gtsam", reason="gtsam extra not installed")
    data = tmp_path / "data"
    shutil.copytree(synth_test_root, data)
    report = run(DemoConfig(out=tmp_path / "demo", dataset=data, fixed=(), rerun=False, workers=1))
    md = report.with_suffix(".md").read_text()
    assert "shipped selector" in md and "fixed cam0" in md and "| selected | 0 % |" in md
    summary = json.loads((tmp_path / "demo" / "slam" / "summary.json").read_text())
    selected = summary["runs"]["selected"]
    assert selected["fusion"]["frames"] == 10 and selected["fusion"]["slam_constrained"] == 0.0
    assert selected["initialisation"]["stream"]["reasons"][0] == "too-short"
    assert any("0 % of the fused trajectory" in w for w in selected["warnings"])
    assert "seq1 / selected: ORB-SLAM3 never initialised in 10 fed frames" in caplog.text
    assert "SLAM CONSTRAINS 0 % OF THE FUSED TRAJECTORY" in caplog.text
