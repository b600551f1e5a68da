from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("onnxruntime", reason="the onnx extra is not installed")

from mucaslam.evaluation.bench import BenchConfig, builtin_frames, read_timings, run, table


def test_builtin_frames_are_640x480_pairs() -> None:
    prev, cur = builtin_frames(6)
    assert len(prev) == len(cur) == 6
    assert all(img.shape == (480, 640, 3) for img in prev + cur)
    assert any((a != b).any() for a, b in zip(prev, cur, strict=True))  # the next frame moved


def test_bench_json_has_machine_and_ratios(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    cfg = BenchConfig(builtin=True, presets=("tiny-cnn",), backends=("onnx",), default_model=False, repeats=2, warmup=1,
                      out=out)
    assert run(cfg) == out and out.with_suffix(".md").read_text().startswith("| method")
    rows = read_timings(out)
    names = [r.method for r in rows]
    assert names[0].startswith("ORB") and "tiny-cnn onnx-cpu" in names
    assert rows[0].ratio_to_orb == pytest.approx(1.0)
    data = json.loads(out.read_text())
    assert {"cpu_model", "cores", "torch", "onnxruntime"} <= set(data["machine"])
    for m in data["methods"].values():
        assert m["median_ms"] > 0 and m["p90_ms"] >= m["median_ms"] * 0.999
        assert m["ratio_to_orb"] == pytest.approx(rows[0].median_ms / m["median_ms"])
    assert "x faster than ORB" in table(rows)


def test_every_method_is_timed_right_after_the_reference():
    from mucaslam.evaluation.bench import time_interleaved

    calls: list[str] = []
    stats = time_interleaved([lambda: calls.append("ref"), lambda: calls.append("a"), lambda: calls.append("b")],
                             repeats=3, warmup=1)
    assert len(stats) == 3 and all(med >= 0 and p90 >= med for med, p90 in stats)
    timed = calls[5:]  # after the warm-up (ref, a, ref, b, ref)
    assert timed == ["ref", "a", "ref", "b"] * 3  # each method follows a reference pass
    assert time_interleaved([], 3, 1) == []
