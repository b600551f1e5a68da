"""The ``numpy`` selector backend: a features-mlp model evaluated in numpy (torch- and ONNX-Runtime-free).

A features model is ~30k multiply-adds; a runtime's fixed cost per call is most of its time. Timed right
after an ORB pass (caches cold), ONNX Runtime's call took ~0.27 ms for 6 frames and this one ~0.12 ms.
The weights come from the model's ``.safetensors`` (the layout of :class:`mucaslam.nets.features_mlp.FeatureNet`,
or ``members.<k>.``-prefixed for an ensemble); an ensemble is fused into one MLP by :func:`fused_state`,
which :func:`mucaslam.nets.features_mlp.fuse` uses too, so the ONNX export and this backend compute the same.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SelectorError

Arrays = Mapping[str, NDArray[np.float32]]
_LINEAR = re.compile(r"body\.(\d+)\.weight")


def linear_layers(state: Arrays) -> list[int]:
    """Indices ``i`` of the ``body.<i>`` linear layers of a FeatureNet state, in order."""
    return sorted(int(m.group(1)) for k in state if (m := _LINEAR.fullmatch(k)))


def fused_state(members: Sequence[Arrays]) -> dict[str, NDArray[np.float32]] | None:
    """The state of one FeatureNet that computes the members' mean output exactly.

    Members side by side: the first layer's rows stacked, the middle layers block-diagonal, the output
    layer's columns stacked and divided by ``K``, the prior's scale and shift averaged. None when the
    members were standardised differently (no shared input layer can express that).
    """
    if not members:
        raise SelectorError("fusing an ensemble needs at least one member")
    first, k = members[0], len(members)
    if any(not (np.array_equal(m["mean"], first["mean"]) and np.array_equal(m["std"], first["std"]))
           for m in members):
        return None
    layers = linear_layers(first)
    out: dict[str, NDArray[np.float32]] = {"mean": first["mean"].copy(), "std": first["std"].copy()}
    for pos, i in enumerate(layers):
        w = [m[f"body.{i}.weight"] for m in members]
        b = [m[f"body.{i}.bias"] for m in members]
        if pos == 0:
            weight, bias = np.concatenate(w, 0), np.concatenate(b)
        elif pos < len(layers) - 1:
            weight = np.zeros((sum(x.shape[0] for x in w), sum(x.shape[1] for x in w)), np.float32)
            r = c = 0
            for x in w:
                weight[r:r + x.shape[0], c:c + x.shape[1]] = x
                r, c = r + x.shape[0], c + x.shape[1]
            bias = np.concatenate(b)
        else:
            weight = (np.concatenate(w, 1) / k).astype(np.float32)
            bias = np.mean(b, axis=0).astype(np.float32)
        out[f"body.{i}.weight"], out[f"body.{i}.bias"] = weight.astype(np.float32), bias.astype(np.float32)
    for name in ("prior_scale", "prior_shift"):
        out[name] = np.mean([m[name] for m in members], axis=0).astype(np.float32)
    return out


def split_members(state: Arrays) -> list[dict[str, NDArray[np.float32]]]:
    """An ensemble's ``members.<k>.`` states (a single model's state as the one member)."""
    keys = [k for k in state if k.startswith("members.")]
    if not keys:
        return [dict(state)]
    count = 1 + max(int(k.split(".")[1]) for k in keys)
    return [{k.split(".", 2)[2]: v for k, v in state.items() if k.startswith(f"members.{j}.")} for j in range(count)]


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
