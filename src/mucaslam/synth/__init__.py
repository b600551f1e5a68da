"""Synthetic multi-camera indoor datasets with ground truth (headless OpenGL on the CPU).

``run(SynthConfig(out=..., preset=Preset.DEMO))`` renders ``seq1..seq3`` into the folder layout;
see :mod:`mucaslam.synth.stage`. moderngl and scikit-image (the ``synth`` extra) are imported lazily.
"""

from pathlib import Path

from mucaslam.synth.presets import Preset, SynthConfig


def run(config: SynthConfig) -> Path:
    """Render ``config``; see :func:`mucaslam.synth.stage.run`."""
    from mucaslam.synth.stage import run as _run

    return _run(config)


__all__ = ["Preset", "SynthConfig", "run"]
