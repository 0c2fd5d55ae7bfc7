"""Quick-look renderer: the spacecraft camera in OpenGL (moderngl, EGL, offscreen), in milliseconds.

Same camera, same truth mesh, same reflectance laws and the same radiometric unit as the Cycles EXR
(radiance per unit solar irradiance, sr^-1), plus alpha:

* flat facets (normals from screen-space derivatives on an indexed mesh, as the truth mesh is
  flat-shaded in Cycles);
* Lambert rho mu0 / pi, Lommel-Seeliger w mu0 / (4 pi (mu0 + mu)), Oren-Nayar (qualitative model of
  Oren & Nayar 1994 with sigma = roughness * pi/2);
* self-shadowing from an orthographic shadow map along the Sun direction, fitted to the body;
* near and far planes fitted to the body every frame (d - r_max, d + r_max), poses formed in float64
  relative to the body and only then cast to float32;
* pixel averaging by rendering ``supersample`` x ``supersample`` sub-pixels and box-filtering, like
  Cycles' one-pixel box filter. Direct light only (no bounces) and no albedo texture: the expected
  error against Cycles is measured by ``tests/test_quicklook.py`` and ``benchmarks/bench_quicklook.py``.

moderngl is imported only when a renderer is created. Each renderer's EGL context lives on a private
thread of its own (:class:`_GLThread`), whatever thread calls it: under libglvnd a thread has one current
context across GLX and EGL, so an EGL context made on a thread where VTK's GLX context is current (the
GUI's main thread once a 3D view has drawn) is never made current and every render read back zeros (the
"empty quick-look images after a GUI test" bug), and an EGL context left current on the GUI thread would
block Qt's and VTK's GLX contexts there. :class:`QuickLookService` serves requests latest-first: a new
request replaces any that has not started.
"""

from __future__ import annotations

import math
import queue
import threading
import weakref
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from .lod import decimate, vertex_normals  # noqa: F401 (decimate and vertex_normals were defined here first)

_VERTEX = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
out vec3 v_pos;
#ifdef SMOOTH
in vec3 in_normal;
out vec3 v_normal;
#endif
#ifdef MODEL
uniform mat4 model_m;  // a multiple system: this body's frame -> the primary's (scene units)
#endif
void main() {
#ifdef MODEL
    v_pos = (model_m * vec4(in_pos, 1.0)).xyz;
#else
    v_pos = in_pos;
#endif
#ifdef SMOOTH
#ifdef MODEL
    v_normal = mat3(model_m) * in_normal;
#else
    v_normal = in_normal;
#endif
#endif
    gl_Position = mvp * vec4(v_pos, 1.0);
}
"""

_FRAGMENT = """
#version 330
uniform vec3 sun_dir;
uniform vec3 cam_pos;
uniform float albedo;
uniform float roughness;
uniform int model;  // 0 Lambert, 1 Lommel-Seeliger, 2 Oren-Nayar
uniform sampler2DShadow shadow_map;  // depth comparison with bilinear weights: 2x2 percentage-closer filter
uniform float shadow_bias;    // depth bias [depth units]
uniform float shadow_offset;  // normal offset [scene units] at grazing Sun (the map's texels)
uniform float shadow_gap;     // normal offset [scene units] at any Sun: the coarser shadow mesh may lie above
                              // the drawn surface by about its edge length whatever the Sun's incidence
uniform mat4 light_mvp;
#ifdef MODEL
uniform float body_id;  // 1: the primary, k + 1: secondary k
#endif
in vec3 v_pos;
#ifdef SMOOTH
in vec3 v_normal;
#endif
out vec4 f_colour;
const float PI = 3.14159265358979;
void main() {
    vec3 view = normalize(cam_pos - v_pos);
#ifdef SMOOTH
    // a decimated level: the normal interpolated from the vertex normals, the pixel-average of the finer
    // facets it replaces (a flat coarse facet would give all its pixels one facet's radiance)
    vec3 n = normalize(v_normal);
#else
    // flat facet normal from screen-space derivatives (indexed mesh, no per-face vertex copies);
    // a visible facet of a closed mesh faces the camera
    vec3 n = normalize(cross(dFdx(v_pos), dFdy(v_pos)));
    if (dot(n, view) < 0.0) n = -n;
#endif
    float mu0 = dot(n, sun_dir);
    float mu = max(dot(n, view), 0.0);
    float radiance = 0.0;
    if (mu0 > 0.0) {
        // light-space position here rather than in the vertex shader (vertex work is the serial part on
        // llvmpipe), moved off the surface along the normal by more the more the Sun grazes it, so that
        // neither the map's texels nor a coarser shadow mesh shadow a facet by itself (acne)
        vec3 p = v_pos + n * (shadow_offset * sqrt(max(1.0 - mu0 * mu0, 0.0)) + shadow_gap);
        vec4 v_light = light_mvp * vec4(p, 1.0);
        vec3 lp = v_light.xyz / v_light.w * 0.5 + 0.5;
        float lit = texture(shadow_map, vec3(lp.xy, lp.z - shadow_bias));
        if (model == 1) {
            radiance = albedo * mu0 / (4.0 * PI * max(mu0 + mu, 1e-3));
        } else if (model == 2) {
            float s2 = pow(roughness * PI / 2.0, 2.0);
            float A = 1.0 - 0.5 * s2 / (s2 + 0.33);
            float B = 0.45 * s2 / (s2 + 0.09);
            float ti = acos(clamp(mu0, -1.0, 1.0));
            float tr = acos(clamp(mu, -1.0, 1.0));
            vec3 li = normalize(sun_dir - n * mu0);
            vec3 lr = normalize(view - n * dot(n, view) + 1e-9);
            float cphi = max(0.0, dot(li, lr));
            radiance = albedo * mu0 / PI * (A + B * cphi * sin(max(ti, tr)) * tan(min(ti, tr)));
        } else {
            radiance = albedo * mu0 / PI;
        }
        radiance *= lit;
    }
#ifdef MODEL
    f_colour = vec4(radiance, 1.0, body_id, 0.0);  // (radiance, alpha, body number) into a three-channel target
#else
    f_colour = vec4(radiance, 1.0, 0.0, 0.0);  // (radiance, alpha) into a two-channel target
#endif
}
"""

_DEPTH_VERTEX = """
#version 330
uniform mat4 light_mvp;
in vec3 in_pos;
#ifdef MODEL
uniform mat4 model_m;
void main() { gl_Position = light_mvp * model_m * vec4(in_pos, 1.0); }
#else
void main() { gl_Position = light_mvp * vec4(in_pos, 1.0); }
#endif
"""

_DEPTH_FRAGMENT = """
#version 330
void main() { }
"""


@dataclass
class QuickLookFrame:
    """One camera pose, body-fixed frame, SI (float64)."""

    cam_pos_m: np.ndarray
    R_body_from_cam: np.ndarray  # columns: camera +x right, +y down, +z forward
    sun_dir: np.ndarray
    # a multiple system: (centre [m], R_primary_from_sec) of each secondary in the primary's body frame
    secondaries: tuple = ()


def _look(R_body_from_cam: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """OpenGL view matrix (camera looks along -z, +y up) from our camera convention."""
    R = np.asarray(R_body_from_cam, dtype=np.float64)
    gl_axes = np.column_stack([R[:, 0], -R[:, 1], -R[:, 2]])  # +x right, +y up, -z forward
    view = np.eye(4)
    view[:3, :3] = gl_axes.T
    view[:3, 3] = -gl_axes.T @ pos
    return view


def _projection(width: int, height: int, focal_px: float, cx: float, cy: float, near: float, far: float) -> np.ndarray:
    """Pinhole projection with pixel (i, j) covering [i, i+1), principal point (cx, cy) from the top left."""
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * focal_px / width
    P[1, 1] = 2.0 * focal_px / height
    P[0, 2] = 1.0 - 2.0 * cx / width
    P[1, 2] = 2.0 * cy / height - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


@dataclass
class QuickLookBody:
    """A secondary of a multiple system for the quick-look: its mesh [m] (own body frame) and surface."""

    vertices_m: np.ndarray
    faces: np.ndarray
    model: str = "lambert"
    albedo: float = 1.0
    roughness: float = 0.5


def _ortho_light(sun_dir: np.ndarray, radius: float) -> np.ndarray:
    """Orthographic view-projection looking along -sun_dir, fitted to a sphere of ``radius`` at the origin."""
    z = np.asarray(sun_dir, dtype=np.float64) / np.linalg.norm(sun_dir)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    view = np.eye(4)
    view[:3, :3] = np.stack([x, y, z])
    view[:3, 3] = -view[:3, :3] @ (z * 2.0 * radius)
    proj = np.diag([1.0 / radius, 1.0 / radius, -1.0 / (2.0 * radius), 1.0])
    proj[2, 3] = -1.0
    return proj @ view


class _GLThread:
    """One private thread that runs every call of one GL context (its creation, draws and release).

    A new thread has no current context of any API, so the EGL context made there is current and stays
    so; callers on any thread (the GUI's, a stage's worker) wait for the result of their call.
    """

    def __init__(self, name: str = "quicklook-gl"):
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._loop, args=(self._calls,), daemon=True, name=name)
        self._thread.start()
        # a renderer dropped without release() still ends its thread (its context goes with the process)
        self._finalizer = weakref.finalize(self, self._calls.put, None)

    @staticmethod
    def _loop(calls: queue.SimpleQueue) -> None:
        while True:
            item = calls.get()
            if item is None:
                return
            func, args, kwargs, future = item
            try:
                future.set_result(func(*args, **kwargs))
            except BaseException as exc:  # noqa: BLE001 (re-raised in the caller's thread)
                future.set_exception(exc)
            del item, func, args, kwargs, future  # hold no renderer while waiting (it may be collected)

    def call(self, func, *args, **kwargs):
        """Run ``func(*args, **kwargs)`` on the GL thread and return its result (or raise its exception)."""
        if threading.current_thread() is self._thread:
            return func(*args, **kwargs)
        if not self._thread.is_alive():
            raise RuntimeError("quick-look renderer already released")
        future: Future = Future()
        self._calls.put((func, args, kwargs, future))
        return future.result()

    def stop(self) -> None:
        """End the thread (after the calls already queued)."""
        self._finalizer()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=10)


class QuickLookRenderer:
    """An offscreen renderer; its GL context lives on a private thread (:class:`_GLThread`), so it may be
    called from any thread, including one where another API's (GLX) context is current.

    Parameters
    ----------
    vertices_m, faces : numpy.ndarray
        The truth mesh, body-fixed, metres.
    shadow_size : int
        Largest side of the shadow map [texels]; with ``lod`` the map is sized to the frame (twice the
        body's apparent diameter, a power of two, at least 256) up to this.
    max_triangles : int, optional
        A fixed level of detail: a heavier mesh is decimated once and :attr:`lod_note` says so.
    lod : bool
        Choose the level of detail per frame from the body's apparent size (:mod:`pipeline.render.lod`:
        facets of about ``facet_px`` pixels on a side); the shadow pass uses a mesh ``shadow_coarsen``
        levels coarser (each level halves the faces).
    smooth : bool
        Shade with vertex normals (:meth:`pipeline.render.lod.LodChain.normals`) rather than flat facets: a
        pixel then sees about the mean normal of the facets inside it, as Cycles' pixel average does.
        Needs a closed, consistently wound mesh (else flat facets).
    cache_shadow : bool
        Reuse the shadow map while the Sun direction, the shadow mesh and the map size stay the same.
    cull : bool
        Skip back faces (half the triangle set-up) when the mesh is closed and consistently wound, which
        is checked once per mesh (:meth:`pipeline.render.lod.LodChain.orientation`); an open or
        inconsistently wound mesh is drawn two-sided whatever this says.

    The shadow map is re-rendered only when the Sun direction in the body frame (which carries the body's
    orientation), its mesh or its size changes; :attr:`shadow_renders` counts the times it was.
    """

    MODELS = {"lambert": 0, "lommel_seeliger": 1, "oren_nayar": 2}

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, shadow_size: int = 2048,
                 max_triangles: int | None = None, lod: bool = False, facet_px: float | None = None,
                 shadow_coarsen: int = 2, cull: bool = True, shadow_texels: float = 1.5, shadow_mesh_gap: float = 0.5,
                 smooth: bool = True, cache_shadow: bool = True, secondaries: list | tuple = ()):
        from .lod import FACET_PX, lod_chain

        self.lod_note = ""
        if max_triangles is not None and len(faces) > max_triangles:
            original = len(faces)
            vertices_m, faces = decimate(vertices_m, faces, max_triangles)
            self.lod_note = f"preview uses a decimated copy: {len(faces)} of {original} triangles"
        self.chain = lod_chain(vertices_m, faces)
        self.lod = bool(lod)
        self.facet_px = FACET_PX if facet_px is None else float(facet_px)
        self.shadow_coarsen = int(shadow_coarsen)
        self.cache_shadow = bool(cache_shadow)
        self.shadow_texels, self.shadow_mesh_gap = float(shadow_texels), float(shadow_mesh_gap)
        self._winding = self.chain.orientation()  # +1 / -1: closed, outward normals by winding; 0: unknown
        self.cull = bool(cull) and self._winding != 0
        self.smooth = bool(smooth) and self._winding != 0  # vertex normals need to know outside from inside
        self._levels: dict[int, tuple] = {}
        self._edges: dict[int, float] = {}
        self._shadow_tex: dict[int, object] = {}
        self._shadow_key = None
        self.shadow_size = int(shadow_size)
        self.shadow_renders = 0
        self.level = 0  # level of detail of the last frame (0: the full mesh)
        self.triangles = len(faces)  # triangles of the last frame's main pass
        self.shadow_triangles = len(faces)  # ... and of its shadow pass
        self._fbo = None
        self._gl = _GLThread()
        try:
            self._gl.call(self._make_context, vertices_m, faces, secondaries)
        except BaseException:
            self._gl.stop()
            raise

    def _make_context(self, vertices_m, faces, secondaries) -> None:
        """The EGL context, programs and state (on the GL thread)."""
        import moderngl

        self.ctx = moderngl.create_standalone_context(backend="egl")
        self.gl_renderer = str(self.ctx.info.get("GL_RENDERER", "unknown"))
        self.unit = float(np.linalg.norm(np.asarray(vertices_m, dtype=np.float64), axis=1).max())  # body's largest radius
        self.prog = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        smooth = "#version 330\n#define SMOOTH"
        self.smooth_prog = self.ctx.program(vertex_shader=_VERTEX.replace("#version 330", smooth),
                                            fragment_shader=_FRAGMENT.replace("#version 330", smooth))
        self.depth_prog = self.ctx.program(vertex_shader=_DEPTH_VERTEX, fragment_shader=_DEPTH_FRAGMENT)
        if self.cull:
            self.ctx.front_face = "ccw" if self._winding > 0 else "cw"
        self.body_index = None  # a multiple system: mean body number (1 primary, k + 1 secondary k) per pixel
        self.secondaries = [self._secondary(b) for b in secondaries]
        if self.secondaries:
            multi = "#version 330\n#define MODEL"
            self.multi_progs = {flag: self.ctx.program(
                vertex_shader=_VERTEX.replace("#version 330", multi + ("\n#define SMOOTH" if flag else "")),
                fragment_shader=_FRAGMENT.replace("#version 330", multi + ("\n#define SMOOTH" if flag else "")))
                for flag in (False, True)}
            self.multi_depth = self.ctx.program(vertex_shader=_DEPTH_VERTEX.replace("#version 330", multi),
                                                fragment_shader=_DEPTH_FRAGMENT)

    def _secondary(self, body: "QuickLookBody") -> dict:
        """Buffers of a secondary (full mesh; vertex normals when closed and consistently wound)."""
        from .lod import lod_chain

        chain = lod_chain(body.vertices_m, body.faces)
        winding = chain.orientation()
        v, f = chain.level(0)
        return {"body": body, "winding": winding, "smooth": winding != 0, "count": len(f),
                "radius": float(np.linalg.norm(np.asarray(body.vertices_m, dtype=np.float64), axis=1).max()),
                "vbo": self.ctx.buffer((np.asarray(v, dtype=np.float64) / self.unit).astype("f4").tobytes()),
                "ibo": self.ctx.buffer(np.asarray(f, dtype="u4").tobytes()),
                "nbo": self.ctx.buffer((winding * chain.normals(0)).astype("f4").tobytes()) if winding else None}

    def _buffers(self, level: int):
        """Vertex array objects (main, depth) of a level of detail, uploaded when first used."""
        if level not in self._levels:
            v, f = self.chain.level(level)
            vbo = self.ctx.buffer((v / self.unit).astype("f4").tobytes())  # scaled in float64 first
            ibo = self.ctx.buffer(np.asarray(f, dtype="u4").tobytes())
            if self.smooth:
                nbo = self.ctx.buffer((self._winding * self.chain.normals(level)).astype("f4").tobytes())
                main = self.ctx.vertex_array(self.smooth_prog, [(vbo, "3f", "in_pos"), (nbo, "3f", "in_normal")], ibo)
            else:
                main = self.ctx.vertex_array(self.prog, [(vbo, "3f", "in_pos")], ibo)
            self._levels[level] = (main, self.ctx.vertex_array(self.depth_prog, [(vbo, "3f", "in_pos")], ibo), len(f))
        return self._levels[level]

    def _cull(self, level: int) -> None:
        """Back faces culled on the full mesh only (its winding is checked): vertex clustering flips some
        triangles of the decimated levels, and culling them left background-coloured holes in the body."""
        import moderngl

        if self.cull and level == 0:
            self.ctx.enable(moderngl.CULL_FACE)
        else:
            self.ctx.disable(moderngl.CULL_FACE)

    def _gap(self, level: int, shadow_level: int) -> float:
        """Mean edge length [scene units] of the shadow mesh when it is coarser than the drawn one, else 0."""
        if shadow_level <= level:
            return 0.0
        if shadow_level not in self._edges:
            v, f = self.chain.level(shadow_level)
            self._edges[shadow_level] = float(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()) / self.unit
        return self._edges[shadow_level]

    def _target(self, width: int, height: int):
        if self._fbo is None or self._fbo[0] != (width, height):
            colour = self.ctx.renderbuffer((width, height), components=2, dtype="f4")  # radiance, alpha
            depth = self.ctx.depth_renderbuffer((width, height))
            self._fbo = ((width, height), self.ctx.framebuffer(colour, depth))
        return self._fbo[1]

    def _shadow(self, sun: np.ndarray, level: int, size: int):
        """The shadow map (depth texture) for this Sun direction, mesh level and size; re-rendered on change."""
        import moderngl

        key = (tuple(float(x) for x in sun), level, size)
        if size not in self._shadow_tex:
            tex = self.ctx.depth_texture((size, size))
            tex.compare_func = "<="  # lit where the point is no deeper than the map
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)  # weights of the 4 comparisons: soft edges ~1 texel wide
            tex.repeat_x = tex.repeat_y = False
            self._shadow_tex[size] = (tex, self.ctx.framebuffer(depth_attachment=tex))
        tex, fbo = self._shadow_tex[size]
        light = _ortho_light(sun, 1.0)
        if key != self._shadow_key or not self.cache_shadow:
            _, depth_vao, n = self._buffers(level)
            fbo.use()
            fbo.clear(depth=1.0)
            self.depth_prog["light_mvp"].write(light.T.astype("f4").tobytes())
            depth_vao.render(moderngl.TRIANGLES)
            self._shadow_key = key
            self.shadow_renders += 1
            self.shadow_triangles = n
        return tex, light

    def render(self, frame: QuickLookFrame, width: int, height: int, focal_px: float, cx: float, cy: float,
               model: str = "lambert", albedo: float = 1.0, roughness: float = 0.5,
               supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Radiance per unit solar irradiance [sr^-1] and alpha, float32 (height, width).

        A multiple system (``secondaries`` given to the renderer, their poses in ``frame.secondaries``) is
        drawn by :meth:`_render_system`, which also sets :attr:`body_index`. The GL work runs on the
        renderer's own thread (:class:`_GLThread`).
        """
        return self._gl.call(self._render, frame, width, height, focal_px, cx, cy, model, albedo, roughness,
                             supersample)

    def _surface_uniforms(self, p, mvp, light, sun, pos, law: str, albedo: float, roughness: float) -> None:
        """The shading uniforms every surface program shares: matrices, Sun and camera, reflectance law."""
        p["mvp"].write(mvp.T.astype("f4").tobytes())
        p["light_mvp"].write(light.T.astype("f4").tobytes())
        p["sun_dir"].value = tuple(sun)
        p["cam_pos"].value = tuple(pos)
        p["albedo"].value = float(albedo)
        p["roughness"].value = float(roughness)
        p["model"].value = self.MODELS[law]
        p["shadow_map"].value = 0

    def _render(self, frame, width, height, focal_px, cx, cy, model, albedo, roughness, supersample):
        import moderngl

        from .lod import apparent_px

        if self.secondaries:
            return self._render_system(frame, width, height, focal_px, cx, cy, model, albedo, roughness, supersample)

        s = max(1, int(supersample))
        pos = np.asarray(frame.cam_pos_m, dtype=np.float64) / self.unit
        dist = float(np.linalg.norm(pos))
        near, far = max(1e-6, 0.999 * (dist - 1.0)), 1.001 * (dist + 1.0)
        mvp = _projection(width * s, height * s, focal_px * s, cx * s, cy * s, near, far) @ _look(frame.R_body_from_cam, pos)
        sun = np.asarray(frame.sun_dir, dtype=np.float64) / np.linalg.norm(frame.sun_dir)
        size, level, shadow_level = self.shadow_size, 0, 0
        if self.lod:
            d_px = apparent_px(1.0, dist, focal_px * s)
            level = self.chain.level_for(d_px, self.facet_px)
            shadow_level = self.chain.clamp(level + self.shadow_coarsen)
            size = int(min(self.shadow_size, max(256, 2 ** math.ceil(math.log2(max(2.0 * min(d_px, 1e6), 1.0))))))
        self.ctx.enable(moderngl.DEPTH_TEST)
        self._cull(shadow_level)
        shadow_tex, light = self._shadow(sun, shadow_level, size)
        vao, _, self.triangles = self._buffers(level)
        self.level = level
        self._cull(level)
        fbo = self._target(width * s, height * s)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        shadow_tex.use(location=0)
        p = vao.program
        self._surface_uniforms(p, mvp, light, sun, pos, model, albedo, roughness)
        # depth spans 4 radii (scene unit: the largest radius); one texel is 2 / size; the normal offset covers
        # the map's texels and the distance between the shadow mesh and the drawn one
        texel = 2.0 / size
        p["shadow_bias"].value = 0.5 * texel / 4.0
        p["shadow_offset"].value = self.shadow_texels * texel
        # the mesh gap is not scaled by the Sun's grazing: under a Sun near the normal a point of the drawn
        # (finer) surface below the coarse shadow mesh was shadowed by it, black specks across the lit disk
        p["shadow_gap"].value = self.shadow_mesh_gap * self._gap(level, shadow_level)
        vao.render(moderngl.TRIANGLES)
        if self.cull:
            self.ctx.disable(moderngl.CULL_FACE)
        raw = np.frombuffer(fbo.read(components=2, dtype="f4"), dtype=np.float32).reshape(height * s, width * s, 2)
        raw = raw[::-1]  # OpenGL rows start at the bottom
        if s > 1:
            raw = raw.reshape(height, s, width, s, 2).mean(axis=(1, 3))
        return np.ascontiguousarray(raw[..., 0], dtype=np.float32), np.ascontiguousarray(raw[..., 1], dtype=np.float32)

    def _render_system(self, frame: QuickLookFrame, width: int, height: int, focal_px: float, cx: float,
                       cy: float, model: str, albedo: float, roughness: float,
                       supersample: int) -> tuple[np.ndarray, np.ndarray]:
        """Every body of a multiple system, each with its own surface, and the shadows they cast on each
        other: one orthographic shadow map along the Sun fitted to the whole system (its texels are larger
        than the one-body map's by the system's size over the primary's), re-rendered every frame as the
        bodies move. Full meshes (no level of detail), direct light only, like the one-body frames."""
        import moderngl

        if len(frame.secondaries) != len(self.secondaries):
            raise ValueError(f"quick-look: {len(frame.secondaries)} secondary poses for {len(self.secondaries)} "
                             "secondaries")
        s = max(1, int(supersample))
        pos = np.asarray(frame.cam_pos_m, dtype=np.float64) / self.unit
        # each body: model matrix (its frame -> the primary's, scene units), radius [scene units]
        bodies = [(np.eye(4), 1.0, None)]
        for sec, (p_k, R_k) in zip(self.secondaries, frame.secondaries):
            M = np.eye(4)
            M[:3, :3] = np.asarray(R_k, dtype=np.float64)
            M[:3, 3] = np.asarray(p_k, dtype=np.float64) / self.unit
            bodies.append((M, sec["radius"] / self.unit, sec))
        reach = max(np.linalg.norm(M[:3, 3]) + r for M, r, _ in bodies)  # the system's radius about the primary
        dists = [np.linalg.norm(pos - M[:3, 3]) for M, _, _ in bodies]
        # the near plane at the nearest body's depth along the boresight (an off-axis body is nearer in depth
        # than in distance), the far plane beyond the farthest
        boresight = np.asarray(frame.R_body_from_cam, dtype=np.float64)[:, 2]
        depths = [float((M[:3, 3] - pos) @ boresight) for M, _, _ in bodies]
        near = max(1e-6, 0.999 * min(z - r for z, (_, r, _) in zip(depths, bodies)))
        far = 1.001 * max(d + r for d, (_, r, _) in zip(dists, bodies))
        mvp = _projection(width * s, height * s, focal_px * s, cx * s, cy * s, near, far) @ _look(frame.R_body_from_cam, pos)
        sun = np.asarray(frame.sun_dir, dtype=np.float64) / np.linalg.norm(frame.sun_dir)
        size = self.shadow_size
        light = _ortho_light(sun, reach)
        self.ctx.enable(moderngl.DEPTH_TEST)
        # the shadow map: every body's depth along the Sun
        if size not in self._shadow_tex:
            tex = self.ctx.depth_texture((size, size))
            tex.compare_func = "<="
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._shadow_tex[size] = (tex, self.ctx.framebuffer(depth_attachment=tex))
        tex, sfbo = self._shadow_tex[size]
        sfbo.use()
        sfbo.clear(depth=1.0)
        self.multi_depth["light_mvp"].write(light.T.astype("f4").tobytes())
        vaos = []
        for M, _, sec in bodies:
            if sec is None:
                v, f = self.chain.level(0)
                key = "primary"
                if key not in self._levels:
                    vbo = self.ctx.buffer((v / self.unit).astype("f4").tobytes())
                    ibo = self.ctx.buffer(np.asarray(f, dtype="u4").tobytes())
                    nbo = (self.ctx.buffer((self._winding * self.chain.normals(0)).astype("f4").tobytes())
                           if self.smooth else None)
                    self._levels[key] = {"vbo": vbo, "ibo": ibo, "nbo": nbo, "winding": self._winding,
                                         "smooth": self.smooth, "count": len(f)}
                sec = self._levels[key]
            if "vaos" not in sec:
                prog = self.multi_progs[bool(sec["smooth"])]
                content = [(sec["vbo"], "3f", "in_pos")] + ([(sec["nbo"], "3f", "in_normal")] if sec["smooth"] else [])
                sec["vaos"] = (self.ctx.vertex_array(prog, content, sec["ibo"]),
                               self.ctx.vertex_array(self.multi_depth, [(sec["vbo"], "3f", "in_pos")], sec["ibo"]))
            vaos.append((M, sec))
            self.multi_depth["model_m"].write(M.T.astype("f4").tobytes())
            sec["vaos"][1].render(moderngl.TRIANGLES)
        self.shadow_renders += 1
        fbo = self._fbo3(width * s, height * s)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        tex.use(location=0)
        texel = 2.0 * reach / size  # [scene units]
        surfaces = [(model, albedo, roughness)] + [(b["body"].model, b["body"].albedo, b["body"].roughness)
                                                   for b in self.secondaries]
        self.triangles = 0
        for number, ((M, sec), (law, alb, rough)) in enumerate(zip(vaos, surfaces), start=1):
            vao = sec["vaos"][0]
            p = vao.program
            self._surface_uniforms(p, mvp, light, sun, pos, law, alb, rough)
            p["model_m"].write(M.T.astype("f4").tobytes())
            p["body_id"].value = float(number)
            p["shadow_bias"].value = 0.5 * (2.0 / size) / 4.0  # depth spans 4 system radii: the same in depth units
            p["shadow_offset"].value = self.shadow_texels * texel
            cull = self.cull and sec["winding"] != 0
            if cull:
                self.ctx.front_face = "ccw" if sec["winding"] > 0 else "cw"
                self.ctx.enable(moderngl.CULL_FACE)
            vao.render(moderngl.TRIANGLES)
            if cull:
                self.ctx.disable(moderngl.CULL_FACE)
            self.triangles += sec["count"]
        if self.cull:
            self.ctx.front_face = "ccw" if self._winding > 0 else "cw"
        raw = np.frombuffer(fbo.read(components=3, dtype="f4"), dtype=np.float32).reshape(height * s, width * s, 3)
        raw = raw[::-1]
        if s > 1:
            raw = raw.reshape(height, s, width, s, 3).mean(axis=(1, 3))
        self.body_index = np.ascontiguousarray(raw[..., 2], dtype=np.float32)
        return np.ascontiguousarray(raw[..., 0], dtype=np.float32), np.ascontiguousarray(raw[..., 1], dtype=np.float32)

    def _fbo3(self, width: int, height: int):
        """A (radiance, alpha, body number) float target with depth, kept while the size stays."""
        if getattr(self, "_fbo_3", None) is None or self._fbo_3[0] != (width, height):
            colour = self.ctx.renderbuffer((width, height), components=3, dtype="f4")
            depth = self.ctx.depth_renderbuffer((width, height))
            self._fbo_3 = ((width, height), self.ctx.framebuffer(colour, depth))
        return self._fbo_3[1]

    def release(self) -> None:
        """Free the GL context and end its thread."""
        try:
            self._gl.call(self.ctx.release)
        finally:
            self._gl.stop()


class QuickLookService:
    """A renderer owned by one worker thread; requests are served latest-first.

    ``submit`` returns a Future; a request that has not started when a newer one arrives is
    cancelled (its future gets ``cancelled()``), so scrubbing a timeline never piles up work.
    """

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, **renderer_options):
        self._options = renderer_options
        self._pending: tuple[Future, tuple, dict] | None = None
        self._cond = threading.Condition()
        self._stop = False
        self._ready = Future()
        self._thread = threading.Thread(target=self._loop, args=(vertices_m, faces), daemon=True)
        self._thread.start()
        self._ready.result()  # raise here if the context cannot be made

    def _loop(self, vertices_m, faces) -> None:
        try:
            renderer = QuickLookRenderer(vertices_m, faces, **self._options)
        except Exception as exc:  # reported to the constructor
            self._ready.set_exception(exc)
            return
        self._ready.set_result(True)
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    renderer.release()
                    return
                future, args, kwargs = self._pending
                self._pending = None
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(renderer.render(*args, **kwargs))
                except Exception as exc:
                    future.set_exception(exc)

    def submit(self, *args, **kwargs) -> Future:
        """Queue a render (arguments of :meth:`QuickLookRenderer.render`), replacing a waiting one."""
        future: Future = Future()
        with self._cond:
            if self._pending is not None:
                self._pending[0].cancel()
            self._pending = (future, args, kwargs)
            self._cond.notify()
        return future

    def close(self) -> None:
        """Stop the worker thread and free the context."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(timeout=10)
