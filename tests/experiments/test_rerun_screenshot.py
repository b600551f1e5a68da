"""experiments/rerun_screenshot.py: the web viewer, shot by headless Chromium, shows the recorded cameras."""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest


def test_free_ports_differ(script: Callable[[str], ModuleType]) -> None:
    shot = script("rerun_screenshot")
    assert len({shot.free_port() for _ in range(3)}) == 3


@pytest.mark.slow
def test_screenshot_of_a_small_recording(
    script: Callable[[str], ModuleType], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("rerun", reason="extra 'rerun' not installed")
    if shutil.which("chromium") is None or not Path(sys.executable).with_name("rerun").is_file():
        pytest.skip("needs chromium (apt-get install chromium) and the rerun CLI")
    import cv2

    from mucaslam.core.recorder import open_recorder

    rrd = tmp_path / "small.rrd"
    cams = ["cam0", "cam1"]
    with open_recorder(rrd, ["seq1"], cams) as rec:
        for k in range(5):
            images = {c: np.full((48, 64, 3), (0, 0, 255) if c == "cam0" else (255, 0, 0), np.uint8) for c in cams}
            rec.log_frameset("seq1", 1_000_000_000 + k * 50_000_000, images, {"cam0": 1.0, "cam1": 0.5}, ("cam0",))
    png = tmp_path / "shot.png"
    monkeypatch.setattr(sys, "argv", ["rerun_screenshot.py", str(rrd), str(png), "--wait", "25", "--size", "800x600"])
    assert script("rerun_screenshot").main() == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] == 800  # the height is the window less the browser frame
    # the two logged cameras are on screen: a red and a blue image (BGR), not the viewer's loading page
    red = np.all(np.abs(img.astype(int) - (0, 0, 255)) < 40, axis=2).sum()
    blue = np.all(np.abs(img.astype(int) - (255, 0, 0)) < 40, axis=2).sum()
    assert red > 500 and blue > 500, (red, blue)
