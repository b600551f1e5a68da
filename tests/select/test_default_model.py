"""The shipped default model is resolved in one place, for both spellings a caller can use (None, "default")."""

from __future__ import annotations

from pathlib import Path

import pytest

from mucaslam.select.selector import DEFAULT_MODEL, DEFAULT_NAME, is_default_model, resolve_model


def test_none_and_default_name_the_shipped_model(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_model(None) == resolve_model(DEFAULT_NAME) == DEFAULT_MODEL
    assert is_default_model(None) and is_default_model("default") and is_default_model(Path("default"))
    assert resolve_model("runs/x/model.onnx") == Path("runs/x/model.onnx")
    (tmp_path / "default").mkdir()  # a real folder called "default" is that folder, not the shipped model
    assert not is_default_model("default") and resolve_model("default") == Path("default")


def test_shipped_default_loads_and_says_what_it_was_trained_on() -> None:
    """Whatever the shipped model is, its sidecar names its measurements, and a temporal one its trained frame
    periods and one history per camera; every real sequence it trained on carries its source and licence."""
    import json

    from mucaslam.select.selector import Selector

    selector = Selector.load(None)
    sidecar = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    temporal = sidecar["input"].get("temporal")
    assert (selector.history is not None) == (temporal is not None)
    if temporal is not None:
        assert temporal["names"][0] == "t_has_prev" and temporal["inputs"]
        periods = temporal["frame_period_s"]
        assert 0 < periods["min"] <= periods["median"] <= periods["max"]
    real = sidecar["training"].get("real") or {}
    for sequence in real.get("sequences", []):
        source = real["sources"][sequence]
        assert source["licence"] and source["source"], sequence
