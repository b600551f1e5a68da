"""Runtime selection: the Selector (numpy, ONNX Runtime or PyTorch backends), switching policies, the select stage."""

from __future__ import annotations

from mucaslam.select.selector import Selector, SelectorConfig

__all__ = ["Selector", "SelectorConfig"]
