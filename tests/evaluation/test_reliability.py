"""An evaluation is redone when what it was computed from changes, even with the same names and mtimes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from learning_toy import make_toy_dataset
from mucaslam.evaluation.evaluate import EvaluateConfig
from mucaslam.evaluation.evaluate import run as evaluate
from mucaslam.train.features import FeatureTrainConfig
from mucaslam.train.features import run as train_features


def _replace_keeping_mtime(path: Path, data: bytes) -> None:
    st = path.stat()
    path.write_bytes(data)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("eval")
    data = make_toy_dataset(root / "data", frames=8)
    base = dict(dataset=data, feature_width=64, epochs=2, batch_sets=4, workers=1)
    a = train_features(FeatureTrainConfig(out=root / "a", seed=0, **base))  # type: ignore[arg-type]
    b = train_features(FeatureTrainConfig(out=root / "b", seed=5, **base))  # type: ignore[arg-type]
    return data, a, b


def test_retrained_weights_with_the_same_mtime_are_evaluated_again(runs: tuple[Path, Path, Path],
                                                                   tmp_path: Path) -> None:
    data, a, b = runs
    model = tmp_path / "model.safetensors"
    model.write_bytes((a / "model.safetensors").read_bytes())
    model.with_suffix(".json").write_bytes((a / "model.json").read_bytes())
    cfg = EvaluateConfig(model=model, dataset=data, out=tmp_path / "eval")
    out = evaluate(cfg)
    first = json.loads((out / "evaluation.json").read_text())["ranking"]["network"]
    mtime = (out / "evaluation.json").stat().st_mtime_ns
    evaluate(cfg)
    assert (out / "evaluation.json").stat().st_mtime_ns == mtime  # unchanged inputs: a checked skip
    _replace_keeping_mtime(model, (b / "model.safetensors").read_bytes())
    evaluate(cfg)
    second = json.loads((out / "evaluation.json").read_text())["ranking"]["network"]
    assert second != first


def test_relabelled_data_with_the_same_size_and_mtime_is_evaluated_again(runs: tuple[Path, Path, Path],
                                                                       tmp_path: Path) -> None:
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    data, a, _ = runs
    labels = tmp_path / "labels.parquet"
    labels.write_bytes((data / "labels.parquet").read_bytes())
    cfg = EvaluateConfig(model=a / "model.safetensors", dataset=data, labels=labels, out=tmp_path / "eval")
    first = json.loads((evaluate(cfg) / "evaluation.json").read_text())["ranking"]["network"]
    table = pq.read_table(labels)
    good = table.column("n_good")
    relabelled = table.set_column(table.schema.get_field_index("n_good"), "n_good",
                                  pc.if_else(pc.greater_equal(good, 0), pc.subtract(900, good), good))
    pq.write_table(relabelled, tmp_path / "new.parquet")
    _replace_keeping_mtime(labels, (tmp_path / "new.parquet").read_bytes())
    second = json.loads((evaluate(cfg) / "evaluation.json").read_text())["ranking"]["network"]
    assert second["spearman"] == pytest.approx(-first["spearman"], abs=1e-9)
