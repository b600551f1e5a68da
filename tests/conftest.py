"""Shared fixtures."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path

import pytest


def pytest_sessionstart(session: pytest.Session) -> None:
    """Load torch's compiler stack (triton's LLVM) before any test renders with Mesa (llvmpipe's LLVM).

    With both LLVMs in one process, the one loaded second crashes it: rendering first and then creating an
    Adam optimiser (which imports ``torch._dynamo``) segfaults. The whole suite happened to import torch's
    first; ``pytest tests/test_synth.py tests/test_train_features.py`` did not. ``mucaslam demo`` trains nothing,
    so it renders in its own process; ``make paper`` runs render and training as separate commands.
    """
    with contextlib.suppress(ImportError):  # no torch: nothing to order
        import torch._dynamo  # noqa: F401


@pytest.fixture(autouse=True)
def _restore_logging() -> Iterator[None]:
    """``mucaslam.cli.main.main`` points the root logger at the (captured) stderr of the test that called it;
    put the handlers and levels back, or later tests log into a closed stream ("--- Logging error ---")."""
    root, ours = logging.getLogger(), logging.getLogger("mucaslam")
    handlers, level, our_level = root.handlers[:], root.level, ours.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
    ours.setLevel(our_level)


@pytest.fixture(scope="session")
def synth_test_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``test`` synth preset (seq1..seq3, 6 cameras, 10 frames each, ground truth), rendered once.

    Skips (with the reason) where moderngl / scikit-image or a headless EGL context is unavailable.
    """
    pytest.importorskip("moderngl", reason="synth extra (moderngl) not installed")
    pytest.importorskip("skimage", reason="synth extra (scikit-image) not installed")
    from mucaslam.synth.presets import Preset, SynthConfig
    from mucaslam.synth.render import egl_available
    from mucaslam.synth.stage import run

    reason = egl_available()
    if reason is not None:
        pytest.skip(f"no headless EGL OpenGL context: {reason}")
    out = tmp_path_factory.mktemp("synth") / "test"
    return run(SynthConfig(out=out, preset=Preset.TEST, progress=False))
