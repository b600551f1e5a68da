"""``mucaslam fit`` end to end on a small real subset, and the shipped default on real JPEG frames."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mucaslam.fit.stage import FitConfig, run
from mucaslam.select.selector import Selector
from mucaslam.sources.images import read_image

REAL = Path(__file__).resolve().parents[1] / "data" / "real"  # subsets of two real sequences (README: licences)


def _subset(tmp: Path, name: str, frames: int) -> Path:
    """The first ``frames`` frames of one real sequence as a folder dataset."""
    src = REAL / name
    if not src.exists():
        pytest.skip(f"real test frames {src} are not in this checkout")
    root = tmp / "rec"
    (root / "seq" / "cam0").mkdir(parents=True)
    shutil.copy(src / "rig.yaml", root / "rig.yaml")
    for f in sorted((src / "seq" / "cam0").glob("*.jpg"))[:frames]:
        shutil.copy(f, root / "seq" / "cam0" / f.name)
    return root


def test_fit_end_to_end_resumes_and_selects(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    data = _subset(tmp_path, "corridor_sparse", 30)
    # threshold 100: every corridor frame has fewer than 350 good features, and a one-class fit is refused
    cfg = FitConfig(dataset=data, out=tmp_path / "model", epochs=2, members=1, photo_sets=0, real_sets=6, workers=1,
                    threshold=100)
    out = run(cfg)
    report = json.loads((out / "report.json").read_text())
    assert report["held_out"] == {"sequences": [], "tail": 0.2, "frames": 6}
    assert {"fitted", "default", "fast-320", "gradient"} <= set(report["methods"])
    assert "| fitted |" in (out / "report.md").read_text()
    assert set(report["verdict"]["against"]) == {"default", "fast-320"}
    assert "Verdict: the fitted model is" in (out / "report.md").read_text()
    sidecar = json.loads((out / "model.json").read_text())
    assert sidecar["training"]["frames"]["train"] == 23 and sidecar["training"]["frames"]["real_views"] == 36
    caplog.clear()
    with caplog.at_level("INFO", logger="mucaslam.fit.stage"):
        run(cfg)  # every step is up to date now
    assert sum("up to date" in r.getMessage() for r in caplog.records) == 3
    selector = Selector.load(out)
    frames = [read_image(p) for p in sorted((data / "seq" / "cam0").glob("*.jpg"))[:6]]
    scores = selector.score_images(frames)
    assert scores.shape == (6,) and np.isfinite(scores).all()


def test_shipped_default_scores_real_jpeg_frames_of_two_sizes() -> None:
    selector = Selector.load(None)
    corridor = sorted((REAL / "corridor_sparse" / "seq" / "cam0").glob("*.jpg"))
    desk = sorted((REAL / "tum_fr2_desk" / "seq" / "cam0").glob("*.jpg"))
    frames = [read_image(corridor[0]), read_image(desk[0])]
    assert frames[0].shape == (384, 512, 3) and frames[1].shape[:2] == (480, 640)
    scores = selector.score_images(frames)
    assert np.isfinite(scores).all()
    # the textured TUM desk (labelled 500-700 good features) above the low-texture corridor (under 150)
    assert scores[1] > scores[0]


def test_fit_on_all_black_frames_is_refused_before_training(tmp_path: Path) -> None:
    from mucaslam.core.errors import TrainError
    from mucaslam.core.rig import default_rig
    from mucaslam.sources.folder import FolderWriter

    writer = FolderWriter(tmp_path / "black", default_rig(2, width=64, height=48))
    for cam in ("cam0", "cam1"):
        for k in range(6):
            writer.write("seq1", cam, 1_700_000_000 * 10**9 + k * 50_000_000, np.zeros((48, 64), np.uint8))
    cfg = FitConfig(dataset=tmp_path / "black", out=tmp_path / "model", epochs=1, members=1, photo_sets=0,
                    real_sets=0, workers=1)
    with pytest.raises(TrainError, match=r"all \d+ labelled frames have n_good 0"):
        run(cfg)
    assert not (tmp_path / "model" / "model.onnx").exists()


def test_verdict_names_every_metric_where_the_fit_loses() -> None:
    from mucaslam.fit.stage import verdict

    base = {"pct_of_oracle_rig": 97.0, "pct_of_oracle_within": 80.0, "pairwise_within": 0.8, "spearman": 0.8}
    better = verdict({"fitted": {k: v + 1 for k, v in base.items()}, "default": base, "fast-320": base})
    assert better["better"] and better["against"]["default"]["spearman"] == pytest.approx(1.0)
    worse = verdict({"fitted": dict(base, pct_of_oracle_rig=float("nan"), spearman=0.7), "default": base,
                     "fast-320": dict(base, pairwise_within=0.9)})
    assert not worse["better"] and "pct_of_oracle_rig" not in worse["against"]["default"]
    assert "spearman 0.7 < default 0.8" in worse["summary"] and "pairwise_within 0.8 < fast-320 0.9" in worse["summary"]
