"""ResNet-18 and MobileNetV3-Small feature extractors, laid out as torchvision lays them out.

The parameter names, shapes and forward passes match ``torchvision.models.resnet18`` and
``mobilenet_v3_small`` with their classification layer removed, so torchvision's ImageNet files
(``resnet18-f37072fd.pth``, ``mobilenet_v3_small-047dcff4.pth``) load into them with ``strict=True``.
They live here so the package needs torch alone: torchvision's PyPI wheels come only with a CUDA build of
torch on x86_64 Linux, several GB that a small robot computer and CI do not need.
``tests/nets/test_backbones.py`` holds both to a reference that torchvision itself produced.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from mucaslam.core.errors import ModelError

__all__ = ["MobileNetV3Small", "ResNet18", "grey_conv"]


def _kaiming_init(module: nn.Module) -> None:
    """torchvision's initialisation: He-normal convs (fan out), unit norms, small normal linears."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d | nn.GroupNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0, 0.01)
            nn.init.zeros_(m.bias)


def grey_conv(conv: nn.Conv2d) -> nn.Conv2d:
    """The same conv on one input channel; weights summed over RGB so grey input keeps its response."""
    if conv.in_channels != 3 or conv.groups != 1:
        raise ModelError(f"grey_conv takes an RGB stem conv (3 input channels, groups 1), got {conv.in_channels} "
                         f"input channels and groups {conv.groups}: call it on a backbone's first conv")
    grey = nn.Conv2d(
        1, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,  # type: ignore[arg-type]
        dilation=conv.dilation, bias=conv.bias is not None, padding_mode=conv.padding_mode,  # type: ignore[arg-type]
        device=conv.weight.device, dtype=conv.weight.dtype,
    )
    with torch.no_grad():
        grey.weight.copy_(conv.weight.sum(dim=1, keepdim=True))
        if conv.bias is not None and grey.bias is not None:
            grey.bias.copy_(conv.bias)
    return grey


# --- ResNet-18 -------------------------------------------------------------------------------------


class _BasicBlock(nn.Module):
    """Two 3x3 convs with a shortcut; the shortcut is a strided 1x1 conv + norm where the shape changes."""

    def __init__(self, inplanes: int, planes: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample: nn.Module | None = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(inplanes, planes, 1, stride=stride, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        result: torch.Tensor = self.relu(out + identity)
        return result


class ResNet18(nn.Module):
    """``(B, C, H, W) -> (B, 512)``: the convolutional part of ResNet-18 and global average pooling."""

    out_features = 512

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = self._stage(64, 64, 1)
        self.layer2 = self._stage(64, 128, 2)
        self.layer3 = self._stage(128, 256, 2)
        self.layer4 = self._stage(256, 512, 2)
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        _kaiming_init(self)

    def to_grey(self) -> None:
        """Take one grey channel: the first conv's (pretrained) weights summed over RGB."""
        self.conv1 = grey_conv(self.conv1)

    @staticmethod
    def _stage(inplanes: int, planes: int, stride: int) -> nn.Sequential:
        return nn.Sequential(_BasicBlock(inplanes, planes, stride), _BasicBlock(planes, planes, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)


# --- MobileNetV3-Small ---------------------------------------------------------------------------

# (kernel, expanded channels, output channels, squeeze-excitation, hard-swish, stride) per block,
# from the MobileNetV3 paper's Table 2; the input of each block is the previous block's output.
_SMALL_BLOCKS: tuple[tuple[int, int, int, bool, bool, int], ...] = (
    (3, 16, 16, True, False, 2),
    (3, 72, 24, False, False, 2),
    (3, 88, 24, False, False, 1),
    (5, 96, 40, True, True, 2),
    (5, 240, 40, True, True, 1),
    (5, 240, 40, True, True, 1),
    (5, 120, 48, True, True, 1),
    (5, 144, 48, True, True, 1),
    (5, 288, 96, True, True, 2),
    (5, 576, 96, True, True, 1),
    (5, 576, 96, True, True, 1),
)
_STEM_CHANNELS = 16
_LAST_CHANNELS = 576


def _round_to_eight(value: float) -> int:
    """The nearest multiple of 8 at or above 90 % of ``value`` (MobileNet's channel rounding)."""
    rounded = max(8, int(value + 4) // 8 * 8)
    return rounded + 8 if rounded < 0.9 * value else rounded


def _conv_norm(
    in_ch: int, out_ch: int, kernel: int, stride: int = 1, groups: int = 1,
    activation: Callable[[], nn.Module] | None = None,
) -> nn.Sequential:
    """Conv (no bias) + batch norm (MobileNetV3's eps and momentum) + optional activation."""
    layers: list[nn.Module] = [
        nn.Conv2d(in_ch, out_ch, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False),
        nn.BatchNorm2d(out_ch, eps=0.001, momentum=0.01),
    ]
    if activation is not None:
        layers.append(activation())
    return nn.Sequential(*layers)


class _SqueezeExcitation(nn.Module):
    """Channel gates from the pooled input: 1x1 conv, ReLU, 1x1 conv, hard sigmoid."""

    def __init__(self, channels: int, squeeze: int) -> None:
        super().__init__()
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc1 = nn.Conv2d(channels, squeeze, 1)
        self.fc2 = nn.Conv2d(squeeze, channels, 1)
        self.activation = nn.ReLU()
        self.scale_activation = nn.Hardsigmoid()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale: torch.Tensor = self.scale_activation(self.fc2(self.activation(self.fc1(self.avgpool(x)))))
        return x * scale


class _InvertedResidual(nn.Module):
    """Expand (1x1, skipped when it would not widen), depthwise, optional gates, project (1x1, linear)."""

    def __init__(
        self, in_ch: int, kernel: int, expanded: int, out_ch: int, gated: bool, hard: bool, stride: int
    ) -> None:
        super().__init__()
        act: Callable[[], nn.Module] = nn.Hardswish if hard else nn.ReLU
        layers: list[nn.Module] = []
        if expanded != in_ch:
            layers.append(_conv_norm(in_ch, expanded, 1, activation=act))
        layers.append(_conv_norm(expanded, expanded, kernel, stride, groups=expanded, activation=act))
        if gated:
            layers.append(_SqueezeExcitation(expanded, _round_to_eight(expanded / 4)))
        layers.append(_conv_norm(expanded, out_ch, 1))
        self.block = nn.Sequential(*layers)
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.block(x)
        return out + x if self.residual else out


class MobileNetV3Small(nn.Module):
    """``(B, C, H, W) -> (B, 576)``: MobileNetV3-Small's feature layers and global average pooling."""

    out_features = _LAST_CHANNELS

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__()
        layers: list[nn.Module] = [_conv_norm(in_channels, _STEM_CHANNELS, 3, 2, activation=nn.Hardswish)]
        prev = _STEM_CHANNELS
        for kernel, expanded, out_ch, gated, hard, stride in _SMALL_BLOCKS:
            layers.append(_InvertedResidual(prev, kernel, expanded, out_ch, gated, hard, stride))
            prev = out_ch
        layers.append(_conv_norm(prev, _LAST_CHANNELS, 1, activation=nn.Hardswish))
        self.features = nn.Sequential(*layers)
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        _kaiming_init(self)

    def to_grey(self) -> None:
        """Take one grey channel: the first conv's (pretrained) weights summed over RGB."""
        stem = self.features[0]
        if not isinstance(stem, nn.Sequential) or not isinstance(stem[0], nn.Conv2d):
            raise ModelError("MobileNetV3Small's first layer is not a Conv2d: call to_grey() on an unmodified backbone")
        stem[0] = grey_conv(stem[0])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.flatten(self.avgpool(self.features(x)), 1)
