"""One sequence's scene: world, trajectory, timestamps, and the rendering of one camera frame.

Frame ``i`` has timestamp ``T0_NS + i * period`` and shows the robot at drive time ``start_s + i / rate``.
The timestamp is the middle of the exposure (and, with rolling shutter, of the centre row's readout); the
ground-truth pose is the pose at that instant.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.types import Camera, Rig
from mucaslam.synth.mesh import Mesh
from mucaslam.synth.presets import SequenceSpec
from mucaslam.synth.render import FAR, NEAR, Renderer
from mucaslam.synth.sensor import Exposure
from mucaslam.synth.textures import Tex
from mucaslam.synth.trajectory import Trajectory, drive, plan_route
from mucaslam.synth.world import World, build_world

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
T0_NS = 1_700_000_000 * 10**9  # epoch-like, as real recordings: float64 seconds or ns would lose up to 128 ns
RS_BANDS = 8
BLUR_PX_PER_SUB = 1.5


@dataclass(frozen=True)
class Scene:
    spec: SequenceSpec
    world: World
    trajectory: Trajectory
    rate_hz: float

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    def timestamp(self, i: int) -> int:
        return T0_NS + i * self.period_ns

    def time(self, i: int) -> float:
        return self.spec.start_s + i / self.rate_hz

    def body_pose(self, t: float) -> F64:
        return self.trajectory.pose(t)

    def movers_at(self, t: float, enabled: bool) -> F32 | None:
        if not enabled or not self.world.movers:
            return None
        mesh = Mesh()
        for m in self.world.movers:
            x, y = m.position(t)
            mesh.box(x, y, 0.45, 0.3, 1.7, Tex.CLOTHES, m.light)
        return mesh.array()


def rig_rate(rig: Rig) -> float:
    rates = {c.rate_hz for c in rig.cameras if c.rate_hz}
    return float(min(rates)) if rates else 20.0


@functools.cache
def build_scene(spec: SequenceSpec, rate_hz: float) -> Scene:
    """World and drive for ``spec`` (cached: every worker builds the same one from the seeds)."""
    world = build_world(spec.world_seed, spec.rooms_per_side, spec.origin, spec.style)
    duration = spec.start_s + spec.frames / rate_hz + 2.0
    rng = np.random.default_rng(spec.route_seed)
    route = plan_route(world, rng, min_length_m=duration * 1.0 + 30.0, reverse=spec.reverse)
    trajectory = drive(route, duration, seed=spec.route_seed, turn_style=spec.turn_style,
                       arc_radius_m=spec.arc_radius_m)
    return Scene(spec, world, trajectory, rate_hz)


def invert(T: F64) -> F64:
    return np.asarray(np.linalg.inv(T), dtype=np.float64)


def _pixel_motion(camera: Camera, T_wc0: F64, T_wc1: F64, depth_m: float = 2.0) -> float:
    """Largest image displacement (px) of a 3x3 grid of points ``depth_m`` in front of the camera."""
    K = camera.K
    u, v = np.meshgrid(np.linspace(0, camera.width, 3), np.linspace(0, camera.height, 3))
    rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(9)])
    pts = np.vstack([rays * depth_m, np.ones(9)])
    p1 = np.linalg.inv(T_wc1) @ T_wc0 @ pts
    z = np.maximum(p1[2], 1e-3)
    uv1 = (K @ (p1[:3] / z))[:2]
    return float(np.max(np.hypot(uv1[0] - u.ravel(), uv1[1] - v.ravel())))


def frame_views(scene: Scene, camera: Camera, t: float, exposure: Exposure, motion_blur: bool, max_sub: int,
                rolling_shutter_ms: float) -> tuple[list[tuple[F64, tuple[int, int] | None]], list[float]]:
    """World-to-camera matrices (and row bands) per sub-frame, plus each sub-frame's time."""
    T_bc = camera.pose
    n_sub = 1
    if motion_blur:
        half = exposure.time_ms / 2000.0
        blur = _pixel_motion(camera, scene.body_pose(t - half) @ T_bc, scene.body_pose(t + half) @ T_bc)
        n_sub = int(min(max_sub, max(1, math.ceil(blur / BLUR_PX_PER_SUB))))
    sub_times = [t + exposure.time_ms / 1000.0 * ((k + 0.5) / n_sub - 0.5) for k in range(n_sub)]
    views: list[tuple[F64, tuple[int, int] | None]] = []
    for ts in sub_times:
        if rolling_shutter_ms <= 0:
            views.append((invert(scene.body_pose(ts) @ T_bc), None))
            continue
        edges = np.linspace(0, camera.height, RS_BANDS + 1).round().astype(int)
        for b in range(RS_BANDS):
            dt = rolling_shutter_ms / 1000.0 * ((b + 0.5) / RS_BANDS - 0.5)
            views.append((invert(scene.body_pose(ts + dt) @ T_bc), (int(edges[b]), int(edges[b + 1]))))
    return views, sub_times


def linear_depth(ndc_depth: F32) -> F32:
    """Window depth in [0, 1] to metres along the optical axis (0 where nothing was drawn)."""
    z = ndc_depth.astype(np.float64) * 2.0 - 1.0
    depth = 2.0 * FAR * NEAR / (FAR + NEAR - z * (FAR - NEAR))
    depth[ndc_depth >= 1.0] = 0.0
    return depth.astype(np.float32)


def render_depth_mm(renderer: Renderer, camera: Camera, view: F64, movers: F32 | None) -> NDArray[np.uint16]:
    """``(H, W)`` uint16 depth in millimetres (0: no surface)."""
    d = linear_depth(renderer.render_depth(camera, view, movers))
    return np.asarray(np.clip(d * 1000.0 + 0.5, 0, 65535), dtype=np.uint16)
