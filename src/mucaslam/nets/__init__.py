"""The models: the paper's CNN presets and the light ones, features-mlp and its measurements, preprocessing,
one sidecar format for every kind, ONNX export. torch loads only when a torch-backed name is used.

Import from the modules (``mucaslam.nets.cnn``, ``.features_mlp``, ``.measurements``, ``.sidecar``, ``.export``,
...); the package re-exports nothing, so torch loads only with a module that needs it.
"""

from __future__ import annotations

__all__: list[str] = []
