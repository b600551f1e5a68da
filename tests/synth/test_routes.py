"""The route presets: long seeded drives with revisits, spot turns and arcs, and blind stretches per camera.

Checked on the floor plan and the drive (synth/visibility.py), without rendering 150 s of images.
"""

from __future__ import annotations

import numpy as np
import pytest

from mucaslam.core.rig import default_rig
from mucaslam.synth.presets import Preset, SynthConfig, resolve
from mucaslam.synth.scene import Scene, build_scene
from mucaslam.synth.trajectory import TurnStyle
from mucaslam.synth.visibility import blind_mask, blind_shares

STEP = 10  # every 10th frame (0.5 s) is enough for stretches of seconds


def scene(preset: Preset, seed: int) -> Scene:
    return build_scene(resolve(SynthConfig(preset=preset, seed=seed)).sequences[0], 20.0)


def times(s: Scene) -> np.ndarray:
    return s.spec.start_s + np.arange(0, s.spec.frames, STEP) / 20.0


def test_route_presets_are_seeded() -> None:
    a, b = scene(Preset.ROUTE, 0), build_scene.__wrapped__(scene(Preset.ROUTE, 0).spec, 20.0)
    assert np.array_equal(a.trajectory.x, b.trajectory.x) and np.array_equal(a.trajectory.yaw, b.trajectory.yaw)
    assert a.world.panels == b.world.panels
    other = scene(Preset.ROUTE, 1)
    assert not np.array_equal(a.trajectory.x[:2000], other.trajectory.x[:2000])


@pytest.mark.parametrize("preset", [Preset.ROUTE, Preset.ROUTE_HARD])
@pytest.mark.parametrize("seed", [0, 1])
def test_route_drives_are_long_indoor_and_come_back(preset: Preset, seed: int) -> None:
    s = scene(preset, seed)
    assert s.spec.turn_style is TurnStyle.MIXED
    t = times(s)
    assert t[-1] - t[0] >= 149.0
    xy = np.array([s.trajectory.pose(float(x))[:2, 3] for x in t])
    assert np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() >= 60.0
    fine = np.arange(t[0], t[-1], 0.05)
    speed = np.array([s.trajectory.speed(float(x)) for x in fine])
    yaw_rate = np.abs(np.gradient(np.interp(fine, s.trajectory.t, s.trajectory.yaw), fine))
    assert speed.max() <= 1.0 + 1e-6 and np.mean(speed > 0.3) > 0.3
    turning = yaw_rate > 0.3
    assert np.mean(turning & (speed < 0.05)) > 0.02  # spot turns
    assert np.mean(turning & (speed > 0.2)) > 0.01  # arcs
    # revisits: the drive passes within 1 m of where it was at least 30 s before
    far_apart = np.abs(t[:, None] - t[None, :]) > 30.0
    assert (np.linalg.norm(xy[:, None] - xy[None, :], axis=2) < 1.0)[far_apart].any()


def _longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for m in mask:
        run = run + 1 if m else 0
        best = max(best, run)
    return best


@pytest.mark.parametrize(("preset", "least_blind", "most_all_blind"),
                         [(Preset.ROUTE, 0.25, 0.1), (Preset.ROUTE_HARD, 0.4, 0.25)])
@pytest.mark.parametrize("seed", [0, 1])
def test_every_fixed_camera_is_blind_for_long_stretches(preset: Preset, least_blind: float, most_all_blind: float,
                                                        seed: int) -> None:
    s = scene(preset, seed)
    mask = blind_mask(s.world, s.trajectory, default_rig(), times(s))
    shares, all_blind = blind_shares(mask)
    assert min(shares.values()) >= least_blind, shares
    assert all_blind <= most_all_blind  # most of the time some camera sees texture: the choice matters
    for name, m in mask.items():
        assert _longest_run(m) * STEP / 20.0 >= 5.0, name  # blind for seconds on end, not frame by frame


def test_route_hard_is_blinder_than_route_and_the_paper_preset_keeps_its_spot_turns() -> None:
    rig = default_rig()
    shares = {}
    for preset in (Preset.ROUTE, Preset.ROUTE_HARD):
        s = scene(preset, 0)
        shares[preset] = np.mean(list(blind_shares(blind_mask(s.world, s.trajectory, rig, times(s)))[0].values()))
    assert shares[Preset.ROUTE_HARD] > shares[Preset.ROUTE]
    assert resolve(SynthConfig(preset=Preset.PAPER)).sequences[0].turn_style is TurnStyle.SPOT
