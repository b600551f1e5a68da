"""Rerun recordings of a dataset and the stages' outputs (extra ``rerun``): ``mucaslam view``.

The entity schema and the writer live in :mod:`mucaslam.core.recorder`, which the stages that record while
they run (select, slam, ros) share; this package reads finished outputs (choices, labels, SLAM runs) and
drives it. See docs/view.md.

The stage is :mod:`mucaslam.view.stage` (``ViewConfig``, ``run``); its inputs are read in :mod:`mucaslam.view.inputs`.
"""

from __future__ import annotations

__all__: list[str] = []
