"""Odometry self-calibration: the yaw scale and yaw bias of a differential drive, from SLAM rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odometry_sim import OdometryNoise, legged_route, simulate_odometry

from mucaslam.fusion.calibration import OdometryCalibration, YawWindow, body_yaw, corrected, estimate
from mucaslam.fusion.graph import FusionConfig

# systematic errors only (and a little noise): 3 % over-counted turns, 0.004 rad of yaw per metre
BIASED = OdometryNoise(wheel_scale=0.0, track_scale=0.03, slip_per_rad=0.0, heading_drift_per_m=0.004,
                       trans_noise_m=0.0002, yaw_noise_rad=0.0002)


def windows(odom: np.ndarray, truth: np.ndarray, step: int = 20) -> list[YawWindow]:
    out = []
    for i in range(0, len(truth) - step, step):
        j = i + step
        o, t = np.linalg.inv(odom[i]) @ odom[j], np.linalg.inv(truth[i]) @ truth[j]
        path = sum(float(np.linalg.norm((np.linalg.inv(odom[k]) @ odom[k + 1])[:3, 3])) for k in range(i, j))
        out.append(YawWindow(body_yaw(o), body_yaw(t), path, step, step))
    return out


def heading_error(poses: np.ndarray, truth: np.ndarray) -> float:
    return max(abs(body_yaw(np.linalg.inv(p) @ t)) for p, t in zip(poses, truth, strict=True))


def test_the_yaw_scale_and_bias_are_recovered_and_the_corrected_odometry_holds_its_heading() -> None:
    truth = legged_route(1200, leg=60, turn_speed=0.03)
    odom = simulate_odometry(truth, seed=3, noise=BIASED)
    calib = estimate(windows(odom, truth), FusionConfig())
    assert calib.applied and calib.rejected == 0
    assert calib.yaw_scale == pytest.approx(0.03, abs=0.005)
    assert calib.yaw_bias_per_m == pytest.approx(0.004, abs=0.0008)
    assert heading_error(corrected(odom, calib), truth) < 0.2 * heading_error(odom, truth)


def test_outlier_windows_are_rejected_and_do_not_move_the_estimate() -> None:
    truth = legged_route(1200, leg=60, turn_speed=0.03)
    odom = simulate_odometry(truth, seed=3, noise=BIASED)
    clean = estimate(windows(odom, truth), FusionConfig())
    bad = windows(odom, truth)
    for n in range(0, len(bad), 10):  # every tenth window from a map that spun 0.3 rad
        w = bad[n]
        bad[n] = YawWindow(w.odometry_yaw, w.slam_yaw + 0.3, w.path_m, w.steps, w.factors)
    calib = estimate(bad, FusionConfig())
    assert calib.rejected >= len(bad) // 10
    assert calib.yaw_scale == pytest.approx(clean.yaw_scale, abs=0.003)
    assert calib.yaw_bias_per_m == pytest.approx(clean.yaw_bias_per_m, abs=0.0005)


def test_too_little_evidence_leaves_the_odometry_as_it_is() -> None:
    truth = legged_route(200, leg=60, turn_speed=0.03)
    odom = simulate_odometry(truth, seed=3, noise=BIASED)
    calib = estimate(windows(odom, truth)[:5], FusionConfig(calib_min_windows=20))
    assert not calib.applied
    np.testing.assert_array_equal(corrected(odom, calib), odom)


def test_the_prior_keeps_weak_evidence_near_zero() -> None:
    """Windows with no turn say nothing of the yaw scale: it stays at its prior's mean."""
    truth = legged_route(600, leg=600)  # one straight leg
    odom = simulate_odometry(truth, seed=3, noise=BIASED)
    calib = estimate(windows(odom, truth), FusionConfig())
    assert abs(calib.yaw_scale) < 1e-6
    assert calib.yaw_bias_per_m == pytest.approx(0.004, abs=0.001)


def test_correction_keeps_the_first_pose_and_the_step_lengths() -> None:
    truth = legged_route(300, leg=60, turn_speed=0.03)
    odom = simulate_odometry(truth, seed=3, noise=BIASED)
    fixed = corrected(odom, OdometryCalibration(0.02, 0.003, 0.0, 0.0, 30, 0, True))
    np.testing.assert_allclose(fixed[0], odom[0])
    steps = [np.linalg.norm((np.linalg.inv(a) @ b)[:3, 3]) for a, b in zip(fixed[:-1], fixed[1:], strict=True)]
    raw = [np.linalg.norm((np.linalg.inv(a) @ b)[:3, 3]) for a, b in zip(odom[:-1], odom[1:], strict=True)]
    np.testing.assert_allclose(steps, raw, atol=1e-12)
    assert math.isclose(float(np.linalg.det(fixed[-1][:3, :3])), 1.0, abs_tol=1e-9)
