"""Training that must not go stale: kill -9 at several points resumes to the same bytes, and a finished run,
the frame cache and the measurement cache notice frames whose pixels changed under the same name and mtime."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from learning_toy import make_toy_dataset, toy_frame
from mucaslam.core.errors import TrainError
from mucaslam.labels.table import read_frame_table
from mucaslam.nets.preprocess import PreprocessConfig
from mucaslam.sources import open_dataset
from mucaslam.train.dataset import build_cache
from mucaslam.train.feature_data import measure
from mucaslam.train.features import FeatureTrainConfig, feature_config

CNN = dict(preset="tiny-cnn", width=48, height=36, batch_size=16, epochs=3, seed=3, threads=1, workers=0,
           cache_workers=1)
FEAT = dict(feature_width=64, epochs=4, batch_sets=4, workers=1)


@pytest.fixture(autouse=True)
def one_thread() -> object:
    """One torch thread here as in the killed child: the same float reductions, so the same bytes."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "data", frames=10)


def _replace_pixels(data: Path, seq: str = "seq1", cam: str = "cam0", index: int = 2) -> Path:
    """New pixels under the same name and modification time."""
    import cv2

    path = sorted((data / seq / cam).glob("*.png"))[index]
    st = path.stat()
    cv2.imwrite(str(path), toy_frame(np.random.default_rng(99), False, (96, 72)))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    return path


def _child(stage: str, data: Path, out: Path, slow: str) -> subprocess.Popen[bytes]:
    """A training process that sleeps at ``slow`` (so a kill lands there whatever the machine load)."""
    if stage == "train":
        call = (f"from mucaslam.train.cnn import TrainConfig as C, run\n"
                f"run(C(dataset=D, out=O, progress=False, **{CNN!r}))")
    else:
        call = f"from mucaslam.train.features import FeatureTrainConfig as C, run\nrun(C(dataset=D, out=O, **{FEAT!r}))"
    code = (
        "import time, importlib, torch\nfrom pathlib import Path\ntorch.set_num_threads(1)\n"
        f"mod, name = {slow!r}.rsplit('.', 1)\nm = importlib.import_module(mod)\nreal = getattr(m, name)\n"
        "setattr(m, name, lambda *a, **k: (time.sleep(0.3), real(*a, **k))[1])\n"
        f"D, O = Path({str(data)!r}), Path({str(out)!r})\n{call}\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.Popen([sys.executable, "-c", code], env=env)


def _kill_when(child: subprocess.Popen[bytes], ready: object) -> None:
    try:
        deadline = time.monotonic() + 120
        while not ready() and time.monotonic() < deadline:  # type: ignore[operator]
            if child.poll() is not None:
                pytest.fail(f"the training process ended (rc {child.returncode}) before it could be killed")
            time.sleep(0.02)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL


def _tensors(path: Path) -> dict[str, np.ndarray]:
    return load_file(str(path))


def _same_model(a: Path, b: Path) -> None:
    ta, tb = _tensors(a), _tensors(b)
    assert sorted(ta) == sorted(tb)
    for k in ta:
        assert ta[k].tobytes() == tb[k].tobytes(), k


@pytest.mark.parametrize(("slow", "point"), [
    ("mucaslam.train.dataset.resize_frame", "cache/train_48x36grey.partial.json"),  # while caching frames
    ("mucaslam.train.cnn.save_checkpoint", "checkpoints/last.pt"),  # after the first epoch's checkpoint
])
def test_train_killed_at_several_points_resumes_to_the_same_bytes(toy: Path, tmp_path: Path, slow: str,
                                                                  point: str) -> None:
    from mucaslam.train.cnn import TrainConfig, run

    clean = run(TrainConfig(dataset=toy, out=tmp_path / "clean", progress=False, **CNN))  # type: ignore[arg-type]
    out = tmp_path / "killed"
    _kill_when(_child("train", toy, out, slow), lambda: (out / point).exists())
    assert not (out / "model.safetensors").exists()
    resumed = run(TrainConfig(dataset=toy, out=out, progress=False, **CNN))  # type: ignore[arg-type]
    _same_model(clean / "model.safetensors", resumed / "model.safetensors")


def test_train_features_killed_after_a_checkpoint_resumes_to_the_same_bytes(toy: Path, tmp_path: Path) -> None:
    from mucaslam.train.features import run

    clean = run(FeatureTrainConfig(dataset=toy, out=tmp_path / "clean", **FEAT))  # type: ignore[arg-type]
    out = tmp_path / "killed"
    _kill_when(_child("features", toy, out, "mucaslam.train.features._write_csv"),
               lambda: (out / "metrics.csv").exists())
    assert not (out / "model.safetensors").exists()
    resumed = run(FeatureTrainConfig(dataset=toy, out=out, **FEAT))  # type: ignore[arg-type]
    _same_model(clean / "model.safetensors", resumed / "model.safetensors")


def test_a_finished_training_is_not_kept_when_its_frames_change(tmp_path: Path) -> None:
    from mucaslam.train.cnn import TrainConfig, run

    data = make_toy_dataset(tmp_path / "data", frames=6)
    cfg = TrainConfig(dataset=data, out=tmp_path / "run", **{**CNN, "epochs": 1})  # type: ignore[arg-type]
    run(replace(cfg, progress=False))
    _replace_pixels(data)
    with pytest.raises(TrainError, match="other frames or labels"):
        run(replace(cfg, progress=False))


def test_the_frame_cache_is_rebuilt_when_pixels_change(tmp_path: Path) -> None:
    data = make_toy_dataset(tmp_path / "data", frames=6)
    table = read_frame_table(data / "labels.parquet").only(["seq1"])
    pre = PreprocessConfig(width=48, height=36)
    first = np.array(build_cache(open_dataset(data), table, pre, tmp_path / "c.npy", 1))
    _replace_pixels(data)
    second = np.array(build_cache(open_dataset(data), table, pre, tmp_path / "c.npy", 1))
    changed = [i for i in range(len(first)) if not np.array_equal(first[i], second[i])]
    assert changed == [2]  # seq1/cam0 frame 2 is the table's third row


def test_the_measurement_cache_is_recomputed_when_pixels_change(tmp_path: Path) -> None:
    data = make_toy_dataset(tmp_path / "data", frames=6)
    table = read_frame_table(data / "labels.parquet").only(["seq1"])
    fcfg = feature_config(FeatureTrainConfig(**FEAT))  # type: ignore[arg-type]
    first = measure(open_dataset(data), table, fcfg, tmp_path / "features", 1)
    _replace_pixels(data)
    second = measure(open_dataset(data), table, fcfg, tmp_path / "features", 1)
    changed = [i for i in range(len(first)) if not np.array_equal(first[i], second[i])]
    assert changed == [2]


def test_a_finished_feature_fit_is_refit_when_its_frames_change(tmp_path: Path) -> None:
    from mucaslam.train.features import run

    data = make_toy_dataset(tmp_path / "data", frames=6)
    cfg = FeatureTrainConfig(dataset=data, out=tmp_path / "run", **{**FEAT, "epochs": 1})  # type: ignore[arg-type]
    out = run(cfg)
    before = (out / "model.safetensors").read_bytes()
    _replace_pixels(data, seq="seq2")  # a training sequence
    run(cfg)
    assert (out / "model.safetensors").read_bytes() != before


def test_another_stage_never_replaces_a_train_run_without_overwrite(toy: Path, tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from mucaslam.cli.main import main
    from mucaslam.train.cnn import TrainConfig
    from mucaslam.train.cnn import run as train

    run = train(TrainConfig(dataset=toy, out=tmp_path / "run", progress=False, **{**CNN, "epochs": 1}))  # type: ignore[arg-type]
    before = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    for argv in (["train-features", str(toy), "--out", str(run)], ["fit", str(toy), "-o", str(run)]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert f"{run} holds a 'train' run; 'mucaslam {argv[0]}' would replace it" in err and "--overwrite" in err
    assert {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before  # model, checkpoint kept
    train(TrainConfig(dataset=toy, out=run, progress=False, **{**CNN, "epochs": 1}))  # type: ignore[arg-type]  # its own
