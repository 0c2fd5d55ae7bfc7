"""Quick-look level of detail (pipeline/render/lod.py), shadow-map caching and the quick-look engine's summary.

The speed these buy and the error they cost against converged Cycles frames are measured by
benchmarks/bench_quicklook.py (docs/render.md); here: the level is chosen from the apparent size by the
stated rule, decimations are built once per mesh, a cached shadow map is re-rendered exactly when the Sun
(in the body frame, i.e. also the body's orientation), its mesh or its size changes and never gives a
stale image, back-face culling leaves the image unchanged, and the summary of a quick-look run states no
Cycles samples and the device it did use.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.render.lod import LodChain, apparent_px, faces_for, lod_chain, mesh_hash
from pipeline.render.quicklook import QuickLookFrame, QuickLookRenderer
from pipeline.scene.shapes import procedural_shape

from render_helpers import camera_looking_along_y, sun_at_phase

FOCAL_PX = 1e4


@pytest.fixture(scope="module")
def body():
    shape = procedural_shape(1000.0, (0.9, 0.8), seed=5, subdivisions=6, relief=0.05, craters=40, boulders=0)
    return np.asarray(shape.vertices), np.asarray(shape.faces)


def _frame(distance_m, phase_deg, sun=None):
    pos, R = camera_looking_along_y(distance_m)
    return QuickLookFrame(np.array(pos), np.array(R), np.array(sun if sun is not None else sun_at_phase(phase_deg)))


def test_faces_for_follows_the_stated_rule():
    # a 100 px disc: 2 pi D^2 / (sqrt(3) e^2) faces, half of them visible, each of edge e px
    assert faces_for(100, 2.0) == math.ceil(2 * math.pi * 100**2 / (math.sqrt(3) * 4))
    assert faces_for(200, 2.0) == pytest.approx(4 * faces_for(100, 2.0), rel=1e-3)  # ~ D^2
    assert faces_for(100, 1.0) == pytest.approx(4 * faces_for(100, 2.0), rel=1e-3)  # ~ 1 / e^2
    # a sphere of radius 1 km at 100 km through a 1e4 px focal length spans 200 px (to 1e-4)
    assert apparent_px(1000.0, 1e5, FOCAL_PX) == pytest.approx(200.0, rel=1e-4)
    assert apparent_px(1000.0, 900.0, FOCAL_PX) == math.inf  # inside the bounding sphere


def test_level_chosen_from_the_apparent_size(body):
    v, f = body
    chain = LodChain(v, f)
    levels = [chain.level_for(d, 2.0) for d in (400, 150, 60, 20, 5)]
    assert faces_for(400, 2.0) > len(f) and levels[0] == 0  # the full mesh is not even fine enough there
    assert levels == sorted(levels) and levels[-1] > levels[1] > 0  # smaller on screen: coarser
    for d in (150, 60, 20):
        k = chain.level_for(d, 2.0)
        need = faces_for(d, 2.0)
        assert len(chain.level(k)[1]) >= need  # never coarser than the rule asks
        if k + 1 < chain.built_levels():
            assert len(chain.level(k + 1)[1]) < need  # ... and the coarsest such level
    assert min(len(chain.level(k)[1]) for k in range(chain.built_levels())) >= chain.min_faces


def test_decimation_cached_by_mesh_hash(body):
    v, f = body
    first = lod_chain(v, f)
    first.clamp(3)
    built = first.decimations
    again = lod_chain(v.copy(), f.copy())  # same content, other arrays
    assert again is first and again.clamp(3) == 3 and again.decimations == built
    moved = v.copy()
    moved[0] += 1e-3
    assert mesh_hash(moved, f) != mesh_hash(v, f) and lod_chain(moved, f) is not first


def test_renderer_uses_fewer_triangles_far_away_and_agrees_with_the_full_mesh(body):
    v, f = body
    full = QuickLookRenderer(v, f)
    lod = QuickLookRenderer(v, f, lod=True, facet_px=2.0)
    near, far = _frame(2.5e5, 40), _frame(1.5e6, 40)  # ~80 px and ~13 px across
    for frame in (near, far):
        ref, ref_a = full.render(frame, 128, 128, FOCAL_PX, 64, 64, "lommel_seeliger", 1.0, supersample=1)
        rad, alpha = lod.render(frame, 128, 128, FOCAL_PX, 64, 64, "lommel_seeliger", 1.0, supersample=1)
        covered = (ref_a > 0.999) & (alpha > 0.999) & (ref > 0.05 * ref.max())
        assert ((ref_a > 0.5) == (alpha > 0.5)).mean() > 0.998
        assert np.abs(rad[covered] - ref[covered]).mean() / ref[covered].mean() < 0.03
        if frame is far:
            assert lod.level > 0 and lod.triangles < len(f) / 4
    full.release()
    lod.release()


def test_shadow_map_rerendered_exactly_when_sun_or_orientation_changes(body):
    v, f = body
    r = QuickLookRenderer(v, f)
    args = (96, 96, FOCAL_PX, 48, 48, "lambert", 1.0)
    first = r.render(_frame(3e5, 80), *args)
    assert r.shadow_renders == 1
    r.render(_frame(3.2e5, 80), *args)  # only the camera moved: same map
    assert r.shadow_renders == 1
    moved_sun = r.render(_frame(3e5, 81), *args)
    assert r.shadow_renders == 2
    # the body turned by 1 deg about its z axis: the Sun moved in the body frame, the map must follow
    c, s = math.cos(math.radians(1)), math.sin(math.radians(1))
    turned = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ np.array(sun_at_phase(80))
    after_turn = r.render(_frame(3e5, 0, sun=turned), *args)
    assert r.shadow_renders == 3
    back = r.render(_frame(3e5, 80), *args)
    assert r.shadow_renders == 4 and np.array_equal(back[0], first[0])
    # never stale: each image equals a fresh renderer's
    for frame, image in ((_frame(3e5, 81), moved_sun), (_frame(3e5, 0, sun=turned), after_turn)):
        fresh = QuickLookRenderer(v, f)
        assert np.array_equal(fresh.render(frame, *args)[0], image[0])
        fresh.release()
    assert not np.array_equal(moved_sun[0], first[0])
    r.release()


def test_lod_level_change_rerenders_the_shadow_from_the_new_mesh(body):
    v, f = body
    r = QuickLookRenderer(v, f, lod=True, facet_px=1.0)
    args = (192, 192, FOCAL_PX, 96, 96, "lambert", 1.0)
    r.render(_frame(1.2e5, 60), *args)  # ~170 px: the full mesh, the shadow from a level 2 coarser
    near_shadow = r.shadow_triangles
    r.render(_frame(1.5e6, 60), *args)  # same Sun, far away: coarser level, coarser shadow mesh
    assert r.shadow_renders == 2 and r.shadow_triangles < near_shadow
    r.release()


def test_back_face_culling_changes_nothing_and_needs_a_closed_consistent_mesh(body):
    v, f = body
    assert LodChain(v, f).orientation() == 1
    assert LodChain(v, f[:, ::-1]).orientation() == -1
    assert LodChain(v, f[1:]).orientation() == 0  # a hole
    frame = _frame(2.5e5, 70)
    images = []
    for faces, cull in ((f, True), (f, False), (f[:, ::-1], True)):
        r = QuickLookRenderer(v, faces, cull=cull)
        assert r.cull == cull
        images.append(r.render(frame, 96, 96, FOCAL_PX, 48, 48, "lambert", 1.0))
        r.release()
    assert np.array_equal(images[0][1], images[1][1]) and np.allclose(images[0][0], images[1][0], atol=1e-6)
    assert np.allclose(images[0][0], images[2][0], atol=1e-5)  # clockwise winding: the other face culled
    opened = QuickLookRenderer(v, f[1:])
    assert not opened.cull and not opened.smooth
    opened.release()


def test_quicklook_run_summary_reports_no_samples_and_its_own_device(quick_copy, tmp_path):
    from pipeline.batch import run_batch
    from pipeline.project import load_project

    project = load_project(quick_copy).with_changes({"render.engine": "quicklook", "sampling.frames": 2,
                                                     "body.max_faces": 20000, "stars.enabled": False})
    project.save(quick_copy)
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", stages=["render"])
    assert outcome.status == "ok", outcome.runs[0].error
    record = {r.name: r for r in outcome.runs[0].records}["render"]
    result = record.entry.result
    assert result["samples"] is None and result["samples_why"].startswith("none: OpenGL rasteriser")
    assert result["device"].startswith("OpenGL: ") and "CPU" != result["device"]
    item = record.entry.item("f0000").result
    assert item["samples"] is None and item["device"] == result["device"]
    from types import SimpleNamespace

    from pipeline.stages.render import RenderStage

    (title, html), = RenderStage().report(SimpleNamespace(model=load_project(quick_copy).model), record.entry)
    assert "samples per pixel" not in html and "none: OpenGL rasteriser" in html and result["device"] in html
