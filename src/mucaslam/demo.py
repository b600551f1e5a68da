"""``mucaslam demo --out runs/demo``: synthetic data -> labels -> train -> evaluate, end to end.

Each stage's ``run()`` skips work it finds done, so a rerun (or a run killed half way) picks up where
it stopped. Sized for a 2-core laptop: the ``demo`` synthetic preset, the light ``tiny-cnn`` preset for
a few epochs. The paper's network is ``--preset resnet18-paper`` (much slower on a CPU).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from mucaslam.core.config import opt
from mucaslam.synth.presets import Preset

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoConfig:
    out: Path = opt(Path("runs/demo"), "demo folder (data, labels, run, report)", flag=("-o", "--out"))
    dataset: Path | None = opt(None, "use this dataset instead of rendering one (default <out>/data)",
                               aliases=("--data",), was=("data",))
    synth_preset: Preset = opt(Preset.DEMO, "synthetic preset to render: demo (~2 min) or test (seconds)")
    preset: str = opt("tiny-cnn", "model preset")
    epochs: int = opt(4, "training epochs")
    frame_stride: int = opt(2, "train on every k-th frame of each camera (20 FPS neighbours are near copies)")
    batch_size: int = opt(64, "batch size")
    suggest_threshold: bool = opt(
        True, "good/bad threshold = median n_good of the training frames (350 is the paper's, for its real cameras)"
    )
    workers: int | None = opt(None, "processes for rendering and labelling (default: every core)")


def _stage(name: str, t0: float) -> None:
    log.info("== %s (%.0f s so far)", name, time.perf_counter() - t0)


def _render(data: Path, config: DemoConfig) -> None:
    """Render in a child process: Mesa's LLVM (EGL renderer) and triton's LLVM (torch.compile, imported by
    the optimiser) segfault when both are loaded into one process."""
    import subprocess
    import sys

    from mucaslam.core.errors import SynthError

    cmd = [sys.executable, "-m", "mucaslam.cli.main", "synth", str(data), "--preset", config.synth_preset.value,
           "--workers", str(config.workers or 0)]
    code = subprocess.run(cmd, check=False).returncode
    if code != 0:
        raise SynthError(f"rendering the demo data failed (exit code {code}): {' '.join(cmd)}")


def run(config: DemoConfig) -> Path:
    """Run every stage; returns the HTML report's path."""
    from mucaslam import labels
    from mucaslam.evaluation.evaluate import EvaluateConfig
    from mucaslam.evaluation.evaluate import run as evaluate
    from mucaslam.train.cnn import TrainConfig
    from mucaslam.train.cnn import run as train

    t0 = time.perf_counter()
    out = Path(config.out)
    data = Path(config.dataset) if config.dataset else out / "data"
    if config.dataset is None:
        _stage(f"1/4 render the '{config.synth_preset.value}' synthetic dataset into {data}", t0)
        _render(data, config)
    _stage("2/4 label: good ORB features per frame (matched with the next frame, F-RANSAC inliers)", t0)
    labels_path = labels.run(labels.LabelRun(dataset=data, labels=labels.LabelConfig(workers=config.workers)))
    _stage(f"3/4 train {config.preset} for {config.epochs} epochs (train seq2+seq3, validate seq1)", t0)
    run_dir = train(TrainConfig(dataset=data, labels=labels_path, out=out / "train", preset=config.preset,
                                epochs=config.epochs, batch_size=config.batch_size, frame_stride=config.frame_stride,
                                suggest_threshold=config.suggest_threshold))
    _stage("4/4 evaluate: Table I, switch-to-best, cheap baselines", t0)
    eval_dir = evaluate(EvaluateConfig(model=run_dir, dataset=data, labels=labels_path, out=out / "eval"))
    log.info("demo finished in %.0f s", time.perf_counter() - t0)
    return eval_dir / "report.html"
