"""experiments/temporal_loso.py holds every sequence of a one-camera and a rig dataset out in turn, and --final
fits one variant on all of them into a model the selector opens with its history; temporal_summary tables it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def two_datasets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from learning_toy import make_toy_dataset

    root = tmp_path_factory.mktemp("loso")
    real = make_toy_dataset(root / "real", sequences=("a", "b"), cameras=("cam0",), frames=14, seed=1)
    rig = make_toy_dataset(root / "rig", sequences=("seq1", "seq2"), frames=8, seed=2)
    return real, rig


def test_every_sequence_is_a_fold_and_the_summary_tables_them(two_datasets, script, tmp_path: Path) -> None:
    pytest.importorskip("skimage", reason="photo sets are cut from scikit-image's photos (synth extra)")
    real, rig = two_datasets
    out = tmp_path / "loso.json"
    loso = script("temporal_loso")
    assert loso.main([str(real), str(rig), "--photo-sets", "1", "--epochs", "1", "--work", str(tmp_path / "w"),
                      "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["folds"]) == {"a", "b", "rig/seq1", "rig/seq2"}
    assert result["folds"]["a"]["kind"] == "stream" and result["folds"]["rig/seq1"]["kind"] == "rig"
    methods = result["folds"]["rig/seq1"]["methods"]
    assert {"fast-320", "shipped default", "+ diff", "+ diff, history removed"} <= set(methods)
    assert 0.0 <= methods["+ diff"]["pct_of_oracle"] <= 100.0
    assert "mean_pairwise" in result["pooled_out_of_fold"]["+ diff"]
    tables = tmp_path / "tables.json"
    assert script("temporal_summary").main([str(out), str(out), "--out", str(tables)]) == 0
    made = json.loads(tables.read_text())["tables"]
    assert made[1]["columns"][-2:] == ["mean over folds", "every fold's sets pooled"] and len(made[1]["columns"]) == 7
    assert made[-1]["columns"][1] == "pairwise across sequences" and made[0]["title"] == "summary over the folds"
    assert made[0]["columns"][1] == "real folds (2): pairwise within"


def test_final_fit_is_a_temporal_model_the_selector_runs_with_history(two_datasets, script, tmp_path: Path) -> None:
    pytest.importorskip("skimage", reason="photo sets are cut from scikit-image's photos (synth extra)")
    pytest.importorskip("onnxruntime")
    from mucaslam.select.selector import Selector

    real, rig = two_datasets
    final = tmp_path / "final"
    assert script("temporal_loso").main([str(real), str(rig), "--photo-sets", "1", "--epochs", "1", "--work",
                                         str(tmp_path / "w"), "--final", str(final), "--members", "2"]) == 0
    sidecar = json.loads((final / "model.json").read_text())
    assert sidecar["input"]["temporal"]["inputs"] == ["log_diff"]
    assert sidecar["architecture"]["members"] == 2 and sidecar["export"]["passed"]
    assert sidecar["training"]["sequences"] == ["a", "b", "rig/seq1", "rig/seq2"]
    assert set(sidecar["input"]["temporal"]["frame_period_s"]) == {"min", "median", "max"}
    for backend in ("numpy", "onnx"):
        selector = Selector.load(final / "model.onnx", backend=backend)
        assert selector.history is not None
        frames = {"x": np.full((72, 96), 100, np.uint8), "y": np.full((72, 96), 140, np.uint8)}
        assert all(np.isfinite(s.score) for s in selector.score(frames))
        assert all(np.isfinite(s.score) for s in selector.score(frames))
        assert selector.history.counts["with_history"] == 2 and selector.history.counts["first"] == 2
