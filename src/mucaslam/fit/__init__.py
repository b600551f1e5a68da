"""Fit the selector to a user's own recording: label, measure, train, evaluate (``mucaslam fit``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mucaslam.fit.stage import FitConfig, run

__all__ = ["FitConfig", "run"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from mucaslam.fit import stage

        return getattr(stage, name)
    raise AttributeError(name)
