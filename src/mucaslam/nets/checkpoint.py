"""Checkpoints and weight files of the image networks (:mod:`mucaslam.nets.cnn`).

Checkpoints are ``torch.save`` dicts of tensors and JSON strings, loaded with ``weights_only=True``;
weights for shipping are safetensors with a JSON sidecar (:func:`sidecar`, the format of
:mod:`mucaslam.nets.sidecar`); every load is ``strict=True``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from mucaslam.core.config import build, to_jsonable
from mucaslam.core.errors import ModelError
from mucaslam.nets.cnn import CHECKPOINT_FORMAT, FrameQualityNet, ModelConfig
from mucaslam.nets.preprocess import PreprocessConfig, input_from_jsonable, input_to_jsonable
from mucaslam.nets.sidecar import ModelMeta, build_sidecar, read_sidecar, save_weights


@dataclass(frozen=True)
class Checkpoint:
    """What :func:`load_checkpoint` returns; ``finished`` marks the last epoch of a completed run."""

    model_config: ModelConfig
    model_state: Mapping[str, torch.Tensor]
    optimizer_state: Mapping[str, Any] | None
    epoch: int
    step: int
    train_config: Mapping[str, Any]
    metrics: Mapping[str, Any]
    finished: bool


def model_config_from_jsonable(data: Mapping[str, Any]) -> ModelConfig:
    return build(ModelConfig, data)


def save_checkpoint(
    path: Path, model: FrameQualityNet, optimizer: torch.optim.Optimizer | None, *, epoch: int, step: int,
    train_config: Mapping[str, Any] | None = None, metrics: Mapping[str, Any] | None = None, finished: bool = False,
) -> Path:
    """Atomically write a ``torch.save`` dict of tensors and JSON strings (loadable with ``weights_only``)."""
    from mucaslam.core.atomic import atomic_path

    payload = {
        "format": CHECKPOINT_FORMAT,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else {},
        "epoch": int(epoch),
        "step": int(step),
        "finished": bool(finished),
        "model_config": json.dumps(to_jsonable(model.config), sort_keys=True),
        "train_config": json.dumps(to_jsonable(train_config or {}), sort_keys=True),
        "metrics": json.dumps(to_jsonable(metrics or {}), sort_keys=True),
    }
    with atomic_path(Path(path)) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    path = Path(path)
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:
        raise ModelError(f"cannot load checkpoint {path}: {err}") from err
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ModelError(f"{path} is not a mucaslam checkpoint (want format {CHECKPOINT_FORMAT})")
    return Checkpoint(
        model_config=model_config_from_jsonable(json.loads(data["model_config"])),
        model_state=data["model"],
        optimizer_state=data["optimizer"] or None,
        epoch=int(data["epoch"]),
        step=int(data["step"]),
        train_config=json.loads(data["train_config"]),
        metrics=json.loads(data["metrics"]),
        finished=bool(data["finished"]),
    )


def model_from_state(config: ModelConfig, state: Mapping[str, torch.Tensor]) -> FrameQualityNet:
    """Rebuild a network and load its weights with ``strict=True`` (no ImageNet init, no warning)."""
    net = FrameQualityNet(config, init_pretrained=False)
    try:
        net.load_state_dict(dict(state), strict=True)
    except RuntimeError as err:
        raise ModelError(f"weights do not fit preset {config.preset!r} ({config.backbone.value}): {err}") from err
    net.eval()
    return net


def sidecar(config: ModelConfig, training: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON sidecar of an image network's weights (safetensors or ONNX); ``input`` is torch-free to read."""
    return build_sidecar(preset=config.preset, head=config.head.value, threshold=config.threshold,
                         input_json=input_to_jsonable(config.preprocess),
                         section=("model_config", to_jsonable(config)), training=training)


def save_safetensors(model: FrameQualityNet, path: Path, training: Mapping[str, Any] | None = None) -> Path:
    """Write ``path`` (``.safetensors``) plus its sidecar (:func:`~mucaslam.nets.sidecar.sidecar_path`); returns
    the weights path."""
    return save_weights(model.state_dict(), path, sidecar(model.config, training))


def meta_from_checkpoint(path: Path) -> ModelMeta:
    """The sidecar a checkpoint would have, built from the model config stored inside it."""
    ckpt = load_checkpoint(path)
    return ModelMeta.from_sidecar(sidecar(ckpt.model_config, ckpt.train_config), str(path))


def load_model(path: Path, map_location: str | torch.device = "cpu") -> FrameQualityNet:
    """A trained network in eval mode from a checkpoint (``.pt``), ``.safetensors`` (+ sidecar) or run folder."""
    path = Path(path)
    if path.is_dir():
        for name in ("model.safetensors", "checkpoints/last.pt"):
            if (path / name).exists():
                return load_model(path / name, map_location)
        raise ModelError(f"{path} holds no model.safetensors or checkpoints/last.pt; train first or name the file")
    if not path.exists():
        raise ModelError(f"model file {path} does not exist")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        config = model_config_from_jsonable(read_sidecar(path)["model_config"])
        return model_from_state(config, load_file(str(path), device=str(map_location)))
    ckpt = load_checkpoint(path, map_location)
    return model_from_state(ckpt.model_config, ckpt.model_state)


def input_config_of(path: Path) -> PreprocessConfig:
    """Torch-free helper re-exported for symmetry: the input a saved model expects."""
    return input_from_jsonable(read_sidecar(path)["input"])
