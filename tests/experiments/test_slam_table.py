"""experiments/slam_table.py over a ``mucaslam slam`` output folder: a row per stream with cov@tol, and the plot."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

pytestmark = pytest.mark.slam


def test_slam_table_rows_and_plot(
    room_with_vocab: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mucaslam.cli.main import main

    out = tmp_path / "runs"
    assert main(["slam", str(room_with_vocab), "--vocab", str(room_with_vocab / "voc.txt"), "--stream", "cam1", "cam4",
                 "--out", str(out), "--pace-ms", "30"]) == 0
    capsys.readouterr()
    plot = tmp_path / "tracking.png"
    argv = [str(out), "--dataset", str(room_with_vocab), "--sequence", "seq1", "--tol", "0.5", "--plot", str(plot)]
    assert script("slam_table").main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| stream | coverage | cov@0.5m |")
    rows = {line.split("|")[1].strip(): line for line in lines[2:] if line.startswith("| ")}
    assert set(rows) == {"cam1", "cam4"}
    summary = json.loads((out / "summary.json").read_text())["runs"]
    for cam, line in rows.items():
        cells = [c.strip() for c in line.strip("|").split("|")]
        coverage = summary[cam]["streams"]["stream"]["coverage"]
        assert cells[1] == f"{100 * coverage:.1f}%"
        assert float(cells[2].rstrip("%")) <= float(cells[1].rstrip("%"))  # accurate frames are tracked frames
    img = cv2.imread(str(plot))
    assert img is not None and img.shape[0] > 50
