"""experiments/synth_calibrate.py: label statistics from quick renders of a preset, and from a labels file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from learning_toy import make_toy_dataset


def test_calibrate_renders_frame_pairs(script, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("moderngl", reason="synth extra (moderngl) not installed")
    from mucaslam.synth.render import egl_available

    if (reason := egl_available()) is not None:
        pytest.skip(f"no headless EGL OpenGL context: {reason}")
    argv = ["--preset", "test", "--frames", "5", "--every", "2", "--sequences", "seq1"]
    assert script("synth_calibrate").main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("seq1: median ")
    rows = re.search(r"rows \(frame: cams\): (.*)", out)
    assert rows is not None
    frames = [r.split(":")[0] for r in rows.group(1).split("; ")]
    assert frames == ["0", "2"]  # pairs (0, 1) and (2, 3) of 5 frames
    assert all(len(r.split(":")[1].split("/")) == 6 for r in rows.group(1).split("; "))


def test_calibrate_from_labels(script, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = make_toy_dataset(tmp_path / "toy", frames=6)
    assert script("synth_calibrate").main(["--labels", str(data / "labels.parquet")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines if line.startswith("seq")] == ["seq1", "seq2", "seq3"]
    assert sum("per camera mean: [" in line for line in lines) == 3
    assert lines[-1].startswith("all: median ")
