"""The real-frame harness scores image networks through the Selector, beside the default and the baselines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from learning_toy import make_toy_dataset
from mucaslam.core.errors import EvaluateError
from mucaslam.evaluation.real import RealEvalConfig, pairwise_accuracy, pseudo_rig_sets, run_evaluation
from mucaslam.labels.table import read_frame_table
from mucaslam.select.selector import Selector
from mucaslam.sources import open_dataset
from mucaslam.train.dataset import frame_loader
from mucaslam.train.feature_data import concat_tables, split_tail


def _tiny_cnn(root: Path) -> Path:
    from mucaslam.nets.checkpoint import save_safetensors
    from mucaslam.nets.cnn import build_model

    net = build_model("tiny-cnn", width=32, height=24, conv_channels=(4, 8), hidden=(8,)).eval()
    return save_safetensors(net, root / "tiny.safetensors", training={"data": "none (test)"})


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("real")
    data = make_toy_dataset(root / "data", sequences=("seqA", "seqB"), cameras=("cam0",), frames=14, size=(80, 60))
    return data, _tiny_cnn(root)


def test_image_network_is_scored_like_the_selector_scores_it(toy: tuple[Path, Path]) -> None:
    data, model = toy
    full = read_frame_table(data / "labels.parquet")
    unseen = concat_tables(full.only(["seqA"]), split_tail(full.only(["seqB"]), 0.3)[1])
    result = run_evaluation(RealEvalConfig(dataset=data, models=("default", str(model)), within_sets=4, workers=1,
                                           batch=5), unseen)
    name = f"{model} (tiny-cnn)"
    assert set(result["methods"]) >= {"default", name, "fast-320", "gradient"}
    assert result["frames"] == len(unseen) and result["sources"] == ["seqA", "seqB"]
    cnn = result["methods"][name]
    assert cnn["pairs_across"] > 0 and 0.0 <= cnn["pairwise_across"] <= 1.0
    assert 0.0 < cnn["pct_of_oracle_rig"] <= 100.0
    # the harness's number is the Selector's own ranking of the same decoded frames, not a separate path
    # (a pseudo-rig set holds one frame per source, so all its pairs are across sources)
    load = frame_loader(open_dataset(data), unseen)
    direct = Selector.load(model).score_images([load(i) for i in range(len(unseen))])
    expected, pairs = pairwise_accuracy(np.asarray(direct, np.float64), unseen.n_good, pseudo_rig_sets(unseen))
    assert pairs == cnn["pairs_across"]
    assert cnn["pairwise_across"] == pytest.approx(expected)


def test_missing_labels_name_the_command(tmp_path: Path) -> None:
    with pytest.raises(EvaluateError, match="mucaslam label"):
        run_evaluation(RealEvalConfig(dataset=tmp_path))


def test_the_temporal_default_is_reported_with_and_without_its_history(toy: tuple[Path, Path]) -> None:
    """The shipped temporal default: stream scores through its history, and its single-frame cue beside them."""
    data, _ = toy
    result = run_evaluation(RealEvalConfig(dataset=data, models=("default",), within_sets=4, workers=1, batch=5))
    assert {"default", "default, history removed", "fast-320", "gradient"} <= set(result["methods"])
    assert result["methods"]["default"]["pairs_across"] == result["methods"]["default, history removed"]["pairs_across"]
    assert result["methods"]["default"]["spearman"] != result["methods"]["default, history removed"]["spearman"]
