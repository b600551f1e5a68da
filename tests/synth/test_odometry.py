"""Simulated wheel odometry (seqN/odometry.txt) and arc turns: determinism, error bounds, layout, routes."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.config import add_arguments, from_namespace, out_from_args
from mucaslam.core.odometry import drift, read_odometry_file
from mucaslam.core.poses import read_tum
from mucaslam.sources.folder import open_folder
from mucaslam.synth.odometry import OdometryNoise, draw_errors, odometry_rng
from mucaslam.synth.presets import Preset, SynthConfig, resolve
from mucaslam.synth.scene import Scene, build_scene
from mucaslam.synth.stage import write_odometry
from mucaslam.synth.trajectory import TurnStyle, drive, plan_route
from mucaslam.synth.world import build_world

NO_NOISE = OdometryNoise(wheel_scale_min=0.0, wheel_scale_max=0.0, wheel_scale_differential=0.0, track_width_error=0.0,
                         turn_slip=0.0, turn_slip_noise=0.0, heading_drift=0.0, speed_noise=0.0,
                         encoder_resolution_m=0.0)


def _scene(frames: int = 1200, seed: int = 0, turn_style: TurnStyle = TurnStyle.SPOT, seq: int = 1) -> Scene:
    config = SynthConfig(preset=Preset.PAPER, frames=frames, seed=seed, turn_style=turn_style)
    return build_scene(resolve(config).sequences[seq], 20.0)


def _groundtruth(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    n = scene.spec.frames
    stamps = np.array([scene.timestamp(i) for i in range(n)], dtype=np.int64)
    return stamps, np.stack([scene.body_pose(scene.time(i)) for i in range(n)])


def _write(tmp_path: Path, scene: Scene, noise: OdometryNoise, name: str = "a") -> Path:
    (tmp_path / name / scene.spec.name).mkdir(parents=True, exist_ok=True)
    return write_odometry(tmp_path / name, scene, noise)


def test_odometry_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    scene = _scene(200)
    a, b = _write(tmp_path, scene, OdometryNoise(), "a"), _write(tmp_path, scene, OdometryNoise(), "b")
    assert a.read_bytes() == b.read_bytes()
    other = _write(tmp_path, _scene(200, seed=1), OdometryNoise(), "c")
    assert other.read_bytes() != a.read_bytes()
    longer = read_odometry_file(_write(tmp_path, _scene(400), OdometryNoise(), "d"))  # --frames 400 resumes 200
    short = read_odometry_file(a)
    np.testing.assert_allclose(longer.poses[: len(short)], short.poses, atol=1e-6)


def test_odometry_rate_span_and_start(tmp_path: Path) -> None:
    scene = _scene(200)
    odo = read_odometry_file(_write(tmp_path, scene, OdometryNoise(rate_hz=100.0)))
    stamps, _ = _groundtruth(scene)
    assert odo.stamps_ns[0] == stamps[0] and odo.stamps_ns[-1] == stamps[-1]
    assert odo.rate_hz == pytest.approx(100.0)
    np.testing.assert_allclose(odo.poses[0], np.eye(4), atol=1e-9)
    assert np.all(odo.poses[:, 2, 3] == 0)  # planar


def test_without_noise_the_odometry_is_the_ground_truth(tmp_path: Path) -> None:
    scene = _scene(600)
    stamps, gt = _groundtruth(scene)
    d = drift(read_odometry_file(_write(tmp_path, scene, NO_NOISE)), stamps, gt)
    assert d.final_error_m < 0.01 and abs(d.heading_error_deg) < 0.1
    assert d.length_ratio == pytest.approx(1.0, abs=1e-3)


def test_path_length_error_is_the_drawn_wheel_scale_error(tmp_path: Path) -> None:
    noise = OdometryNoise()
    for seed in (0, 3):
        scene = _scene(1200, seed=seed)
        errors = draw_errors(noise, odometry_rng(scene.spec.route_seed))
        for scale in (errors.scale_left, errors.scale_right):
            assert noise.wheel_scale_min - noise.wheel_scale_differential <= abs(scale)
            assert abs(scale) <= noise.wheel_scale_max + noise.wheel_scale_differential
        assert abs(errors.track_width) <= noise.track_width_error
        stamps, gt = _groundtruth(scene)
        d = drift(read_odometry_file(_write(tmp_path, scene, noise, f"s{seed}")), stamps, gt)
        expected = 1 + (errors.scale_left + errors.scale_right) / 2
        assert d.length_ratio == pytest.approx(expected, abs=0.003), seed


def test_each_error_term_adds_drift_and_the_default_stays_a_few_percent(tmp_path: Path) -> None:
    scene = _scene(1200)
    stamps, gt = _groundtruth(scene)

    def final_pct(noise: OdometryNoise, name: str) -> float:
        return drift(read_odometry_file(_write(tmp_path, scene, noise, name)), stamps, gt).final_error_pct

    base = final_pct(NO_NOISE, "none")
    for name, value in (("wheel_scale_differential", 0.003), ("track_width_error", 0.05), ("turn_slip", 0.03),
                        ("heading_drift", 0.01)):
        assert final_pct(dataclasses.replace(NO_NOISE, **{name: value}), name) > base + 0.2, name
    assert 0.2 < final_pct(OdometryNoise(), "default") < 10.0


def test_arcs_turn_with_forward_speed_and_stay_in_the_building() -> None:
    world = build_world(5, 3)
    route = plan_route(world, np.random.default_rng(1), min_length_m=80.0)
    medians = {}
    for style in TurnStyle:
        traj = drive(route, 90.0, turn_style=style)
        speed = np.hypot(np.diff(traj.x), np.diff(traj.y)) / np.diff(traj.t)
        yaw_rate = np.abs(np.diff(traj.yaw)) / np.diff(traj.t)
        medians[style] = float(np.median(speed[yaw_rate > 0.6]))
        x0, x1, half = world.corridor
        rooms = [*world.rooms, world.hall]
        assert all(any(r.x0 - 0.3 <= x <= r.x1 + 0.3 and r.y0 - 0.3 <= y <= r.y1 + 0.3 for r in rooms)
                   or (x0 <= x <= x1 + 0.3 and abs(y) <= half) for x, y in zip(traj.x, traj.y, strict=True))
        assert speed.max() <= 1.0 + 1e-6
    assert medians[TurnStyle.ARC] > 0.3  # turning while driving: radius >= 0.6 m at up to 0.9 rad/s
    assert medians[TurnStyle.SPOT] < 0.2  # turning in place
    radius = medians[TurnStyle.ARC] / 0.9
    assert radius > 0.3


def test_config_and_cli_record_the_turn_style_and_noise() -> None:
    from mucaslam.cli.synth import add_cli

    parser = argparse.ArgumentParser()
    add_cli(parser)
    args = parser.parse_args(["out", "--turn-style", "arc", "--arc-radius-m", "0.8", "--odometry-rate-hz", "50",
                              "--odometry-turn-slip", "0.02"])
    noise = from_namespace(OdometryNoise, args)
    config = from_namespace(SynthConfig, args, out=out_from_args(args), odometry=noise)
    assert config.out == Path("out") and config.turn_style is TurnStyle.ARC and config.arc_radius_m == 0.8
    assert config.odometry.rate_hz == 50.0 and config.odometry.turn_slip == 0.02
    assert {s.turn_style for s in resolve(config).sequences} == {TurnStyle.ARC}
    plain = argparse.ArgumentParser()
    add_arguments(plain, SynthConfig)
    default = from_namespace(SynthConfig, plain.parse_args([]))
    assert default.turn_style is None  # the preset's: spot, mixed for the route presets
    assert {s.turn_style for s in resolve(default).sequences} == {TurnStyle.SPOT}
    route = dataclasses.replace(default, preset=Preset.ROUTE)
    assert {s.turn_style for s in resolve(route).sequences} == {TurnStyle.MIXED}


def test_synth_writes_odometry_for_every_sequence(synth_test_root: Path) -> None:
    record = json.loads((synth_test_root / "synth.json").read_text())
    assert record["config"]["odometry"]["rate_hz"] == OdometryNoise().rate_hz
    assert record["config"]["turn_style"] is None  # the test preset's own: spot
    ds = open_folder(synth_test_root)
    for name, seq in ds.sequences.items():
        odo = seq.odometry()
        assert odo is not None and odo.origin == str(synth_test_root / name / "odometry.txt")
        stamps, _ = read_tum(synth_test_root / name / "groundtruth_body.txt")
        assert odo.covers(int(stamps[0])) and odo.covers(int(stamps[-1]))
        assert odo.at(stamps).shape == (len(stamps), 4, 4)
        errors = record["odometry_errors"][name]
        assert math.isfinite(errors["scale_left"]) and abs(errors["track_width"]) <= 0.02
