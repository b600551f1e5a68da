"""The models: the paper's CNN presets and the light ones, features-mlp and its measurements, preprocessing,
one sidecar format for every kind, ONNX export. torch loads only when a torch-backed name is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.nets.cheap_scores import fast_count, gradient_energy
    from mucaslam.nets.checkpoint import load_checkpoint, load_model, save_checkpoint, save_safetensors
    from mucaslam.nets.cnn import PRESETS, FrameQualityNet, Head, ModelConfig, build_model, model_config
    from mucaslam.nets.export import ExportConfig, export_onnx
    from mucaslam.nets.measurements import FeatureConfig, batch_features, frame_features
    from mucaslam.nets.preprocess import ColorMode, PreprocessConfig, preprocess
    from mucaslam.nets.sidecar import ModelMeta, build_sidecar, is_feature_model, read_sidecar

# The heavy modules (torch, ...) load on first use of one of their names, not at import.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.nets.cheap_scores": (
            "fast_count",
            "gradient_energy",
        ),
        "mucaslam.nets.checkpoint": (
            "load_checkpoint",
            "load_model",
            "save_checkpoint",
            "save_safetensors",
        ),
        "mucaslam.nets.cnn": (
            "PRESETS",
            "FrameQualityNet",
            "Head",
            "ModelConfig",
            "build_model",
            "model_config",
        ),
        "mucaslam.nets.export": (
            "ExportConfig",
            "export_onnx",
        ),
        "mucaslam.nets.measurements": (
            "FeatureConfig",
            "batch_features",
            "frame_features",
        ),
        "mucaslam.nets.preprocess": (
            "ColorMode",
            "PreprocessConfig",
            "preprocess",
        ),
        "mucaslam.nets.sidecar": (
            "ModelMeta",
            "build_sidecar",
            "is_feature_model",
            "read_sidecar",
        ),
    },
)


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
