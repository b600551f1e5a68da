"""The backbones are torchvision's layout: same names and shapes, same features from the same weights."""

import json

import pytest
import torch

from backbone_reference import REFERENCE, reference_input, reference_state
from mucaslam.core.errors import ModelError
from mucaslam.nets.backbones import MobileNetV3Small, ResNet18, grey_conv

REFERENCE_TABLE = json.loads(REFERENCE.read_text(encoding="utf-8"))


@pytest.mark.parametrize(("name", "backbone"), [("resnet18", ResNet18), ("mobilenet_v3_small", MobileNetV3Small)])
def test_backbone_matches_torchvision(name, backbone):
    reference = REFERENCE_TABLE["backbones"][name]
    net = backbone()
    state = net.state_dict()
    # the same names in the same order with the same shapes: torchvision's ImageNet files load strictly
    assert [(k, list(v.shape)) for k, v in state.items()] == [(k, v) for k, v in reference["shapes"].items()]
    net.load_state_dict(reference_state(state), strict=True)
    with torch.no_grad():
        features = net.eval()(reference_input())
    expected = torch.tensor(reference["features"])
    assert features.shape == expected.shape == (2, backbone.out_features)
    assert torch.allclose(features, expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("backbone", [ResNet18, MobileNetV3Small])
def test_fresh_backbones_start_from_he_init_and_train(backbone):
    torch.manual_seed(0)
    net = backbone()
    first_conv = next(m for m in net.modules() if isinstance(m, torch.nn.Conv2d))
    fan_out = first_conv.out_channels * first_conv.kernel_size[0] * first_conv.kernel_size[1]
    assert first_conv.weight.std().item() == pytest.approx((2.0 / fan_out) ** 0.5, rel=0.15)
    x = torch.randn(4, 3, 48, 64)
    loss = net.train()(x).pow(2).mean()
    loss.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


@pytest.mark.parametrize("backbone", [ResNet18, MobileNetV3Small])
def test_grey_input_sees_what_rgb_saw_of_a_grey_image(backbone):
    net = backbone().eval()
    grey = torch.rand(1, 1, 48, 64)
    with torch.no_grad():
        rgb_features = net(grey.expand(1, 3, 48, 64))
        net.to_grey()
        grey_features = net(grey)
    assert torch.allclose(grey_features, rgb_features, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("backbone", [ResNet18, MobileNetV3Small])
def test_a_second_to_grey_is_refused_with_a_model_error(backbone):
    net = backbone()
    net.to_grey()
    with pytest.raises(ModelError, match="got 1 input channels"):
        net.to_grey()


def test_grey_conv_keeps_dilation_padding_mode_and_dtype():
    rgb = torch.nn.Conv2d(3, 4, 3, padding=2, dilation=2, padding_mode="reflect", dtype=torch.float64)
    grey = grey_conv(rgb)
    assert (grey.in_channels, grey.dilation, grey.padding_mode, grey.weight.dtype) == (1, (2, 2), "reflect",
                                                                                        torch.float64)
    image = torch.rand(1, 1, 9, 9, dtype=torch.float64)
    assert torch.allclose(grey(image), rgb(image.expand(1, 3, 9, 9)))
    with pytest.raises(ModelError, match="groups 3"):
        grey_conv(torch.nn.Conv2d(3, 3, 3, groups=3))
