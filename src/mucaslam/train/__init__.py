"""Training: the CNN loop (``mucaslam train``), the features-mlp loop (``train-features``), datasets, augmentation.

The stages are ``mucaslam.train.cnn`` (``mucaslam train``), ``.features`` (``train-features``) and ``.degrade``
(``augment``); the package re-exports nothing, so torch loads only with a module that needs it.
"""

from __future__ import annotations

__all__: list[str] = []
