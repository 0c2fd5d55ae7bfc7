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

moderngl is imported only when a renderer is created. The EGL context stays current on the thread that
made it (and would block Qt's GLX context there), so :class:`QuickLookService` owns it in one worker
thread and serves requests latest-first: a new request replaces any that has not started.
"""

from __future__ import annotations

import math
import threading
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

_VERTEX = """
#version 330
uniform mat4 mvp;
uniform mat4 light_mvp;
in vec3 in_pos;
out vec3 v_pos;
out vec4 v_light;
void main() {
    v_pos = in_pos;
    v_light = light_mvp * vec4(in_pos, 1.0);
    gl_Position = mvp * vec4(in_pos, 1.0);
}
"""

_FRAGMENT = """
#version 330
uniform vec3 sun_dir;
uniform vec3 cam_pos;
uniform float albedo;
uniform float roughness;
uniform int model;  // 0 Lambert, 1 Lommel-Seeliger, 2 Oren-Nayar
uniform sampler2D shadow_map;
uniform float shadow_bias;
in vec3 v_pos;
in vec4 v_light;
out vec4 f_colour;
const float PI = 3.14159265358979;
void main() {
    // flat facet normal from screen-space derivatives (indexed mesh, no per-face vertex copies);
    // a visible facet of a closed mesh faces the camera
    vec3 view = normalize(cam_pos - v_pos);
    vec3 n = normalize(cross(dFdx(v_pos), dFdy(v_pos)));
    if (dot(n, view) < 0.0) n = -n;
    float mu0 = dot(n, sun_dir);
    float mu = max(dot(n, view), 0.0);
    float radiance = 0.0;
    if (mu0 > 0.0) {
        vec3 lp = v_light.xyz / v_light.w * 0.5 + 0.5;
        float lit = (texture(shadow_map, lp.xy).r + shadow_bias >= lp.z) ? 1.0 : 0.0;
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
    f_colour = vec4(radiance, 0.0, 0.0, 1.0);
}
"""

_DEPTH_VERTEX = """
#version 330
uniform mat4 light_mvp;
in vec3 in_pos;
void main() { gl_Position = light_mvp * vec4(in_pos, 1.0); }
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


def decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation (Rossignac & Borrel 1993) to about ``target_faces`` triangles.

    Vertices are merged per cubic cell (cell size from the mean edge length and the reduction wanted);
    collapsed and duplicate faces are dropped. Good enough for previews, where facets below a pixel are
    invisible anyway.
    """
    vertices, faces = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    if len(faces) <= target_faces:
        return vertices, faces
    edges = np.linalg.norm(vertices[faces[:, 0]] - vertices[faces[:, 1]], axis=1)
    cell = float(edges.mean()) * math.sqrt(len(faces) / max(target_faces, 1))
    keys = np.floor(vertices / cell).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    merged = np.zeros((counts.size, 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    new = inverse[faces]
    keep = (new[:, 0] != new[:, 1]) & (new[:, 1] != new[:, 2]) & (new[:, 0] != new[:, 2])
    new = new[keep]
    _, first = np.unique(np.sort(new, axis=1), axis=0, return_index=True)
    return merged, new[np.sort(first)]


class QuickLookRenderer:
    """An offscreen renderer bound to the thread that creates it.

    ``max_triangles`` sets a level of detail: a heavier mesh is decimated for the preview and
    :attr:`lod_note` says so.
    """

    MODELS = {"lambert": 0, "lommel_seeliger": 1, "oren_nayar": 2}

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, shadow_size: int = 2048,
                 max_triangles: int | None = None):
        import moderngl

        self.lod_note = ""
        if max_triangles is not None and len(faces) > max_triangles:
            original = len(faces)
            vertices_m, faces = decimate(vertices_m, faces, max_triangles)
            self.lod_note = f"preview uses a decimated copy: {len(faces)} of {original} triangles"
        self.ctx = moderngl.create_standalone_context(backend="egl")
        verts = np.asarray(vertices_m, dtype=np.float64)
        self.unit = float(np.linalg.norm(verts, axis=1).max())  # scene unit: the body's largest radius
        self.triangles = len(faces)
        self.vbo = self.ctx.buffer((verts / self.unit).astype("f4").tobytes())  # scaled in float64 first
        self.ibo = self.ctx.buffer(np.asarray(faces, dtype="u4").tobytes())
        self.prog = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self.depth_prog = self.ctx.program(vertex_shader=_DEPTH_VERTEX, fragment_shader=_DEPTH_FRAGMENT)
        self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f", "in_pos")], self.ibo)
        self.depth_vao = self.ctx.vertex_array(self.depth_prog, [(self.vbo, "3f", "in_pos")], self.ibo)
        self.shadow_tex = self.ctx.depth_texture((shadow_size, shadow_size))
        self.shadow_tex.compare_func = ""
        self.shadow_fbo = self.ctx.framebuffer(depth_attachment=self.shadow_tex)
        self.shadow_size = shadow_size
        self._fbo = None

    def _target(self, width: int, height: int):
        if self._fbo is None or self._fbo[0] != (width, height):
            colour = self.ctx.renderbuffer((width, height), components=4, dtype="f4")
            depth = self.ctx.depth_renderbuffer((width, height))
            self._fbo = ((width, height), self.ctx.framebuffer(colour, depth))
        return self._fbo[1]

    def render(self, frame: QuickLookFrame, width: int, height: int, focal_px: float, cx: float, cy: float,
               model: str = "lambert", albedo: float = 1.0, roughness: float = 0.5,
               supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Radiance per unit solar irradiance [sr^-1] and alpha, float32 (height, width)."""
        import moderngl

        s = max(1, int(supersample))
        pos = np.asarray(frame.cam_pos_m, dtype=np.float64) / self.unit
        dist = float(np.linalg.norm(pos))
        near, far = max(1e-6, 0.999 * (dist - 1.0)), 1.001 * (dist + 1.0)
        mvp = _projection(width * s, height * s, focal_px * s, cx * s, cy * s, near, far) @ _look(frame.R_body_from_cam, pos)
        sun = np.asarray(frame.sun_dir, dtype=np.float64) / np.linalg.norm(frame.sun_dir)
        light = _ortho_light(sun, 1.0)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.shadow_fbo.use()
        self.shadow_fbo.clear(depth=1.0)
        self.depth_prog["light_mvp"].write(light.T.astype("f4").tobytes())
        self.depth_vao.render(moderngl.TRIANGLES)
        fbo = self._target(width * s, height * s)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.shadow_tex.use(location=0)
        p = self.prog
        p["mvp"].write(mvp.T.astype("f4").tobytes())
        p["light_mvp"].write(light.T.astype("f4").tobytes())
        p["sun_dir"].value = tuple(sun)
        p["cam_pos"].value = tuple(pos)
        p["albedo"].value = float(albedo)
        p["roughness"].value = float(roughness)
        p["model"].value = self.MODELS[model]
        p["shadow_map"].value = 0
        p["shadow_bias"].value = 2.0 / self.shadow_size
        self.vao.render(moderngl.TRIANGLES)
        raw = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(height * s, width * s, 4)
        raw = raw[::-1]  # OpenGL rows start at the bottom
        small = raw.reshape(height, s, width, s, 4).mean(axis=(1, 3))
        return small[..., 0].astype(np.float32), small[..., 3].astype(np.float32)

    def release(self) -> None:
        """Free the GL context."""
        self.ctx.release()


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
