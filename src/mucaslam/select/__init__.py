"""Runtime selection: the Selector (numpy, ONNX Runtime or PyTorch backends), switching policies, the select stage."""

from __future__ import annotations

from mucaslam.core.choices import read_choices
from mucaslam.select.policy import (
    ArgmaxPolicy,
    HysteresisPolicy,
    Policy,
    PolicyConfig,
    PolicyKind,
    TopKPolicy,
    apply_policy,
    make_policy,
)
from mucaslam.select.selector import DEFAULT_MODEL, Backend, Selector, SelectorConfig, read_meta
from mucaslam.select.stage import SelectConfig, run

__all__ = [
    "DEFAULT_MODEL",
    "ArgmaxPolicy",
    "Backend",
    "HysteresisPolicy",
    "Policy",
    "PolicyConfig",
    "PolicyKind",
    "SelectConfig",
    "Selector",
    "SelectorConfig",
    "TopKPolicy",
    "apply_policy",
    "make_policy",
    "read_choices",
    "read_meta",
    "run",
]
