"""The models: the paper's CNN presets and the light ones, features-mlp and its measurements, preprocessing,
one sidecar format for every kind, ONNX export. torch loads only when a torch-backed name is used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mucaslam.nets.cheap_scores import fast_count, gradient_energy
    from mucaslam.nets.checkpoint import load_checkpoint, load_model, save_checkpoint, save_safetensors
    from mucaslam.nets.cnn import PRESETS, FrameQualityNet, Head, ModelConfig, build_model, model_config
    from mucaslam.nets.export import ExportConfig, export_onnx
    from mucaslam.nets.measurements import FeatureConfig, batch_features, frame_features
    from mucaslam.nets.preprocess import ColorMode, PreprocessConfig, preprocess
    from mucaslam.nets.sidecar import ModelMeta, build_sidecar, is_feature_model, read_sidecar

# name -> module: the heavy modules (torch, ...) load on first use, not at import.
_WHERE = {
    "fast_count": "mucaslam.nets.cheap_scores",
    "gradient_energy": "mucaslam.nets.cheap_scores",
    "load_checkpoint": "mucaslam.nets.checkpoint",
    "load_model": "mucaslam.nets.checkpoint",
    "save_checkpoint": "mucaslam.nets.checkpoint",
    "save_safetensors": "mucaslam.nets.checkpoint",
    "PRESETS": "mucaslam.nets.cnn",
    "FrameQualityNet": "mucaslam.nets.cnn",
    "Head": "mucaslam.nets.cnn",
    "ModelConfig": "mucaslam.nets.cnn",
    "build_model": "mucaslam.nets.cnn",
    "model_config": "mucaslam.nets.cnn",
    "ExportConfig": "mucaslam.nets.export",
    "export_onnx": "mucaslam.nets.export",
    "FeatureConfig": "mucaslam.nets.measurements",
    "batch_features": "mucaslam.nets.measurements",
    "frame_features": "mucaslam.nets.measurements",
    "ColorMode": "mucaslam.nets.preprocess",
    "PreprocessConfig": "mucaslam.nets.preprocess",
    "preprocess": "mucaslam.nets.preprocess",
    "ModelMeta": "mucaslam.nets.sidecar",
    "build_sidecar": "mucaslam.nets.sidecar",
    "is_feature_model": "mucaslam.nets.sidecar",
    "read_sidecar": "mucaslam.nets.sidecar",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "PRESETS",
    "ColorMode",
    "ExportConfig",
    "FeatureConfig",
    "FrameQualityNet",
    "Head",
    "ModelConfig",
    "ModelMeta",
    "PreprocessConfig",
    "batch_features",
    "build_model",
    "build_sidecar",
    "export_onnx",
    "fast_count",
    "frame_features",
    "gradient_energy",
    "is_feature_model",
    "load_checkpoint",
    "load_model",
    "model_config",
    "preprocess",
    "read_sidecar",
    "save_checkpoint",
    "save_safetensors",
]
