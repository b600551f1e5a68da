"""``mucaslam bench``: what one 6-camera iteration costs, ORB matching versus the selector (paper Sec. III-C).

In one process and one run, on the same frames (6 cameras, 640x480, two consecutive frame sets):

* ``orb``: what labelling / ORB-SLAM pays per iteration for every camera: ORB extraction on the 6 new
  frames (1000 features, scale 1.2, 8 levels; OpenCV), Hamming matching (ratio test) against the previous
  frame of the same camera (its features cached, as a stream would have them) and a fundamental-matrix
  RANSAC (2 px, 0.99) — the labelling code itself (:mod:`mucaslam.labels.orb`).
* cheap hand-made scores on the 6 frames: gradient energy and FAST count (on 160x120).
* every selector backend x preset: ``Selector.score_images`` on the 6 raw frames, preprocessing
  included. Presets are timed with random weights (the cost does not depend on them); the shipped
  default model is timed as ``default``.

Each method runs ``warmup`` iterations, then ``repeats`` timed rounds in which every method runs once in
turn (round-robin, so a change of machine load hits all methods alike); the table reports the median and
p90 in ms and the ratio of ORB's median to the method's (how many times faster than ORB). All threads
are pinned to the cores this process may use. ``-o PATH`` writes the machine and the numbers.
"""

from __future__ import annotations

import itertools
import json
import logging
import platform
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mucaslam.core.config import opt, to_jsonable
from mucaslam.core.errors import ConfigError, DatasetError, MucaslamError
from mucaslam.core.sequence import SyncConfig
from mucaslam.core.types import Image
from mucaslam.nets import cheap_scores
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)

DEFAULT_DATA = Path("data/demo")
FRAME_SIZE = (640, 480)


@dataclass(frozen=True)
class BenchConfig:
    """What to time and how often."""

    dataset: Path | None = opt(None, "dataset to take the 6 frames from; default data/demo, else built-in photos",
                               aliases=("--data",), was=("data",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, ...)", cli=False)
    sync: SyncConfig = opt(SyncConfig(), "how frame sets are formed (--mode, --tolerance-ms, ...)", cli=False)
    builtin: bool = opt(False, "use the built-in photos even when data/demo exists")
    presets: tuple[str, ...] = opt((), "model presets to time (random weights); default all; 'none' for none")
    backends: tuple[str, ...] = opt(("onnx", "torch"), "selector backends to time (onnx, torch)")
    default_model: bool = opt(True, "also time the shipped default model")
    models: tuple[str, ...] = opt((), "trained model files (.onnx + .json) to time as well")
    repeats: int = opt(50, "timed iterations per method")
    warmup: int = opt(5, "untimed iterations before timing")
    threads: int | None = opt(None, "threads for OpenCV, torch and ONNX Runtime; default all available cores")
    cameras: int = opt(6, "frames per iteration (the paper's rig: 6)")
    out: Path = opt(Path("runs/bench.json"), "the results as JSON (machine, per method median/p90 ms and the "
                                             "ratio to ORB); the Markdown table goes beside it (.md)",
                    flag=("-o", "--out"), aliases=("--json",), was=("json_path",))


@dataclass(frozen=True)
class Timing:
    method: str
    median_ms: float
    p90_ms: float
    ratio_to_orb: float
    note: str = ""


def builtin_frames(n: int = 6) -> tuple[list[Image], list[Image]]:
    """``n`` textured 640x480 BGR frames and their "next" frames (a small camera motion, warped)."""
    try:
        from mucaslam.synth.photos import load_photo

        # read the files bundled in scikit-image's wheel directly: its loader functions may fetch from the net
        names = ["astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "camera.png", "brick.png", "grass.png",
                 "gravel.png"]
        photos = [load_photo(name) for name in names]
    except MucaslamError:
        rng = np.random.default_rng(0)
        photos = [np.asarray(cv2.GaussianBlur(rng.integers(0, 256, (480, 640), dtype=np.uint8), (0, 0), 2), np.uint8)
                  for _ in range(n)]
    prev: list[Image] = []
    cur: list[Image] = []
    for i in range(n):
        photo = photos[i % len(photos)]
        colour = photo if photo.ndim == 3 else cv2.cvtColor(photo, cv2.COLOR_GRAY2BGR)
        img = np.asarray(cv2.resize(colour, FRAME_SIZE, interpolation=cv2.INTER_AREA), np.uint8)
        motion = cv2.getRotationMatrix2D((320.0, 240.0), 0.8 + 0.1 * i, 1.01)
        motion[:, 2] += np.array([4.0, 2.0])
        prev.append(np.ascontiguousarray(img))
        cur.append(np.ascontiguousarray(cv2.warpAffine(img, motion, FRAME_SIZE, borderMode=cv2.BORDER_REFLECT)))
    return prev, cur


def dataset_frames(
    path: Path, n: int = 6, source: SourceConfig | None = None, sync: SyncConfig | None = None,
) -> tuple[list[Image], list[Image]]:
    """Two consecutive complete frame sets of the first sequence with ``n`` cameras, resized to 640x480."""
    ds = (source or SourceConfig()).open(path)
    for name in sorted(ds.sequences):
        seq = ds.sequences[name]
        sets = []
        for fs in seq.framesets(sync):
            if len(fs.present) >= n:
                sets.append(fs)
            if len(sets) == 2:
                break
        if len(sets) == 2:
            cams = sets[0].present[:n]
            if all(sets[1].frames.get(c) is not None for c in cams):

                def load(fs: Any, cam: str) -> Image:
                    img = fs.frames[cam].load()
                    return np.ascontiguousarray(cv2.resize(img, FRAME_SIZE, interpolation=cv2.INTER_AREA))

                return [load(sets[0], c) for c in cams], [load(sets[1], c) for c in cams]
    raise DatasetError(f"{path}: no sequence with two consecutive frame sets of {n} cameras to benchmark on")


class OrbIteration:
    """What labelling computes, streamed: ORB on the new frames, match to the previous ones, F-RANSAC.

    Uses :func:`mucaslam.labels.orb.extract` and :func:`mucaslam.labels.orb.count_pair` with the default
    :class:`~mucaslam.labels.orb.LabelConfig` (cv2 ORB 1000 / 1.2 / 8, ratio test, F-RANSAC 2 px); the previous
    frames' features are computed once, as a stream has them from the last iteration.
    """

    def __init__(self, prev: Sequence[Image]) -> None:
        from mucaslam.labels import LabelConfig, count_pair, extract

        self.config = LabelConfig(workers=1, progress=False)
        self._extract = extract
        self._count = count_pair
        self.prev = [extract(img, self.config) for img in prev]
        self.last_good: list[int] = []

    def __call__(self, frames: Sequence[Image]) -> None:
        good = []
        for f0, img in zip(self.prev, frames, strict=True):
            f1 = self._extract(img, self.config)
            good.append(self._count(f0, f1, self.config)[1] if len(f0) and len(f1) else 0)
        self.last_good = good


def per_frame(score: Callable[..., float], frames: Sequence[Image], *args: Any) -> list[float]:
    """``score(frame, *args)`` of every frame (a hand-made score of :mod:`mucaslam.nets.cheap_scores`)."""
    return [score(img, *args) for img in frames]


def stateful_call(selector: Any, prev: Sequence[Image], cur: Sequence[Image]) -> Callable[[], object]:
    """A call scoring the next frame set of a stream that alternates ``prev`` and ``cur`` (camera ``k`` =
    frame ``k``) with ``selector.score``, so a temporal model reads each camera's history every time."""
    names = [f"cam{k}" for k in range(len(cur))]
    sets = itertools.cycle([dict(zip(names, prev, strict=True)), dict(zip(names, cur, strict=True))])
    selector.score(next(sets))  # every camera has a previous frame from the first timed call on
    return lambda: selector.score(next(sets))


def time_interleaved(fns: Sequence[Callable[[], object]], repeats: int, warmup: int) -> list[tuple[float, float]]:
    """Median and p90 ms of each function, timed round-robin so that load changes hit every method alike.

    The first function is the reference (ORB) and runs, timed, before *every* other one: a selector call
    right after ORB-sized OpenCV work finds cold caches, as on a robot whose SLAM runs between frame sets,
    and is 20-40 % slower than one right after another cheap call (6 demo frames: 1.5 vs 1.1 ms). Timing
    each method in the same place keeps that from favouring whichever method happens to run later.
    """
    from mucaslam.core.progress import progress_bar

    if not fns:
        return []
    reference, others = fns[0], list(fns[1:])
    for _ in range(warmup):
        reference()
        for fn in others:
            fn()
            reference()
    times: list[list[float]] = [[] for _ in fns]

    def timed(k: int, fn: Callable[[], object]) -> None:
        t0 = time.perf_counter()
        fn()
        times[k].append((time.perf_counter() - t0) * 1e3)

    for _ in progress_bar(range(max(1, repeats)), desc="bench", unit="round"):
        if not others:
            timed(0, reference)
        for k, fn in enumerate(others, start=1):
            timed(0, reference)
            timed(k, fn)
    return [(float(np.median(t)), float(np.percentile(t, 90))) for t in times]


def machine_info(threads: int) -> dict[str, Any]:
    info: dict[str, Any] = {"platform": platform.platform(), "python": platform.python_version(), "threads": threads}
    import os

    from mucaslam.core.threads import cpu_model

    info.update(cpu_model=cpu_model(), cores=os.cpu_count(), opencv=cv2.__version__, numpy=np.__version__)
    try:
        import torch

        info["torch"] = torch.__version__
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except ImportError:
        info["torch"] = None
    try:
        import onnxruntime as ort

        info["onnxruntime"] = ort.__version__
        info["onnxruntime_providers"] = list(ort.get_available_providers())
    except ImportError:
        info["onnxruntime"] = None
    return info


def _selectors(config: BenchConfig, tmp: Path, threads: int) -> list[tuple[str, Any]]:
    """``(method name, Selector)`` for each preset x backend (+ the default model)."""
    from mucaslam.select.selector import DEFAULT_MODEL, Selector, SelectorConfig

    out: list[tuple[str, Any]] = []
    if config.default_model and DEFAULT_MODEL.exists():
        default = Selector.load(DEFAULT_MODEL, threads=threads)  # what `Selector.load(None)` runs
        out.append((f"default ({default.meta.preset}) {default.backend.name}", default))
        if default.backend.name != "onnx-cpu":
            on_ort = Selector.load(DEFAULT_MODEL, backend="onnx", threads=threads)
            out.append((f"default ({on_ort.meta.preset}) {on_ort.backend.name}", on_ort))
    for path in config.models:
        sel = Selector.load(Path(path), threads=threads)
        out.append((f"{Path(path).parent.name}/{Path(path).name} ({sel.meta.preset}) {sel.backend.name}", sel))
    import torch

    from mucaslam.nets.checkpoint import save_safetensors, sidecar
    from mucaslam.nets.cnn import PRESETS, ScoringNet, build_model
    from mucaslam.nets.export import export_onnx
    from mucaslam.nets.sidecar import write_sidecar

    devices = ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]
    for preset in config.presets or tuple(PRESETS):
        if preset == "none":
            continue
        net = build_model(preset, pretrained=False).eval()
        for backend in config.backends:
            if backend == "onnx":
                onnx = export_onnx(ScoringNet(net).eval(), tmp / f"{preset}.onnx", net.config.preprocess.shape)
                write_sidecar(onnx, sidecar(net.config))
                sel = Selector.load(onnx, threads=threads)
                out.append((f"{preset} {sel.backend.name}", sel))
            elif backend == "torch":
                st = save_safetensors(net, tmp / f"{preset}.safetensors")
                for dev in devices:
                    sel = Selector.load(st, backend="torch", config=SelectorConfig(device=dev), threads=threads)
                    out.append((f"{preset} {sel.backend.name}", sel))
            else:
                raise ConfigError(f"unknown backend {backend!r}; choose onnx or torch")
    return out


def run(config: BenchConfig) -> Path:
    """Time every method on the same frames; writes the JSON (and its Markdown table) and returns its path.

    Timings are never skipped as up to date: a benchmark measures this machine now."""
    from mucaslam.core.threads import available_cores

    threads = config.threads or available_cores()
    cv2.setNumThreads(threads)
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:
        pass
    data = config.dataset if config.dataset is not None else (DEFAULT_DATA if DEFAULT_DATA.exists() else None)
    if config.builtin:
        data = None
    try:
        if data is not None:
            prev, cur = dataset_frames(data, config.cameras, config.source, config.sync)
        else:
            prev, cur = builtin_frames(config.cameras)
    except MucaslamError as err:
        if config.dataset is not None:
            raise
        log.warning("%s; using the built-in photos instead", err)
        data = None
        prev, cur = builtin_frames(config.cameras)
    source = str(data) if data is not None else "built-in photos (scikit-image) with a warped next frame"
    log.info("benchmark frames: %d x %s from %s; %d threads", len(cur), FRAME_SIZE, source, threads)

    orb = OrbIteration(prev)
    methods: list[tuple[str, Callable[[], object], str]] = [
        ("ORB extract+match+F-RANSAC", partial(orb, cur), ""),
        ("gradient energy", partial(per_frame, cheap_scores.gradient_energy, cur), "hand-made score"),
        ("FAST count", partial(per_frame, cheap_scores.fast_count, cur), "hand-made score"),
        ("FAST count 320 px", partial(per_frame, cheap_scores.fast_count, cur, 320, 20, 16), "hand-made score"),
    ]
    with tempfile.TemporaryDirectory(prefix="mucaslam-bench-") as tmp:
        for name, sel in _selectors(config, Path(tmp), threads):
            if sel.history is not None:  # a temporal model: per-camera history, as select and the nodes run it
                methods.append((f"{name} with history", stateful_call(sel, prev, cur),
                                f"{sel.meta.input_note} + temporal"))
            else:
                methods.append((name, partial(sel.score_images, cur), sel.meta.input_note))
        timed = time_interleaved([fn for _, fn, _ in methods], config.repeats, config.warmup)
    results = [(name, med, p90, note) for (name, _, note), (med, p90) in zip(methods, timed, strict=True)]
    results[0] = (*results[0][:3], f"good features {orb.last_good}")
    orb_ms = results[0][1]
    rows = [Timing(n, m, p, orb_ms / m if m > 0 else float("inf"), note) for n, m, p, note in results]
    from mucaslam.core.atomic import write_text_atomic

    payload = {
        "machine": machine_info(threads),
        "frames": {"count": len(cur), "size": list(FRAME_SIZE), "source": source},
        "repeats": config.repeats,
        "warmup": config.warmup,
        "methods": {r.method: {"median_ms": r.median_ms, "p90_ms": r.p90_ms, "ratio_to_orb": r.ratio_to_orb,
                               "note": r.note} for r in rows},
        "config": to_jsonable(config),
    }
    out = Path(config.out)
    write_text_atomic(out, json.dumps(payload, indent=2) + "\n")
    write_text_atomic(out.with_suffix(".md"), table(rows) + "\n")
    return out


def read_timings(path: Path) -> list[Timing]:
    """The rows of a bench JSON file, in the order they were timed (ORB first)."""
    try:
        methods = json.loads(Path(path).read_text())["methods"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise MucaslamError(f"{path} is not a mucaslam bench JSON ({err}); rerun `mucaslam bench`") from err
    return [Timing(name, m["median_ms"], m["p90_ms"], m["ratio_to_orb"], m.get("note", ""))
            for name, m in methods.items()]


def table(rows: Sequence[Timing]) -> str:
    """A Markdown table like the paper's Sec. III-C (ratio = how many times faster than ORB)."""
    lines = [
        "| method (6 frames 640x480) | median ms | p90 ms | x faster than ORB | input |",
        "|---|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(f"| {r.method} | {r.median_ms:.2f} | {r.p90_ms:.2f} | {r.ratio_to_orb:.1f} | {r.note} |")
    return "\n".join(lines)
