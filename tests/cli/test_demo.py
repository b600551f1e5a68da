import json
import os
import shutil
import subprocess
import sys

import pytest

from learning_toy import make_toy_dataset
from mucaslam.demo import DemoConfig, run


def test_demo_stages_on_an_existing_dataset(tmp_path):
    """label -> train -> evaluate wired together (rendering is the synth stage's own test)."""
    data = make_toy_dataset(tmp_path / "data", frames=8, size=(160, 120))
    (data / "labels.parquet").unlink()  # the demo labels the frames itself
    report = run(DemoConfig(out=tmp_path / "demo", dataset=data, epochs=1, batch_size=16, workers=1))
    assert report.exists() and report.name == "report.html"
    result = json.loads((report.parent / "evaluation.json").read_text())
    assert result["preset"] == "tiny-cnn" and result["sequences"] == ["seq1"]
    assert (data / "labels.parquet").exists()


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
