"""A model's sidecar must describe the ONNX graph and the network beside it: checked at load, not at a frame."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from mucaslam.core.errors import ModelError, SelectorError
from mucaslam.select.selector import Selector

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def tiny_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mucaslam.nets.checkpoint import save_safetensors
    from mucaslam.nets.cnn import build_model
    from mucaslam.nets.export import ExportConfig, run

    torch.manual_seed(0)
    net = build_model("tiny-cnn", width=32, height=24, conv_channels=(4, 8), hidden=(8,)).eval()
    root = tmp_path_factory.mktemp("model")
    st = save_safetensors(net, root / "tiny.safetensors", training={"data": "none (test)"})
    return run(ExportConfig(checkpoint=st, out=root / "tiny.onnx"))


def _copy_with_sidecar(onnx: Path, folder: Path, **changes: object) -> Path:
    folder.mkdir()
    copy = Path(shutil.copy(onnx, folder / onnx.name))
    sidecar = json.loads(onnx.with_suffix(".json").read_text())
    for dotted, value in changes.items():
        node = sidecar
        *parents, leaf = dotted.split("__")
        for key in parents:
            node = node[key]
        node[leaf] = value
    copy.with_suffix(".json").write_text(json.dumps(sidecar))
    return copy


def test_an_onnx_graph_unlike_its_sidecar_input_is_refused_at_load(tiny_onnx: Path, tmp_path: Path) -> None:
    bad = _copy_with_sidecar(tiny_onnx, tmp_path / "m", input__width=160, input__height=120,
                             model_config__width=160, model_config__height=120)
    with pytest.raises(SelectorError) as err:
        Selector.load(bad)
    text = str(err.value)
    assert "\n" not in text and "1x24x32" in text and "1x120x160" in text and str(bad) in text


@pytest.mark.parametrize(("changes", "message"), [
    ({"preset": "resnet18-paper"}, "preset is 'resnet18-paper' but model_config.preset is 'tiny-cnn'"),
    ({"input__width": 160}, "input.width is 160 but model_config.width is 32"),
    ({"input__color": "rgb", "input__mean": [0.5] * 3, "input__std": [0.2] * 3},
     "input.color is 'rgb' but model_config.color is 'grey'"),
])
def test_a_sidecar_contradicting_its_model_config_is_refused(tiny_onnx: Path, tmp_path: Path,
                                                             changes: dict[str, object], message: str) -> None:
    bad = _copy_with_sidecar(tiny_onnx, tmp_path / "m", **changes)
    with pytest.raises(ModelError, match=message):
        Selector.load(bad)


def test_the_exported_pair_still_loads(tiny_onnx: Path) -> None:
    assert Selector.load(tiny_onnx).meta.preset == "tiny-cnn"
