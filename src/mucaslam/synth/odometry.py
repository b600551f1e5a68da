"""Simulated wheel odometry: a differential drive's encoders along the ground-truth drive, integrated with errors.

The true drive gives each wheel's travel per sample (forward travel -+ half the track width times the yaw
increment). The odometry sees it through seeded, fixed errors of the robot and random ones of the floor:

* each wheel's radius scale error: a common error of 1-2 % (sign at random) plus a small one per wheel, so
  the path length is off by ~the common error and straight legs curve (a yaw bias);
* a track-width error: every turn is over- or under-counted by that fraction;
* skid on turns: the wheels report more yaw than the body turned (a fraction of the turn), with random skid
  growing with the square root of the angle turned;
* heading drift (no gyro): a random walk on heading with the square root of the wheels' travel;
* per-sample noise: white noise on each wheel's travel and the encoders' quantisation.

The integration is planar (z = 0, no roll or pitch) from ``T_odom_body = I`` at the first frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt
from mucaslam.synth.trajectory import Trajectory

F64 = NDArray[np.float64]


def _flag(name: str) -> str:
    return "--odometry-" + name.replace("_", "-")


@dataclass(frozen=True)
class OdometryNoise:
    """The wheel odometry model: sample rate, robot geometry and error magnitudes (fractions unless stated)."""

    rate_hz: float = opt(100.0, "odometry samples per second", flag=_flag("rate_hz"))
    track_width_m: float = opt(0.5, "distance between the two drive wheels (m)", flag=_flag("track_width_m"))
    wheel_scale_min: float = opt(0.01, "smallest common wheel-radius scale error (its sign is drawn)",
                                 flag=_flag("wheel_scale_min"))
    wheel_scale_max: float = opt(0.02, "largest common wheel-radius scale error", flag=_flag("wheel_scale_max"))
    wheel_scale_differential: float = opt(0.001, "largest extra scale error of each wheel on its own (uniform +-): "
                                          "a yaw bias on straight legs", flag=_flag("wheel_scale_differential"))
    track_width_error: float = opt(0.02, "largest track-width error (uniform +-): a yaw scale error on every turn",
                                   flag=_flag("track_width_error"))
    turn_slip: float = opt(0.01, "yaw the wheels over-report on turns (skid), share of the angle turned",
                           flag=_flag("turn_slip"))
    turn_slip_noise: float = opt(0.02, "random skid on turns: heading noise std per sqrt(rad turned)",
                                 flag=_flag("turn_slip_noise"))
    heading_drift: float = opt(0.003, "heading random walk std per sqrt(m of wheel travel), rad",
                               flag=_flag("heading_drift"))
    speed_noise: float = opt(0.01, "white noise std on each wheel's travel per sample, share of that travel",
                             flag=_flag("speed_noise"))
    encoder_resolution_m: float = opt(0.0005, "wheel travel per encoder tick (m)", flag=_flag("encoder_resolution_m"))


@dataclass(frozen=True)
class OdometryErrors:
    """The fixed errors drawn for one sequence (recorded in synth.json)."""

    scale_left: float
    scale_right: float
    track_width: float


def draw_errors(noise: OdometryNoise, rng: np.random.Generator) -> OdometryErrors:
    common = float(rng.uniform(noise.wheel_scale_min, noise.wheel_scale_max)) * float(rng.choice([-1.0, 1.0]))
    diff = noise.wheel_scale_differential
    return OdometryErrors(common + float(rng.uniform(-diff, diff)), common + float(rng.uniform(-diff, diff)),
                          float(rng.uniform(-noise.track_width_error, noise.track_width_error)))


def odometry_rng(route_seed: int) -> np.random.Generator:
    """The odometry's own generator: the same seed gives the same odometry, other seeds (routes) do not move."""
    return np.random.default_rng([route_seed, 0x0D0])


def _quantise(travel: F64, resolution: float) -> F64:
    """Per-sample travel as the encoder counts it (cumulative ticks, so nothing is lost between samples)."""
    if resolution <= 0:
        return travel
    ticks = np.round(np.concatenate([[0.0], np.cumsum(travel)]) / resolution)
    return np.asarray(np.diff(ticks) * resolution, dtype=np.float64)


def simulate(trajectory: Trajectory, times_s: F64, noise: OdometryNoise,
             rng: np.random.Generator) -> tuple[F64, OdometryErrors]:
    """``(N, 4, 4)`` odometry poses ``T_odom_body`` at drive times ``times_s``, the identity at the first."""
    errors = draw_errors(noise, rng)
    x = np.interp(times_s, trajectory.t, trajectory.x)
    y = np.interp(times_s, trajectory.t, trajectory.y)
    yaw = np.interp(times_s, trajectory.t, trajectory.yaw)
    d_yaw = np.diff(yaw)
    mid = yaw[:-1] + d_yaw / 2
    forward = np.diff(x) * np.cos(mid) + np.diff(y) * np.sin(mid)
    half = noise.track_width_m / 2
    left_true, right_true = forward - d_yaw * half, forward + d_yaw * half
    # one row of draws per sample, so a longer render extends the same odometry (same prefix)
    draws = rng.standard_normal((len(forward), 4))
    left = left_true * (1 + errors.scale_left) * (1 + noise.speed_noise * draws[:, 0])
    right = right_true * (1 + errors.scale_right) * (1 + noise.speed_noise * draws[:, 1])
    left, right = _quantise(left, noise.encoder_resolution_m), _quantise(right, noise.encoder_resolution_m)
    odo_forward = (left + right) / 2
    odo_yaw = (right - left) / (noise.track_width_m * (1 + errors.track_width))
    odo_yaw += noise.turn_slip * d_yaw + noise.turn_slip_noise * np.sqrt(np.abs(d_yaw)) * draws[:, 2]
    travel = (np.abs(left_true) + np.abs(right_true)) / 2
    odo_yaw += noise.heading_drift * np.sqrt(travel) * draws[:, 3]
    heading = np.concatenate([[0.0], np.cumsum(odo_yaw)])
    h_mid = heading[:-1] + odo_yaw / 2
    px = np.concatenate([[0.0], np.cumsum(odo_forward * np.cos(h_mid))])
    py = np.concatenate([[0.0], np.cumsum(odo_forward * np.sin(h_mid))])
    poses = np.tile(np.eye(4), (len(times_s), 1, 1))
    c, s = np.cos(heading), np.sin(heading)
    poses[:, 0, 0], poses[:, 0, 1], poses[:, 1, 0], poses[:, 1, 1] = c, -s, s, c
    poses[:, 0, 3], poses[:, 1, 3] = px, py
    return poses, errors
