"""GTSAM factors of the odometry + SLAM fusion (extra ``gtsam``): one builder for the batch and the iSAM2 path.

Variables: ``x<k>`` (``Pose3``) is the body pose ``T_odom_body`` at frame set ``k``; ``s<n>`` (a 1-vector) is
the log scale of SLAM segment ``n`` (metres per map unit = ``exp(s)``).

* Odometry: a ``BetweenFactorPose3`` between consecutive frame sets with the odometry's relative pose and a
  diagonal noise that grows with the step (translation ``floor + per_m * d``; rotation
  ``floor + per_rad * |angle| + per_m * d``).
* SLAM: a custom factor on ``(x_i, x_j, s_n)`` for two consecutive observations ``i < j`` of one segment, with
  sigmas that grow by ``sqrt(j - i)`` across a tracking gap (``slam_span_sqrt``).
  The map-frame camera motion ``dC = C_i^-1 C_j`` has its translation scaled by ``exp(s_n)`` and is mapped
  into the body frame, ``M = T_body_cam_i dC(s) T_body_cam_j^-1`` (the lever arm stays metric); the error
  is ``Log(M^-1 x_i^-1 x_j)``, under a robust (Cauchy or Huber) loss so a scale collapse is an outlier.
* Revisits: a ``BetweenFactorPose3`` on ``(x_i, x_j)`` that holds only the body's yaw between two visits of one
  place (measured from two images, ``slam/revisits.py``): roll, pitch and translation get sigmas so loose that
  they leave those to the rest of the graph; robust loss as SLAM's. They bound the heading drift that odometry
  accumulates between the visits.
* Priors: the first pose (the gauge) and a weak prior on each segment's log scale at its first estimate
  (keeps a segment that sees no translation solvable).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt
from mucaslam.core.errors import FusionError
from mucaslam.core.extras import require
from mucaslam.core.poses import rotation_angle


class RobustLoss(enum.Enum):
    CAUCHY = "cauchy"
    HUBER = "huber"


# the sigma terms that may be 0 (the term is off) but never negative
NOISE_TERMS = ("odom_trans_per_m", "odom_rot_per_rad", "odom_rot_per_m", "odom_floor_m", "odom_floor_rad",
               "slam_trans_m", "slam_trans_rel")
# the terms a residual is divided by: they must be > 0
POSITIVE_TERMS = ("slam_rot_rad", "robust_k", "scale_prior_sigma", "revisit_yaw_rad")
# a revisit factor holds the yaw only: these sigmas (rad, m) leave roll, pitch and translation free
_FREE_ROT_RAD, _FREE_TRANS_M = 10.0, 1e3


@dataclass(frozen=True)
class FusionConfig:
    """Noise model and scale checks of the odometry + SLAM fusion."""

    # The odometry defaults follow synth's default drift model (synth/odometry.py: 1-2 % wheel scale, 2 % track
    # width + 1 % skid on turns, 0.003 rad/sqrt(m) heading walk + a 0.1 % per-wheel yaw bias): set them from
    # your robot's drift (docs/fusion.md), since the gate judges SLAM against them.
    odom_trans_per_m: float = opt(0.02, "odometry translation sigma per metre driven")
    odom_rot_per_rad: float = opt(0.03, "odometry rotation sigma per radian turned")
    odom_rot_per_m: float = opt(0.006, "odometry heading sigma (rad) per metre driven")
    odom_floor_m: float = opt(0.002, "odometry translation sigma floor per step (m)")
    odom_floor_rad: float = opt(0.002, "odometry rotation sigma floor per step (rad)")
    # the per-radian error (track width, skid) is one fraction of every turn, the same from step to step; chained
    # independent steps of per_rad * angle shrink it by sqrt(steps) over a turn (a quarter spot turn at 20 Hz:
    # 35 steps, 1/6 of the drift model's error) and trust the odometry over the map on turns. 1 by default: on
    # tuning streams 35 helped where a map's turns were good and broke the 1.05 x rule where they were not
    odom_turn_correlation_steps: int = opt(1, "steps over which odometry's per-radian error is correlated: a "
                                              "step's turn sigma is per_rad * angle * sqrt(this)")
    # measured on a tuning render (route seed 11, monocular ORB-SLAM3 against ground truth): 0.013 rad per
    # sqrt(step) on segments of >= 150 factors, 0.06 and more on shorter ones; synth's odometry 0.003
    slam_rot_rad: float = opt(0.01, "SLAM relative rotation sigma per step (rad)")
    # monocular translation is the weak part: over 1 m windows of tuning renders its error (at the solved scale,
    # one per segment) was 3-8x odometry's; 0.05 m (more than a 20 Hz step) leaves odometry the translation and
    # SLAM the rotation, where it often beats odometry on turns
    slam_trans_m: float = opt(0.05, "SLAM relative translation sigma floor per step (m)")
    slam_trans_rel: float = opt(0.05, "SLAM relative translation sigma as a share of the step length")
    # with one step's sigma, a factor across a gap (a relocalisation into the map) outweighs the odometry over the
    # whole gap: on tuning streams such factors erred up to 8 deg over 387 frame sets against odometry's 1.9 and set
    # the worst fusions (1.38 and 1.43 x odometry alone; with the growth 0.93 and 1.05 x)
    slam_span_sqrt: bool = opt(True, "SLAM sigmas of a factor spanning n frame sets (across a tracking gap, a "
                                     "relocalisation) grow by sqrt(n), as n chained steps' would")
    # two-view yaw at the odometry's revisits on the tuning render (route seed 11): 0.9 deg median error against
    # ground truth, against odometry's 1.7 deg over the same spans (experiments/fusion_ceiling.py)
    revisit_yaw_rad: float = opt(0.0175, "least yaw sigma of a revisit factor (rad; the camera pairs' spread "
                                         "when larger, 3x with one pair): the body's yaw between two visits")
    robust: RobustLoss = opt(RobustLoss.CAUCHY, "robust loss on the SLAM and revisit factors")
    robust_k: float = opt(2.0, "robust loss threshold (whitened units)")
    scale_prior_sigma: float = opt(1.0, "sigma of the weak prior on each segment's log scale")
    scale_window: int = opt(15, "observations in the sliding window that measures a segment's local scale")
    scale_factor: float = opt(2.0, "start a new segment when the local scale leaves [ref/F, ref*F] of odometry's")
    scale_min_motion_m: float = opt(0.1, "odometry camera path in the window needed to measure the scale")
    rot_tolerance_rad: float = opt(
        0.0, "also start a new segment when the SLAM's rotation over the window differs from odometry's by more "
        "than this plus --rot-tolerance-rel of odometry's (0: no rotation check)"
    )
    rot_tolerance_rel: float = opt(0.1, "rotation check: share of odometry's rotation over the window allowed")
    gate: bool = opt(True, "test segments and the result against the odometry drift model (fusion/gate.py)")
    gate_window_m: float = opt(1.0, "gate windows: this much odometry path ...")
    gate_window_rad: float = opt(0.5, "... or this much turn")
    gate_drop_z: float = opt(3.0, "drop a segment whose median window departs from odometry by more sigmas")
    gate_final_z: float = opt(3.0, "block SLAM where the fused motion departs from odometry by more sigmas")
    gate_passes: int = opt(3, "solves after the first before the gate falls back to odometry alone")
    gate_min_factors: int = opt(20, "segments with fewer factors are down-weighted by sqrt(this / factors)")
    gate_ref_points: int = opt(100, "segments tracking fewer map points are down-weighted by sqrt(this / points)")
    gate_scale_cv: float = opt(0.1, "segments whose local scales spread more (sd / mean) are down-weighted")
    # not on the offline command line: only the live (iSAM2) path uses it; the batch path has the full gate
    live_gate: bool = opt(True, "live path: a segment's factors enter one gate window at a time, only when the "
                                "window agrees with odometry within gate_drop_z sigmas", cli=False)

    def __post_init__(self) -> None:
        for name in NOISE_TERMS:
            if not getattr(self, name) >= 0:  # `not >=` also refuses NaN
                raise FusionError(f"{name} = {getattr(self, name)}: a noise-model term must be >= 0")
        for name in POSITIVE_TERMS:
            if not getattr(self, name) > 0:
                raise FusionError(f"{name} = {getattr(self, name)}: must be > 0 (it divides a residual)")
        if self.odom_turn_correlation_steps < 1:
            raise FusionError(f"odom_turn_correlation_steps = {self.odom_turn_correlation_steps}: must be >= 1 "
                              "(1: independent steps)")


def X(k: int) -> int:
    gtsam = _gtsam()
    return int(gtsam.symbol("x", k))


def S(n: int) -> int:
    gtsam = _gtsam()
    return int(gtsam.symbol("s", n))


def _gtsam() -> Any:
    return require("gtsam", "gtsam", "odometry + SLAM fusion")


def pose3(T: NDArray[np.float64]) -> Any:
    return _gtsam().Pose3(np.asarray(T, dtype=np.float64))


def odometry_sigmas(config: FusionConfig, delta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(6,)`` sigmas (rotation first, as GTSAM orders Pose3 tangents) of one odometry step."""
    d = float(np.linalg.norm(delta[:3, 3]))
    angle = rotation_angle(delta[:3, :3])
    turn = angle * math.sqrt(config.odom_turn_correlation_steps)
    rot = config.odom_floor_rad + config.odom_rot_per_rad * turn + config.odom_rot_per_m * d
    trans = config.odom_floor_m + config.odom_trans_per_m * d
    return np.array([rot] * 3 + [trans] * 3)


def slam_sigmas(config: FusionConfig, span: int, step_m: float) -> tuple[float, float]:
    """``(rotation rad, translation m)`` sigma of a SLAM factor between frame sets ``span`` apart, ``step_m`` of
    odometry path apart."""
    grow = math.sqrt(max(span, 1)) if config.slam_span_sqrt else 1.0
    return config.slam_rot_rad * grow, config.slam_trans_m * grow + config.slam_trans_rel * step_m


def slam_measurement(
    dC: NDArray[np.float64], T_bc_i: NDArray[np.float64], T_bc_j: NDArray[np.float64], log_scale: float
) -> NDArray[np.float64]:
    """Metric body motion ``T_body_cam_i dC(s) T_body_cam_j^-1`` of a map-frame camera motion ``dC``."""
    D = dC.copy()
    D[:3, 3] *= math.exp(log_scale)
    return np.asarray(T_bc_i @ D @ np.linalg.inv(T_bc_j))


class FactorBuilder:
    """Builds the fusion's factors and initial values; the batch and the iSAM2 path use the same calls."""

    def __init__(self, config: FusionConfig) -> None:
        self.config = config
        self.gtsam = _gtsam()
        g = self.gtsam
        self._robust_est = (
            g.noiseModel.mEstimator.Cauchy.Create(config.robust_k)
            if config.robust is RobustLoss.CAUCHY
            else g.noiseModel.mEstimator.Huber.Create(config.robust_k)
        )

    def pose_prior(self, k: int, T: NDArray[np.float64]) -> Any:
        g = self.gtsam
        return g.PriorFactorPose3(X(k), pose3(T), g.noiseModel.Diagonal.Sigmas(np.full(6, 1e-4)))

    def scale_prior(self, n: int, log_scale: float) -> Any:
        g = self.gtsam
        noise = g.noiseModel.Isotropic.Sigma(1, self.config.scale_prior_sigma)
        return g.PriorFactorVector(S(n), np.array([log_scale]), noise)

    def odometry_factor(self, k: int, T_k: NDArray[np.float64], T_next: NDArray[np.float64]) -> Any:
        g = self.gtsam
        delta = np.linalg.inv(T_k) @ T_next
        noise = g.noiseModel.Diagonal.Sigmas(odometry_sigmas(self.config, delta))
        return g.BetweenFactorPose3(X(k), X(k + 1), pose3(delta), noise)

    def revisit_factor(self, i: int, j: int, yaw_rad: float, sigma_rad: float) -> Any:
        """The body's yaw from frame set ``i`` to ``j`` (a revisit) with sigma ``sigma_rad``, nothing else."""
        g = self.gtsam
        D = np.eye(4)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        D[:2, :2] = [[c, -s], [s, c]]
        sigmas = np.array([_FREE_ROT_RAD, _FREE_ROT_RAD, sigma_rad] + [_FREE_TRANS_M] * 3)
        noise = g.noiseModel.Robust.Create(self._robust_est, g.noiseModel.Diagonal.Sigmas(sigmas))
        return g.BetweenFactorPose3(X(i), X(j), pose3(D), noise)

    def slam_factor(
        self,
        i: int,
        j: int,
        n: int,
        dC: NDArray[np.float64],
        T_bc_i: NDArray[np.float64],
        T_bc_j: NDArray[np.float64],
        step_m: float,
        inflation: float = 1.0,
    ) -> Any:
        """Relative-pose factor of segment ``n`` between frame sets ``i`` and ``j`` (``step_m``: odometry step);
        ``inflation`` multiplies its sigmas (the gate's weight of the segment)."""
        g = self.gtsam
        rot, trans = slam_sigmas(self.config, j - i, step_m)
        sigmas = inflation * np.array([rot] * 3 + [trans] * 3)
        noise = g.noiseModel.Robust.Create(self._robust_est, g.noiseModel.Diagonal.Sigmas(sigmas))
        error = make_slam_error(dC, T_bc_i, T_bc_j)
        return g.CustomFactor(noise, [X(i), X(j), S(n)], error)


def make_slam_error(
    dC: NDArray[np.float64], T_bc_i: NDArray[np.float64], T_bc_j: NDArray[np.float64]
) -> Callable[[Any, Any, Any], NDArray[np.float64]]:
    """The error function of a SLAM factor, with analytic pose Jacobians and a central difference in scale."""
    g = _gtsam()
    Pose3 = g.Pose3
    # T_bc_i D(s) T_bc_j^-1 is linear in the scale s = exp(log_scale), since D(s) = [R, s t; 0 1]: split it once
    # into its rotation and translation parts, so each evaluation (the optimiser calls it thousands of times on
    # a long route) is one 4x4 sum instead of products and an inverse
    inv_j = np.linalg.inv(T_bc_j)
    rotation_part = np.eye(4)
    rotation_part[:3, :3] = dC[:3, :3]
    translation_part = np.zeros((4, 4))
    translation_part[:3, 3] = dC[:3, 3]
    fixed = T_bc_i @ rotation_part @ inv_j
    per_scale = T_bc_i @ translation_part @ inv_j

    def measured(log_scale: float) -> Any:
        return Pose3(fixed + math.exp(log_scale) * per_scale)

    def error(this: Any, values: Any, H: Any) -> NDArray[np.float64]:
        ki, kj, ks = this.keys()
        Xi, Xj = values.atPose3(ki), values.atPose3(kj)
        log_scale = float(values.atVector(ks)[0])
        P = Xi.between(Xj)
        E = measured(log_scale).between(P)
        e = np.asarray(Pose3.Logmap(E))
        if H is not None:
            J = np.asarray(Pose3.LogmapDerivative(E))
            H[0] = -J @ np.asarray(P.inverse().AdjointMap())
            H[1] = J
            h = 1e-6
            plus = np.asarray(Pose3.Logmap(measured(log_scale + h).between(P)))
            minus = np.asarray(Pose3.Logmap(measured(log_scale - h).between(P)))
            H[2] = ((plus - minus) / (2 * h)).reshape(6, 1)
        return e

    return error
