"""Training: the CNN loop (``mucaslam train``), the features-mlp loop (``train-features``), datasets, augmentation."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.train.cnn import TrainConfig
    from mucaslam.train.dataset import split_by_sequence
    from mucaslam.train.degrade import DegradeConfig, degrade
    from mucaslam.train.features import FeatureTrainConfig

# The heavy modules (torch, ...) load on first use of one of their names, not at import.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.train.cnn": ("TrainConfig",),
        "mucaslam.train.dataset": ("split_by_sequence",),
        "mucaslam.train.degrade": (
            "DegradeConfig",
            "degrade",
        ),
        "mucaslam.train.features": ("FeatureTrainConfig",),
    },
)


__all__ = [
    "DegradeConfig",
    "FeatureTrainConfig",
    "TrainConfig",
    "degrade",
    "split_by_sequence",
]
