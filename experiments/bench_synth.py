"""Render throughput of ``mucaslam synth`` (images/s and frame sets/s), variants side by side in one run.

    .venv/bin/python experiments/bench_synth.py [--frames 20] [--workers 1 2] [--preset demo] [--json out.json]

Each variant renders the preset's (default ``demo``) first ``--frames`` frames of every sequence (6 cameras) from
scratch into a temporary folder. Wall-clock rates depend on the machine's load; CPU-ms per image (this
process and its workers, including process start and texture building) much less. Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from mucaslam.synth.presets import Preset, SynthConfig, resolve
from mucaslam.synth.stage import run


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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames per sequence")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--preset", type=Preset, default=Preset.DEMO, choices=list(Preset))
    parser.add_argument("--sequences", nargs="*", default=[], help="render only these sequences (default: all)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    args = parser.parse_args(argv)
    print(f"machine: {os.cpu_count()} CPU(s), load average {os.getloadavg()[0]:.1f}")
    base = SynthConfig(preset=args.preset, frames=args.frames, sequences=tuple(args.sequences), progress=False)
    rendered = [s for s in resolve(base).sequences if not base.sequences or s.name in base.sequences]
    n_images = sum(s.frames for s in rendered) * 6  # the paper's rig: 6 cameras
    ref = None
    rows = []
    for name, overrides in _variants(args.workers):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = dataclasses.replace(base, out=Path(tmp) / "bench", **overrides)  # type: ignore[arg-type]
            cpu0 = _cpu_s()
            start = time.perf_counter()
            run(cfg)
            elapsed = time.perf_counter() - start
            cpu = _cpu_s() - cpu0
        rate = n_images / elapsed
        ref = ref or rate
        print(f"{name:48s} {rate:6.1f} images/s  {rate / 6:5.2f} frame sets/s  x{rate / ref:4.2f}  ({elapsed:.1f} s; "
              f"{1000 * cpu / n_images:.0f} CPU-ms/image)")
        rows.append({"variant": name, "images": n_images, "wall_s": elapsed, "images_per_s": rate,
                     "cpu_ms_per_image": 1000 * cpu / n_images})
    if args.json is not None:
        report = {"preset": args.preset.value, "frames": args.frames, "cpu_count": os.cpu_count(), "rows": rows}
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
