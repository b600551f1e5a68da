"""Evaluation: Table I metrics, switch-to-best against baselines and ORB-cost references, real-frame checks, the
report, the bench."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.core.metrics import binary_metrics, roc_auc, spearman
    from mucaslam.evaluation.bench import BenchConfig
    from mucaslam.evaluation.evaluate import EvaluateConfig
    from mucaslam.evaluation.real import RealEvalConfig, run_evaluation

# The heavy modules (torch, ...) load on first use of one of their names, not at import.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.evaluation.bench": ("BenchConfig",),
        "mucaslam.evaluation.evaluate": ("EvaluateConfig",),
        "mucaslam.evaluation.real": ("RealEvalConfig", "run_evaluation"),
        "mucaslam.core.metrics": ("binary_metrics", "roc_auc", "spearman"),
    },
)


__all__ = ["BenchConfig", "EvaluateConfig", "RealEvalConfig", "binary_metrics", "roc_auc", "run_evaluation", "spearman"]
