"""Triangle soup for the renderer: textured quads (walls, floors, boxes) as ``(N, 7)`` float32 rows.

Row layout ``x y z u v layer light``: world position in metres, texture coordinates, texture-array layer and
the surface's radiance scale (see :mod:`mucaslam.synth.world`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class Panel:
    """One wall panel as drawn: from ``a`` to ``b`` on the floor plan, its material and radiance (the route
    presets' blind stretches are checked on these, without rendering)."""

    a: tuple[float, float]
    b: tuple[float, float]
    kind: str
    light: float


class Mesh:
    """Accumulates textured quads as triangles (and the wall panels they came from)."""

    def __init__(self) -> None:
        self.parts: list[F32] = []
        self.panels: list[Panel] = []

    def quad(self, corners: NDArray[np.float64], uv: NDArray[np.float64], layer: int, light: float) -> None:
        """``corners`` ``(4, 3)`` in order top-left, top-right, bottom-right, bottom-left; ``uv`` ``(4, 2)``."""
        idx = [0, 1, 2, 0, 2, 3]
        rows = np.zeros((6, 7), np.float32)
        rows[:, :3] = corners[idx]
        rows[:, 3:5] = uv[idx]
        rows[:, 5] = layer
        rows[:, 6] = light
        self.parts.append(rows)

    def wall(self, a: tuple[float, float], b: tuple[float, float], z0: float, z1: float, layer: int, light: float,
             scale: float = 1.0, whole: bool = False, offset: float = 0.0) -> None:
        """A vertical quad over the floor segment ``a -> b``; ``whole`` maps the texture once (posters)."""
        ax, ay = a
        bx, by = b
        length = math.hypot(bx - ax, by - ay)
        if length < 1e-6:
            return
        nx, ny = (by - ay) / length * offset, -(bx - ax) / length * offset
        c = np.array([[ax + nx, ay + ny, z1], [bx + nx, by + ny, z1], [bx + nx, by + ny, z0], [ax + nx, ay + ny, z0]])
        if whole:
            uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
        else:
            u1, v1 = length / scale, (z1 - z0) / scale
            uv = np.array([[0, 0], [u1, 0], [u1, v1], [0, v1]], np.float64)
        shade = 0.8 + 0.2 * abs((bx - ax) / length)  # walls of the two orientations differ a little
        self.quad(c, uv, layer, light * shade)

    def floor(self, x0: float, y0: float, x1: float, y1: float, z: float, layer: int, light: float,
              scale: float = 2.0) -> None:
        c = np.array([[x0, y1, z], [x1, y1, z], [x1, y0, z], [x0, y0, z]], np.float64)
        uv = np.array([[0, 0], [(x1 - x0) / scale, 0], [(x1 - x0) / scale, (y1 - y0) / scale], [0, (y1 - y0) / scale]])
        self.quad(c, uv, layer, light)

    def box(self, cx: float, cy: float, sx: float, sy: float, h: float, layer: int, light: float,
            top_layer: int | None = None, z0: float = 0.0) -> None:
        x0, x1, y0, y1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2
        for a, b in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
            self.wall(a, b, z0, z0 + h, layer, light, scale=max(sx, sy, h), whole=True)
        top = top_layer if top_layer is not None else layer
        self.floor(x0, y0, x1, y1, z0 + h, top, light * 1.1, scale=max(sx, sy))

    def array(self) -> F32:
        return np.concatenate(self.parts).astype(np.float32) if self.parts else np.zeros((0, 7), np.float32)
