"""The paper's Table II on this machine: time per iteration of SLAM with and without camera selection.

    .venv/bin/python experiments/bench_slam_table2.py data/demo --sequence seq2 --frames 80 \
        --vocab data/demo/voc.txt [--model model.onnx | --paper-cnn] --json docs/bench_slam_table2.json

Methods, each over the same frame sets, one after another (so they see the same load):

* ``1xSLAM`` — ORB-SLAM3 (worker subprocess) on one fixed camera;
* ``6xSLAM`` — one ORB-SLAM3 per camera, all six fed in parallel;
* ``1xSLAM + 6x ORB matcher`` — ORB extract + match + F-RANSAC on the six new frames against the previous
  ones (what labelling computes), then SLAM on the camera with the most good matches;
* ``1xSLAM + 6x selector`` — the selector scores the six frames (one batch), SLAM on the best;
* ``2xSLAM + 6x selector`` — the same, the two best cameras each feeding their own SLAM in parallel.

An iteration is everything from "six frames arrived" to "SLAM returned" (frames are decoded beforehand).
The SLAM workers are not paced here (``pace_ms=0``): the time is what tracking costs, not a frame rate.
The selector is the shipped default model (``mucaslam.select.selector.resolve_model``, as ``mucaslam select``
runs it) unless ``--model`` names another; ``--paper-cnn`` times the paper's ``resnet18-paper`` instead, exported
to ONNX with random weights (its timing does not depend on the weights). The model timed (path, preset, backend,
SHA-256 of the file the backend runs) is printed and written into the JSON. Prints ratios measured side by side;
write JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def load_frames(
    dataset: Path, sequence: str | None, n: int, start: int = 0
) -> tuple[Any, list[int], list[dict[str, np.ndarray]]]:
    from mucaslam.slam.runs import pick_sequence
    from mucaslam.sources import open_dataset

    ds = open_dataset(dataset)
    seq = pick_sequence(ds, sequence)
    stamps, frames = [], []
    for fs in seq.framesets():
        if fs.index < start or len(fs.present) < len(ds.rig):
            continue
        stamps.append(fs.timestamp_ns)
        frames.append({c: fs.frames[c].load() for c in ds.rig.names})  # type: ignore[union-attr]
        if len(frames) >= n:
            break
    return ds.rig, stamps, frames


def selector_for(model: Path | None, tmp: Path, paper_cnn: bool = False) -> Any:
    """The selector to time: ``model``, else the shipped default; ``paper_cnn``: resnet18-paper, random weights."""
    from mucaslam.select.selector import Selector, resolve_model

    if not paper_cnn:
        return Selector.load(resolve_model(model))
    from mucaslam.core.atomic import write_text_atomic
    from mucaslam.nets.checkpoint import sidecar
    from mucaslam.nets.cnn import ScoringNet, build_model
    from mucaslam.nets.export import export_onnx

    net = build_model("resnet18-paper", pretrained=False).eval()
    path = export_onnx(ScoringNet(net).eval(), tmp / "resnet18-paper.onnx", net.config.preprocess.shape)
    write_text_atomic(path.with_suffix(".json"), json.dumps(sidecar(net.config)))
    return Selector.load(path)


def describe_selector(selector: Any, model: Path | None, paper_cnn: bool) -> dict[str, Any]:
    """Which model was timed: the shipped default, a given file, or the paper's CNN with random weights."""
    from mucaslam.core.stamps import digest_file
    from mucaslam.select.selector import is_default_model

    weights = selector.weights_path
    source = "shipped default" if is_default_model(model) else "--model"
    if paper_cnn:
        source = "paper-cnn (random weights)"
    return {
        "source": source,
        "name": selector.name,
        "preset": selector.meta.preset,
        "model": None if paper_cnn else str(selector.model_path),
        "runs": None if paper_cnn else str(weights),
        "sha256": None if paper_cnn or weights is None else digest_file(Path(weights))[:16],
    }


class Workers:
    """Unpaced SLAM workers by camera, started before timing."""

    def __init__(self, rig: Any, vocab: Path, cams: Sequence[str], tmp: Path) -> None:
        from mucaslam.slam.worker import SlamWorker

        self.workers = {c: SlamWorker(rig.camera(c), vocab, work_dir=tmp / c, pace_ms=0.0) for c in cams}
        for w in self.workers.values():
            if not w.start():
                raise SystemExit(f"ORB-SLAM3 did not start: {w.crash.describe() if w.crash else '?'}")

    def feed(self, cams: Sequence[str], frames: dict[str, np.ndarray], stamp: int, index: int) -> list[str]:
        for c in cams:
            self.workers[c].submit(frames[c], stamp, index)
        return [self.workers[c].collect().state for c in cams]

    def close(self) -> None:
        for w in self.workers.values():
            w.close()


def time_method(name: str, step: Callable[[int], list[str]], n: int) -> dict[str, Any]:
    times, tracked = [], 0
    for i in range(n):
        t0 = time.perf_counter()
        states = step(i)
        times.append((time.perf_counter() - t0) * 1e3)
        tracked += sum(s in ("OK", "OK_KLT") for s in states)
    arr = np.array(times[2:] if n > 4 else times)  # the first frames build the map: not steady state
    print(f"  {name}: median {np.median(arr):.1f} ms, p90 {np.percentile(arr, 90):.1f} ms", file=sys.stderr)
    return {
        "method": name,
        "median_ms": float(np.median(arr)),
        "p90_ms": float(np.percentile(arr, 90)),
        "mean_ms": float(arr.mean()),
        "iterations": len(arr),
        "tracked_frames": tracked,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--sequence", default=None)
    parser.add_argument("--frames", type=int, default=80)
    parser.add_argument("--start", type=int, default=0, help="first frame set (skip a stretch SLAM cannot start on)")
    parser.add_argument("--vocab", type=Path, required=True)
    parser.add_argument("--model", type=Path, default=None, help="selector model (default: the shipped default)")
    parser.add_argument("--paper-cnn", action="store_true",
                        help="time the paper's resnet18 (random weights, ONNX) instead of a trained model")
    parser.add_argument("--camera", default=None, help="camera of 1xSLAM (default: the rig's first)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    from mucaslam.core.threads import available_cores
    from mucaslam.evaluation.bench import machine_info

    rig, stamps, frames = load_frames(args.dataset, args.sequence, args.frames + 1, args.start)
    if len(frames) < 3:
        raise SystemExit(f"{args.dataset}: fewer than 3 complete frame sets")
    cams = list(rig.names)
    fixed = args.camera or cams[0]
    n = len(frames) - 1
    rows = []
    with tempfile.TemporaryDirectory(prefix="table2-") as tmp_name:
        tmp = Path(tmp_name)
        selector = selector_for(args.model, tmp, args.paper_cnn)
        timed = describe_selector(selector, args.model, args.paper_cnn)
        print(f"selector timed: {timed['source']} {timed['name']} ({timed['runs'] or 'exported here'})",
              file=sys.stderr)

        def fresh(cams_needed: Sequence[str], tag: str) -> Workers:
            return Workers(rig, args.vocab, cams_needed, tmp / tag)

        w = fresh([fixed], "one")
        rows.append(time_method("1xSLAM", lambda i: w.feed([fixed], frames[i + 1], stamps[i + 1], i), n))
        w.close()

        w6 = fresh(cams, "six")
        rows.append(time_method("6xSLAM", lambda i: w6.feed(cams, frames[i + 1], stamps[i + 1], i), n))
        w6.close()

        from mucaslam.labels import LabelConfig, count_pair, extract

        label_config = LabelConfig(workers=1, progress=False)
        prev = [extract(frames[0][c], label_config) for c in cams]
        w = fresh(cams, "orb")

        def orb_step(i: int) -> list[str]:
            now = [extract(frames[i + 1][c], label_config) for c in cams]
            pairs = zip(prev, now, strict=True)
            good = [count_pair(f0, f1, label_config)[1] if len(f0) and len(f1) else 0 for f0, f1 in pairs]
            prev[:] = now  # a stream keeps this frame's features for the next iteration
            best = cams[int(np.argmax(good))]
            return w.feed([best], frames[i + 1], stamps[i + 1], i)

        rows.append(time_method("1xSLAM + 6x ORB matcher", orb_step, n))
        w.close()

        def selector_step(k: int, workers: Workers) -> Callable[[int], list[str]]:
            def step(i: int) -> list[str]:
                scores = selector.score_images([frames[i + 1][c] for c in cams])
                best = [cams[int(j)] for j in np.argsort(-scores)[:k]]
                return workers.feed(best, frames[i + 1], stamps[i + 1], i)

            return step

        for k, label in ((1, "1xSLAM + 6x selector"), (2, "2xSLAM + 6x selector")):
            w = fresh(cams, f"sel{k}")
            rows.append(time_method(label, selector_step(k, w), n))
            w.close()

    base = rows[0]["median_ms"]
    orb_ms = rows[2]["median_ms"]
    for r in rows:
        r["ratio_to_1xslam"] = r["median_ms"] / base if base else None
        r["ratio_to_orb"] = r["median_ms"] / orb_ms if orb_ms else None
    print(f"selector: {timed['source']}, {timed['name']}, {timed['runs'] or 'exported here'}"
          + (f", sha256 {timed['sha256']}" if timed["sha256"] else ""))
    print("| method | median ms / iteration | p90 ms | x 1xSLAM | frames tracked |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['method']} | {r['median_ms']:.1f} | {r['p90_ms']:.1f} | {r['ratio_to_1xslam']:.2f} | "
            f"{r['tracked_frames']} |"
        )
    if args.json:
        info = machine_info(available_cores())
        out = {
            "machine": info,
            "dataset": str(args.dataset),
            "sequence": args.sequence,
            "start": args.start,
            "load_average": list(os.getloadavg()),
            "iterations": n,
            "selector": timed,
            "methods": rows,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
        print(f"written {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
