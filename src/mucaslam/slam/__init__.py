"""ORB-SLAM3 in the loop (extra ``slam``): vocabularies, worker subprocesses, stream runs and evaluation.

Nothing here imports ``pyorbslam3`` or ``evo`` at import time; the worker process and the evaluation
import them when they run and raise :class:`~mucaslam.core.errors.MissingExtraError` when they are missing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.slam.runs import SlamConfig, run
    from mucaslam.slam.vocab import build_vocabulary, load_vocabulary
    from mucaslam.slam.vocab_stage import VocabConfig
    from mucaslam.slam.worker import SlamWorker

# The modules load on first use of one of their names: importing the package imports no extra.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.slam.runs": (
            "SlamConfig",
            "run",
        ),
        "mucaslam.slam.vocab": (
            "build_vocabulary",
            "load_vocabulary",
        ),
        "mucaslam.slam.vocab_stage": ("VocabConfig",),
        "mucaslam.slam.worker": ("SlamWorker",),
    },
)

__all__ = ["SlamConfig", "SlamWorker", "VocabConfig", "build_vocabulary", "load_vocabulary", "run"]
