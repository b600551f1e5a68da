"""Rerun recordings of a dataset and the stages' outputs (extra ``rerun``): ``mucaslam view``.

The entity schema and the writer live in :mod:`mucaslam.core.recorder`, which the stages that record while
they run (select, slam, ros) share; this package reads finished outputs (choices, labels, SLAM runs) and
drives it. See docs/view.md.
"""

from __future__ import annotations

from mucaslam.view.inputs import SetChoice, read_choice_sets, read_good_features, read_slam_runs
from mucaslam.view.stage import ViewConfig, record_sequence, run

__all__ = ["SetChoice", "ViewConfig", "read_choice_sets", "read_good_features", "read_slam_runs",
           "record_sequence", "run"]
