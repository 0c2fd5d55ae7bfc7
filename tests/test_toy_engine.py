"""A render engine added from one file (this one): registered here, accepted by the schema, run by the stage.

The toy engine is a real, if limited, renderer: it splats the projected area of every front-facing facet
of the truth mesh, times its Lambert radiance per unit irradiance (rho / pi) cos(i), into the pixel of
the facet's centroid. For a convex body that is the exact integrated flux (no facet hides another);
it has no shadows and no sub-pixel placement. The test holds it to the disk-integrated radiometry of a
Lambert sphere (tests/render_helpers.py lambert_sphere_electrons: Phi A_ap rho (R/D)^2 (2 / 3 pi) [sin a +
(pi - a) cos a]), within 1 %: the facet tessellation under-states the sphere's area by well under that.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.project import ProjectError, load_project
from pipeline.render.engines import ENGINES, RenderEngine
from pipeline.render.images import write_exr
from pipeline.stages import default_graph
from pipeline.stage import compute_key

from conftest import registered
from render_helpers import assert_lambert_sphere_flux


class SplatEngine(RenderEngine):
    """Projected-area splatting of front-facing facets (convex bodies; Lambert only)."""

    name = "toy_splat"
    version = 1
    libraries = ("numpy",)

    def note(self, model) -> str:
        return "toy splat engine: convex bodies only, no shadows"

    def render(self, setup, frames, out, token, on_frame, on_fail) -> None:
        v, f = setup.vertices, setup.faces
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        normal = np.cross(b - a, c - a)
        area = 0.5 * np.linalg.norm(normal, axis=1)
        normal /= np.maximum(2.0 * area[:, None], 1e-300)
        centre = (a + b + c) / 3.0
        for spec in frames:
            token.check()
            start = time.perf_counter()
            cam_pos, R_body_from_cam = np.array(spec["cam_pos_m"]), np.array(spec["R_body_from_cam"])
            to_cam = cam_pos - centre
            dist = np.linalg.norm(to_cam, axis=1)
            cos_e = np.einsum("ij,ij->i", normal, to_cam) / dist
            cos_i = normal @ np.array(spec["sun_dir"])
            front = cos_e > 0
            p = (centre[front] - cam_pos) @ R_body_from_cam  # camera frame (R_body_from_cam.T applied)
            u = setup.width / 2 + setup.focal_px * p[:, 0] / p[:, 2]
            w = setup.height / 2 + setup.focal_px * p[:, 1] / p[:, 2]
            # projected solid angle of a facet in pixels: area cos(e) / d^2 * f^2
            pixels = area[front] * cos_e[front] / dist[front] ** 2 * setup.focal_px ** 2
            radiance = setup.albedo / math.pi * np.clip(cos_i[front], 0.0, None)
            ix, iy = np.floor(u).astype(int), np.floor(w).astype(int)
            inside = (ix >= 0) & (ix < setup.width) & (iy >= 0) & (iy < setup.height)
            flux = np.zeros((setup.height, setup.width))
            cover = np.zeros((setup.height, setup.width))
            np.add.at(flux, (iy[inside], ix[inside]), (pixels * radiance)[inside])
            np.add.at(cover, (iy[inside], ix[inside]), pixels[inside])
            rgba = np.dstack([flux, flux, flux, np.clip(cover, 0.0, 1.0)]).astype(np.float32)
            write_exr(out[spec["id"]], {"ViewLayer.Combined": rgba})
            on_frame(spec["id"], {"seconds": time.perf_counter() - start, "crop": None, "samples": 0, "zoom": None,
                                  "body_centre_px": None, "engine": self.name})


@pytest.fixture
def toy_engine():
    with registered(ENGINES, SplatEngine) as backend:
        yield backend


SPHERE = {"body.axis_ratios": [1.0, 1.0], "body.relief": 0.0, "body.craters": 0, "body.boulders": 0,
          "body.reflectance": "lambert", "body.albedo_convention": "lambert", "body.albedo": 1.0,
          "body.albedo_variation": 0.0, "stars.enabled": False, "sensor.read_noise": "0 e-",
          "sampling.frames": 3, "sampling.duration": "30 s", "encounter.distance": "150 km",
          "encounter.speed": "10 km/s", "render.engine": "toy_splat", "render.noise_check": False}


def test_toy_engine_from_one_file_renders_the_lambert_sphere_flux(toy_engine, quick_copy, tmp_path):
    project = load_project(quick_copy).with_changes(SPHERE)
    project.save(quick_copy)
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", stages=["compose"])
    assert outcome.status == "ok", outcome.runs[0].error
    m = load_project(quick_copy).model
    assert_lambert_sphere_flux(tmp_path / "o", m, 3, 390.0)
    render = {r.name: r for r in outcome.runs[0].records}["render"]
    assert render.entry.result["engine"] == "toy_splat" and render.entry.result["note"] == toy_engine.note(m)
    assert render.entry.result["noise_check"] is None


def test_the_engine_and_its_version_enter_the_render_key(toy_engine, quick_copy, monkeypatch):
    graph = default_graph()
    project = load_project(quick_copy).with_changes(SPHERE)
    scene_key = compute_key(graph.stages["scene"], project, {})
    key = compute_key(graph.stages["render"], project, {"scene": scene_key})
    assert key != compute_key(graph.stages["render"], project.with_changes({"render.engine": "cycles"}),
                              {"scene": scene_key})
    monkeypatch.setattr(SplatEngine, "version", 2)
    assert compute_key(graph.stages["render"], project, {"scene": scene_key}) != key


def test_an_unregistered_engine_is_refused_with_the_known_names(quick_copy):
    project = load_project(quick_copy)
    with pytest.raises(ProjectError, match=r"render\.engine.*unknown render engine 'toy_splat'.*cycles, quicklook"):
        project.with_changes({"render.engine": "toy_splat"})
