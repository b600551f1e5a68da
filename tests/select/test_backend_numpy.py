"""The numpy backend of features-mlp models: the same scores as PyTorch and ONNX Runtime, chosen by auto."""

import numpy as np
import pytest
import torch

from mucaslam.core.errors import SelectorError
from mucaslam.nets.features_mlp import FeatureEnsemble, FeatureNet
from mucaslam.nets.fused_mlp import fused_state, split_members
from mucaslam.nets.measurements import feature_names
from mucaslam.select.backend_numpy import NumpyMlpBackend
from mucaslam.select.selector import DEFAULT_MODEL, Selector


def _members(k: int, prior: int | None = 1, seed: int = 0) -> list[FeatureNet]:
    torch.manual_seed(seed)
    nets = []
    for _ in range(k):
        net = FeatureNet(7, (8, 5), prior)
        net.set_standardisation(torch.arange(7.0), torch.linspace(0.5, 2.0, 7))
        with torch.no_grad():
            net.prior_scale.fill_(float(torch.rand(1)))
            net.prior_shift.fill_(float(torch.rand(1)))
        nets.append(net.eval())
    return nets


def _state(module: torch.nn.Module) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy() for k, v in module.state_dict().items()}


@pytest.mark.parametrize(("k", "prior"), [(1, 1), (3, 1), (3, None)])
def test_numpy_backend_equals_torch_for_single_models_and_ensembles(k, prior):
    nets = _members(k, prior)
    model = nets[0] if k == 1 else FeatureEnsemble(nets).eval()
    x = torch.rand(9, 7) * 6
    with torch.inference_mode():
        expected = model(x).numpy()
    got = NumpyMlpBackend(_state(model), prior).run(x.numpy())
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_members_standardised_differently_are_averaged_unfused():
    nets = _members(2)
    with torch.no_grad():
        nets[1].mean.add_(0.5)
    ensemble = FeatureEnsemble(nets).eval()
    state = _state(ensemble)
    assert len(split_members(state)) == 2 and fused_state(split_members(state)) is None
    x = torch.rand(4, 7) * 6
    with torch.inference_mode():
        np.testing.assert_allclose(NumpyMlpBackend(state, 1).run(x.numpy()), ensemble(x).numpy(), atol=1e-5)


def test_shipped_default_runs_on_numpy_by_default_and_agrees_with_onnx():
    pytest.importorskip("onnxruntime")
    auto, onnx = Selector.load(None), Selector.load(None, backend="onnx")
    assert auto.backend.name == "numpy" and onnx.backend.name == "onnx-cpu"
    names = feature_names(auto.meta.input)  # single-frame measurements, then any temporal ones
    scale = [{"contrast": 0.5, "t_has_prev": 1.0}.get(n, 4.0 if n.startswith("t_") else 7.0) for n in names]
    x = (np.random.default_rng(0).random((32, len(names))) * scale).astype(np.float32)
    np.testing.assert_allclose(auto.backend.run(x), onnx.backend.run(x), atol=1e-5)


def test_numpy_backend_refuses_what_it_cannot_run(tmp_path):
    onnx_only = tmp_path / "m.onnx"
    onnx_only.write_bytes(DEFAULT_MODEL.read_bytes())
    (tmp_path / "m.json").write_text(DEFAULT_MODEL.with_suffix(".json").read_text())
    with pytest.raises(SelectorError, match="does not exist; use --backend onnx"):
        Selector.load(onnx_only, backend="numpy")
    with pytest.raises(SelectorError, match="unknown backend"):
        Selector.load(None, backend="jax")
