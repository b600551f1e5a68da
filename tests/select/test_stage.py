from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime", reason="the onnx extra is not installed")
torch = pytest.importorskip("torch")

from mucaslam.cli.main import main  # noqa: E402
from mucaslam.core.choices import read_choices  # noqa: E402
from mucaslam.core.rig import default_rig  # noqa: E402
from mucaslam.select.policy import PolicyConfig, PolicyKind  # noqa: E402
from mucaslam.select.stage import SelectConfig, run  # noqa: E402
from mucaslam.sources.folder import FolderWriter  # noqa: E402


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 cameras x 6 frames at 20 Hz, 64x48; cam1 misses frame 2 (a gap)."""
    root = tmp_path_factory.mktemp("ds")
    rig = default_rig(n_cameras=3, width=64, height=48)
    writer = FolderWriter(root, rig)
    rng = np.random.default_rng(0)
    for i in range(6):
        for c, cam in enumerate(rig.names):
            if cam == rig.names[1] and i == 2:
                continue
            img = rng.integers(0, 256 if c != 2 else 40, size=(48, 64, 3), dtype=np.uint8)
            writer.write("seq1", cam, 1_000_000_000 + i * 50_000_000, img)
    return root


@pytest.fixture(scope="module")
def tiny_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mucaslam.nets.checkpoint import save_safetensors
    from mucaslam.nets.cnn import build_model
    from mucaslam.nets.export import ExportConfig
    from mucaslam.nets.export import run as export

    torch.manual_seed(1)
    net = build_model("tiny-cnn", width=32, height=24, conv_channels=(4, 8), hidden=(8,)).eval()
    root = tmp_path_factory.mktemp("m")
    return export(ExportConfig(checkpoint=save_safetensors(net, root / "m.safetensors"), out=root / "m.onnx"))


def test_select_writes_long_parquet_and_stream(small_dataset: Path, tiny_onnx: Path, tmp_path: Path) -> None:
    out = tmp_path / "choices.parquet"
    top2 = PolicyConfig(policy=PolicyKind.TOP_K, k=2)
    cfg = SelectConfig(dataset=small_dataset, out=out, model=tiny_onnx, policy=top2)
    assert run(cfg) == out
    df, meta = read_choices(out)
    assert list(df.columns) == [
        "sequence", "timestamp_ns", "index", "camera", "present", "score", "probability", "chosen", "rank"
    ]
    cams = default_rig(n_cameras=3).names
    assert len(df) == 6 * 3 and set(df.camera) == set(cams)
    gap = df[(df.camera == cams[1]) & ~df.present]
    assert len(gap) == 1 and not gap.chosen.any() and (gap["rank"] == 0).all() and gap.score.isna().all()
    per_set = df.groupby("timestamp_ns")
    assert (per_set.chosen.sum() == 2).all()  # top-2, every set has >= 2 cameras present
    top = df[df["rank"] == 1]
    assert len(top) == 6 and top.chosen.all()
    assert meta["policy"]["name"] == "top-k(k=2)" and meta["model"]["preset"] == "tiny-cnn"
    assert meta["model"]["sha256"] and meta["model"]["backend"] == "onnx-cpu"
    # the selected stream: one frame per set, from the best camera, plus its camera list and rig
    stream = tmp_path / "choices_stream"
    frames = sorted((stream / "seq1" / "selected").glob("*.png"))
    assert len(frames) == 6
    lines = (stream / "seq1" / "selected.csv").read_text().splitlines()
    assert lines[0] == "timestamp_ns,camera" and len(lines) == 7
    assert [ln.split(",")[1] for ln in lines[1:]] == top.sort_values("timestamp_ns").camera.tolist()
    assert (stream / "rig.yaml").exists()
    # a rerun with the same config and model is skipped (the file is not rewritten)
    mtime = out.stat().st_mtime_ns
    run(cfg)
    assert out.stat().st_mtime_ns == mtime


def test_select_cli_argmax(small_dataset: Path, tiny_onnx: Path, tmp_path: Path) -> None:
    out = tmp_path / "c.parquet"
    code = main(["select", str(small_dataset), "--model", str(tiny_onnx), "--policy", "hysteresis",
                 "--no-stream", "-o", str(out)])
    assert code == 0
    df, meta = read_choices(out)
    assert (df.groupby("timestamp_ns").chosen.sum() == 1).all()
    assert meta["policy"]["policy"] == "hysteresis"
    assert not (tmp_path / "c_stream").exists()
    assert main(["select", str(small_dataset), "--model", str(tmp_path / "none.onnx"), "-o", str(out)]) == 1
