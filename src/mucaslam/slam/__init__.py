"""ORB-SLAM3 in the loop (extra ``slam``): vocabularies, worker subprocesses, stream runs and evaluation.

The odometry fusion of a run (``--odometry``) is :mod:`mucaslam.fusion`; :mod:`mucaslam.slam.fusion_run` feeds it a
run's streams and writes the fused outputs.

Nothing here imports ``pyorbslam3`` or ``evo`` at import time; the worker process and the evaluation
import them when they run and raise :class:`~mucaslam.core.errors.MissingExtraError` when they are missing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.slam.config import SlamConfig
    from mucaslam.slam.fusion_run import refuse
    from mucaslam.slam.keyframes import MapSnapshot, read_snapshots
    from mucaslam.slam.runs import run_stream
    from mucaslam.slam.stage import SlamRun, run
    from mucaslam.slam.summary import read_runs, read_summary
    from mucaslam.slam.vocab import build_vocabulary, load_vocabulary
    from mucaslam.slam.vocab_stage import VocabConfig
    from mucaslam.slam.worker import SlamWorker

# The modules load on first use of one of their names: importing the package imports no extra.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.slam.config": ("SlamConfig",),
        "mucaslam.slam.fusion_run": ("refuse",),
        "mucaslam.slam.keyframes": ("MapSnapshot", "read_snapshots"),
        "mucaslam.slam.runs": ("run_stream",),
        "mucaslam.slam.stage": ("SlamRun", "run"),
        "mucaslam.slam.summary": ("read_runs", "read_summary"),
        "mucaslam.slam.vocab": (
            "build_vocabulary",
            "load_vocabulary",
        ),
        "mucaslam.slam.vocab_stage": ("VocabConfig",),
        "mucaslam.slam.worker": ("SlamWorker",),
    },
)

__all__ = [
    "MapSnapshot",
    "SlamConfig",
    "SlamRun",
    "SlamWorker",
    "VocabConfig",
    "build_vocabulary",
    "load_vocabulary",
    "read_runs",
    "read_snapshots",
    "read_summary",
    "refuse",
    "run",
    "run_stream",
]
