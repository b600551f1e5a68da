"""``features-mlp``: a small MLP from :mod:`mucaslam.nets.measurements` measurements to ``log1p(n_good)``.

The standardisation of the inputs is part of the network (buffers ``mean`` / ``std``), so the ONNX graph
takes the raw ``(B, F)`` measurements and gives ``(B,)`` scores; nothing about the training data has to
travel beside it. Weights: safetensors + JSON sidecar (``preset``, ``head = regress``, ``threshold``,
``input = {"kind": "features", ...}``, ``architecture``, ``training``), loaded with ``strict=True``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mucaslam.core.errors import ModelError
from mucaslam.nets.measurements import FeatureConfig, feature_names, features_to_jsonable
from mucaslam.nets.sidecar import (
    FEATURES_PRESET,
    ModelMeta,
    build_sidecar,
    is_feature_model,
    read_sidecar,
    save_weights,
    sidecar_path,
)

PRESET = FEATURES_PRESET


class FeatureNet(nn.Module):
    """``(B, F)`` float32 measurements -> ``(B,)`` predicted ``log1p(n_good)``.

    With ``prior`` (a feature index, e.g. the log FAST count at 320 px) the output is
    ``a * x[prior] + b + mlp(x)``: the MLP learns a correction to a count that already ranks frames
    well, so on frames unlike the training data the model falls back towards that count instead of
    extrapolating freely.
    """

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, n_features: int, hidden: Sequence[int] = (32, 32), prior: int | None = None) -> None:
        super().__init__()
        if n_features < 1 or not hidden or min(hidden) < 1:
            raise ModelError(f"FeatureNet needs >= 1 feature and hidden sizes >= 1, got {n_features}, {hidden}")
        if prior is not None and not 0 <= prior < n_features:
            raise ModelError(f"prior feature index {prior} is outside 0..{n_features - 1}")
        self.register_buffer("mean", torch.zeros(n_features))
        self.register_buffer("std", torch.ones(n_features))
        layers: list[nn.Module] = []
        width = n_features
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.body = nn.Sequential(*layers)
        self.n_features = n_features
        self.hidden = tuple(int(h) for h in hidden)
        self.prior = prior
        self.prior_scale = nn.Parameter(torch.ones(1))
        self.prior_shift = nn.Parameter(torch.zeros(1))

    def set_standardisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Input statistics of the training set; constant features get std 1 (they carry nothing)."""
        self.mean.copy_(mean)
        self.std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.body((x - self.mean) / self.std)[:, 0]
        if self.prior is not None:
            out = out + self.prior_scale * x[:, self.prior] + self.prior_shift
        return out


class FeatureEnsemble(nn.Module):
    """``K`` :class:`FeatureNet` of one architecture, fitted with ``K`` seeds: ``(B, F) -> (B,)`` mean output.

    Averaging the seeds instead of shipping the one that scored best on validation keeps the validation
    sequence out of the choice (and was better than the median seed on every check, docs/selector.md).
    """

    def __init__(self, nets: Sequence[FeatureNet]) -> None:
        super().__init__()
        if not nets or not all(isinstance(n, FeatureNet) for n in nets):
            kinds = [type(n).__name__ for n in nets]
            raise ModelError(f"an ensemble needs one or more FeatureNet members, got {kinds}")
        first = nets[0]
        if any((n.n_features, n.hidden, n.prior) != (first.n_features, first.hidden, first.prior) for n in nets):
            raise ModelError("the members of an ensemble must share one architecture")
        self.members = nn.ModuleList(nets)
        self.n_features, self.hidden, self.prior = first.n_features, first.hidden, first.prior

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(x) for m in self.members]).mean(0)


FeatureModel = FeatureNet | FeatureEnsemble


def fuse(ensemble: FeatureEnsemble) -> FeatureNet | None:
    """One :class:`FeatureNet` that computes exactly the ensemble's mean: the members side by side in wider,
    block-diagonal layers and an output layer that averages them (ONNX Runtime then runs 3 matrix products,
    not 3 K: its per-operator cost is most of a tiny MLP's time). None when the members were standardised
    differently (fitted on different data), which one shared input layer cannot express. The arithmetic is
    :func:`mucaslam.nets.fused_mlp.fused_state`, which the numpy backend runs too.
    """
    from mucaslam.nets.fused_mlp import fused_state

    states = [{k: v.detach().cpu().numpy() for k, v in m.state_dict().items()} for m in ensemble.members]
    fused_arrays = fused_state(states)
    if fused_arrays is None:
        return None
    k = len(states)
    fused = FeatureNet(ensemble.n_features, tuple(h * k for h in ensemble.hidden), ensemble.prior)
    fused.load_state_dict({name: torch.from_numpy(v) for name, v in fused_arrays.items()}, strict=True)
    return fused.eval()


def members_of(net: FeatureModel) -> int:
    return len(net.members) if isinstance(net, FeatureEnsemble) else 1


def sidecar(
    net: FeatureModel, features: FeatureConfig, threshold: float, training: Mapping[str, Any] | None = None,
    frame_period_s: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """The JSON beside ``model.safetensors`` / ``model.onnx``, in the format of :mod:`mucaslam.nets.sidecar`;
    ``frame_period_s``: the frame periods a temporal model was trained at (the selector warns outside them)."""
    architecture = {"n_features": net.n_features, "hidden": list(net.hidden), "prior": net.prior,
                    "members": members_of(net)}
    return build_sidecar(preset=PRESET, head="regress", threshold=threshold,
                         input_json=features_to_jsonable(features, frame_period_s),
                         section=("architecture", architecture), training=training)


def save(net: FeatureModel, path: Path, features: FeatureConfig, threshold: float,
         training: Mapping[str, Any] | None = None, frame_period_s: Mapping[str, float] | None = None) -> Path:
    """Write ``path`` (.safetensors) and its sidecar atomically; returns the weights path."""
    return save_weights(net.state_dict(), path, sidecar(net, features, threshold, training, frame_period_s))


def load(path: Path) -> tuple[FeatureModel, FeatureConfig]:
    """A saved :class:`FeatureNet` (or :class:`FeatureEnsemble`) in eval mode and the measurements it expects."""
    from safetensors.torch import load_file

    path = Path(path)
    if path.is_dir():
        path = path / "model.safetensors"
    if path.suffix != ".safetensors" or not path.exists():
        raise ModelError(f"{path}: a features-mlp model is a .safetensors file with its .json sidecar")
    meta = read_sidecar(path)
    if not is_feature_model(meta):
        raise ModelError(f"{path} is a {meta.get('preset')!r} model with image input, not {PRESET}")
    checked = ModelMeta.from_sidecar(meta, str(sidecar_path(path)))  # head, input, n_features
    if not isinstance(checked.input, FeatureConfig):
        raise ModelError(f"{path}: a {PRESET} sidecar's input is the features measurements; re-export the model")
    features = checked.input
    arch = meta.get("architecture", {})
    prior = arch.get("prior")
    def member() -> FeatureNet:
        return FeatureNet(int(arch.get("n_features", len(feature_names(features)))),
                          tuple(arch.get("hidden", (32, 32))), None if prior is None else int(prior))

    k = int(arch.get("members", 1))
    if k < 1:
        raise ModelError(f"{path}: architecture names {k} members; retrain")
    net: FeatureModel = member() if k == 1 else FeatureEnsemble([member() for _ in range(k)])
    if net.n_features != len(feature_names(features)):
        raise ModelError(f"{path}: architecture takes {net.n_features} features, the input names "
                         f"{len(feature_names(features))}; the sidecar is inconsistent, retrain")
    try:
        net.load_state_dict(load_file(str(path)), strict=True)
    except RuntimeError as err:
        raise ModelError(f"{path}: weights do not fit the sidecar's architecture {arch}: {err}") from err
    return net.eval(), features


def export_onnx(net: FeatureModel, path: Path, opset: int = 17) -> Path:
    """ONNX graph ``features (B, F) -> score (B,)`` with a dynamic batch axis, written atomically.

    An ensemble is exported fused (:func:`fuse`): the same scores from one MLP.
    """
    import warnings

    from mucaslam.core.atomic import atomic_path

    graph: nn.Module = net
    if isinstance(net, FeatureEnsemble):
        graph = fuse(net) or net
    dummy = torch.zeros((2, net.n_features), dtype=torch.float32)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(graph.eval(), (dummy,), str(tmp), dynamo=False, opset_version=opset,
                          input_names=["features"], output_names=["score"],
                          dynamic_axes={"features": {0: "batch"}, "score": {0: "batch"}})
    return path
