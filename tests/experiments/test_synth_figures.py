"""experiments/synth_figures.py: good-feature summary, histogram and mosaic PNGs of a rendered dataset."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest


def test_synth_figures_writes_histogram_and_mosaic(
    synth_test_root: Path, script, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert not (synth_test_root / "labels.parquet").exists()  # the counts are computed here
    assert script("synth_figures").main([str(synth_test_root), "--step", "4", "--out", str(tmp_path),
                                         "--name", "t"]) == 0
    printed = capsys.readouterr().out
    assert "pairs: 54;" in printed  # 3 sequences x 6 cameras x frames 0, 4, 8 (each with its next frame)
    assert "mean per camera: cam0" in printed
    hist = cv2.imread(str(tmp_path / "t_hist.png"))
    mosaic = cv2.imread(str(tmp_path / "t_mosaic.png"), cv2.IMREAD_GRAYSCALE)
    assert hist is not None and hist.shape == (320, 600, 3)
    assert mosaic is not None and mosaic.shape == (3 * 180, 6 * 240)  # a row of 6 tiles per sequence
