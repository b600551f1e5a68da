import csv
import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace

import pytest
import torch

from learning_toy import make_toy_dataset
from mucaslam.core.errors import TrainError
from mucaslam.nets.checkpoint import load_checkpoint, load_model
from mucaslam.train.cnn import Schedule, TrainConfig, learning_rate, run


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "data", frames=16)


def _config(toy, out, **kw):
    base = dict(dataset=toy, out=out, preset="tiny-cnn", width=48, height=36, batch_size=16, epochs=4, seed=3,
                threads=1)
    base.update(kw)
    return TrainConfig(**base)


def _history(run_dir):
    with open(run_dir / "metrics.csv") as fh:
        return list(csv.DictReader(fh))


def test_learning_rate_is_pure_and_follows_schedule():
    cfg = TrainConfig(warmup_steps=10, schedule=Schedule.COSINE, lr=1e-3)
    assert learning_rate(0, 100, cfg) == pytest.approx(1e-4)
    assert learning_rate(10, 100, cfg) == pytest.approx(1e-3)
    assert learning_rate(100, 100, cfg) == pytest.approx(0.0, abs=1e-12)
    assert learning_rate(55, 100, cfg) == learning_rate(55, 100, cfg)
    assert learning_rate(77, 100, TrainConfig()) == 1e-3  # the paper: constant


def test_training_lowers_the_loss_on_a_learnable_set(toy, tmp_path):
    out = run(replace(_config(toy, tmp_path / "run"), progress=False))
    rows = _history(out)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]
    assert float(rows[-1]["train_loss"]) < 0.6 * float(rows[0]["train_loss"])
    assert float(rows[-1]["val_accuracy"]) >= 0.85
    summary = json.loads((out / "train.json").read_text())
    assert summary["class_balance"]["train"]["all"]["frames"] == 2 * 3 * 15
    model = load_model(out)  # model.safetensors + sidecar
    assert model.config.width == 48 and model.config.preset == "tiny-cnn"
    # a second identical run is skipped: nothing is rewritten
    stamp = (out / "model.safetensors").stat().st_mtime_ns
    run(replace(_config(toy, tmp_path / "run"), progress=False))
    assert (out / "model.safetensors").stat().st_mtime_ns == stamp
    with pytest.raises(TrainError):
        run(replace(_config(toy, tmp_path / "run", lr=0.5), progress=False))


def test_resume_continues_from_the_last_checkpoint(toy, tmp_path):
    full = run(replace(_config(toy, tmp_path / "full", epochs=3), progress=False))
    part = run(replace(_config(toy, tmp_path / "part", epochs=2), progress=False))
    ckpt = load_checkpoint(part / "checkpoints" / "last.pt")
    assert (ckpt.epoch, ckpt.finished) == (2, True)
    resumed = run(replace(_config(toy, tmp_path / "part", epochs=3), progress=False))
    rows_full, rows_resumed = _history(full), _history(resumed)
    assert len(rows_resumed) == 3 and load_checkpoint(resumed / "checkpoints" / "last.pt").step == ckpt.step * 3 // 2
    # same seed and data: resuming reproduces the uninterrupted run
    assert float(rows_resumed[-1]["train_loss"]) == pytest.approx(float(rows_full[-1]["train_loss"]), rel=1e-4)
    a, b = load_model(full), load_model(resumed)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert ka == kb and torch.allclose(va.float(), vb.float(), atol=1e-5)


def test_relabelled_data_does_not_resume_an_old_checkpoint(tmp_path):
    import pandas as pd

    data = make_toy_dataset(tmp_path / "data", frames=8)
    part = run(replace(_config(data, tmp_path / "run", epochs=1), progress=False))
    labels = pd.read_parquet(data / "labels.parquet")
    labels.loc[labels.n_good >= 0, "n_good"] = (labels.n_good[labels.n_good >= 0] + 7) % 900  # relabelled
    labels.to_parquet(data / "labels.parquet")
    with pytest.raises(TrainError, match="other frames or labels"):
        run(replace(_config(data, part, epochs=2), progress=False))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("torchrun", path=os.path.dirname(sys.executable)) is None, reason="no torchrun")
def test_ddp_two_processes_on_cpu(tmp_path):
    data = make_toy_dataset(tmp_path / "data", frames=10)
    torchrun = shutil.which("torchrun", path=os.path.dirname(sys.executable))
    cmd = [torchrun, "--nproc-per-node", "2", "-m", "mucaslam.cli", "-q", "train", str(data),
           "--preset", "tiny-cnn",
           "--out", str(tmp_path / "run"), "--epochs", "2", "--width", "48", "--height", "36", "--batch-size", "8",
           "--threads", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert len(lines) == 3  # header + 2 epochs, written by rank 0 only
    # 2 x 9 x 3 = 54 training frames split over 2 ranks: 27 each -> 4 batches of 8 per epoch
    assert lines[-1].split(",")[1] == "8"
