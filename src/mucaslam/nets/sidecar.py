"""The one metadata format of every model kind: a JSON sidecar beside the weights.

``model.json`` sits beside ``model.onnx`` / ``model.safetensors`` (``format: mucaslam-model/1``). Every
model kind (the CNN presets and features-mlp) writes it with :func:`build_sidecar` and every reader goes
through :func:`read_sidecar` and :class:`ModelMeta`. Fields: ``preset``, ``head`` (``classify`` or
``regress``), ``score`` (what the score means), ``score_threshold``, ``threshold`` (good-feature count),
``input`` (an image network's :class:`~mucaslam.nets.preprocess.PreprocessConfig`, or the features-mlp
measurements ``{"kind": "features", ...}``), ``training`` (the resolved training config and data), plus
one kind-specific section: ``model_config`` for a CNN, ``architecture`` for features-mlp.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mucaslam.core.atomic import atomic_path, write_text_atomic
from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import ModelError, MucaslamError
from mucaslam.core.sidecar import sidecar_path as beside
from mucaslam.nets.measurements import FeatureConfig, feature_names, features_from_jsonable, is_features_input
from mucaslam.nets.preprocess import PreprocessConfig, input_from_jsonable

SIDECAR_FORMAT = "mucaslam-model/1"
FEATURES_PRESET = "features-mlp"
HEADS = ("classify", "regress")
KEYS = ("format", "preset", "head", "score", "score_threshold", "threshold", "input", "training")
"""The keys every sidecar has (written by :func:`build_sidecar`); plus one of :data:`SECTIONS`, and ``export``
once the model is exported."""
SECTIONS = ("model_config", "architecture")


def build_sidecar(
    *,
    preset: str,
    head: str,
    threshold: float,
    input_json: Mapping[str, Any],
    section: tuple[str, Mapping[str, Any]],
    training: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The sidecar of any model kind; ``section`` is its kind-specific ``(name, content)``."""
    if head not in HEADS:
        raise ModelError(f"head {head!r} is not one of {HEADS}")
    if section[0] not in SECTIONS:
        raise ModelError(f"sidecar section {section[0]!r} is not one of {SECTIONS}")
    classify = head == "classify"
    return {
        "format": SIDECAR_FORMAT,
        "preset": preset,
        "head": head,
        "score": "P(good)" if classify else "predicted log1p(n_good)",
        "score_threshold": 0.5 if classify else math.log1p(threshold),
        "threshold": threshold,
        "input": dict(input_json),
        section[0]: to_jsonable(dict(section[1])),
        "training": to_jsonable(dict(training or {})),
    }


def save_weights(state: Mapping[str, Any], path: Path, sidecar_data: Mapping[str, Any]) -> Path:
    """Write ``path`` (.safetensors, torch tensors) and its sidecar atomically; returns the weights path."""
    from safetensors.torch import save_file

    path = Path(path).with_suffix(".safetensors")
    tensors = {k: v.detach().cpu().contiguous() for k, v in state.items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"format": SIDECAR_FORMAT, "preset": str(sidecar_data["preset"])})
    write_sidecar(path, sidecar_data)
    return path


def write_sidecar(model_path: Path, sidecar_data: Mapping[str, Any]) -> Path:
    """Write the sidecar of ``model_path`` (at :func:`sidecar_path`) atomically; returns the sidecar's path."""
    if sidecar_data.get("format") != SIDECAR_FORMAT:
        raise ModelError(f"sidecar of {model_path}: format {sidecar_data.get('format')!r} is not {SIDECAR_FORMAT}; "
                         "build it with build_sidecar")
    path = sidecar_path(model_path)
    write_text_atomic(path, json.dumps(to_jsonable(dict(sidecar_data)), indent=2, sort_keys=True) + "\n")
    return path


def is_feature_model(sidecar_data: Mapping[str, Any]) -> bool:
    """Whether a sidecar describes a features-mlp model: its input is measurements, not pixels (the one
    check every reader uses; :class:`ModelMeta` decides the same way)."""
    data = sidecar_data.get("input")
    return isinstance(data, Mapping) and is_features_input(data)


def read_sidecar(path: Path) -> dict[str, Any]:
    """The model's JSON sidecar (``model.json`` beside ``model.safetensors`` / ``model.onnx``)."""
    path = sidecar_path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ModelError(f"cannot read model sidecar {path}: {err}; it is written beside the weights") from err
    if not isinstance(data, dict):
        raise ModelError(f"{path}: a model sidecar is a JSON object, not {type(data).__name__}; re-export the model")
    if data.get("format") != SIDECAR_FORMAT:
        raise ModelError(f"{path}: not a mucaslam model sidecar (format {data.get('format')!r}, want {SIDECAR_FORMAT})")
    return data


def sidecar_path(model_path: Path) -> Path:
    """``model.onnx`` / ``model.safetensors`` / ``model.pt`` -> ``model.json`` (the rule of
    :func:`mucaslam.core.sidecar.sidecar_path`; a path ending in ``.json`` is the sidecar itself)."""
    return beside(model_path)


@dataclass(frozen=True)
class ModelMeta:
    """What the selector needs from a model's JSON sidecar (written by :func:`build_sidecar`)."""

    preset: str
    input: PreprocessConfig | FeatureConfig  # an image network's input, or the measurements of features-mlp
    head: str = "classify"  # "classify": score = P(good); "regress": score = predicted log1p(n_good)
    threshold: float = 350.0  # good-feature count splitting good from bad frames
    score_threshold: float = 0.5  # the score at which a frame counts as good
    sidecar: Mapping[str, Any] = field(default_factory=dict, repr=False)  # the whole JSON, for reports

    @property
    def input_size(self) -> tuple[int, int]:
        """``(W, H)`` the frames are resized to (for features-mlp: its finest measurement level)."""
        if isinstance(self.input, FeatureConfig):
            return (self.input.width, self.input.width * 3 // 4)
        return (self.input.width, self.input.height)

    @property
    def input_note(self) -> str:
        """What the model looks at, for tables: ``128x96 grey`` or ``features of a 320 px grey pyramid``."""
        if isinstance(self.input, FeatureConfig):
            return f"features of a {self.input.width} px grey pyramid"
        return f"{self.input.width}x{self.input.height} {self.input.color.value}"

    def probability(self, score: float) -> float | None:
        """``P(good)`` where the head gives one; a count head has none."""
        return score if self.head == "classify" else None

    def predicts_good(self, score: float) -> bool:
        return score >= self.score_threshold

    @classmethod
    def from_sidecar(cls, data: Mapping[str, Any], origin: str = "sidecar") -> ModelMeta:
        if not isinstance(data, Mapping):
            raise ModelError(f"{origin}: a model sidecar is a JSON object, not {type(data).__name__}; "
                             "re-run `mucaslam export`")
        try:
            head = str(data.get("head", "classify"))
            if head not in HEADS:
                raise ModelError(f"head {head!r} is not one of {HEADS}")
            threshold = float(data.get("threshold", 350.0))
            default_cut = 0.5 if head == "classify" else math.log1p(threshold)
            if not isinstance(data["input"], Mapping):
                raise ModelError(f"input is a {type(data['input']).__name__}, not an object")
            meta = cls(
                preset=str(data["preset"]),
                input=features_from_jsonable(data["input"]) if is_feature_model(data)
                else input_from_jsonable(data["input"]),
                head=head,
                threshold=threshold,
                score_threshold=float(data.get("score_threshold", default_cut)),
                sidecar=dict(data),
            )
            if isinstance(meta.input, FeatureConfig):
                _check_n_features(meta.input, data.get("architecture", {}))
            else:
                _check_model_config(meta, data.get("model_config"))
            return meta
        except (KeyError, TypeError, ValueError, AttributeError, MucaslamError) as err:
            raise ModelError(f"{origin}: malformed model sidecar ({err}); re-run `mucaslam export`") from err


def _check_model_config(meta: ModelMeta, model_config: Any) -> None:
    """An image network's ``preset`` and ``input`` must be the ones of the ``model_config`` it was built from
    (a sidecar claiming another preset or input size is refused rather than recorded as-is)."""
    if model_config is None:
        return
    if not isinstance(model_config, Mapping):
        raise ModelError(f"model_config is a {type(model_config).__name__}, not an object")
    built = model_config.get("preset", meta.preset)
    if built != meta.preset:
        raise ModelError(f"preset is {meta.preset!r} but model_config.preset is {built!r}")
    if isinstance(meta.input, FeatureConfig):
        return
    for name in ("width", "height"):
        want = model_config.get(name, getattr(meta.input, name))
        if want != getattr(meta.input, name):
            raise ModelError(f"input.{name} is {getattr(meta.input, name)} but model_config.{name} is {want!r}")
    color = model_config.get("color", meta.input.color.value)
    if color != meta.input.color.value:
        raise ModelError(f"input.color is {meta.input.color.value!r} but model_config.color is {color!r}")


def _check_n_features(features: FeatureConfig, architecture: Any) -> None:
    """A features model's ``architecture.n_features`` must be the number of measurements its input names."""
    if not isinstance(architecture, Mapping):
        raise ModelError(f"architecture is a {type(architecture).__name__}, not an object")
    want = len(feature_names(features))
    got = architecture.get("n_features", want)
    if not isinstance(got, int) or isinstance(got, bool) or got != want:
        raise ModelError(f"architecture.n_features is {got!r} but the input names {want} measurements")


