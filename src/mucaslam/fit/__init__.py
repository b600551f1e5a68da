"""Fit the selector to a user's own recording: label, measure, train, evaluate (``mucaslam fit``).

The stage is :mod:`mucaslam.fit.stage` (``FitConfig``, ``run``).
"""

from __future__ import annotations

__all__: list[str] = []
