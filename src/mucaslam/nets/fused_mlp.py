"""The arithmetic of a fused features-mlp ensemble, in numpy: one MLP that computes the members' mean exactly.

:func:`mucaslam.nets.features_mlp.fuse` builds the fused network for export from it, and the selector's numpy
backend (:mod:`mucaslam.select.backend_numpy`) runs the same fused state, so both compute the same numbers.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import ModelError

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
        raise ModelError("fusing an ensemble needs at least one member")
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
