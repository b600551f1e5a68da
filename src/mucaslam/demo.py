"""``mucaslam demo --out runs/demo``: the product end to end on a short synthetic drive.

1. render a short ``route`` drive (the first 240 frame sets, 12 s, of the route preset's seq1: six cameras, ground
   truth and wheel odometry);
2. label it (good ORB features per frame: what the selector is judged against);
3. select with the shipped default selector (:mod:`mucaslam.select`);
4. evaluate the selector against FAST counts, random picks and each fixed camera (switch-to-best, % of oracle);
5. build a small ORB vocabulary and run ORB-SLAM3 on the selected stream (and on fixed cameras) with the wheel
   odometry fused (:mod:`mucaslam.fusion`), recorded to Rerun;
6. write ``report.md`` / ``report.html``: the selection table, the SLAM table and the fused trajectory plot.

Every stage is called in this process through its ``run(config)`` and skips work it finds done, so a rerun (or a
run killed half way) picks up where it stopped. Training the paper's CNN is ``make paper`` (docs/training.md).

Why the ``route`` preset: its walls are blank in long runs, so the camera choice matters from the first metres.
On 240 frame sets (seed 0, one run each on the same machine) the shipped selector reached 99 % of the label
oracle's good features against 9-66 % for the fixed cameras and 41 % for random picks, and ORB-SLAM3 tracked
83 % of the selected stream against 32 % of cam1; the ``demo`` preset's classic rooms gave 29 % and 8 %.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mucaslam.core.config import opt

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoConfig:
    out: Path = opt(Path("runs/demo"), "demo folder (data, choices, evaluation, SLAM runs, report)",
                    flag=("-o", "--out"))
    dataset: Path | None = opt(None, "use this dataset (with odometry) instead of rendering one (default <out>/data)",
                               aliases=("--data",), was=("data",))
    frames: int = opt(240, "frame sets of the route preset's drive to render (20 Hz)")
    seed: int = opt(0, "seed of the rendered world and drive")
    fixed: tuple[str, ...] = opt(("cam1",), "fixed cameras to run SLAM on beside the selected stream")
    vocab: Path | None = opt(None, "ORB vocabulary (default: build a small one from the data)")
    rerun: bool = opt(True, "record the SLAM runs to <out>/demo.rrd (needs the rerun extra)")
    workers: int | None = opt(None, "processes for rendering and labelling (default: every core)")


def _stage(name: str, t0: float) -> None:
    log.info("== %s (%.0f s so far)", name, time.perf_counter() - t0)


def _f(x: Any, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def slam_rows(summary: dict[str, Any]) -> list[list[str]]:
    """One row per stream of the SLAM runs' summary: coverage, fused and odometry ATE, SLAM share, gate."""
    rows = []
    for label, stream in summary.get("runs", {}).items():
        metrics: dict[str, Any] = next(iter(stream.get("streams", {}).values()), {})
        fusion = stream.get("fusion") or {}
        fused = (fusion.get("fused") or {}).get("ate_rmse_m")
        odom = (fusion.get("odometry_alone") or {}).get("ate_rmse_m")
        gate = fusion.get("gate") or {}
        rows.append([label, f"{100 * metrics.get('coverage', 0.0):.0f} %", _f(fused), _f(odom),
                     _f(fused / odom, 2) if fused and odom else "—",
                     f"{100 * fusion.get('slam_constrained', 0.0):.0f} %",
                     f"{gate.get('dropped', 0)} of {len(gate.get('segments', []))}"])
    return rows


def selection_rows(evaluation: dict[str, Any]) -> list[list[str]]:
    """Switch-to-best of the selector (``network``), the cheap scores and random picks, then each fixed camera: mean
    good features of the chosen frame and its share of the label oracle's."""
    rows = []
    for seq, per_method in evaluation.get("switch", {}).items():
        oracle = 0.0
        for method, stats in per_method.items():
            oracle = float(stats["oracle"])
            name = "shipped selector" if method == "network" else method
            rows.append([seq, name, f"{float(stats['pct_of_oracle']):.1f}", f"{float(stats['chosen']):.0f}"])
        first: dict[str, Any] = next(iter(per_method.values()), {})
        for cam, good in first.get("per_camera", {}).items():
            rows.append([seq, f"fixed {cam}", f"{100 * float(good) / oracle:.1f}" if oracle else "—", f"{good:.0f}"])
    return rows


def write_report(out: Path, summary: dict[str, Any], evaluation: dict[str, Any], plots: list[Path],
                 recording: Path | None) -> Path:
    """``report.md`` and ``report.html`` in ``out``; returns the HTML."""
    from mucaslam.core.atomic import write_text_atomic
    from mucaslam.evaluation.report import Block, recording_blocks, to_html, to_markdown

    content: list[Block] = [
        ("h", 1, "mucaslam demo: camera selection, SLAM and odometry fusion"),
        ("p", "A short synthetic drive with six cameras. The shipped selector picks one camera per frame set; "
              "ORB-SLAM3 runs on that stream and its map segments are fused with the wheel odometry into one "
              "metric trajectory (docs/fusion.md). Ground truth is used only for the numbers below."),
        ("h", 2, "Selection: good features of the chosen camera, % of the label oracle"),
        ("table", ["sequence", "method", "% of oracle", "chosen good features (mean)"], selection_rows(evaluation)),
        ("link", "eval/report.html", "the full selector evaluation (Table I, ROC, switch plots)"),
        ("h", 2, "SLAM with odometry fusion (ATE after one SE(3) alignment)"),
        ("table", ["stream", "SLAM tracked", "fused ATE [m]", "odometry ATE [m]", "fused / odometry",
                   "constrained by SLAM", "segments dropped by the gate"], slam_rows(summary)),
    ]
    warned = [[label, w] for label, stream in summary.get("runs", {}).items() for w in stream.get("warnings", [])]
    if warned:  # what the SLAM log warned about: a stream that never initialised, a fusion SLAM did not constrain
        content += [("h", 2, "What the SLAM runs warned about"), ("table", ["stream", "warning"], warned)]
    content += [("img", str(p.relative_to(out)), p.stem) for p in plots]
    content += recording_blocks(out, [recording] if recording is not None and recording.is_file() else [])
    write_text_atomic(out / "report.md", to_markdown(content))
    write_text_atomic(out / "report.html", to_html(content, "mucaslam demo"))
    return out / "report.html"


def run(config: DemoConfig) -> Path:
    """Run every stage; returns the HTML report's path."""
    from mucaslam import labels
    from mucaslam.evaluation.evaluate import EvaluateConfig
    from mucaslam.evaluation.evaluate import run as evaluate
    from mucaslam.select.stage import SelectConfig
    from mucaslam.select.stage import run as select
    from mucaslam.slam.config import SlamConfig
    from mucaslam.slam.stage import SlamRun
    from mucaslam.slam.stage import run as slam
    from mucaslam.slam.summary import read_summary
    from mucaslam.slam.vocab_stage import VocabConfig
    from mucaslam.slam.vocab_stage import run as build_vocab

    t0 = time.perf_counter()
    out = Path(config.out)
    data = Path(config.dataset) if config.dataset else out / "data"
    if config.dataset is None:
        from mucaslam.synth import SynthConfig
        from mucaslam.synth import run as synth
        from mucaslam.synth.presets import Preset

        _stage(f"1/6 render {config.frames} frame sets of the 'route' drive into {data}", t0)
        synth(SynthConfig(out=data, preset=Preset.ROUTE, sequences=("seq1",), frames=config.frames,
                          seed=config.seed, workers=config.workers or 0, progress=False))
    _stage("2/6 label: good ORB features per frame (the selector's ground truth)", t0)
    labels_path = labels.run(labels.LabelRun(dataset=data, labels=labels.LabelConfig(workers=config.workers)))
    _stage("3/6 select with the shipped default selector", t0)
    choices = select(SelectConfig(dataset=data, out=out / "choices.parquet", stream=False))
    _stage("4/6 evaluate the selector against FAST, random and fixed cameras", t0)
    eval_dir = evaluate(EvaluateConfig(model=Path("default"), dataset=data, labels=labels_path, sequences=("seq1",),
                                       out=out / "eval"))
    vocab = config.vocab
    if vocab is None:
        _stage("5/6 build a small ORB vocabulary (k=10, L=3)", t0)
        # small: at L=4 from 40 000 descriptors it was the demo's longest step (415 s on a loaded 2-core machine)
        vocab = build_vocab(VocabConfig(dataset=data, out=out / "voc.txt", levels=3, max_descriptors=20_000))
    _stage("6/6 ORB-SLAM3 on the selected stream and fixed cameras, fused with the wheel odometry", t0)
    recording = out / "demo.rrd" if config.rerun else None
    slam_config = SlamConfig(vocab=vocab, choices=choices, rerun=str(recording) if recording else None)
    summary_path = slam(SlamRun(dataset=data, out=out / "slam", streams=("selected", *config.fixed),
                                slam=slam_config))
    summary = read_summary(summary_path)
    evaluation = json.loads((eval_dir / "evaluation.json").read_text())
    plots = []
    for label in summary.get("runs", {}):
        png = out / "slam" / label / "trajectory_fused.png"
        if png.is_file():
            plots.append(Path(shutil.copy(png, out / f"trajectory_{label}.png")))
    report = write_report(out, summary, evaluation, plots, recording)
    log.info("demo finished in %.0f s: %s", time.perf_counter() - t0, report)
    return report
