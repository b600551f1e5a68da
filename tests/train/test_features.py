import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from learning_toy import make_toy_dataset
from mucaslam.core.errors import TrainError
from mucaslam.core.metrics import grouped_pct_of_oracle
from mucaslam.evaluation.evaluate import EvaluateConfig
from mucaslam.evaluation.evaluate import run as evaluate
from mucaslam.nets.features_mlp import FeatureEnsemble, FeatureNet, fuse, load
from mucaslam.select.selector import Selector
from mucaslam.train.feature_data import photo_sets, set_probabilities
from mucaslam.train.feature_loss import RankLoss, learning_rate, loss_terms
from mucaslam.train.features import FeatureTrainConfig, run


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    root = tmp_path_factory.mktemp("feat")
    data = make_toy_dataset(root / "data", frames=14, seed=3)
    cfg = FeatureTrainConfig(dataset=data, out=root / "run", feature_width=64, epochs=6, batch_sets=4, workers=1)
    return data, cfg, run(cfg)


def test_fit_writes_model_onnx_and_learns_the_toy_set(fitted):
    _data, _cfg, out = fitted
    side = json.loads((out / "model.onnx").with_suffix(".json").read_text())
    assert side["preset"] == "features-mlp" and side["head"] == "regress" and side["input"]["kind"] == "features"
    assert side["export"]["passed"] and side["export"]["parity_max_abs_diff"] <= 1e-4
    history = side["training"]["history"]
    assert [h["epoch"] for h in history] == list(range(1, 7))
    assert history[-1]["spearman"] > 0.6  # sharp noise vs blurred dim frames is easy
    assert (out / "metrics.csv").read_text().count("\n") == 7
    assert side["training"]["key"]["config"]["epochs"] == 6  # the resolved config travels with the model


def test_onnx_and_torch_selectors_agree_on_frames(fitted):
    import cv2

    data, _cfg, out = fitted
    imgs = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted((data / "seq1" / "cam0").glob("*.png"))[:6]]
    onnx = Selector.load(out / "model.onnx").score_images(imgs)
    torch_scores = Selector.load(out / "model.safetensors", backend="torch").score_images(imgs)
    np.testing.assert_allclose(onnx, torch_scores, atol=1e-5)
    assert Selector.load(out).meta.preset == "features-mlp"  # a run folder works too


def test_rerun_is_skipped_and_interrupted_fit_resumes(fitted):
    _data, cfg, out = fitted
    stamp = (out / "model.onnx").stat().st_mtime_ns
    run(cfg)
    assert (out / "model.onnx").stat().st_mtime_ns == stamp
    before, _ = load(out / "model.safetensors")
    (out / "model.json").unlink()  # as if killed after the last checkpoint, before the model was written
    run(cfg)
    after, _ = load(out / "model.safetensors")
    for a, b in zip(before.state_dict().values(), after.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)


def test_evaluate_scores_a_features_run(fitted):
    _data, _cfg, out = fitted
    res = json.loads((evaluate(EvaluateConfig(model=out, workers=1)) / "evaluation.json").read_text())
    assert res["preset"] == "features-mlp" and res["input"].startswith("features")
    assert res["ranking"]["network"]["spearman"] > 0.5


def test_members_make_an_ensemble_of_seeds(fitted, tmp_path):
    import cv2

    data, cfg, single = fitted
    out = run(dataclasses.replace(cfg, out=tmp_path / "ens", members=2))
    net, _ = load(out / "model.safetensors")
    assert isinstance(net, FeatureEnsemble) and len(net.members) == 2
    side = json.loads((out / "model.json").read_text())
    assert side["architecture"]["members"] == 2 and side["export"]["passed"]
    assert [m["seed"] for m in side["training"]["members"]] == [0, 1]
    member0, _ = load(single / "model.safetensors")  # seed 0 alone is the single-model run
    x = torch.rand(5, net.n_features) * 4
    with torch.inference_mode():
        torch.testing.assert_close(net.members[0](x), member0(x))
        torch.testing.assert_close(net(x), (net.members[0](x) + net.members[1](x)) / 2)
    imgs = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted((data / "seq1" / "cam1").glob("*.png"))[:4]]
    np.testing.assert_allclose(Selector.load(out / "model.onnx").score_images(imgs),
                               Selector.load(out / "model.safetensors", backend="torch").score_images(imgs), atol=1e-5)
    fused = fuse(net)  # what model.onnx holds: one MLP with the members side by side
    assert fused is not None and fused.hidden == (64, 64)
    with torch.inference_mode():
        torch.testing.assert_close(fused(x), net(x), atol=1e-5, rtol=1e-5)
    with torch.no_grad():
        net.members[1].mean.add_(1.0)  # members standardised differently cannot share an input layer
    assert fuse(net) is None
    with pytest.raises(TrainError, match="members"):
        run(dataclasses.replace(cfg, out=tmp_path / "none", members=0))


def test_evaluate_takes_the_onnx_export_and_the_shipped_default(fitted, tmp_path):
    import pandas as pd

    data, _cfg, out = fitted
    onnx_dir = evaluate(EvaluateConfig(model=out / "model.onnx", workers=1, out=tmp_path / "onnx"))
    torch_dir = evaluate(EvaluateConfig(model=out, workers=1, out=tmp_path / "torch"))
    a = pd.read_parquet(onnx_dir / "frame_scores.parquet")
    b = pd.read_parquet(torch_dir / "frame_scores.parquet")
    np.testing.assert_allclose(a["network"], b["network"], atol=1e-5)  # same model, two runtimes
    shipped = evaluate(EvaluateConfig(model=Path("default"), dataset=data, sequences=("seq1",), workers=1,
                                      out=tmp_path / "default"))
    res = json.loads((shipped / "evaluation.json").read_text())
    assert res["preset"] == "features-mlp" and res["model"].endswith("default.onnx")


def test_checkpoint_resumes_only_on_the_same_data(tmp_path):
    from mucaslam.labels.table import FrameTable
    from mucaslam.train.features import fit

    rng = np.random.default_rng(0)
    n = 60  # 10 frame sets of 6 cameras
    x = rng.normal(size=(n, 7)).astype(np.float32)
    y = rng.integers(0, 800, n)
    groups = np.repeat(np.arange(10), 6)
    photo = np.zeros(n, bool)
    cams = np.asarray([f"cam{i % 6}" for i in range(n)])
    val = FrameTable(np.full(n, "s"), cams, groups.astype(np.int64), groups.astype(np.int64) * 50, y.astype(np.int64))
    cfg = FeatureTrainConfig(epochs=2, batch_sets=4, prior_feature="")
    names = tuple(f"f{i}" for i in range(7))
    ckpt = tmp_path / "checkpoints" / "last.pt"
    _, first = fit(cfg, (x, y, groups, photo), x, val, 350.0, tmp_path, names=names)
    stamp = ckpt.stat().st_mtime_ns
    _, resumed = fit(cfg, (x, y, groups, photo), x, val, 350.0, tmp_path, names=names)
    assert resumed == first and ckpt.stat().st_mtime_ns == stamp  # resumed after the last epoch: nothing refitted
    y2 = (y + 100) % 800  # relabelled: the same config must not resume from the old fit
    _, refit = fit(cfg, (x, y2, groups, photo), x, val, 350.0, tmp_path, names=names)
    assert ckpt.stat().st_mtime_ns != stamp
    assert [h["epoch"] for h in refit] == [1, 2] and refit[0]["fit_loss"] != first[0]["fit_loss"]


def test_missing_labels_are_a_clear_error(tmp_path):
    with pytest.raises(TrainError, match="mucaslam label"):
        run(FeatureTrainConfig(dataset=tmp_path, out=tmp_path / "run"))


def test_ranking_loss_counts_only_same_set_pairs_beyond_the_margin():
    target = torch.tensor([1.0, 3.0, 1.0, 3.0])
    groups = torch.tensor([0, 0, 1, 1])
    right = torch.tensor([0.0, 5.0, 0.0, 5.0])
    wrong = torch.tensor([5.0, 0.0, 5.0, 0.0])
    pair = RankLoss.PAIRWISE
    assert loss_terms(right, target, groups, pair)[1] < 0.01 < loss_terms(wrong, target, groups, pair)[1]
    _, none = loss_terms(wrong, target, torch.tensor([0, 1, 2, 3]), pair)  # no two frames share a set
    assert float(none) == 0.0
    lw = RankLoss.LISTWISE
    assert loss_terms(right, target, groups, lw)[1] < loss_terms(wrong, target, groups, lw)[1]
    # listwise: a set's loss does not depend on where its scores sit, only on their differences
    shifted = loss_terms(right + torch.tensor([0.0, 0.0, 7.0, 7.0]), target, groups, lw)[1]
    torch.testing.assert_close(shifted, loss_terms(right, target, groups, lw)[1])


def test_pure_helpers():
    assert learning_rate(0, 100, 1e-3) == pytest.approx(1e-3)
    assert learning_rate(100, 100, 1e-3) == pytest.approx(0.0)
    p = set_probabilities(np.array([True, False, False, False]), 0.5)
    assert p is not None and p[0] == pytest.approx(0.5) and p.sum() == pytest.approx(1.0)
    assert set_probabilities(np.array([False, False]), 0.5) is None
    n_good = np.array([10, 50, 30, 0])
    groups = np.array([0, 0, 1, 1])
    assert grouped_pct_of_oracle(np.array([0.0, 1.0, 1.0, 0.0]), n_good, groups) == pytest.approx(100.0)
    assert grouped_pct_of_oracle(np.array([1.0, 0.0, 0.0, 1.0]), n_good, groups) == pytest.approx(12.5)


def test_photo_sets_are_labelled_grouped_and_cached(tmp_path):
    from mucaslam.nets.measurements import FeatureConfig

    pytest.importorskip("skimage")
    cfg = FeatureConfig(width=160)
    x, y, g = photo_sets(2, 0, 1.0, cfg, tmp_path, workers=1)
    assert x.shape[0] == y.shape[0] == g.shape[0] == 12 and list(g) == [0] * 6 + [1] * 6
    assert (y >= 0).all() and y.max() > 0
    x2, y2, _ = photo_sets(2, 0, 1.0, cfg, tmp_path, workers=1)
    np.testing.assert_array_equal(x, x2)
    np.testing.assert_array_equal(y, y2)


def test_feature_net_standardises_inside_the_graph():
    net = FeatureNet(3, (4,))
    net.set_standardisation(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([2.0, 0.0, 1.0]))
    assert net.std.tolist() == [2.0, 1.0, 1.0]  # a constant feature is not divided by zero
    assert net(torch.zeros(5, 3)).shape == (5,)


def test_export_redoes_a_features_model(fitted, tmp_path):
    from mucaslam.nets.export import ExportConfig
    from mucaslam.nets.export import run as export

    _data, _cfg, out = fitted
    onnx = export(ExportConfig(checkpoint=out / "model.safetensors", out=tmp_path / "again.onnx"))
    side = json.loads(onnx.with_suffix(".json").read_text())
    assert side["export"]["passed"] and side["preset"] == "features-mlp"
    x = np.random.default_rng(0).normal(size=(4, side["architecture"]["n_features"])).astype(np.float32)
    from mucaslam.select.backend_onnx import OnnxBackend

    np.testing.assert_allclose(OnnxBackend(onnx).run(x), OnnxBackend(out / "model.onnx").run(x), atol=1e-6)


def test_fit_keeps_the_best_validation_epoch_and_warns_when_validation_falls(tmp_path, caplog):
    import logging

    from mucaslam.train.dataset import FrameTable
    from mucaslam.train.features import KeepEpoch, fit, kept_epoch, validation_metrics

    rng = np.random.default_rng(1)
    n = 240  # 40 frame sets of 6
    x = rng.normal(size=(n, 3)).astype(np.float32)
    y = np.exp(4 + x[:, 0]).astype(np.int64)  # training: more is better along x0
    groups = np.repeat(np.arange(40), 6)
    y_val = np.exp(4 + 0.3 * x[:, 0] - x[:, 1] ** 2).astype(np.int64)  # validation rewards x0 only a little
    cams = np.asarray([f"cam{i % 6}" for i in range(n)])
    val = FrameTable(np.full(n, "s"), cams, groups.astype(np.int64), groups.astype(np.int64) * 50, y_val)
    names = ("a", "b", "c")
    cfg = FeatureTrainConfig(epochs=8, batch_sets=8, prior_feature="", lr=3e-2)
    with caplog.at_level(logging.WARNING):
        best_net, history = fit(cfg, (x, y, groups, np.zeros(n, bool)), x, val, 350.0, tmp_path / "b", names)
    last_net, _ = fit(dataclasses.replace(cfg, keep_epoch=KeepEpoch.LAST), (x, y, groups, np.zeros(n, bool)), x,
                      val, 350.0, tmp_path / "l", names)
    values = [h["pct_of_oracle"] for h in history]
    at = kept_epoch(history, KeepEpoch.BEST)
    assert values[at - 1] == max(values) and kept_epoch(history, KeepEpoch.LAST) == len(history)
    with torch.inference_mode():
        kept = validation_metrics(best_net(torch.from_numpy(x)).numpy().astype(np.float64), val, 350.0)
        final = validation_metrics(last_net(torch.from_numpy(x)).numpy().astype(np.float64), val, 350.0)
    assert kept["pct_of_oracle"] == pytest.approx(max(values))
    assert final["pct_of_oracle"] == pytest.approx(values[-1])
    assert at < len(history) and max(values) - values[-1] > 1.0  # this data makes validation fall late
    assert any("validation fell" in r.message and f"keeping epoch {at}" in r.message for r in caplog.records)


def test_temporal_model_trains_and_keeps_history_in_the_selector(tmp_path):
    data = make_toy_dataset(tmp_path / "data", frames=14, seed=4)
    cfg = FeatureTrainConfig(dataset=data, out=tmp_path / "run", feature_width=64, epochs=3, batch_sets=4, workers=1,
                             temporal=("log_diff", "shift", "overlap"))
    out = run(cfg)
    side = json.loads((out / "model.json").read_text())
    temporal = side["input"]["temporal"]
    assert temporal["names"] == ["t_has_prev", "t_log_diff", "t_shift", "t_overlap"] and side["input"]["version"] == 7
    assert temporal["frame_period_s"]["min"] > 0 and side["architecture"]["n_features"] == 11
    sel = Selector.load(out)
    assert sel.history is not None
    from mucaslam.sources import open_dataset

    for fs in list(open_dataset(data).sequence("seq1"))[:5]:
        sel.choose(fs)
    assert sel.history.counts["with_history"] > 0 and sel.history.counts["first"] == len(fs.frames)
    # evaluate feeds a temporal model whole camera streams, as select does, not unrelated frames
    res = json.loads((evaluate(EvaluateConfig(model=out, workers=1, out=tmp_path / "ev")) / "evaluation.json")
                     .read_text())
    assert np.isfinite(res["ranking"]["network"]["spearman"])
    with pytest.raises(TrainError, match="--temporal"):
        run(dataclasses.replace(cfg, temporal=("optical_flow",), out=tmp_path / "bad"))


def test_best_epoch_ties_on_the_oracle_are_broken_by_spearman():
    from mucaslam.train.features import KeepEpoch, kept_epoch

    one_frame_sets = [{"pct_of_oracle": 100.0, "spearman": r} for r in (0.70, 0.76, 0.74, 0.71)]
    assert kept_epoch(one_frame_sets, KeepEpoch.BEST) == 2 and kept_epoch(one_frame_sets, KeepEpoch.LAST) == 4
    assert kept_epoch([{"pct_of_oracle": float("nan"), "spearman": float("nan")}] * 3, KeepEpoch.BEST) == 3
