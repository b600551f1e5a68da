"""Odometry + SLAM fusion: factors, scale breaks, batch vs iSAM2, odometry interpolation, outputs."""

from __future__ import annotations

import numpy as np
import pytest

from odometry_sim import OdometryNoise, legged_route, simulate_odometry, yaw_pose

pytest.importorskip("gtsam", reason="gtsam extra not installed")
pytest.importorskip("evo", reason="slam extra (evo) not installed")

from mucaslam.core.errors import FusionError
from mucaslam.core.rig import default_rig
from mucaslam.fusion.core import FusedTrajectory, IncrementalFusion, Observation, fuse
from mucaslam.fusion.graph import FusionConfig, slam_measurement
from mucaslam.fusion.metrics import trajectory_metrics

RATE_NS = 50_000_000
DRIFTY = OdometryNoise(wheel_scale=0.01, track_scale=-0.04, slip_per_rad=0.05, heading_drift_per_m=0.03)
# the odometry sigmas of that drifting model (the defaults follow synth's milder one); the SLAM observations are
# exact, so they earn a tight SLAM sigma (the default is what monocular ORB-SLAM3 measured on the route renders)
FOR_DRIFTY = FusionConfig(odom_trans_per_m=0.03, odom_rot_per_rad=0.03, odom_rot_per_m=0.02, slam_rot_rad=0.002)


def route(n: int, leg: int = 60) -> np.ndarray:
    """Drive 3 m straight (1 m/s at 20 Hz), turn 90° on the spot, repeat: the hard case for monocular scale."""
    return legged_route(n, leg)


def map_frame() -> np.ndarray:
    """An arbitrary SLAM map frame: rotated, offset."""
    S, a = np.eye(4), 0.7
    S[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    S[:3, 3] = [5.0, -1.0, 2.0]
    return S


def slam_observations(gt: np.ndarray, scales: np.ndarray, camera: str = "cam0") -> list[list[Observation]]:
    """One segment: the true camera poses in a map frame with the per-frame map scale ``scales``."""
    T_bc, S = default_rig().camera(camera).pose, map_frame()
    out = []
    for T, scale in zip(gt, scales, strict=True):
        Tc = S @ T @ T_bc
        Tc[:3, 3] *= scale
        out.append([Observation("cam0/cam0:0", camera, Tc)])
    return out


def rig_poses() -> dict[str, np.ndarray]:
    return {c.name: c.pose for c in default_rig().cameras}


def test_slam_measurement_keeps_the_lever_arm_metric() -> None:
    T_bc = default_rig().camera("cam2").pose
    body_motion = np.eye(4)
    body_motion[:3, 3] = [0.4, 0.1, 0.0]
    dC = np.linalg.inv(T_bc) @ body_motion @ T_bc
    dC[:3, 3] *= 0.25  # the map's units are 4x the metre
    assert np.allclose(slam_measurement(dC, T_bc, T_bc, np.log(4.0)), body_motion, atol=1e-12)


def test_fusion_with_consistent_slam_beats_drifting_odometry_and_finds_its_scale() -> None:
    gt = route(480)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=1, noise=DRIFTY)
    # noise-free SLAM poses: tell the fusion so (the default sigmas are for ORB-SLAM3's tracking-time poses)
    precise = FusionConfig(slam_rot_rad=0.0005)
    fused = fuse(stamps, odom, slam_observations(gt, np.full(len(gt), 0.3)), rig_poses(), precise)
    assert fused.poses.shape == (len(gt), 4, 4) and len(fused.sources) == len(gt)
    assert fused.breaks == ()
    assert fused.segments == 1 and fused.segment_scales[0] == pytest.approx(1 / 0.3, rel=0.05)
    assert fused.slam_share == 1.0
    ate_odom = trajectory_metrics(odom, gt, stamps).ate_rmse_m
    ate_fused = trajectory_metrics(fused.poses, gt, stamps).ate_rmse_m
    # the heading drift goes; odometry's wheel-scale error stays (SLAM is scale-free)
    assert ate_fused < 0.7 * ate_odom, (ate_fused, ate_odom)
    rot_odom = trajectory_metrics(odom, gt, stamps).rpe_1m_rot_deg
    rot_fused = trajectory_metrics(fused.poses, gt, stamps).rpe_1m_rot_deg
    assert rot_odom is not None and rot_fused is not None and rot_fused < 0.3 * rot_odom


def test_a_x10_scale_jump_is_rejected_and_the_trajectory_stays_within_odometry_error() -> None:
    gt = route(480)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=1, noise=DRIFTY)
    jump = 150  # in the middle of the on-the-spot turn at 120..180, where monocular scale collapses
    scales = np.where(np.arange(len(gt)) < jump, 0.3, 3.0)
    obs = slam_observations(gt, scales)
    fused = fuse(stamps, odom, obs, rig_poses())
    assert len(fused.breaks) == 1
    brk = fused.breaks[0]
    assert jump <= brk.frame <= jump + 3
    assert brk.local_scale < brk.ref_scale / 2
    assert fused.segments == 2
    assert fused.segment_scales[0] == pytest.approx(1 / 0.3, rel=0.05)
    assert fused.segment_scales[1] == pytest.approx(1 / 3.0, rel=0.05)
    ate_odom = trajectory_metrics(odom, gt, stamps).ate_rmse_m
    ate_fused = trajectory_metrics(fused.poses, gt, stamps).ate_rmse_m
    assert ate_fused <= ate_odom, (ate_fused, ate_odom)
    assert FusionConfig().scale_factor == 2.0  # the band the break was detected with


def test_incremental_isam2_matches_the_batch() -> None:
    gt = route(200)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=3, noise=DRIFTY)
    obs = slam_observations(gt, np.full(len(gt), 0.5))
    obs[80:110] = [[] for _ in range(30)]  # SLAM lost: odometry bridges the gap
    batch = fuse(stamps, odom, obs, rig_poses(), FOR_DRIFTY)
    live = IncrementalFusion(rig_poses(), FOR_DRIFTY)
    for t, T, o in zip(stamps, odom, obs, strict=True):
        live.step(int(t), T, o)
    inc: FusedTrajectory = live.trajectory()
    assert inc.sources == batch.sources
    assert inc.sources[90] == "odometry" and inc.sources[10] == "both"
    # iSAM2 relinearises lazily: close to the batch optimum, not equal
    assert np.abs(inc.poses[:, :3, 3] - batch.poses[:, :3, 3]).max() < 0.05
    ate_batch = trajectory_metrics(batch.poses, gt, stamps).ate_rmse_m
    ate_inc = trajectory_metrics(inc.poses, gt, stamps).ate_rmse_m
    assert ate_inc < 1.3 * ate_batch and ate_inc < trajectory_metrics(odom, gt, stamps).ate_rmse_m
    with pytest.raises(Exception, match="increase"):
        live.step(int(stamps[-1]), odom[-1], [])


def test_frame_sets_outside_the_odometry_are_a_clear_error() -> None:
    from mucaslam.core.errors import SlamError
    from mucaslam.core.odometry import Odometry
    from mucaslam.slam.fusion_run import odometry_at_frames

    gt = route(40)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odometry = Odometry(stamps[::2], gt[::2], origin="half-rate")
    assert np.allclose(odometry_at_frames(odometry, stamps[:-1])[:, :3, 3], gt[:-1, :3, 3], atol=1e-9)
    with pytest.raises(SlamError, match="does not cover"):
        odometry_at_frames(odometry, stamps)


def test_live_fusion_waits_for_slam_poses_and_bridges_with_odometry() -> None:
    from mucaslam.fusion.live import FusionNodeConfig, LiveFusion

    gt = route(480)
    stamps = 1_000_000_000 + np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=4, noise=DRIFTY)
    obs = slam_observations(gt, np.full(len(gt), 0.5))
    live = LiveFusion(rig_poses(), FusionNodeConfig(odometry_topic="/odom", slam_pose_topic="/orb/pose",
                                                    slam_wait_ms=100), FOR_DRIFTY)
    released = []
    for k, t in enumerate(stamps):
        now = int(t) + 5_000_000
        live.add_frame_set(int(t), "cam0", now)
        live.add_odometry(int(t), odom[k])
        if not 130 <= k < 160:  # SLAM lost for 30 frame sets: those wait 100 ms, then odometry bridges them
            live.add_slam_pose(int(t), obs[k][0].pose_wc)
        released += live.poll(now)
    released += live.poll(int(stamps[-1]) + 10**9)
    assert [p.stamp_ns for p in released] == list(stamps)
    assert [p.source for p in released] == ["odometry" if 130 <= k < 160 else "both" for k in range(len(gt))]
    assert live.segment == 1  # the gap of 30 > 10 frame sets: the poses after it start a new segment
    odom_metrics = trajectory_metrics(odom, gt, stamps)
    causal = trajectory_metrics(np.stack([p.pose for p in released]), gt, stamps)  # as published, unsmoothed
    assert causal.rpe_1m_rot_deg is not None and odom_metrics.rpe_1m_rot_deg is not None
    # the live gate admits SLAM factors one agreeing window (1 m) late, so the published poses gain less than
    # the smoothed trajectory: 0.72 x odometry's rotation error per metre on this drive
    assert causal.rpe_1m_rot_deg < 0.8 * odom_metrics.rpe_1m_rot_deg
    smoothed = trajectory_metrics(live.fusion.trajectory().poses, gt, stamps)
    assert smoothed.ate_rmse_m < odom_metrics.ate_rmse_m
    live.add_odometry(int(stamps[3]), odom[3])  # out of order: dropped, not an error
    assert live.dropped == 1


def test_a_map_whose_rotation_drifts_from_odometry_is_cut_when_the_rotation_check_is_on() -> None:
    gt = route(240)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=5, noise=DRIFTY)
    obs = slam_observations(gt, np.full(len(gt), 0.5))
    for k in range(100, len(gt)):  # from frame set 100 the map spins 0.02 rad per frame set about the camera's z
        obs[k] = [Observation(obs[k][0].segment, "cam0", obs[k][0].pose_wc @ yaw_pose(0.02 * (k - 100)))]
    assert fuse(stamps, odom, obs, rig_poses()).breaks == ()  # the scale check alone does not see it
    checked = fuse(stamps, odom, obs, rig_poses(), FusionConfig(rot_tolerance_rad=0.1))
    assert checked.breaks and all(b.kind == "rotation" for b in checked.breaks)
    assert 100 < checked.breaks[0].frame <= 130  # within about one window (15) of the start of the drift


def test_rpe_over_10_s_needs_10_s_of_trajectory_and_grows_with_drift() -> None:
    gt = route(480)  # 24 s at 20 Hz
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    exact = trajectory_metrics(gt, gt, stamps)
    assert exact.rpe_10s_rmse_m is not None and exact.rpe_10s_rmse_m < 1e-9
    assert trajectory_metrics(gt[:150], gt[:150], stamps[:150]).rpe_10s_rmse_m is None  # 7.5 s: no 10 s pair
    drifting = simulate_odometry(gt, seed=1, noise=DRIFTY)
    m = trajectory_metrics(drifting, gt, stamps)
    assert m.rpe_5s_rmse_m is not None and m.rpe_10s_rmse_m is not None
    assert m.rpe_10s_rmse_m > m.rpe_5s_rmse_m > 0.0  # drift accumulates with the interval


def test_the_slam_factor_error_is_the_measured_body_motion_against_the_poses() -> None:
    pytest.importorskip("gtsam", reason="gtsam extra")
    import gtsam

    from mucaslam.fusion.graph import make_slam_error

    T_bc_i, T_bc_j = default_rig().camera("cam1").pose, default_rig().camera("cam4").pose
    dC = map_frame()
    log_scale = np.log(2.5)
    body = slam_measurement(dC, T_bc_i, T_bc_j, log_scale)
    values = gtsam.Values()
    values.insert(1, gtsam.Pose3(np.eye(4)))
    values.insert(2, gtsam.Pose3(body))
    values.insert(3, np.array([log_scale]))
    factor = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(6), [1, 2, 3], make_slam_error(dC, T_bc_i, T_bc_j))
    assert np.allclose(factor.unwhitenedError(values), 0.0, atol=1e-9)  # poses that match the measurement: no error
    values.update(3, np.array([log_scale + 0.1]))
    assert np.linalg.norm(factor.unwhitenedError(values)) > 1e-3  # another scale: an error


def test_revisits_bound_the_heading_drift_and_a_wrong_one_is_an_outlier() -> None:
    from mucaslam.fusion.core import Revisit

    gt = route(480)  # two laps of a 3 m square: frame k + 240 is frame k's place and heading again
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=1, noise=DRIFTY)
    no_slam: list[list[Observation]] = [[] for _ in gt]

    def yaw(R: np.ndarray) -> float:
        return float(np.arctan2(R[1, 0], R[0, 0]))

    true = [Revisit(k, k + 240, yaw(gt[k][:3, :3].T @ gt[k + 240][:3, :3])) for k in range(0, 240, 20)]
    ate_odom = trajectory_metrics(odom, gt, stamps).ate_rmse_m
    fused = fuse(stamps, odom, no_slam, rig_poses(), FOR_DRIFTY, true)
    ate = trajectory_metrics(fused.poses, gt, stamps).ate_rmse_m
    assert fused.revisits == len(true) and fused.slam_share == 0.0
    assert ate < 0.7 * ate_odom, (ate, ate_odom)
    # a wrong match 90 deg off, among the right ones: the robust loss leaves it out
    wrong = [*true, Revisit(100, 400, true[5].yaw_rad + np.pi / 2)]
    ate_wrong = trajectory_metrics(fuse(stamps, odom, no_slam, rig_poses(), FOR_DRIFTY, wrong).poses, gt,
                                   stamps).ate_rmse_m
    assert ate_wrong < 1.05 * ate, (ate_wrong, ate)
    with pytest.raises(FusionError, match="revisit"):
        fuse(stamps, odom, no_slam, rig_poses(), FOR_DRIFTY, [Revisit(300, 200, 0.0)])


def test_a_revisit_is_as_uncertain_as_its_camera_pairs_disagree() -> None:
    from mucaslam.fusion.core import Revisit, revisit_sigma

    config = FusionConfig(revisit_yaw_rad=0.01)
    assert revisit_sigma(config, Revisit(0, 9, 0.3, views=1)) == pytest.approx(0.03)  # one pair: no evidence
    assert revisit_sigma(config, Revisit(0, 9, 0.3, views=3, spread_rad=0.002)) == pytest.approx(0.01)  # the floor
    assert revisit_sigma(config, Revisit(0, 9, 0.3, views=2, spread_rad=0.05)) == pytest.approx(0.05)
    with pytest.raises(FusionError, match="revisit_yaw_rad"):
        FusionConfig(revisit_yaw_rad=0.0)
