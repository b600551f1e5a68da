"""Evaluation: Table I metrics, switch-to-best against baselines and ORB-cost references, real-frame checks, the
report, the bench.

The stages are ``mucaslam.evaluation.evaluate``, ``.real`` and ``.bench`` (``run`` / ``run_evaluation`` and their
configs); the package re-exports nothing, so no module loads torch before it is used.
"""

from __future__ import annotations

__all__: list[str] = []
