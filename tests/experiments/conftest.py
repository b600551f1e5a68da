"""Shared fixtures of the experiments/ smoke tests: load a script as a module, and a small trained features run."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.fixture
def script(monkeypatch: pytest.MonkeyPatch) -> Callable[[str], ModuleType]:
    """``script("heldout")`` imports ``experiments/heldout.py`` as a module, as ``python experiments/heldout.py`` would
    see it (the experiments folder first on ``sys.path``, so a script can import its neighbours)."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, name, module)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="session")
def features_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A features-mlp run on the toy dataset (``model.onnx``, ``features/*.npz``), evaluated into ``eval/``."""
    from learning_toy import make_toy_dataset
    from mucaslam.evaluation.evaluate import EvaluateConfig
    from mucaslam.evaluation.evaluate import run as evaluate
    from mucaslam.train.features import FeatureTrainConfig
    from mucaslam.train.features import run as train

    root = tmp_path_factory.mktemp("features_run")
    data = make_toy_dataset(root / "data", frames=14, seed=3)
    config = FeatureTrainConfig(dataset=data, out=root / "feat_toy", feature_width=64, epochs=3, batch_sets=4,
                                workers=1)
    out = train(config)
    evaluate(EvaluateConfig(model=out, workers=1))
    return out


@pytest.fixture(scope="session")
def room_with_vocab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The SLAM test room (cam1 and cam4 of the default rig, 14 frames, ground truth) with a small vocabulary."""
    pytest.importorskip("pyorbslam3", reason="slam extra (pyorbslam3) not installed")
    pytest.importorskip("skimage", reason="scikit-image (synth extra) renders the test room")
    from mucaslam.cli.main import main
    from slam_scene import write_room_dataset

    room = write_room_dataset(tmp_path_factory.mktemp("room") / "room", 14, ("cam1", "cam4"))
    argv = ["vocab", "build", str(room), "-o", str(room / "voc.txt"), "--levels", "3", "--max-descriptors", "8000"]
    assert main(argv) == 0
    return room
