"""PyTorch backend of the selector: a trained network (checkpoint or safetensors) scored in eval mode.

``torch.set_num_threads`` is set to the selector's thread count; ``device="auto"`` uses CUDA when present.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from mucaslam.core.errors import SelectorError
from mucaslam.nets.checkpoint import load_model
from mucaslam.nets.cnn import ScoringNet, pick_device
from mucaslam.nets.sidecar import ModelMeta

log = logging.getLogger(__name__)


class TorchBackend:
    """``(B, C, H, W)`` float32 -> ``(B,)`` scores through a PyTorch module (softmax included)."""

    def __init__(self, net: torch.nn.Module, *, threads: int = 1, device: str = "auto") -> None:
        self.device = pick_device(device)
        if self.device.type == "cpu":
            torch.set_num_threads(max(1, int(threads)))
        self.net = net.to(self.device).eval()
        self.name = "torch-cuda" if self.device.type == "cuda" else "torch-cpu"

    @classmethod
    def from_file(cls, path: Path, meta: ModelMeta, *, threads: int = 1, device: str = "auto") -> TorchBackend:
        from mucaslam.nets.measurements import FeatureConfig

        if isinstance(meta.input, FeatureConfig):
            from mucaslam.nets.features_mlp import load

            feature_net, features = load(Path(path))
            if features != meta.input:
                raise SelectorError(f"{path}: the sidecar's features {meta.input} differ from the weights' {features}")
            return cls(feature_net, threads=threads, device=device)
        net = load_model(Path(path))
        if net.config.preprocess != meta.input:
            raise SelectorError(
                f"{path}: the sidecar's input {meta.input} differs from the checkpoint's {net.config.preprocess}; "
                "re-export the model"
            )
        return cls(ScoringNet(net), threads=threads, device=device)

    def run(self, batch: NDArray[np.float32]) -> NDArray[np.float32]:
        with torch.inference_mode():
            out = self.net(torch.from_numpy(np.ascontiguousarray(batch)).to(self.device))
        return np.asarray(out.float().cpu().numpy(), dtype=np.float32).reshape(-1)
