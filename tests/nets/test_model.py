import logging

import pytest
import torch

from backbone_reference import reference_state
from mucaslam.core.errors import ModelError
from mucaslam.nets.checkpoint import (
    input_config_of,
    load_checkpoint,
    load_model,
    model_from_state,
    save_checkpoint,
    save_safetensors,
)
from mucaslam.nets.cnn import (
    PRESETS,
    Backbone,
    Head,
    ScoringNet,
    build_model,
    parameter_count,
    score,
    score_threshold,
    scores,
)
from mucaslam.nets.sidecar import read_sidecar


@pytest.fixture(autouse=True)
def _empty_torch_home(tmp_path, monkeypatch):
    """No ImageNet file: pretrained presets must fall back to random init without any download."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))


def _conv(cin, cout, k):
    return cin * cout * k * k


def _bn(c):
    return 2 * c


def _basic_block(cin, cout, downsample):
    n = _conv(cin, cout, 3) + _bn(cout) + _conv(cout, cout, 3) + _bn(cout)
    return n + (_conv(cin, cout, 1) + _bn(cout) if downsample else 0)


def expected_resnet18_paper_params():
    """ResNet-18 convolutional part (He et al., Table 1) + the paper's head FC512-ReLU-FC512-ReLU-FC2."""
    n = _conv(3, 64, 7) + _bn(64)
    for cin, cout in ((64, 64), (64, 128), (128, 256), (256, 512)):
        n += _basic_block(cin, cout, downsample=cin != cout) + _basic_block(cout, cout, downsample=False)
    head = (512 * 512 + 512) + (512 * 512 + 512) + (512 * 2 + 2)
    return n + head


def test_resnet18_paper_shape_and_parameter_count(caplog):
    with caplog.at_level(logging.WARNING, logger="mucaslam.nets.cnn"):
        model = build_model("resnet18-paper")
        build_model("resnet18-paper")
    assert sum("random init" in r.getMessage() for r in caplog.records) <= 1
    cfg = model.config
    assert (cfg.width, cfg.height, cfg.color.value, cfg.hidden) == (224, 224, "rgb", (512, 512))
    assert cfg.head is Head.CLASSIFY
    assert parameter_count(model) == expected_resnet18_paper_params() == 11_702_850
    model.eval()
    with torch.no_grad():
        out = model(torch.randn(2, 3, 224, 224))
    assert out.shape == (2, 2)
    p = scores(out)
    assert torch.allclose(p, torch.softmax(out, 1)[:, 1]) and ((p >= 0) & (p <= 1)).all()


@pytest.mark.parametrize("preset", sorted(set(PRESETS) - {"resnet18-paper"}))
def test_light_presets_forward(preset):
    model = build_model(preset).eval()
    c = model.config
    with torch.no_grad():
        out = model(torch.randn(3, c.color.channels, c.height, c.width))
    assert out.shape == (3, 2)
    if c.backbone is not Backbone.RESNET18:
        assert parameter_count(model) < expected_resnet18_paper_params() / 5


def test_overrides_regress_head_and_grey():
    model = build_model("resnet18-low", head="regress", color="grey", width=64, height=48).eval()
    assert model.config.mean == (0.449,) and model.backbone.conv1.in_channels == 1
    out = model(torch.randn(2, 1, 48, 64))
    assert out.shape == (2, 1)
    assert score(out[0]) == pytest.approx(out[0, 0].item())
    assert score_threshold(model.config) == pytest.approx(torch.log1p(torch.tensor(350.0)).item())
    with pytest.raises(ModelError):
        build_model("no-such-preset")
    with pytest.raises(ModelError):
        build_model("tiny-cnn", hiden=(3,))


def test_weights_file_initialises_backbone(tmp_path):
    from mucaslam.nets.backbones import MobileNetV3Small

    state = reference_state(MobileNetV3Small().state_dict())  # a file laid out as torchvision's
    torch.save(state, tmp_path / "mnv3.pth")
    model = build_model("mobilenetv3-small", weights=tmp_path / "mnv3.pth")
    assert torch.equal(model.backbone.features[0][0].weight, state["features.0.0.weight"])
    with pytest.raises(ModelError, match="does not exist"):
        build_model("mobilenetv3-small", weights=tmp_path / "missing.pth")
    with pytest.raises(ModelError, match="do not fit the resnet18 backbone"):
        build_model("resnet18-low", weights=tmp_path / "mnv3.pth")


def test_checkpoint_roundtrip_weights_only_strict(tmp_path):
    model = build_model("tiny-cnn", width=64, height=48)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(4, 1, 48, 64)).sum().backward()
    opt.step()
    path = save_checkpoint(tmp_path / "c.pt", model, opt, epoch=3, step=42, train_config={"lr": 1e-3}, finished=True)
    raw = torch.load(path, weights_only=True)  # plain tensors and strings only
    assert raw["format"] == "mucaslam-checkpoint/1"
    ckpt = load_checkpoint(path)
    assert (ckpt.epoch, ckpt.step, ckpt.finished, ckpt.train_config["lr"]) == (3, 42, True, 1e-3)
    assert ckpt.model_config == model.config
    again = load_model(path)
    x = torch.randn(2, 1, 48, 64)
    model.eval()
    assert torch.allclose(again(x), model(x))
    bad = dict(ckpt.model_state)
    bad.pop(next(iter(bad)))
    with pytest.raises(ModelError):
        model_from_state(ckpt.model_config, bad)


def test_safetensors_and_sidecar(tmp_path):
    model = build_model("tiny-cnn", head="regress").eval()
    path = save_safetensors(model, tmp_path / "model", training={"data": "x"})
    assert path.suffix == ".safetensors" and path.with_suffix(".json").exists()
    side = read_sidecar(path)
    assert side["preset"] == "tiny-cnn" and side["head"] == "regress" and side["training"] == {"data": "x"}
    assert input_config_of(path) == model.config.preprocess
    again = load_model(path)
    x = torch.randn(2, 1, 96, 128)
    assert torch.allclose(again(x), model(x))
    assert torch.allclose(ScoringNet(again)(x), model(x)[:, 0])
