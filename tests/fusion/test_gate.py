"""The fusion gate: SLAM segments that disagree with odometry are dropped or down-weighted, never ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from odometry_sim import OdometryNoise, legged_route, simulate_odometry, yaw_pose

pytest.importorskip("gtsam", reason="gtsam extra not installed")
pytest.importorskip("evo", reason="slam extra (evo) not installed")

from mucaslam.core.rig import default_rig
from mucaslam.fusion.core import IncrementalFusion, Observation, fuse
from mucaslam.fusion.gate import OdometryEnvelope, segment_weight
from mucaslam.fusion.graph import FusionConfig
from mucaslam.fusion.metrics import trajectory_metrics

RATE_NS = 50_000_000
# the observations below are exact (or drift by design): a SLAM this precise earns the old, tight sigma
PRECISE = FusionConfig(slam_rot_rad=0.002)
# an odometry close to synth's default drift model (the case where SLAM must earn its place)
MILD = OdometryNoise(wheel_scale=0.01, track_scale=-0.01, slip_per_rad=0.01, heading_drift_per_m=0.003,
                     trans_noise_m=0.0005, yaw_noise_rad=0.0003)


def route(n: int, leg: int = 60) -> np.ndarray:
    """3 m straight at 1 m/s (20 Hz), a 90 degree arc, repeated."""
    return legged_route(n, leg, turn_speed=0.03)


def rig_poses() -> dict[str, np.ndarray]:
    return {c.name: c.pose for c in default_rig().cameras}


def observations(gt: np.ndarray, spin_per_frame: float = 0.0, start: int = 0, segment: str = "s/cam0:0",
                 scale: float = 0.4) -> list[list[Observation]]:
    """A map of camera poses at ``scale``; from ``start`` the map spins about the camera's z (a drifting map)."""
    T_bc = default_rig().camera("cam0").pose
    out = []
    for k, T in enumerate(gt):
        Tc = T @ T_bc
        Tc[:3, 3] *= scale
        if k >= start and spin_per_frame:
            Tc = Tc @ yaw_pose(spin_per_frame * (k - start))
        out.append([Observation(segment, "cam0", Tc, 300)])
    return out


def ate(poses: np.ndarray, gt: np.ndarray, stamps: np.ndarray) -> float:
    return trajectory_metrics(poses, gt, stamps).ate_rmse_m


def test_a_drifting_map_is_dropped_and_the_result_stays_within_5_percent_of_odometry() -> None:
    gt = route(240)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=2, noise=MILD)
    obs = observations(gt, spin_per_frame=0.008)  # the whole map rotates away from the truth
    ungated = fuse(stamps, odom, obs, rig_poses(), FusionConfig(gate=False, slam_rot_rad=0.002))
    gated = fuse(stamps, odom, obs, rig_poses(), PRECISE)
    assert ate(ungated.poses, gt, stamps) > 1.5 * ate(odom, gt, stamps)  # the case the gate exists for
    assert gated.gate is not None and gated.gate.dropped == 1 and gated.gate.segments[0].verdict == "dropped"
    assert ate(gated.poses, gt, stamps) <= 1.05 * ate(odom, gt, stamps)
    assert gated.slam_share == 0.0


def test_a_consistent_map_is_kept_and_removes_the_heading_drift() -> None:
    gt = route(240)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=3, noise=OdometryNoise())
    fused = fuse(stamps, odom, observations(gt), rig_poses(),
                 FusionConfig(odom_trans_per_m=0.03, odom_rot_per_rad=0.03, odom_rot_per_m=0.02, slam_rot_rad=0.002))
    assert fused.gate is not None and fused.gate.dropped == 0 and not fused.gate.fallback
    assert fused.gate.segments[0].verdict == "kept"
    assert fused.slam_share == 1.0
    # SLAM takes its scale from odometry, so the wheel-scale error stays (and without the turn error that partly
    # cancelled it, the ATE moves little); the heading drift goes
    assert ate(fused.poses, gt, stamps) <= 1.1 * ate(odom, gt, stamps)
    rot_fused = trajectory_metrics(fused.poses, gt, stamps).rpe_1m_rot_deg
    rot_odom = trajectory_metrics(odom, gt, stamps).rpe_1m_rot_deg
    assert rot_fused is not None and rot_odom is not None and rot_fused < 0.5 * rot_odom


def test_a_map_that_drifts_half_way_is_judged_by_its_windows() -> None:
    gt = route(240)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=4, noise=MILD)
    good = observations(gt[:120], segment="s/cam0:0")
    bad = observations(gt, spin_per_frame=0.006, start=120, segment="s/cam0:1")[120:]
    fused = fuse(stamps, odom, good + bad, rig_poses(), PRECISE)
    assert fused.gate is not None
    verdicts = {v.segment: v.verdict for v in fused.gate.segments}
    assert verdicts["s/cam0:1"] == "dropped" and verdicts["s/cam0:0"] != "dropped"
    assert fused.sources[50] == "both" and fused.sources[200] == "odometry"
    assert ate(fused.poses, gt, stamps) <= 1.05 * ate(odom, gt, stamps)


def test_segment_weights_follow_length_map_points_and_scale_spread() -> None:
    config = FusionConfig()
    assert segment_weight(config, [0.5] * 10, 100, [1.0] * 10, [300] * 10) == (1.0, "kept")
    assert segment_weight(config, [5.0], 100, [1.0], [300])[1] == "dropped"
    short, _ = segment_weight(config, [0.5], 5, [1.0] * 3, [300])
    assert short == pytest.approx(math.sqrt(config.gate_min_factors / 5))
    thin, _ = segment_weight(config, [0.5], 100, [1.0] * 3, [25])
    assert thin == pytest.approx(math.sqrt(config.gate_ref_points / 25))
    wobbly, verdict = segment_weight(config, [0.5], 100, [0.6, 1.0, 1.4], [0])
    assert wobbly > 1.0 and verdict == "down-weighted"


def test_the_odometry_envelope_grows_with_path_and_turn() -> None:
    gt = route(240)
    env = OdometryEnvelope(gt, FusionConfig())
    rot_a, trans_a = env.sigmas(0, 20)
    rot_b, trans_b = env.sigmas(0, 200)
    assert rot_b > rot_a and trans_b > trans_a
    assert env.z(0, 20, np.linalg.inv(gt[0]) @ gt[20]) == pytest.approx(0.0, abs=1e-6)


def wandering_observations(gt: np.ndarray, seed: int, sd_rad: float) -> list[list[Observation]]:
    """A map whose heading wanders as a random walk of ``sd_rad`` per frame set about the camera's z (what a
    monocular map does: the route renders measured about 0.013 rad per sqrt(step) on long segments)."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, sd_rad, len(gt)))
    out = []
    for (obs,), a in zip(observations(gt), walk, strict=True):
        T = obs.pose_wc.copy()
        T[:3, :3] = T[:3, :3] @ yaw_pose(a)[:3, :3]
        out.append([Observation(obs.segment, obs.camera, T, obs.map_points)])
    return out


@pytest.mark.parametrize("seed", [1, 3])
def test_a_wandering_map_does_not_make_the_default_fusion_worse_than_odometry(seed: int) -> None:
    """The default SLAM rotation sigma is the measured one: trusting the map as a precise one bends the result."""
    gt = route(400)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=seed, noise=MILD)
    obs = wandering_observations(gt, seed, 0.006)
    alone = ate(odom, gt, stamps)
    assert ate(fuse(stamps, odom, obs, rig_poses(), PRECISE).poses, gt, stamps) > 1.3 * alone
    assert ate(fuse(stamps, odom, obs, rig_poses()).poses, gt, stamps) <= 1.05 * alone


def live(stamps: np.ndarray, odom: np.ndarray, obs: list[list[Observation]], config: FusionConfig
         ) -> tuple[np.ndarray, IncrementalFusion]:
    """The live path: the pose published at each frame set (causal), and the fusion."""
    inc = IncrementalFusion(rig_poses(), config)
    poses = np.stack([inc.step(int(t), T, o) for t, T, o in zip(stamps, odom, obs, strict=True)])
    return poses, inc


def test_the_live_gate_keeps_a_drifting_map_out_of_the_published_poses() -> None:
    gt = route(240)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=2, noise=MILD)
    obs = observations(gt, spin_per_frame=0.008)  # the whole map rotates away from the truth
    ungated, _ = live(stamps, odom, obs, dataclasses.replace(PRECISE, live_gate=False))
    gated, inc = live(stamps, odom, obs, PRECISE)
    assert ate(ungated, gt, stamps) > 1.5 * ate(odom, gt, stamps)  # what the live path published without it
    assert inc.gate is not None and inc.gate.rejected > 0 and inc.gate.admitted == 0
    assert ate(gated, gt, stamps) <= 1.05 * ate(odom, gt, stamps)


def test_the_live_gate_admits_a_consistent_map_one_window_late() -> None:
    gt = route(240)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=3, noise=OdometryNoise())
    config = FusionConfig(odom_trans_per_m=0.03, odom_rot_per_rad=0.03, odom_rot_per_m=0.02, slam_rot_rad=0.002)
    poses, inc = live(stamps, odom, observations(gt), config)
    assert inc.gate is not None and inc.gate.admitted > 0 and inc.gate.rejected == 0
    rot_live = trajectory_metrics(poses, gt, stamps).rpe_1m_rot_deg
    rot_odom = trajectory_metrics(odom, gt, stamps).rpe_1m_rot_deg
    assert rot_live is not None and rot_odom is not None and rot_live < 0.5 * rot_odom


def test_the_live_gate_judges_a_backlog_window_by_window_and_a_segments_tail_when_it_ends() -> None:
    from mucaslam.fusion.gate import CausalGate

    gate = CausalGate(FusionConfig())
    poses = []
    for k in range(70):  # 5 cm per frame set along x: a window (1 m) every 20 frame sets
        T = np.eye(4)
        T[0, 3] = 0.05 * k
        poses.append(T)
        gate.envelope.append(T)
    eye = np.eye(4)
    factors = [((k, k + 1, np.linalg.inv(poses[k]) @ poses[k + 1], eye, eye), k) for k in range(69)]
    admitted = gate.offer("s:0", factors, 0.0)  # three full windows waited (the scale came late), one part-window
    assert gate.admitted == 3 and gate.rejected == 0 and [p for _, p in admitted] == list(range(60))
    assert [p for _, p in gate.close("s:0")] == list(range(60, 69)) and gate.admitted == 4  # the tail, judged
    assert gate.close("s:0") == []  # closed once
    bent = [((k, k + 1, _yawed(0.05), eye, eye), k)
            for k in range(20)]
    assert gate.offer("s:1", bent, 0.0) == [] and gate.rejected == 1  # a window that turns 57 deg unlike odometry


def _yawed(step_m: float) -> np.ndarray:
    return yaw_pose(0.05, step_m)  # 0.05 rad per frame set, while odometry drives straight


def test_a_relocalisation_that_lands_off_cannot_pull_the_heading_across_its_gap() -> None:
    # one map, lost for 180 frame sets; it relocalises 6 degrees off (a rotation of the whole map frame after the
    # gap), so only the factor across the gap is wrong; its sigma grows like the chained steps it stands for
    gt = route(480)
    stamps = np.arange(len(gt), dtype=np.int64) * RATE_NS
    odom = simulate_odometry(gt, seed=3, noise=MILD)
    obs = observations(gt)
    off = yaw_pose(math.radians(6.0))
    for k in range(len(gt)):
        if 150 <= k < 330:
            obs[k] = []
        elif k >= 330:
            obs[k] = [dataclasses.replace(o, pose_wc=off @ o.pose_wc) for o in obs[k]]
    grown = fuse(stamps, odom, obs, rig_poses())
    one_step = fuse(stamps, odom, obs, rig_poses(), FusionConfig(slam_span_sqrt=False))
    assert grown.breaks == () and grown.gate is not None and grown.gate.dropped == 0
    e_odom, e_grown, e_one = ate(odom, gt, stamps), ate(grown.poses, gt, stamps), ate(one_step.poses, gt, stamps)
    assert e_grown <= 1.05 * e_odom < e_one, (e_odom, e_grown, e_one)
