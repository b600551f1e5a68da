"""Lazy public names for packages whose modules pull in heavy dependencies (torch, ONNX Runtime, ...).

``__getattr__ = lazy_names(__name__, {"mucaslam.slam.runs": ("SlamConfig", ...)})`` in a package's
``__init__`` makes ``from mucaslam.slam import SlamConfig`` import ``mucaslam.slam.runs`` on first use only,
so importing the package itself stays cheap and free of side effects.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_names(package: str, modules: Mapping[str, Sequence[str]]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that resolves each name of ``modules`` (module -> its names) on first use."""
    where = {name: module for module, names in modules.items() for name in names}

    def __getattr__(name: str) -> Any:
        if name in where:
            return getattr(importlib.import_module(where[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
