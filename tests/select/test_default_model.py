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
