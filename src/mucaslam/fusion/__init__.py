"""Wheel odometry + SLAM map segments fused into one metric body trajectory (extra ``gtsam``).

* :mod:`mucaslam.fusion.graph` — the noise model (:class:`FusionConfig`) and the GTSAM factors;
* :mod:`mucaslam.fusion.core` — :class:`FusionCore` (causal segment bookkeeping, scale checks), the batch
  :func:`fuse` (Levenberg-Marquardt; also takes :class:`Revisit` loop closures) and the live
  :class:`IncrementalFusion` (iSAM2);
* :mod:`mucaslam.fusion.live` — :class:`LiveFusion`, the ROS-free buffer that turns stamped odometry, frame
  sets and SLAM poses into fused poses in stamp order (the ROS nodes hand it their messages);
* :mod:`mucaslam.fusion.metrics` — ATE after one SE(3) alignment and RPE of a whole body trajectory (evo).

The package imports only :mod:`mucaslam.core`: ``slam/`` (offline, ``mucaslam slam --odometry``) and ``ros/``
(live) both use it. Nothing here imports ``gtsam`` or ``evo`` at import time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mucaslam.core.lazy import lazy_names

if TYPE_CHECKING:
    from mucaslam.fusion.core import FusedTrajectory, Observation, Revisit, fuse
    from mucaslam.fusion.graph import FusionConfig
    from mucaslam.fusion.live import FusedPose, FusionNodeConfig, LiveFusion
    from mucaslam.fusion.metrics import se3_aligned, trajectory_metrics

# The modules load on first use of one of their names: importing the package imports no extra.
__getattr__ = lazy_names(
    __name__,
    {
        "mucaslam.fusion.core": ("FusedTrajectory", "Observation", "Revisit", "fuse"),
        "mucaslam.fusion.graph": ("FusionConfig",),
        "mucaslam.fusion.live": ("FusedPose", "FusionNodeConfig", "LiveFusion"),
        "mucaslam.fusion.metrics": ("se3_aligned", "trajectory_metrics"),
    },
)

__all__ = [
    "FusedPose",
    "FusedTrajectory",
    "FusionConfig",
    "FusionNodeConfig",
    "LiveFusion",
    "Observation",
    "Revisit",
    "fuse",
    "se3_aligned",
    "trajectory_metrics",
]
