"""Training: the CNN loop (``mucaslam train``), the features-mlp loop (``train-features``), datasets, augmentation."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mucaslam.train.cnn import TrainConfig
    from mucaslam.train.dataset import FrameTable, read_labels, split_by_sequence
    from mucaslam.train.degrade import DegradeConfig, degrade
    from mucaslam.train.features import FeatureTrainConfig

# name -> module: the heavy modules (torch, ...) load on first use, not at import.
_WHERE = {
    "TrainConfig": "mucaslam.train.cnn",
    "FrameTable": "mucaslam.train.dataset",
    "read_labels": "mucaslam.train.dataset",
    "split_by_sequence": "mucaslam.train.dataset",
    "DegradeConfig": "mucaslam.train.degrade",
    "degrade": "mucaslam.train.degrade",
    "FeatureTrainConfig": "mucaslam.train.features",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DegradeConfig",
    "FeatureTrainConfig",
    "FrameTable",
    "TrainConfig",
    "degrade",
    "read_labels",
    "split_by_sequence",
]
