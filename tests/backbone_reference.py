"""A fixed state and input for the backbones, and the reference torchvision gave for them.

``tests/data/backbone_reference.json`` holds, per backbone, torchvision's parameter names and shapes
and the features its model computes from :func:`reference_state` and :func:`reference_input`.
The project does not install torchvision; the file was written with torchvision 0.29.1 by

    python tests/backbone_reference.py tests/data/backbone_reference.json

in an environment that has it.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import torch

REFERENCE = Path(__file__).parent / "data" / "backbone_reference.json"
SEED = 20261225


def reference_state(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Seeded values for every tensor of ``state``, scaled so activations neither vanish nor explode."""
    gen = torch.Generator().manual_seed(SEED)
    out: dict[str, torch.Tensor] = {}
    for key in sorted(state):
        tensor = state[key]
        if not tensor.is_floating_point():
            out[key] = tensor.clone()
        elif key.endswith("running_var"):
            out[key] = 0.5 + torch.rand(tensor.shape, generator=gen)
        elif key.endswith(("running_mean", "bias")):
            out[key] = 0.1 * torch.randn(tensor.shape, generator=gen)
        elif tensor.ndim == 1:  # norm scales
            out[key] = 1.0 + 0.1 * torch.randn(tensor.shape, generator=gen)
        else:
            fan_in = tensor[0].numel()
            out[key] = torch.randn(tensor.shape, generator=gen) / math.sqrt(fan_in)
    return out


def reference_input() -> torch.Tensor:
    return torch.randn((2, 3, 64, 80), generator=torch.Generator().manual_seed(SEED + 1))


def _write(path: Path) -> None:
    import torchvision

    nets = {
        "resnet18": torchvision.models.resnet18(weights=None),
        "mobilenet_v3_small": torchvision.models.mobilenet_v3_small(weights=None),
    }
    nets["resnet18"].fc = torch.nn.Identity()
    nets["mobilenet_v3_small"].classifier = torch.nn.Identity()
    table = {"torchvision": torchvision.__version__, "torch": torch.__version__, "backbones": {}}
    for name, net in nets.items():
        state = net.state_dict()
        net.load_state_dict(reference_state(state), strict=True)
        with torch.no_grad():
            features = net.eval()(reference_input())
        table["backbones"][name] = {
            "shapes": {key: list(value.shape) for key, value in state.items()},
            "features": [[float(f"{v:.7g}") for v in row] for row in features.tolist()],
        }
    path.write_text(json.dumps(table, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    _write(Path(sys.argv[1]))
