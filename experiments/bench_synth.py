"""Render throughput of ``mucaslam synth`` (images/s and frame sets/s), variants side by side in one run.

    .venv/bin/python benchmarks/bench_synth.py [--frames 20] [--workers 1 2]

Each variant renders the ``demo`` preset's first ``--frames`` frames of seq1..seq3 (6 cameras) from
scratch into a temporary folder. Wall-clock rates depend on the machine's load; CPU-ms per image (this
process and its workers, including process start and texture building) much less. Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import tempfile
import time
from pathlib import Path

from mucaslam.synth.presets import Preset, SynthConfig
from mucaslam.synth.runner import run


def _variants(workers: list[int]) -> list[tuple[str, dict[str, object]]]:
    out: list[tuple[str, dict[str, object]]] = []
    for w in workers:
        out.append((f"default (no MSAA, blur sub-frames), {w} worker(s)", {"workers": w}))
    w = workers[-1]
    out += [
        (f"MSAA 4x, {w} worker(s)", {"workers": w, "msaa": 4}),
        (f"no motion blur, {w} worker(s)", {"workers": w, "motion_blur": False}),
        (f"rolling shutter 20 ms, {w} worker(s)", {"workers": w, "rolling_shutter_ms": 20.0}),
    ]
    return out


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its finished children (robust to a busy machine)."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames per sequence")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} CPU(s), load average {os.getloadavg()[0]:.1f}")
    base = SynthConfig(preset=Preset.DEMO, frames=args.frames, progress=False)
    ref = None
    for name, overrides in _variants(args.workers):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = dataclasses.replace(base, out=Path(tmp) / "bench", **overrides)  # type: ignore[arg-type]
            cpu0 = _cpu_s()
            start = time.perf_counter()
            run(cfg)
            elapsed = time.perf_counter() - start
            cpu = _cpu_s() - cpu0
        images = 3 * 6 * args.frames
        rate = images / elapsed
        ref = ref or rate
        print(f"{name:48s} {rate:6.1f} images/s  {rate / 6:5.2f} frame sets/s  x{rate / ref:4.2f}  ({elapsed:.1f} s; "
              f"{1000 * cpu / images:.0f} CPU-ms/image)")


if __name__ == "__main__":
    main()
