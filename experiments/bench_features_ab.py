#!/usr/bin/env python
"""Time the features-mlp default as measured by an older commit against this checkout, side by side.

    python scripts/bench_features_ab.py db3952e [--old-threads 2] [--repeats 200]

Cross-session ratios to ORB are not comparable on a shared host (ORB on the same frames took 71 ms one
evening and 53 ms the next), so a speed change is measured here in one process: ORB, the old
``frame_features`` (read from ``git show OLD:src/mucaslam/frame_features.py``) with the old ONNX Runtime
thread count and that commit's default model, and the current code and default, interleaved round-robin
(``mucaslam.evaluation.bench.time_interleaved``: each one right after an ORB pass) on the built-in photo frames and
on data/demo.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from mucaslam.evaluation import bench
from mucaslam.nets.measurements import FeatureConfig, batch_features
from mucaslam.nets.onnx_runtime import OnnxBackend
from mucaslam.select.selector import DEFAULT_MODEL, Selector, read_meta

REPO = Path(__file__).resolve().parents[1]


def git_file(commit: str, path: str, out: Path) -> Path:
    shown = subprocess.run(["git", "-C", str(REPO), "show", f"{commit}:{path}"], check=True, capture_output=True)
    out.write_bytes(shown.stdout)
    return out


def old_module(commit: str, folder: Path) -> object:
    path = git_file(commit, "src/mucaslam/frame_features.py", folder / "frame_features_old.py")
    spec = importlib.util.spec_from_file_location("frame_features_old", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", help="commit whose frame_features.py is the baseline")
    parser.add_argument("--old-threads", type=int, default=2, help="ONNX Runtime threads the old code used")
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    cv2.setNumThreads(2)
    with tempfile.TemporaryDirectory(prefix="mucaslam-ab-") as tmp:
        return compare(args.old, Path(tmp), args.old_threads, args.repeats)


def compare(commit: str, folder: Path, old_threads: int, repeats: int) -> int:
    old = old_module(commit, folder)
    old_model = git_file(commit, "src/mucaslam/models/default.onnx", folder / "default_old.onnx")
    old_backend = OnnxBackend(old_model, threads=old_threads)
    current = Selector.load(None)  # the shipped default as `Selector.load(None)` runs it (numpy backend)
    new_backend = current.backend
    features = read_meta(DEFAULT_MODEL).input
    if not isinstance(features, FeatureConfig):
        raise SystemExit(f"{DEFAULT_MODEL} is not a features model")
    print(f"| frames | ORB ms | old default ms (x ORB) | current default ({new_backend.name}) ms (x ORB) |")
    print("|---|---:|---:|---:|")
    sources = {"built-in photos": bench.builtin_frames}
    if Path("data/demo").exists():
        sources["data/demo"] = lambda n: bench.dataset_frames(Path("data/demo"), n)
    for name, load in sources.items():
        prev, cur = load(6)
        orb = bench.OrbIteration(prev)

        def run_old(cur: list[np.ndarray] = cur) -> object:
            return old_backend.run(np.stack([old.frame_features(c) for c in cur]))  # type: ignore[attr-defined]

        def run_new(cur: list[np.ndarray] = cur) -> object:
            return new_backend.run(batch_features(cur, features))

        (o, _), (a, _), (b, _) = bench.time_interleaved([partial(orb, cur), run_old, run_new], repeats, 5)
        print(f"| {name} | {o:.2f} | {a:.2f} ({o / a:.1f}x) | {b:.2f} ({o / b:.1f}x) |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
