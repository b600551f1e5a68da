"""The ``numpy`` selector backend: a features-mlp model evaluated in numpy (torch- and ONNX-Runtime-free).

A features model is ~30k multiply-adds; a runtime's fixed cost per call is most of its time. Timed right
after an ORB pass (caches cold), ONNX Runtime's call took ~0.27 ms for 6 frames and this one ~0.12 ms.
The weights come from the model's ``.safetensors`` (the layout of :class:`mucaslam.nets.features_mlp.FeatureNet`,
or ``members.<k>.``-prefixed for an ensemble); an ensemble is fused into one MLP by :func:`fused_state`,
which :func:`mucaslam.nets.features_mlp.fuse` uses too, so the ONNX export and this backend compute the same.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SelectorError
from mucaslam.nets.fused_mlp import Arrays, fused_state, linear_layers, split_members


def check_member(state: Arrays, n_features: int | None, origin: str) -> None:
    """Refuse weights that lack a FeatureNet tensor or whose shapes do not chain (one clear line, not a
    numpy broadcasting error at the first frame)."""
    missing = [k for k in ("mean", "std", "prior_scale", "prior_shift") if k not in state]
    layers = linear_layers(state)
    if not layers:
        missing.append("body.<i>.weight")
    missing += [f"body.{i}.bias" for i in layers if f"body.{i}.bias" not in state]
    if missing:
        raise SelectorError(f"{origin}: features-mlp weights lack {', '.join(missing)}; re-export the model")
    width = int(np.asarray(state["mean"]).reshape(-1).shape[0])
    if n_features is not None and width != n_features:
        raise SelectorError(f"{origin}: the weights take {width} measurements, the sidecar names {n_features}")
    if np.asarray(state["std"]).shape != (width,):
        raise SelectorError(f"{origin}: std has shape {np.asarray(state['std']).shape}, want ({width},)")
    for pos, i in enumerate(layers):
        weight, bias = np.asarray(state[f"body.{i}.weight"]), np.asarray(state[f"body.{i}.bias"])
        rows = 1 if pos == len(layers) - 1 else None
        if weight.ndim != 2 or weight.shape[1] != width or (rows is not None and weight.shape[0] != rows) \
                or bias.shape != (weight.shape[0],):
            raise SelectorError(f"{origin}: body.{i} has weight {weight.shape} and bias {bias.shape}; after "
                                f"{width} inputs it needs ({rows or 'H'}, {width}) and (H,); re-export the model")
        width = int(weight.shape[0])


class NumpyMlpBackend:
    """``(B, F)`` float32 measurements -> ``(B,)`` scores of a features-mlp model, in numpy."""

    name = "numpy"

    def __init__(
        self, state: Arrays, prior: int | None, n_features: int | None = None, origin: str = "weights"
    ) -> None:
        members = split_members(state)
        for j, member in enumerate(members):
            check_member(member, n_features, origin if len(members) == 1 else f"{origin} member {j}")
        n_inputs = int(members[0]["mean"].shape[0])
        if prior is not None and not 0 <= prior < n_inputs:
            raise SelectorError(f"{origin}: prior feature index {prior} is outside 0..{n_inputs - 1}; re-export")
        fused = fused_state(members)
        self._prior = prior
        self._plans = [self._plan(m) for m in ([fused] if fused is not None else members)]

    @classmethod
    def from_file(cls, path: Path, architecture: Mapping[str, Any], n_features: int | None = None) -> NumpyMlpBackend:
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        try:
            state = load_file(str(path))
        except (OSError, SafetensorError) as err:
            raise SelectorError(f"cannot read the features-mlp weights {path}: {err}") from err
        prior = architecture.get("prior")
        try:
            prior_index = None if prior is None else int(prior)
        except (TypeError, ValueError) as err:
            raise SelectorError(f"{path}: architecture.prior {prior!r} is not a feature index; re-export") from err
        return cls({k: np.asarray(v, np.float32) for k, v in state.items()}, prior_index, n_features, str(path))

    @staticmethod
    def _plan(state: Arrays) -> tuple[NDArray[np.float32], NDArray[np.float32], list[tuple[Any, Any]], float, float]:
        try:
            layers = [(np.ascontiguousarray(state[f"body.{i}.weight"].T), state[f"body.{i}.bias"])
                      for i in linear_layers(state)]
            return (state["mean"], (1.0 / state["std"]).astype(np.float32), layers,
                    float(state["prior_scale"].reshape(-1)[0]), float(state["prior_shift"].reshape(-1)[0]))
        except KeyError as err:
            raise SelectorError(f"features-mlp weights lack {err}; re-export the model") from err

    def run(self, batch: NDArray[np.float32]) -> NDArray[np.float32]:
        x = np.asarray(batch, dtype=np.float32)
        outs = []
        for mean, inv_std, layers, scale, shift in self._plans:
            h = (x - mean) * inv_std
            for pos, (w, b) in enumerate(layers):
                h = h @ w + b
                if pos < len(layers) - 1:
                    np.maximum(h, 0.0, out=h)
            out = h[:, 0]
            if self._prior is not None:
                out = out + scale * x[:, self._prior] + shift
            outs.append(out)
        return np.mean(outs, axis=0).astype(np.float32) if len(outs) > 1 else outs[0].astype(np.float32)
