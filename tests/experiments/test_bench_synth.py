"""experiments/bench_synth.py: render throughput of each variant, as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_bench_synth_json(script, tmp_path: Path) -> None:
    pytest.importorskip("moderngl", reason="synth extra (moderngl) not installed")
    from mucaslam.synth.render import egl_available

    if (reason := egl_available()) is not None:
        pytest.skip(f"no headless EGL OpenGL context: {reason}")
    out = tmp_path / "synth_bench.json"
    assert script("bench_synth").main(["--preset", "test", "--frames", "2", "--workers", "1", "--sequences", "seq1",
                                       "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["preset"] == "test" and report["frames"] == 2
    names = [r["variant"] for r in report["rows"]]
    assert names[0].startswith("default") and any("MSAA" in n for n in names) and len(names) == 4
    for r in report["rows"]:
        assert r["images"] == 6 * 2 and r["images_per_s"] > 0 and r["cpu_ms_per_image"] > 0
