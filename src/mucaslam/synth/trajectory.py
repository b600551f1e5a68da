"""Robot routes through a :class:`World` and a smooth unicycle drive along them.

The route visits rooms through their doorways, loops around the hall and comes back; a simulated
ground robot (speed 0.3-1.0 m/s, limited acceleration and yaw rate, stops at some waypoints) follows it.
At corners it turns on the spot (:attr:`TurnStyle.SPOT`, the hard case for monocular SLAM) or along arcs
with forward speed (:attr:`TurnStyle.ARC`). :class:`Trajectory` gives ``T_world_body`` at any time.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.synth.world import HALL_LOOP, INSET, World

F64 = NDArray[np.float64]


class TurnStyle(enum.Enum):
    """How the robot turns at corners."""

    SPOT = "spot"  # stop, turn in place (camera centres swing around the axis), drive on
    ARC = "arc"  # keep driving: start the turn before the corner, radius at least the arc radius
    MIXED = "mixed"  # arcs round the hall loop, spot turns at doorways and inside rooms (the route presets)


@dataclass(frozen=True)
class Waypoint:
    x: float
    y: float
    stop_s: float = 0.0
    speed: float = 0.6
    open_corner: bool = False  # a corner with room to arc (the hall loop): an arc with TurnStyle.MIXED


def _room_visit(world: World, i: int, rng: np.random.Generator, speed: float) -> list[Waypoint]:
    room = world.rooms[i]
    oy = (world.hall.y0 + world.hall.y1) / 2
    dx, dy = room.door
    entry = Waypoint(dx, dy + room.inward * 1.0, speed=0.5)
    pts = [Waypoint(dx, oy, float(rng.uniform(1.0, 3.0)) if rng.random() < 0.3 else 0.0, speed), entry]
    for _ in range(int(rng.integers(2, 4))):
        pts.append(Waypoint(float(rng.uniform(room.x0 + INSET, room.x1 - INSET)),
                            float(rng.uniform(room.y0 + INSET, room.y1 - INSET)),
                            float(rng.uniform(0.5, 2.5)) if rng.random() < 0.3 else 0.0, float(rng.uniform(0.3, 1.0))))
    pts += [entry, Waypoint(dx, oy, 0.0, 0.5)]
    return pts


def _hall_loop(world: World, rng: np.random.Generator) -> list[Waypoint]:
    h = world.hall
    oy = (h.y0 + h.y1) / 2
    x0, x1, y0, y1 = h.x0 + HALL_LOOP, h.x1 - HALL_LOOP, h.y0 + HALL_LOOP, h.y1 - HALL_LOOP
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    if rng.random() < 0.5:
        corners = corners[::-1]
    speed = float(rng.uniform(0.5, 1.0))
    pts = [Waypoint(h.x0 - 0.5, oy, speed=speed), Waypoint(x0, oy, speed=speed)]
    pts += [Waypoint(x, y, float(rng.uniform(1.0, 2.0)) if rng.random() < 0.25 else 0.0, speed, open_corner=True)
            for x, y in corners]
    pts += [Waypoint(x0, oy, speed=speed), Waypoint(h.x0 - 0.5, oy, speed=speed)]
    return pts


def plan_route(world: World, rng: np.random.Generator, min_length_m: float, reverse: bool = False,
               p_visit: float = 0.6) -> list[Waypoint]:
    """Waypoints along the corridor (into some rooms) to the hall and back, until ``min_length_m``."""
    ox = world.corridor[0]
    oy = (world.hall.y0 + world.hall.y1) / 2
    order = sorted(range(len(world.rooms)), key=lambda i: world.rooms[i].door[0])
    route: list[Waypoint] = []
    length = 0.0

    def leg(forward: bool) -> list[Waypoint]:
        pts: list[Waypoint] = []
        for i in order if forward else order[::-1]:
            if rng.random() < p_visit:
                pts += _room_visit(world, i, rng, float(rng.uniform(0.4, 1.0)))
        return pts

    start = [Waypoint(ox + 0.8, oy, 0.0, 0.6)]
    outward = reverse
    while length < min_length_m:
        if not outward:
            piece = [*start, *leg(True), *_hall_loop(world, rng)]
        else:
            piece = [*_hall_loop(world, rng), *leg(False), *start]
        outward = not outward
        for wp in piece:
            if route:
                length += math.hypot(wp.x - route[-1].x, wp.y - route[-1].y)
            route.append(wp)
    return route


class Trajectory:
    """Simulated drive along waypoints, sampled every ``dt`` seconds; poses interpolate in between."""

    def __init__(self, t: F64, x: F64, y: F64, yaw: F64, wobble_seed: int = 0) -> None:
        self.t, self.x, self.y, self.yaw = t, x, y, np.unwrap(yaw)
        rng = np.random.default_rng(wobble_seed)
        self._wobble = rng.uniform(0, 2 * math.pi, 4)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def pose(self, t: float) -> F64:
        """``(4, 4)`` ``T_world_body`` at time ``t`` seconds (clamped to the drive)."""
        x = float(np.interp(t, self.t, self.x))
        y = float(np.interp(t, self.t, self.y))
        yaw = float(np.interp(t, self.t, self.yaw))
        # floor unevenness: a fraction of a degree of roll and pitch
        roll = math.radians(0.25) * math.sin(2.1 * t + self._wobble[0]) * math.sin(0.7 * t + self._wobble[1])
        pitch = math.radians(0.25) * math.sin(1.7 * t + self._wobble[2]) * math.sin(0.5 * t + self._wobble[3])
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        T = np.eye(4)
        T[:3, :3] = Rz @ Ry @ Rx
        T[:3, 3] = (x, y, 0.0)
        return T

    def speed(self, t: float) -> float:
        i = int(np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1))
        return float(math.hypot(self.x[i] - self.x[i - 1], self.y[i] - self.y[i - 1]) / (self.t[i] - self.t[i - 1]))


def _switch_distance(route: list[Waypoint], i: int, radius: float) -> float:
    """How far before waypoint ``i`` an arc turn starts: the tangent length of a fillet of ``radius``."""
    if i + 1 >= len(route) or i < 1:
        return 0.2
    a, b, c = route[i - 1], route[i], route[i + 1]
    h_in, h_out = math.atan2(b.y - a.y, b.x - a.x), math.atan2(c.y - b.y, c.x - b.x)
    turn = abs((h_out - h_in + math.pi) % (2 * math.pi) - math.pi)
    next_leg = math.hypot(c.x - b.x, c.y - b.y)
    return max(0.2, min(radius * math.tan(min(turn, math.radians(150)) / 2), radius, 0.5 * next_leg))


def _arc_command(err: float, dist: float, v: float, v_goal: float, max_yaw_rate: float,
                 radius: float) -> tuple[float, float]:
    """Speed and yaw-rate goals of an arc turn: radius at least ``radius`` unless the waypoint lies inside that
    circle (the robot would orbit it), then the tighter arc through the waypoint; slower where the yaw rate
    limit could not hold the arc."""
    through = dist / (2 * abs(math.sin(err))) if abs(math.sin(err)) > 1e-6 else math.inf
    tightest = min(radius, through)
    turning = abs(err) > math.radians(10)
    v_goal = min(v_goal, max_yaw_rate * tightest) if turning else v_goal
    limit = max(v, 0.05) / tightest
    return v_goal, max(-limit, min(limit, max(-max_yaw_rate, min(max_yaw_rate, 2.5 * err))))


def drive(route: list[Waypoint], duration_s: float, dt: float = 0.01, max_yaw_rate: float = 0.9,
          accel: float = 0.6, yaw_accel: float = 2.5, seed: int = 0, turn_style: TurnStyle = TurnStyle.SPOT,
          arc_radius_m: float = 0.6) -> Trajectory:
    """Follow ``route`` for ``duration_s`` seconds with a unicycle controller (stays put once done)."""

    def arcs_at(i: int) -> bool:
        if turn_style is TurnStyle.MIXED:
            return i < len(route) and route[i].open_corner
        return turn_style is TurnStyle.ARC

    n = math.ceil(duration_s / dt) + 2
    t = np.arange(n, dtype=np.float64) * dt
    xs, ys, yaws = np.zeros(n), np.zeros(n), np.zeros(n)
    x, y = route[0].x, route[0].y
    yaw = math.atan2(route[1].y - y, route[1].x - x) if len(route) > 1 else 0.0
    v = w = 0.0
    i, hold = 1, 0.0
    arc = arcs_at(i)
    switch = _switch_distance(route, i, arc_radius_m) if arc else 0.2
    for k in range(n):
        xs[k], ys[k], yaws[k] = x, y, yaw
        v_goal = w_goal = 0.0
        if hold > 0:
            hold -= dt
        elif i < len(route):
            wp = route[i]
            dist = math.hypot(wp.x - x, wp.y - y)
            if dist < switch:
                hold = wp.stop_s
                i += 1
                arc = arcs_at(i)
                switch = _switch_distance(route, i, arc_radius_m) if arc else 0.2
                continue
            err = (math.atan2(wp.y - y, wp.x - x) - yaw + math.pi) % (2 * math.pi) - math.pi
            slow = min(1.0, 0.25 + dist / 1.2) if wp.stop_s > 0 or i == len(route) - 1 else 1.0
            if arc:
                v_goal, w_goal = _arc_command(err, dist, v, wp.speed * slow, max_yaw_rate, arc_radius_m)
            else:
                w_goal = max(-max_yaw_rate, min(max_yaw_rate, 2.5 * err))
                align = max(0.0, math.cos(err)) ** 6 if abs(err) < math.radians(50) else 0.0
                v_goal = wp.speed * align * slow
        v += max(-accel * dt, min(accel * dt, v_goal - v))
        w += max(-yaw_accel * dt, min(yaw_accel * dt, w_goal - w))
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
    return Trajectory(t, xs, ys, yaws, wobble_seed=seed)
