"""The odometry noise model of the fusion graph: a turn's error is one fraction of the turn, not a sum of coin flips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mucaslam.core.errors import FusionError
from mucaslam.core.rig import default_rig
from mucaslam.fusion.core import Observation, fuse
from mucaslam.fusion.graph import NOISE_TERMS, POSITIVE_TERMS, FusionConfig, odometry_sigmas
from mucaslam.fusion.metrics import trajectory_metrics
from odometry_sim import OdometryNoise, legged_route, simulate_odometry, yaw_pose

RATE_NS = 50_000_000
TURN_ONLY = {"odom_floor_rad": 0.0, "odom_rot_per_m": 0.0}


def _chained_turn_sigma(config: FusionConfig, turn: float, steps: int) -> float:
    """Rotation sigma of ``steps`` chained odometry factors that together turn ``turn`` on the spot."""
    step = odometry_sigmas(config, yaw_pose(turn / steps))[0]
    return math.sqrt(steps) * float(step)


def test_a_correlated_turn_error_is_the_drift_models_fraction_of_a_turn_of_that_many_steps() -> None:
    quarter, steps = math.pi / 2, 35  # a quarter spot turn at 0.9 rad/s and 20 Hz
    correlated = FusionConfig(odom_turn_correlation_steps=steps, **TURN_ONLY)
    independent = FusionConfig(odom_turn_correlation_steps=1, **TURN_ONLY)
    # chained over the correlation length, the sigma is per_rad x the turn, as the gate's envelope has it
    assert _chained_turn_sigma(correlated, quarter, steps) == pytest.approx(0.03 * quarter)
    # independent steps shrink it by sqrt(steps): the odometry looked 6x surer of its turns than its drift model
    assert _chained_turn_sigma(independent, quarter, steps) == pytest.approx(0.03 * quarter / math.sqrt(steps))
    # a straight step's yaw noise (1 mrad) keeps a sigma far under the floor: straights are judged as before
    assert odometry_sigmas(FusionConfig(odom_turn_correlation_steps=steps), yaw_pose(0.001))[0] < 0.0023


@pytest.mark.parametrize("name", [*NOISE_TERMS, *POSITIVE_TERMS])
def test_a_negative_noise_term_is_refused_naming_it(name: str) -> None:
    with pytest.raises(FusionError, match=f"{name} = -0.01"):
        FusionConfig(**{name: -0.01})
    with pytest.raises(FusionError, match=f"{name} = nan"):
        FusionConfig(**{name: float("nan")})
    if name in NOISE_TERMS:
        FusionConfig(**{name: 0.0})  # 0 switches a term off
    else:
        with pytest.raises(FusionError, match=f"{name} = 0.0"):
            FusionConfig(**{name: 0.0})


@pytest.mark.parametrize("steps", [0, -1])
def test_a_correlation_length_under_one_step_is_refused(steps: int) -> None:
    with pytest.raises(FusionError, match=f"odom_turn_correlation_steps = {steps}: must be >= 1"):
        FusionConfig(odom_turn_correlation_steps=steps)


def test_the_map_corrects_the_odometrys_turn_scale_only_when_the_turn_error_is_correlated() -> None:
    pytest.importorskip("gtsam", reason="gtsam extra not installed")
    pytest.importorskip("evo", reason="slam extra (evo) not installed")
    # spot turns; the odometry over-counts every turn by 3 % (track width + skid), the map's rotation is exact
    gt = legged_route(600, leg=40)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    noise = OdometryNoise(wheel_scale=0.01, track_scale=0.03, slip_per_rad=0.01, heading_drift_per_m=0.0,
                          trans_noise_m=0.0005, yaw_noise_rad=0.0003)
    odom = simulate_odometry(gt, seed=4, noise=noise)
    rig = {c.name: c.pose for c in default_rig().cameras}
    obs = []
    for T in gt:
        Tc = T @ rig["cam0"]
        Tc[:3, 3] *= 0.4  # a monocular map's own scale
        obs.append([Observation("s/cam0:0", "cam0", Tc, 300)])

    def ate(config: FusionConfig) -> float:
        return trajectory_metrics(fuse(stamps, odom, obs, rig, config).poses, gt, stamps).ate_rmse_m

    e_odom = trajectory_metrics(odom, gt, stamps).ate_rmse_m
    e_independent = ate(FusionConfig(odom_turn_correlation_steps=1))
    e_correlated = ate(FusionConfig(odom_turn_correlation_steps=35))
    assert e_correlated < 0.7 * e_independent and e_independent <= 1.05 * e_odom, (e_odom, e_independent, e_correlated)
