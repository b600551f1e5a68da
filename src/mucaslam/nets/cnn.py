"""Frame-quality networks: presets, building and scoring (checkpoints and files: :mod:`mucaslam.nets.checkpoint`).

A model is a backbone (features ``(B, F)``) plus an MLP head, built from a frozen :class:`ModelConfig`
that travels inside every checkpoint and sidecar. ``forward`` returns raw outputs: logits ``(B, 2)``
for the ``classify`` head (the paper's 2-way softmax is applied by :func:`scores`, so training uses
cross-entropy on logits: the same model), or ``(B, 1)`` predicted ``log1p(n_good)`` for ``regress``.
Scores are higher-is-better: P(good) for classify, the predicted log-count for regress.

Add a preset with :func:`register_preset`; add a backbone with a builder in ``_BACKBONES``.
Pretrained ImageNet weights are never downloaded: they are read from ``--weights FILE`` or from the
torch hub cache (``$TORCH_HOME/hub/checkpoints/<torchvision file name>``) when that file exists.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mucaslam.core.config import build, opt
from mucaslam.core.errors import ModelError
from mucaslam.nets.backbones import MobileNetV3Small, ResNet18
from mucaslam.nets.preprocess import (
    GREY_MEAN,
    GREY_STD,
    IMAGENET_MEAN,
    IMAGENET_STD,
    ColorMode,
    PreprocessConfig,
)

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "mucaslam-checkpoint/1"


class Backbone(enum.Enum):
    RESNET18 = "resnet18"
    MOBILENET_V3_SMALL = "mobilenet_v3_small"
    TINY_CNN = "tiny_cnn"


class Head(enum.Enum):
    """``classify``: 2-way softmax good/bad (the paper). ``regress``: predicted ``log1p(n_good)``."""

    CLASSIFY = "classify"
    REGRESS = "regress"


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a network; saved in every checkpoint and sidecar."""

    preset: str = opt("resnet18-paper", "preset this config started from")
    backbone: Backbone = opt(Backbone.RESNET18, "feature extractor")
    width: int = opt(224, "input width")
    height: int = opt(224, "input height")
    color: ColorMode = opt(ColorMode.RGB, "grey or rgb input")
    mean: tuple[float, ...] = opt(IMAGENET_MEAN, "per-channel normalisation mean")
    std: tuple[float, ...] = opt(IMAGENET_STD, "per-channel normalisation std")
    head: Head = opt(Head.CLASSIFY, "classify (good/bad softmax) or regress (log1p good-count)")
    hidden: tuple[int, ...] = opt((512, 512), "hidden sizes of the MLP head (each Linear + ReLU)")
    dropout: float = opt(0.0, "dropout before each hidden layer of the head (the paper: none)")
    conv_channels: tuple[int, ...] = opt((16, 32, 64, 128), "tiny_cnn: channels of each conv stage")
    pretrained: bool = opt(True, "start the backbone from ImageNet weights when they are on this machine")
    weights: Path | None = opt(None, "backbone weight file (torchvision state dict); default: torch hub cache")
    threshold: float = opt(350.0, "good-feature count splitting good from bad frames")

    def __post_init__(self) -> None:
        self.preprocess  # noqa: B018 - validates size, colour and normalisation
        if self.head is Head.CLASSIFY and self.threshold < 0:
            raise ModelError(f"threshold must be >= 0, got {self.threshold}")
        if any(h <= 0 for h in self.hidden) or not 0.0 <= self.dropout < 1.0:
            raise ModelError(f"hidden sizes must be positive and dropout in [0, 1): {self.hidden}, {self.dropout}")

    @property
    def preprocess(self) -> PreprocessConfig:
        return PreprocessConfig(width=self.width, height=self.height, color=self.color, mean=self.mean, std=self.std)

    @property
    def outputs(self) -> int:
        return 2 if self.head is Head.CLASSIFY else 1


PRESETS: dict[str, ModelConfig] = {}


def pick_device(name: str = "auto") -> torch.device:
    """The torch device a network runs on: ``auto`` is CUDA when torch sees one, else the CPU; naming CUDA
    without one is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ModelError(f"device {name!r} asked for but torch sees no CUDA device; use --device cpu or auto")
    try:
        return torch.device(name)
    except RuntimeError as err:
        raise ModelError(f"device {name!r} is not a torch device ({err}); use auto, cpu or cuda[:N]") from err


def register_preset(config: ModelConfig) -> ModelConfig:
    """Add a preset under ``config.preset``; names are unique."""
    if config.preset in PRESETS:
        raise ModelError(f"preset {config.preset!r} already exists")
    PRESETS[config.preset] = config
    return config


# The paper's network: 224x224 RGB (ImageNet size and normalisation, which the pretrained weights expect).
register_preset(ModelConfig(preset="resnet18-paper"))
register_preset(ModelConfig(preset="resnet18-low", width=160, height=120))
register_preset(
    ModelConfig(preset="mobilenetv3-small", backbone=Backbone.MOBILENET_V3_SMALL, width=160, height=120, hidden=(256,))
)
register_preset(
    ModelConfig(
        preset="tiny-cnn", backbone=Backbone.TINY_CNN, width=128, height=96, color=ColorMode.GREY,
        mean=GREY_MEAN, std=GREY_STD, hidden=(64,), pretrained=False,
    )
)


def model_config(preset: str, **overrides: Any) -> ModelConfig:
    """The preset's config with ``overrides`` (field names of :class:`ModelConfig`, values or their JSON)."""
    if preset not in PRESETS:
        raise ModelError(f"unknown model preset {preset!r}; choose one of {sorted(PRESETS)}")
    base = PRESETS[preset]
    values = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    values.update({k: v for k, v in overrides.items() if v is not None or k == "weights"})
    if values.get("color") != base.color and "mean" not in overrides:
        grey = ColorMode(values["color"]) is ColorMode.GREY
        values["mean"], values["std"] = (GREY_MEAN, GREY_STD) if grey else (IMAGENET_MEAN, IMAGENET_STD)
    try:
        return build(ModelConfig, values)
    except Exception as err:
        raise ModelError(f"invalid overrides for preset {preset!r}: {err}") from err


# --- backbones -----------------------------------------------------------------------------------

_warned_random: set[str] = set()


def _pretrained_state(cfg: ModelConfig, file_name: str) -> dict[str, torch.Tensor] | None:
    """The ImageNet state dict from ``cfg.weights`` or the hub cache; ``None`` (one warning) if absent."""
    if not cfg.pretrained:
        return None
    path = cfg.weights or Path(torch.hub.get_dir()) / "checkpoints" / file_name
    if cfg.weights is not None and not path.exists():
        raise ModelError(f"weight file {path} does not exist; pass a torchvision state dict or --no-pretrained")
    if not path.exists():
        if cfg.backbone.value not in _warned_random:
            _warned_random.add(cfg.backbone.value)
            log.warning(
                "no ImageNet weights for %s on this machine (looked for %s): the backbone starts from random "
                "init. Copy the torchvision file there or pass --weights FILE (nothing is downloaded).",
                cfg.backbone.value, path,
            )
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ModelError(f"cannot read weight file {path}: {err}") from err
    if not isinstance(state, dict):
        raise ModelError(f"{path} is not a state dict")
    log.info("backbone %s initialised from %s", cfg.backbone.value, path)
    return {k: v for k, v in state.items() if not k.startswith(("fc.", "classifier."))}


def _load_backbone(net: nn.Module, state: Mapping[str, torch.Tensor], cfg: ModelConfig) -> None:
    """ImageNet backbone weights, strictly: a file for another architecture is an error, not a partial load."""
    try:
        net.load_state_dict(dict(state), strict=True)
    except RuntimeError as err:
        where = cfg.weights or "the torch hub cache"
        raise ModelError(
            f"ImageNet weights from {where} do not fit the {cfg.backbone.value} backbone of preset {cfg.preset!r}: "
            f"{str(err).splitlines()[0]}; pass the torchvision file for this backbone"
        ) from err


def _with_imagenet_state(net: nn.Module, cfg: ModelConfig, init: bool, weights_file: str) -> None:
    """Load the pretrained state of the headless backbone from a local torchvision file when asked."""
    state = _pretrained_state(cfg, weights_file) if init else None
    if state is not None:
        _load_backbone(net, state, cfg)


def _resnet18(cfg: ModelConfig, init: bool) -> tuple[nn.Module, int]:
    net = ResNet18()
    _with_imagenet_state(net, cfg, init, "resnet18-f37072fd.pth")
    if cfg.color is ColorMode.GREY:
        net.to_grey()
    return net, ResNet18.out_features


def _mobilenet_v3_small(cfg: ModelConfig, init: bool) -> tuple[nn.Module, int]:
    net = MobileNetV3Small()
    _with_imagenet_state(net, cfg, init, "mobilenet_v3_small-047dcff4.pth")
    if cfg.color is ColorMode.GREY:
        net.to_grey()
    return net, MobileNetV3Small.out_features


class TinyCNN(nn.Module):
    """Conv3x3-BN-ReLU-MaxPool per stage, then global average pooling: ``(B, C, H, W) -> (B, channels[-1])``."""

    def __init__(self, in_channels: int, channels: tuple[int, ...]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        prev = in_channels
        for i, ch in enumerate(channels):
            stride = 2 if i == 0 else 1  # a strided first conv keeps the cost low at full input size
            conv = nn.Conv2d(prev, ch, 3, stride=stride, padding=1, bias=False)
            layers += [conv, nn.BatchNorm2d(ch), nn.ReLU(inplace=True)]
            if i < len(channels) - 1:
                layers.append(nn.MaxPool2d(2))
            prev = ch
        layers += [nn.AdaptiveAvgPool2d(1), nn.Flatten()]
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.body(x)
        return out


def _tiny_cnn(cfg: ModelConfig, init: bool) -> tuple[nn.Module, int]:
    if not cfg.conv_channels:
        raise ModelError("tiny_cnn needs at least one conv stage (conv_channels)")
    return TinyCNN(cfg.color.channels, cfg.conv_channels), cfg.conv_channels[-1]


_BACKBONES: dict[Backbone, Callable[[ModelConfig, bool], tuple[nn.Module, int]]] = {
    Backbone.RESNET18: _resnet18,
    Backbone.MOBILENET_V3_SMALL: _mobilenet_v3_small,
    Backbone.TINY_CNN: _tiny_cnn,
}


class FrameQualityNet(nn.Module):
    """``(B, C, H, W)`` normalised frames -> ``(B, 2)`` logits (classify) or ``(B, 1)`` log-count (regress)."""

    def __init__(self, config: ModelConfig, init_pretrained: bool = True) -> None:
        super().__init__()
        self.config = config
        self.backbone, features = _BACKBONES[config.backbone](config, init_pretrained)
        layers: list[nn.Module] = []
        prev = features
        for size in config.hidden:
            if config.dropout > 0:
                layers.append(nn.Dropout(config.dropout))
            layers += [nn.Linear(prev, size), nn.ReLU(inplace=True)]
            prev = size
        last = nn.Linear(prev, config.outputs)
        if config.head is Head.REGRESS:
            # Start near a typical log-count (~100 good features), not 0: Adam moves a bias ~lr per step.
            nn.init.constant_(last.bias, math.log1p(100.0))
        layers.append(last)
        self.head = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.head(torch.flatten(self.backbone(x), 1))
        return out


class ScoringNet(nn.Module):
    """A model whose output is the ``(B,)`` score itself (softmax included): what ``mucaslam export`` traces."""

    def __init__(self, net: FrameQualityNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return scores(self.net(x))


def build_model(preset: str = "resnet18-paper", **overrides: Any) -> FrameQualityNet:
    """Build a preset, e.g. ``build_model("tiny-cnn", head="regress", width=96, height=72)``."""
    return FrameQualityNet(model_config(preset, **overrides))


def scores(output: torch.Tensor) -> torch.Tensor:
    """Model output ``(B, 2)`` or ``(B, 1)`` -> ``(B,)`` higher-is-better scores (P(good) or log-count)."""
    if output.ndim != 2 or output.shape[1] not in (1, 2):
        raise ModelError(f"expected a (B, 2) or (B, 1) model output, got {tuple(output.shape)}")
    if output.shape[1] == 2:
        return torch.softmax(output, dim=1)[:, 1]
    return output[:, 0]


def score(model_output: torch.Tensor) -> float:
    """One frame's score from its output ``(2,)``/``(1,)`` or ``(1, 2)``/``(1, 1)``."""
    out = model_output.detach().reshape(1, -1)
    return float(scores(out)[0])


def score_threshold(config: ModelConfig) -> float:
    """The score at which a frame counts as good: 0.5 for P(good), ``log1p(threshold)`` for a log-count."""
    return 0.5 if config.head is Head.CLASSIFY else math.log1p(config.threshold)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
