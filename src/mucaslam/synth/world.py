"""Indoor worlds from a seed: a corridor with rooms on both sides and a hall at its end.

World frame: x, y on the floor, z up, metres. Geometry is a flat list of textured triangles,
``(N, 7)`` float32 rows ``x y z u v layer light``; ``light`` is the radiance scale of the surface (room
lights on ~1, off ~0.1, windows emissive > 1). Obstacles stay in a 0.9 m strip along the walls and the
robot's waypoints keep 1.2 m inside, so straight segments between waypoints never hit anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mucaslam.synth.mesh import F32, Mesh, Panel
from mucaslam.synth.textures import CLEAN_PAINT, N_POSTERS, Tex

WALL_H = 2.6
STRIP = 0.9  # obstacles live within this distance of a wall
INSET = 1.2  # waypoints keep this far from room walls
HALL_LOOP = 2.0  # the hall route is the rectangle this far inside the hall walls
HALL_CORE = 3.2  # hall pillars stand inside the rectangle this far inside the walls
WALL_GAP = 0.1  # between neighbouring rooms, and between the last room and the hall


@dataclass(frozen=True)
class Room:
    """An axis-aligned room ``[x0, x1] x [y0, y1]``; ``door`` is the doorway centre on the corridor wall."""

    x0: float
    y0: float
    x1: float
    y1: float
    light: float
    door: tuple[float, float]
    inward: float  # +1 if the room lies at +y of its door, -1 otherwise


@dataclass(frozen=True)
class Mover:
    """A people-sized box walking back and forth between ``a`` and ``b`` at ``speed`` m/s."""

    a: tuple[float, float]
    b: tuple[float, float]
    speed: float
    phase: float
    light: float

    def position(self, t: float) -> tuple[float, float]:
        length = math.dist(self.a, self.b)
        s = (self.phase + self.speed * t) % (2 * length)
        f = (s if s < length else 2 * length - s) / length
        return (self.a[0] + f * (self.b[0] - self.a[0]), self.a[1] + f * (self.b[1] - self.a[1]))


@dataclass(frozen=True)
class WorldStyle:
    """How texture and light are spread over a building (a preset-level setting).

    ``per_room`` (the classic style of ``demo``/``test``): one richness per room, drawn from a Beta, and
    ``dark_rooms`` of the rooms with the lights off. Otherwise every wall (and every ``run_m`` stretch of a
    corridor side) is either blank (richness ``blank_richness``) or rich (``rich_richness``), blank with
    probability ``blank_share``; the two corridor sides are anti-correlated, so a robot driving along a
    blank stretch on one side usually has texture on the other. ``dim_share`` of the walls are in shadow
    (radiance x ``dim_light``): dark corners for the cameras facing them, not for the whole rig.
    """

    per_room: bool = True
    dark_rooms: float = 0.25
    blank_share: float = 0.4
    blank_richness: float = 0.0
    rich_richness: float = 1.0
    run_m: tuple[float, float] = (4.0, 9.0)
    dim_share: float = 0.0
    dim_light: float = 0.15
    extra_posters: int = 0  # posters added to each rich panel (more corners on textured walls)
    clean_blank: bool = False  # blank walls, floors, ceilings freshly painted: no scuffs, tiles, windows, skirting
    rich_walls: int = 0  # rooms and the hall get exactly this many rich walls (0: each wall drawn on its own)


CLASSIC = WorldStyle()


@dataclass
class World:
    """Static triangles, rooms (with doors) for the route planner, and moving obstacles."""

    triangles: F32
    rooms: list[Room]
    corridor: tuple[float, float, float]  # x_start, x_end, half width
    hall: Room
    movers: list[Mover] = field(default_factory=list)
    panels: list[Panel] = field(default_factory=list)  # the wall panels (floor plan, material, radiance)


def panel_material(rng: np.random.Generator, richness: float) -> str:
    """Draw a wall panel's material; ``richness`` in [0, 1] shifts weight from plain to textured.

    ``richness`` -1/16 leaves the textured materials no weight at all (a blank wall).
    """
    poor = {"paint": 0.55, "dust": 0.15, "glass": 0.08, "window": 0.04}
    rich = {"brick": 0.10, "books": 0.10, "poster": 0.14, "tiles": 0.05, "door": 0.07}
    names = list(poor) + list(rich)
    w = np.array([p * (1.2 - richness) for p in poor.values()] + [p * (0.1 + 1.6 * richness) for p in rich.values()])
    w = np.maximum(w, 0.0)
    return str(names[int(rng.choice(len(names), p=w / w.sum()))])


def _wall_run(mesh: Mesh, rng: np.random.Generator, a: tuple[float, float], b: tuple[float, float], light: float,
              richness: float | Callable[[float], float], gaps: list[tuple[float, float]], frames: bool = True,
              extra_posters: int = 0, clean: bool = False) -> None:
    """Split the wall ``a -> b`` into panels of 1.5-4 m (skipping doorway ``gaps`` in metres along it).

    ``richness`` is one value for the whole wall or a function of the distance along it (corridor runs).
    """
    length = math.dist(a, b)
    if length < 1e-6:
        return
    d = ((b[0] - a[0]) / length, (b[1] - a[1]) / length)
    normal = (-d[1], d[0])  # the side the wall is seen from (left of a -> b)

    def pts(s: float) -> tuple[float, float]:
        return (a[0] + d[0] * s, a[1] + d[1] * s)

    edges = sorted([0.0, length] + [g for gap in gaps for g in gap])
    spans = [(edges[i], edges[i + 1]) for i in range(0, len(edges) - 1, 2)]
    for g0, g1 in gaps:  # door frames on both sides of each gap (one wall of a doorway draws them)
        if frames:  # deep enough to close the slot between this wall and the corridor's, plus a soffit
            along_x = abs(d[0]) > 0.5
            for s in (g0, g1):
                p = pts(s)
                c = (p[0] - normal[0] * 0.05, p[1] - normal[1] * 0.05)
                mesh.box(c[0], c[1], 0.12 if along_x else 0.22, 0.22 if along_x else 0.12, 2.1, Tex.FRAME, light)
            a0, a1 = pts(g0), pts(g1)
            b0 = (a0[0] - normal[0] * 0.16, a0[1] - normal[1] * 0.16)
            b1 = (a1[0] - normal[0] * 0.16, a1[1] - normal[1] * 0.16)
            corners = np.array([[*b0, 2.1], [*b1, 2.1], [*a1, 2.1], [*a0, 2.1]], np.float64)
            mesh.quad(corners, np.array([[0, 0], [1, 0], [1, 0.1], [0, 0.1]], np.float64), Tex.FRAME, light)
        mesh.wall(pts(g0), pts(g1), 2.1, WALL_H, Tex.PAINT, light)
    for s0, s1 in spans:
        s = s0
        while s1 - s > 0.05:
            w = min(float(rng.uniform(1.5, 4.0)), s1 - s)
            if s1 - s - w < 1.0:
                w = s1 - s
            p0, p1 = pts(s), pts(s + w)
            r = richness(s + w / 2) if callable(richness) else richness
            kind = panel_material(rng, r)
            if clean and r < 0.0:  # a blank wall of the clean style: fresh paint only
                kind = "clean"
            _panel(mesh, rng, kind, p0, p1, normal, light)
            mesh.panels.append(Panel(p0, p1, kind, light))
            if extra_posters and r > 0.5 and w >= 1.0 and kind not in ("window", "books", "door"):
                _panel(mesh, rng, "poster", p0, p1, normal, light, layer_gap=0.03, count=extra_posters)
            if rng.random() < 0.5 and not (clean and r < 0.0):  # skirting board: a strong edge, few corners
                mesh.wall(p0, p1, 0.0, 0.08, Tex.FRAME, light * 0.8, scale=0.5, offset=-0.01)
            s += w


def _panel(mesh: Mesh, rng: np.random.Generator, kind: str, p0: tuple[float, float], p1: tuple[float, float],
           normal: tuple[float, float], light: float, layer_gap: float = 0.0, count: int = 0) -> None:
    """One panel; ``count > 0`` hangs only ``count`` posters on it (``layer_gap`` in front of earlier ones)."""
    def off(p: tuple[float, float], k: float) -> tuple[float, float]:
        return (p[0] + normal[0] * k, p[1] + normal[1] * k)

    base = {"dust": Tex.PAINT_DUST, "glass": Tex.GLASS, "brick": Tex.BRICK, "tiles": Tex.TILES,
            "clean": CLEAN_PAINT}.get(kind, Tex.PAINT)
    scale = {"brick": 1.3, "tiles": 1.2}.get(kind, 2.0)
    if count == 0:
        mesh.wall(p0, p1, 0.0, WALL_H, base, light, scale=scale)
    length = math.dist(p0, p1)
    mid = ((p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2)
    d = ((p1[0] - p0[0]) / length, (p1[1] - p0[1]) / length)

    def along(c: tuple[float, float], s: float) -> tuple[float, float]:
        return (c[0] + d[0] * s, c[1] + d[1] * s)

    if kind == "window":
        w = min(length - 0.4, 1.6)
        mesh.wall(off(along(mid, -w / 2), 0.01), off(along(mid, w / 2), 0.01), 0.6, 2.2, Tex.WINDOW,
                  float(rng.uniform(4.0, 8.0)), whole=True)
    elif kind == "poster":
        for k in range(count or int(rng.integers(1, 3))):  # a second poster may overlap the first: in front
            w = float(rng.uniform(0.6, min(1.2, length - 0.2)))
            c = along(mid, float(rng.uniform(-(length - w) / 2, (length - w) / 2)))
            z0 = float(rng.uniform(0.25, 0.6))
            layer = Tex.POSTER0 + int(rng.integers(0, N_POSTERS))
            gap = 0.01 + 0.008 * k + layer_gap
            mesh.wall(off(along(c, -w / 2), gap), off(along(c, w / 2), gap), z0, z0 + w, layer, light, whole=True)
    elif kind == "books":
        depth = 0.35
        c = off(mid, depth / 2 + 0.01)
        sx, sy = (length - 0.1, depth) if abs(d[0]) > 0.5 else (depth, length - 0.1)
        mesh.box(c[0], c[1], sx, sy, 1.9, Tex.WOOD, light)
        mesh.wall(off(along(mid, -(length - 0.1) / 2), depth + 0.02), off(along(mid, (length - 0.1) / 2), depth + 0.02),
                  0.05, 1.85, Tex.BOOKS, light, scale=1.8)
    elif kind == "door":
        w = 0.9
        mesh.wall(off(along(mid, -w / 2), 0.02), off(along(mid, w / 2), 0.02), 0.0, 2.05, Tex.DOOR, light, whole=True)
        for s in (-w / 2 - 0.05, w / 2 + 0.05):
            p = off(along(mid, s), 0.04)
            mesh.box(p[0], p[1], 0.1, 0.1, 2.1, Tex.FRAME, light)


def _clutter(mesh: Mesh, rng: np.random.Generator, room: Room, n: int) -> None:
    """Boxes, crates and tables along the walls (inside the obstacle strip), away from the doorway."""
    for _ in range(n):
        side = int(rng.integers(0, 4))
        sx, sy = float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.3, 0.8))
        h = float(rng.uniform(0.3, 1.1))
        margin = 0.1 + max(sx, sy) / 2
        if side in (0, 1):  # along the x walls
            cx = float(rng.uniform(room.x0 + margin, room.x1 - margin))
            cy = room.y0 + margin if side == 0 else room.y1 - margin
        else:
            cy = float(rng.uniform(room.y0 + margin, room.y1 - margin))
            cx = room.x0 + margin if side == 2 else room.x1 - margin
        if math.dist((cx, cy), room.door) < 1.6 + max(sx, sy) / 2:
            continue
        layer = int(rng.choice([Tex.BOX, Tex.CLUTTER, Tex.WOOD, Tex.BOX, Tex.PAINT_DUST]))
        mesh.box(cx, cy, sx, sy, h, layer, room.light, top_layer=Tex.CLUTTER if layer == Tex.WOOD else None)
        if rng.random() < 0.35 and h < 0.8:
            mesh.box(cx, cy, sx * 0.7, sy * 0.7, h * 0.8, Tex.BOX, room.light, z0=h)


def _wall_look(style: WorldStyle, srng: np.random.Generator, richness: float, light: float,
               rich: bool | None = None) -> tuple[float, float]:
    """Richness and radiance of one wall: the room's in the classic style, else blank/rich (``rich`` when the
    room picked its rich walls) and maybe dim."""
    if style.per_room:
        return richness, light
    blank = srng.random() < style.blank_share if rich is None else not rich
    dim = srng.random() < style.dim_share
    return (style.blank_richness if blank else style.rich_richness), light * (style.dim_light if dim else 1.0)


def _rich_walls(style: WorldStyle, srng: np.random.Generator) -> list[bool] | None:
    """Which of a room's four walls are rich when the style fixes how many (else ``None``: drawn one by one)."""
    if style.per_room or style.rich_walls <= 0:
        return None
    picked = set(srng.choice(4, size=min(style.rich_walls, 4), replace=False).tolist())
    return [w in picked for w in range(4)]


def _ceiling(style: WorldStyle) -> int:
    return CLEAN_PAINT if style.clean_blank else int(Tex.CEILING)


def _panel_rng(style: WorldStyle, rng: np.random.Generator, srng: np.random.Generator) -> np.random.Generator:
    """The generator a wall's panels draw from: the world's own in the classic style, else one per wall, so
    that the materials of one wall do not move the rooms and clutter drawn after it."""
    return rng if style.per_room else np.random.default_rng(int(srng.integers(2**62)))


def _room_shell(mesh: Mesh, rng: np.random.Generator, room: Room, door_w: float,
                style: WorldStyle = CLASSIC, srng: np.random.Generator | None = None) -> None:
    richness = float(rng.beta(1.2, 1.5))
    srng = srng if srng is not None else rng
    x0, y0, x1, y1 = room.x0, room.y0, room.x1, room.y1
    # walls are listed so that the room lies to their left (seen from inside)
    door_wall_y = room.door[1]
    rich = _rich_walls(style, srng)
    for side, (a, b) in enumerate((((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)),
                                ((x0, y1), (x0, y0)))):
        gaps: list[tuple[float, float]] = []
        if abs(a[1] - b[1]) < 1e-9 and abs(a[1] - door_wall_y) < 1e-9:
            s = abs(room.door[0] - a[0])
            gaps = [(s - door_w / 2, s + door_w / 2)]
        wall_richness, wall_light = _wall_look(style, srng, richness, room.light, rich[side] if rich else None)
        _wall_run(mesh, _panel_rng(style, rng, srng), a, b, wall_light, wall_richness, gaps,
                  extra_posters=style.extra_posters, clean=style.clean_blank)
    floor_layer: int = Tex.FLOOR if rng.random() < 0.8 else Tex.TILES
    floor_light = room.light * 0.9
    if style.clean_blank:  # scuffed and tiled floors give ORB-SLAM3's grid FAST corners wherever a camera looks
        floor_layer, floor_light = CLEAN_PAINT, room.light * 0.6
    mesh.floor(x0, y0, x1, y1, 0.0, floor_layer, floor_light, scale=2.0 if floor_layer != Tex.TILES else 1.5)
    mesh.floor(x0, y0, x1, y1, WALL_H, _ceiling(style), room.light * 0.7)
    if rng.random() < 0.3:  # a rug: a textured patch on a plain floor
        w, h = float(rng.uniform(1.0, 2.0)), float(rng.uniform(1.0, 2.0))
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        mesh.floor(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, 0.005, Tex.GRAVEL, room.light * 0.8, scale=1.0)
    _clutter(mesh, rng, room, int(rng.integers(2, 9)))


def _corridor_runs(style: WorldStyle, srng: np.random.Generator, length: float) -> Callable[[float], float]:
    """Richness along the corridor's -y side as a function of x - x_start: blank and rich runs alternate."""
    edges, blank = [0.0], [bool(srng.random() < 0.5)]
    while edges[-1] < length:
        edges.append(edges[-1] + float(srng.uniform(*style.run_m)))
        blank.append(not blank[-1] if srng.random() < 0.85 else blank[-1])
    table = np.asarray(edges)

    def richness(x: float) -> float:
        k = int(np.searchsorted(table, x, side="right")) - 1
        return style.blank_richness if blank[max(0, min(k, len(blank) - 1))] else style.rich_richness
    return richness


def build_world(seed: int, n_rooms_per_side: int = 4, origin: tuple[float, float] = (0.0, 0.0),
                style: WorldStyle = CLASSIC) -> World:
    """A corridor along +x with ``n_rooms_per_side`` rooms on each side and a hall at its far end.

    ``style`` spreads texture and light (:class:`WorldStyle`); its own draws come from a second generator,
    so the classic style's worlds do not depend on the other styles' knobs.
    """
    rng = np.random.default_rng(seed)
    srng = np.random.default_rng([seed, 7919])
    ox, oy = origin
    half = float(rng.uniform(1.0, 1.5))
    door_w = 1.2
    mesh = Mesh()
    rooms: list[Room] = []
    gaps: dict[int, list[tuple[float, float]]] = {1: [], -1: []}
    corridor_end = 0.0
    for side in (1, -1):
        x = ox
        for _ in range(n_rooms_per_side):
            w, depth = float(rng.uniform(4.5, 7.0)), float(rng.uniform(4.5, 6.5))
            lit = rng.random() > style.dark_rooms
            light = float(rng.uniform(0.8, 1.2)) if lit else float(rng.uniform(0.05, 0.15))
            door_x = float(rng.uniform(x + 1.4, x + w - 1.4))
            wall_y = oy + side * (half + 0.1)
            y_far = wall_y + side * depth
            room = Room(x, min(wall_y, y_far), x + w, max(wall_y, y_far), light, (door_x, wall_y), float(side))
            rooms.append(room)
            _room_shell(mesh, rng, room, door_w, style, srng)
            gaps[side].append((door_x - ox - door_w / 2, door_x - ox + door_w / 2))
            x += w + WALL_GAP  # neighbouring rooms' walls must not be coplanar (z-fighting)
        corridor_end = max(corridor_end, x)
    length = corridor_end - ox
    corridor_light = float(rng.uniform(0.8, 1.1))
    # corridor walls: the +y wall seen from -y runs -x, so run it from the far end
    # the classic style draws the +y side's richness after the -y side's panels (keeps its worlds as they were)
    runs = None if style.per_room else _corridor_runs(style, srng, length)
    top = style.blank_richness + style.rich_richness
    rich_minus: float | Callable[[float], float] = float(rng.uniform(0.1, 0.5))
    if runs is not None:  # anti-correlated runs: where one side is blank, the other is (mostly) rich
        rich_minus = runs
    _wall_run(mesh, _panel_rng(style, rng, srng), (ox, oy - half), (corridor_end, oy - half), corridor_light,
              rich_minus, gaps[-1], frames=False, extra_posters=style.extra_posters, clean=style.clean_blank)
    rev = [(length - g1, length - g0) for g0, g1 in gaps[1]]
    rich_plus: float | Callable[[float], float] = float(rng.uniform(0.1, 0.5))
    if runs is not None:
        def rich_plus(s: float) -> float:  # this wall runs from the far end back
            return top - runs(length - s)
    _wall_run(mesh, _panel_rng(style, rng, srng), (corridor_end, oy + half), (ox, oy + half), corridor_light,
              rich_plus, rev, frames=False, extra_posters=style.extra_posters, clean=style.clean_blank)
    mesh.wall((ox, oy + half), (ox, oy - half), 0.0, WALL_H, Tex.PAINT_DUST, corridor_light)
    floor_layer, floor_light = (CLEAN_PAINT, 0.6) if style.clean_blank else (Tex.FLOOR, 0.9)
    mesh.floor(ox, oy - half, corridor_end, oy + half, 0.0, floor_layer, corridor_light * floor_light)
    mesh.floor(ox, oy - half, corridor_end, oy + half, WALL_H, _ceiling(style), corridor_light * 0.7)
    hw, hd = float(rng.uniform(9.0, 12.0)), float(rng.uniform(9.0, 12.0))
    hall = Room(corridor_end, oy - hd / 2, corridor_end + hw, oy + hd / 2, float(rng.uniform(0.9, 1.3)),
                (corridor_end, oy), 0.0)
    _hall_shell(mesh, rng, hall, half, style, srng)
    movers = [
        Mover((ox + 1.0, oy + s * (half - 0.35)), (corridor_end - 1.0, oy + s * (half - 0.35)),
              float(rng.uniform(0.7, 1.3)), float(rng.uniform(0, 50)), corridor_light)
        for s in (1, -1) if rng.random() < 0.8
    ]
    hx = hall.x0 + 0.6
    movers.append(Mover((hx, hall.y0 + 0.6), (hx, hall.y1 - 0.6), 0.9, float(rng.uniform(0, 20)), hall.light))
    movers.append(Mover((hall.x1 - 0.6, hall.y0 + 0.6), (hall.x1 - 0.6, hall.y1 - 0.6), 1.1, 3.0, hall.light))
    return World(mesh.array(), rooms, (ox, corridor_end, half), hall, movers, mesh.panels)


def _hall_shell(mesh: Mesh, rng: np.random.Generator, hall: Room, corridor_half: float,
                style: WorldStyle = CLASSIC, srng: np.random.Generator | None = None) -> None:
    x0, y0, x1, y1 = hall.x0, hall.y0, hall.x1, hall.y1
    richness = float(rng.uniform(0.3, 0.9))
    srng = srng if srng is not None else rng
    oy = hall.door[1]
    opening = (y1 - (oy + corridor_half), y1 - (oy - corridor_half))
    # the wall at x0 has the corridor opening
    rich = _rich_walls(style, srng)
    for side, (a, b, gaps) in enumerate((((x0, y0), (x1, y0), []), ((x1, y0), (x1, y1), []),
                                      ((x1, y1), (x0, y1), []), ((x0, y1), (x0, y0), [opening]))):
        wall_richness, wall_light = _wall_look(style, srng, richness, hall.light, rich[side] if rich else None)
        _wall_run(mesh, _panel_rng(style, rng, srng), a, b, wall_light, wall_richness, gaps,
                  extra_posters=style.extra_posters, clean=style.clean_blank)
    floor_layer, floor_light = (CLEAN_PAINT, 0.6) if style.clean_blank else (Tex.FLOOR, 0.9)
    mesh.floor(x0, y0, x1, y1, 0.0, floor_layer, hall.light * floor_light)
    mesh.floor(x0, y0, x1, y1, WALL_H, _ceiling(style), hall.light * 0.7)
    for _ in range(int(rng.integers(3, 7))):  # pillars and crates inside the route's loop
        cx = float(rng.uniform(x0 + HALL_CORE + 0.4, x1 - HALL_CORE - 0.4))
        cy = float(rng.uniform(y0 + HALL_CORE + 0.4, y1 - HALL_CORE - 0.4))
        layer = int(rng.choice([Tex.BOX, Tex.BRICK, Tex.PAINT, Tex.WOOD, Tex.BOOKS]))
        mesh.box(cx, cy, 0.7, 0.7, float(rng.uniform(0.6, 3.5)), layer, hall.light)
    inner = Room(x0 + 0.1, y0 + 0.1, x1 - 0.1, y1 - 0.1, hall.light, hall.door, 0.0)
    _clutter(mesh, rng, inner, int(rng.integers(4, 10)))
