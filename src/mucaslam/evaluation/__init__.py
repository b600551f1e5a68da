"""Evaluation: Table I metrics, switch-to-best against baselines and ORB-cost references, the report, the bench."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mucaslam.evaluation.bench import BenchConfig
    from mucaslam.evaluation.evaluate import EvaluateConfig
    from mucaslam.evaluation.metrics import binary_metrics, roc_auc, spearman
    from mucaslam.evaluation.real import RealEvalConfig, run_evaluation

# name -> module: the heavy modules (torch, ...) load on first use, not at import.
_WHERE = {
    "BenchConfig": "mucaslam.evaluation.bench",
    "EvaluateConfig": "mucaslam.evaluation.evaluate",
    "binary_metrics": "mucaslam.evaluation.metrics",
    "roc_auc": "mucaslam.evaluation.metrics",
    "spearman": "mucaslam.evaluation.metrics",
    "RealEvalConfig": "mucaslam.evaluation.real",
    "run_evaluation": "mucaslam.evaluation.real",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["BenchConfig", "EvaluateConfig", "RealEvalConfig", "binary_metrics", "roc_auc", "run_evaluation", "spearman"]
