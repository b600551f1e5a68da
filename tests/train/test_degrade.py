from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import DatasetError
from mucaslam.train.degrade import DegradeConfig, degrade, random_params, run


def _texture(seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    return np.asarray(cv2.GaussianBlur(rng.integers(0, 256, (120, 160), dtype=np.uint8), (0, 0), 1.0))


def test_degrade_keeps_shape_and_zero_strength_is_identity() -> None:
    img = _texture(0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        out = degrade(img, random_params(rng), seed=1)
        assert out.shape == img.shape and out.dtype == np.uint8
    none = random_params(rng, strength=0.0)
    assert np.array_equal(degrade(img, none, seed=1), img)
    dark = {**none, "gain": 0.3}
    assert degrade(img, dark, seed=1).mean() < 0.4 * img.mean()


def test_run_writes_relabelled_copies(tmp_path: Path) -> None:
    from mucaslam.core.rig import default_rig
    from mucaslam.labels import LabelConfig, LabelRun, read_labels
    from mucaslam.labels import run as label
    from mucaslam.sources.folder import FolderWriter

    src = tmp_path / "src"
    rig = default_rig(n_cameras=2, width=160, height=120)
    writer = FolderWriter(src, rig)
    base = _texture(3)
    for seq in ("seq1", "seq2"):
        for i in range(6):
            for cam in rig.names:
                writer.write(seq, cam, 1_000_000_000 + i * 50_000_000, np.roll(base, 2 * i, axis=1))
    with pytest.raises(DatasetError, match="labels"):
        run(DegradeConfig(dataset=src, out=tmp_path / "out", sequences=("seq2",)))
    label(LabelRun(dataset=src, labels=LabelConfig(workers=1, progress=False)))
    out = run(DegradeConfig(dataset=src, out=tmp_path / "out", sequences=("seq2",), window=4, period=6, segment=2,
                            workers=1))
    df = read_labels(out / "labels.parquet")
    assert set(df.sequence) == {"seq1", "seq2", "seq2_d0"}
    deg = df[df.sequence == "seq2_d0"]
    assert len(deg) == 2 * 4  # 4-frame window, 2 cameras
    assert (deg.n_good >= -1).all() and (deg.n_good >= 0).sum() == 2 * 3  # the window's last frame has no label
    assert len(list((out / "seq2_d0" / rig.names[0]).glob("*.png"))) == 4
    assert (out / "seq1").is_dir() and (out / "rig.yaml").exists()
