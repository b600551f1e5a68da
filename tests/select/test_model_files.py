"""Broken model files give one clear line (a ``MucaslamError``), never a traceback or a silent wrong score."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mucaslam.cli.main import main
from mucaslam.core.errors import MucaslamError
from mucaslam.core.rig import default_rig
from mucaslam.nets.sidecar import ModelMeta
from mucaslam.select.selector import MODELS_DIR, Selector
from mucaslam.sources.folder import FolderWriter


def _model(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in (".onnx", ".safetensors", ".json"):
        shutil.copyfile(MODELS_DIR / f"default{suffix}", folder / f"m{suffix}")
    return folder / "m.safetensors"


def _sidecar(model: Path, edit: Callable[[dict[str, Any]], Any]) -> None:
    path = model.with_suffix(".json")
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))


def _weights(model: Path, edit: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]]) -> None:
    from safetensors.numpy import load_file, save_file

    save_file({k: np.ascontiguousarray(v) for k, v in edit(dict(load_file(str(model)))).items()}, str(model))


def _without(state: dict[str, np.ndarray], suffix: str) -> dict[str, np.ndarray]:
    return {k: v for k, v in state.items() if not k.endswith(suffix)}


def _reshaped(state: dict[str, np.ndarray], suffix: str) -> dict[str, np.ndarray]:
    return {k: (v[:, :-1] if k.endswith(suffix) else v) for k, v in state.items()}


_N = len(json.loads((MODELS_DIR / "default.json").read_text())["input"]["names"])  # the shipped model's inputs
CASES: dict[str, tuple[str, Callable[[Path], None], str]] = {
    "sidecar is a list": ("sidecar", lambda m: _sidecar(m, lambda d: [d]), "JSON object, not list"),
    "architecture is a list": ("sidecar", lambda m: _sidecar(m, lambda d: {**d, "architecture": [1, 2]}),
                               "architecture is a list"),
    "input is a list": ("sidecar", lambda m: _sidecar(m, lambda d: {**d, "input": [1]}), "input is a list"),
    "head banana": ("sidecar", lambda m: _sidecar(m, lambda d: {**d, "head": "banana"}), "head 'banana'"),
    "wrong n_features": ("sidecar", lambda m: _sidecar(m, lambda d: {**d, "architecture": {
        **d["architecture"], "n_features": len(d["input"]["names"]) + 2}}), f"n_features is {_N + 2} but the input "
        f"names {_N}"),
    "missing key": ("weights", lambda m: _weights(m, lambda s: _without(s, "prior_shift")), "lack prior_shift"),
    "missing std": ("weights", lambda m: _weights(m, lambda s: _without(s, ".std")), "lack std"),
    "wrong shape": ("weights", lambda m: _weights(m, lambda s: _reshaped(s, "body.2.weight")), "body.2 has weight"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_broken_model_is_one_clear_error(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, breaks, message = CASES[case]
    model = _model(tmp_path / "model")
    breaks(model)
    with pytest.raises(MucaslamError, match=message):
        Selector.load(model)
    ds = tmp_path / "ds"
    writer = FolderWriter(ds, default_rig(n_cameras=1, width=64, height=48))
    writer.write("seq", "cam0", 1000, np.full((48, 64), 128, np.uint8))
    assert main(["select", str(ds), "--model", str(model), "-o", str(tmp_path / "c.parquet")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("mucaslam: error:") and message in err and "Traceback" not in err


def test_model_meta_refuses_a_list_directly() -> None:
    with pytest.raises(MucaslamError, match="JSON object, not list"):
        ModelMeta.from_sidecar([{"preset": "x"}])  # type: ignore[arg-type]


@pytest.mark.parametrize("case", ["architecture is a list", "head banana", "wrong n_features", "missing key"])
def test_the_torch_backend_refuses_the_same_models(case: str, tmp_path: Path) -> None:
    pytest.importorskip("torch")
    _, breaks, message = CASES[case]
    model = _model(tmp_path / "model")
    breaks(model)
    with pytest.raises(MucaslamError, match=message if case != "missing key" else "prior_shift"):
        Selector.load(model, backend="torch")
