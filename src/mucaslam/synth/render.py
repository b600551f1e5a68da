"""Headless OpenGL rendering of a :class:`~mucaslam.synth.world.World` (moderngl, EGL, Mesa llvmpipe).

Output is linear radiance, ``(H, W)`` float32, row 0 at the top. The projection is built from OpenCV
intrinsics so that GL window row ``j`` is image row ``v = j``: ``glReadPixels`` (bottom row first) then
returns the image top row first with no flip. That mirrors the image in GL's eyes, so face culling stays off.
Sub-frames (motion blur) are rendered one by one and averaged; rolling shutter renders row bands with
the scissor at their own times. Textures use trilinear mipmaps: anisotropic filtering is pathologically
slow on llvmpipe.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SynthError
from mucaslam.core.extras import require
from mucaslam.core.types import Camera

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

_VERTEX = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
in vec2 in_uv;
in float in_layer;
in float in_light;
out vec2 uv;
out float layer;
out float light;
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    uv = in_uv;
    layer = in_layer;
    light = in_light;
}
"""

_FRAGMENT = """
#version 330
uniform sampler2DArray tex;
in vec2 uv;
in float layer;
in float light;
out float radiance;
void main() {
    radiance = texture(tex, vec3(uv, layer)).r * light;
}
"""

NEAR, FAR = 0.05, 60.0


def projection(camera: Camera, width: int | None = None, height: int | None = None) -> F64:
    """``(4, 4)`` clip matrix for OpenCV camera coordinates (x right, y down, z forward).

    Pixel ``(u, v)`` (OpenCV, centre of the top-left pixel at 0, 0) lands at NDC
    ``((2u + 1) / W - 1, (2v + 1) / H - 1)``: GL's window row ``v`` is image row ``v``. ``width`` and
    ``height`` scale the intrinsics for a smaller render (exposure metering).
    """
    W, H = camera.width, camera.height
    sx = (width or W) / W
    sy = (height or H) / H
    fx, fy = camera.fx * sx, camera.fy * sy
    cx, cy = (camera.cx + 0.5) * sx - 0.5, (camera.cy + 0.5) * sy - 0.5
    w, h = width or W, height or H
    P = np.zeros((4, 4))
    P[0, 0] = 2 * fx / w
    P[0, 2] = (2 * cx + 1) / w - 1
    P[1, 1] = 2 * fy / h
    P[1, 2] = (2 * cy + 1) / h - 1
    P[2, 2] = (FAR + NEAR) / (FAR - NEAR)
    P[2, 3] = -2 * FAR * NEAR / (FAR - NEAR)
    P[3, 2] = 1.0
    return P


def egl_available() -> str | None:
    """``None`` if a headless EGL context can be created here, otherwise the reason why not."""
    try:
        moderngl = require("moderngl", "synth", "the synthetic renderer")
        ctx = moderngl.create_standalone_context(backend="egl")
        ctx.release()
    except Exception as err:  # any failure here means "no renderer", with its reason
        return f"{type(err).__name__}: {err}"
    return None


class Renderer:
    """One EGL context with the texture array, a static world buffer and a dynamic one for movers."""

    def __init__(self, width: int, height: int, textures: NDArray[np.uint8], samples: int = 4,
                 meter_size: tuple[int, int] = (80, 60), max_dynamic_triangles: int = 4096) -> None:
        moderngl = require("moderngl", "synth", "the synthetic renderer")
        self._gl = moderngl
        try:
            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as err:
            raise SynthError(
                f"cannot create a headless EGL OpenGL context ({err}); install the Mesa EGL packages "
                "(scripts/system-deps.sh: libegl1 libegl-mesa0 libgl1-mesa-dri)"
            ) from err
        ctx = self.ctx
        self.width, self.height = width, height
        n, s = textures.shape[0], textures.shape[1]
        self.tex = ctx.texture_array((s, s, n), 1, np.ascontiguousarray(textures).tobytes())
        self.tex.build_mipmaps()
        self.tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self.tex.repeat_x = self.tex.repeat_y = True
        self.prog = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self.tex.use(0)
        self.prog["tex"].value = 0
        self.fbo = self._target(width, height, samples)
        self.resolved = self._target(width, height, 0)
        self.meter = self._target(*meter_size, 0)
        self.meter_size = meter_size
        self._dyn = ctx.buffer(reserve=max_dynamic_triangles * 3 * 7 * 4, dynamic=True)
        self._dyn_cap = max_dynamic_triangles * 3
        self._dyn_vao = self._vao(self._dyn)
        self._static: Any = None
        self._static_key: object = None
        self.back_to_front = False  # only to check that the draw order never shows (no coplanar overlaps)

    def _target(self, w: int, h: int, samples: int) -> Any:
        color = self.ctx.renderbuffer((w, h), components=1, samples=samples, dtype="f4")
        depth = self.ctx.depth_renderbuffer((w, h), samples=samples)
        return self.ctx.framebuffer(color_attachments=[color], depth_attachment=depth)

    def _vao(self, buf: Any) -> Any:
        return self.ctx.vertex_array(self.prog, [(buf, "3f 2f 1f 1f", "in_pos", "in_uv", "in_layer", "in_light")])

    def _make_current(self) -> None:
        """Bind this context: creating or releasing another EGL context in the process unbinds it."""
        self.ctx.__enter__()

    def set_world(self, key: object, triangles: F32) -> None:
        """Keep the static ``(N, 7)`` triangle rows of a world (``key`` identifies it; same key, no work)."""
        self._make_current()
        if self._static_key == key:
            return
        if self._static is not None:
            self._static[0].release()
            self._static[1].release()
        tris = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3, 7)
        self._tris = tris
        self._centroids = tris[:, :, :3].mean(axis=1)
        buf = self.ctx.buffer(reserve=max(1, tris.nbytes), dynamic=True)
        self._static = (buf, self._vao(buf), 0)
        self._static_key = key
        self._eye: tuple[float, ...] | None = None

    def _order_for(self, view: F64) -> None:
        """Upload the world sorted front to back from this view's eye: early depth rejection on llvmpipe
        then skips most hidden fragments (~1.5x faster than a fixed order), images are unchanged."""
        if self._static is None:
            return
        R, t = view[:3, :3], view[:3, 3]
        eye = -R.T @ t
        key = tuple(np.round(eye, 2))
        if key == self._eye:
            return
        dist2 = np.einsum("ij,ij->i", self._centroids - eye, self._centroids - eye)
        order = np.argsort(-dist2 if self.back_to_front else dist2, kind="stable")
        self._static[0].write(self._tris[order].tobytes())
        self._static = (self._static[0], self._static[1], len(order) * 3)
        self._eye = key

    def _draw(self, mvp: F64, dynamic: F32 | None) -> None:
        self.prog["mvp"].write(np.ascontiguousarray(mvp.T, np.float32).tobytes())  # GL is column-major
        if self._static is not None and self._static[2]:
            self._static[1].render(self._gl.TRIANGLES, vertices=self._static[2])
        if dynamic is not None and len(dynamic):
            n = min(len(dynamic), self._dyn_cap)
            self._dyn.write(np.ascontiguousarray(dynamic[:n], np.float32).tobytes())
            self._dyn_vao.render(self._gl.TRIANGLES, vertices=n)

    def render(self, camera: Camera, views: list[tuple[F64, tuple[int, int] | None]],
               dynamic: Callable[[int], F32 | None] | None = None, n_sub: int = 1) -> F32:
        """Average radiance over sub-frames, ``(H, W)`` float32 with row 0 at the top.

        ``views`` holds, per sub-frame and row band, the world-to-camera ``(4, 4)`` matrix and the band's
        image rows ``(r0, r1)`` (``None`` = whole image); ``dynamic(k)`` gives sub-frame ``k``'s mover
        triangles; the views list is ``n_sub`` equal groups, one per sub-frame.
        """
        self._make_current()
        ctx = self.ctx
        P = projection(camera)
        ctx.enable(self._gl.DEPTH_TEST)
        ctx.disable(self._gl.BLEND)
        per_sub = max(1, len(views) // n_sub)
        if views:
            self._order_for(views[len(views) // 2][0])
        total: F32 | None = None
        for k in range(n_sub):
            self.fbo.use()
            ctx.scissor = None
            self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            movers = dynamic(k) if dynamic is not None else None
            for view, rows in views[k * per_sub:(k + 1) * per_sub]:
                ctx.scissor = None if rows is None else (0, rows[0], self.width, rows[1] - rows[0])
                self._draw(P @ view, movers)
            ctx.scissor = None
            ctx.copy_framebuffer(self.resolved, self.fbo)
            sub = np.frombuffer(self.resolved.read(components=1, dtype="f4"), np.float32)
            total = sub.copy() if total is None else np.add(total, sub, out=total)
        if total is None:
            raise SynthError(f"render() needs at least one sub-frame, got n_sub={n_sub} and {len(views)} view(s)")
        if n_sub > 1:
            total *= 1.0 / n_sub
        return total.reshape(self.height, self.width)

    def render_meter(self, camera: Camera, view: F64, dynamic: F32 | None = None) -> F32:
        """A small ``(h, w)`` render of the same view for exposure metering."""
        self._make_current()
        w, h = self.meter_size
        self._order_for(view)
        self.meter.use()
        self.ctx.scissor = None
        self.meter.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(self._gl.DEPTH_TEST)
        self.ctx.disable(self._gl.BLEND)
        self._draw(projection(camera, w, h) @ view, dynamic)
        return np.frombuffer(self.meter.read(components=1, dtype="f4"), np.float32).reshape(h, w)

    def render_depth(self, camera: Camera, view: F64, dynamic: F32 | None = None) -> F32:
        """``(H, W)`` window depth in [0, 1] (1: nothing drawn), row 0 at the top, no anti-aliasing."""
        self._make_current()
        self._order_for(view)
        self.resolved.use()
        self.ctx.scissor = None
        self.resolved.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(self._gl.DEPTH_TEST)
        self._draw(projection(camera) @ view, dynamic)
        raw = self.resolved.read(components=1, dtype="f4", attachment=-1)
        return np.frombuffer(raw, np.float32).reshape(self.height, self.width)

    def release(self) -> None:
        self.ctx.release()


