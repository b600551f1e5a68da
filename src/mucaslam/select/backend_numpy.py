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


class NumpyMlpBackend:
    """``(B, F)`` float32 measurements -> ``(B,)`` scores of a features-mlp model, in numpy."""

    name = "numpy"

    def __init__(self, state: Arrays, prior: int | None) -> None:
        members = split_members(state)
        fused = fused_state(members)
        self._prior = prior
        self._plans = [self._plan(m) for m in ([fused] if fused is not None else members)]

    @classmethod
    def from_file(cls, path: Path, architecture: Mapping[str, Any]) -> NumpyMlpBackend:
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        try:
            state = load_file(str(path))
        except (OSError, SafetensorError) as err:
            raise SelectorError(f"cannot read the features-mlp weights {path}: {err}") from err
        prior = architecture.get("prior")
        return cls({k: np.asarray(v, np.float32) for k, v in state.items()}, None if prior is None else int(prior))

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
