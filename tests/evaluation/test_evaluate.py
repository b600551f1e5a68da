import json
import re

import numpy as np
import pytest

from learning_toy import make_toy_dataset
from mucaslam.core.errors import EvaluateError
from mucaslam.core.metrics import binary_metrics
from mucaslam.evaluation.evaluate import EvaluateConfig, run, table_one
from mucaslam.labels.table import read_frame_table
from mucaslam.nets.cheap_scores import fast_count, gradient_energy
from mucaslam.train.cnn import TrainConfig
from mucaslam.train.cnn import run as train


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    data = make_toy_dataset(root / "data", frames=14, seed=4)
    out = train(TrainConfig(dataset=data, out=root / "run", preset="tiny-cnn", width=48, height=36, batch_size=16,
                            epochs=3, threads=1, progress=False))
    return data, out


def test_cheap_scores_prefer_texture():
    rng = np.random.default_rng(0)
    flat = np.full((120, 160), 128, np.uint8)
    noisy = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    assert fast_count(flat) == 0 and gradient_energy(flat) == 0
    assert fast_count(noisy) > 50 and gradient_energy(noisy) > 1000
    edge = flat.copy()
    edge[:, :10] = noisy[:, :10]  # texture only within the border ORB leaves out
    assert fast_count(edge) > 0 and fast_count(edge, border=12) == 0
    assert fast_count(noisy, border=12) < fast_count(noisy)


def test_table_one_per_camera_by_hand(tmp_path):
    data = make_toy_dataset(tmp_path / "d", cameras=("a", "b"), sequences=("seq1",), frames=5)
    table = read_frame_table(data / "labels.parquet")
    s = (table.n_good / 1000.0).astype(float)
    t1 = table_one(table, s, 350, 0.35)  # a perfect score: n_good / 1000 against 350 / 1000
    assert t1["mean"]["accuracy"] == 1.0 and t1["pooled"]["accuracy"] == 1.0
    flipped = np.where(table.camera == "a", 1 - s, s)
    t1 = table_one(table, flipped, 350, 0.5)
    a = table.camera == "a"
    expected = binary_metrics(table.n_good[a] >= 350, flipped[a], 0.5)
    assert t1["per_camera"]["a"]["f1"] == expected.f1
    assert t1["mean"]["accuracy"] == pytest.approx((expected.accuracy + t1["per_camera"]["b"]["accuracy"]) / 2)


def test_evaluate_writes_report_and_consistent_numbers(trained):
    _data, run_dir = trained
    out = run(EvaluateConfig(model=run_dir))
    res = json.loads((out / "evaluation.json").read_text())
    assert res["sequences"] == ["seq1"] and res["frames"] == 3 * 13
    sw = res["switch"]["seq1"]
    for method in ("network", "fast", "gradient", "random"):
        assert sw[method]["chosen"] <= sw[method]["oracle"] + 1e-9
        assert 0 < sw[method]["pct_of_oracle"] <= 100
    assert sw["network"]["mean_camera"] == sw["random"]["mean_camera"]  # same frames for every method
    assert sw["network"]["chosen"] > sw["network"]["mean_camera"]  # the toy set is learnable
    assert any("cheap" in line for line in res["verdict"])
    refs = res["references"]
    assert set(refs) == {"orb-keypoints", "previous-frame"}
    assert -1 <= refs["previous-frame"]["spearman"] <= 1 and 0 < refs["previous-frame"]["best_f1"] <= 1
    assert np.isnan(refs["orb-keypoints"]["spearman"])  # the toy labels give every frame 1000 keypoints
    assert 0 < res["ranking"]["network"]["best_f1"] <= 1
    assert set(sw) >= {"orb-keypoints", "previous-frame"}
    assert sw["previous-frame"]["n_timestamps"] == sw["network"]["n_timestamps"]  # the same frame sets
    for name in ("report.md", "report.html", "switch_seq1.png", "roc.png", "frame_scores.parquet"):
        assert (out / name).exists(), name
    md = (out / "report.md").read_text()
    assert "Table I" in md and "0.926" in md and "691 / 386" in md and "previous-frame (reference, costs ORB)" in md
    assert "<img src=\"switch_seq1.png\"" in (out / "report.html").read_text()
    stamp = (out / "evaluation.json").stat().st_mtime_ns
    run(EvaluateConfig(model=run_dir))
    assert (out / "evaluation.json").stat().st_mtime_ns == stamp  # skipped: same inputs


def test_temporal_network_is_reported_beside_its_single_frame_cue_and_a_compared_model(tmp_path):
    """One table: the temporal model with its history, the same model with its history removed, a compared
    single-frame model (a previous default), FAST and gradient, on the same frames and frame sets."""
    pytest.importorskip("onnxruntime")
    from mucaslam.train.features import FeatureTrainConfig
    from mucaslam.train.features import run as train_features

    data = make_toy_dataset(tmp_path / "data", frames=12, seed=5)
    common = {"dataset": data, "feature_width": 64, "epochs": 2, "batch_sets": 4, "workers": 1}
    single = train_features(FeatureTrainConfig(out=tmp_path / "single", **common))
    temporal = train_features(FeatureTrainConfig(out=tmp_path / "temporal", temporal=("log_diff",), **common))
    out = run(EvaluateConfig(model=temporal, compare=(str(single / "model.onnx"),), out=tmp_path / "eval"))
    res = json.loads((out / "evaluation.json").read_text())
    rows = ("network", "network, history removed", "compare: single/model.onnx", "fast-fine", "gradient")
    assert set(rows) <= set(res["ranking"]) and set(rows) <= set(res["switch"]["seq1"])
    for m in rows:
        assert 0 < res["switch"]["seq1"][m]["pct_of_oracle"] <= 100
    md = (out / "report.md").read_text()
    assert "| network, history removed |" in md and "chosen by compare: single/model.onnx" in md
    with pytest.raises(EvaluateError, match="does not exist"):
        run(EvaluateConfig(model=temporal, compare=(str(tmp_path / "nope.onnx"),), out=tmp_path / "eval2"))
    (tmp_path / "other" / "single").mkdir(parents=True)
    twin = tmp_path / "other" / "single" / "model.onnx"
    twin.write_bytes((single / "model.onnx").read_bytes())
    with pytest.raises(EvaluateError, match=re.escape("two models get the row 'compare: single/model.onnx'")):
        run(EvaluateConfig(model=temporal, compare=(str(single / "model.onnx"), str(twin)), out=tmp_path / "eval3"))
