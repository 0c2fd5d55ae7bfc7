"""samples = "auto" and the limiting magnitude follow the exposure actually used (auto exposure), and the
compose stage reports the render-noise/shot-noise ratio achieved with it."""

from __future__ import annotations

import math

import pytest

from pipeline.batch import run_batch
from pipeline.project import load_project
from pipeline.render.job import (AUTO_EXPOSURE_FILL, RENDER_NOISE_1SPP, auto_samples, expected_peak_electrons,
                                 planned_exposure, render_noise_ratio)
from pipeline.render.photometry import limiting_magnitude
from pipeline.stage import compute_key
from pipeline.stages import default_graph

from conftest import registered
from test_toy_engine import SPHERE, SplatEngine

AU = 1.495978707e11


def _model(quick_copy, **changes):
    return load_project(quick_copy).with_changes({"render.samples": "auto", **changes}).model


def test_auto_exposure_plans_the_samples_for_the_brightest_pixel_at_the_fill_level(quick_copy):
    fixed = _model(quick_copy)
    auto = _model(quick_copy, **{"sensor.exposure_mode": "auto"})
    n_fixed, _ = auto_samples(fixed, AU)
    n_auto, why = auto_samples(auto, AU)
    e_fill = AUTO_EXPOSURE_FILL * auto.sensor.full_well
    assert n_auto == math.ceil(RENDER_NOISE_1SPP**2 * e_fill / auto.render.noise_fraction**2)
    assert render_noise_ratio(n_auto, e_fill) <= auto.render.noise_fraction  # met at the brightest pixel
    assert render_noise_ratio(n_auto - 1, e_fill) > auto.render.noise_fraction  # and the smallest such N
    assert n_auto != n_fixed and "auto exposure" in why and f"{e_fill:.0f} e-" in why
    # the fixed-exposure count is unchanged: I/F = p at the nominal exposure
    e_p = expected_peak_electrons(fixed, AU)
    assert n_fixed == max(1, math.ceil(RENDER_NOISE_1SPP**2 * e_p / fixed.render.noise_fraction**2))


def test_planned_exposure_puts_the_fill_level_into_a_pixel_of_i_over_f_p(quick_copy):
    auto = _model(quick_copy, **{"sensor.exposure_mode": "auto"})
    t = planned_exposure(auto, 1.2 * AU)
    assert expected_peak_electrons(auto, 1.2 * AU, t) == pytest.approx(AUTO_EXPOSURE_FILL * auto.sensor.full_well)
    assert planned_exposure(_model(quick_copy), 1.2 * AU) == _model(quick_copy).sampling.exposure


def test_keys_follow_the_auto_exposure_basis_and_fixed_keys_stay(quick_copy):
    """Under auto exposure the full well changes the samples (render key) and the star limit (scene key);
    under a fixed exposure neither key moves, so existing caches stay valid."""
    graph = default_graph()
    base = load_project(quick_copy).with_changes({"render.samples": "auto"})

    def keys(project):
        scene = compute_key(graph.stages["scene"], project, {})
        return scene, compute_key(graph.stages["render"], project, {"scene": scene})

    auto = base.with_changes({"sensor.exposure_mode": "auto"})
    assert keys(auto) != keys(auto.with_changes({"sensor.full_well": "40 ke-"}))
    scene_a, render_a = keys(base)
    scene_b, render_b = keys(base.with_changes({"sensor.full_well": "40 ke-"}))
    assert scene_a == scene_b and render_a == render_b


class _SampledSplat(SplatEngine):
    """The toy engine reporting the samples the setup asked for (it renders noise-free)."""

    name = "toy_sampled"

    def render(self, setup, frames, out, token, on_frame, on_fail) -> None:
        super().render(setup, frames, out, token, lambda item, facts: on_frame(item, {**facts, "samples": setup.samples}),
                       on_fail)


@pytest.fixture
def sampled_engine():
    from pipeline.render.engines import ENGINES

    with registered(ENGINES, _SampledSplat) as backend:
        yield backend


def test_compose_reports_the_ratio_and_limit_at_the_exposure_used(sampled_engine, quick_copy, tmp_path):
    """A Lambert sphere (I/F <= p) under auto exposure: the brightest pixel gets 0.8 full well, the
    samples were planned for it, so the achieved ratio there equals the plan and meets the target."""
    project = load_project(quick_copy).with_changes({**SPHERE, "render.engine": "toy_sampled", "render.samples": "auto",
                                                    "sensor.exposure_mode": "auto", "stars.enabled": True})
    project.save(quick_copy)
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", stages=["compose"])
    assert outcome.status == "ok", outcome.runs[0].error
    records = {r.name: r for r in outcome.runs[0].records}
    m = load_project(quick_copy).model
    samples = records["render"].entry.result["samples"]
    c = records["compose"].entry.result
    assert abs(math.log(c["exposure_s_min"] / m.sampling.exposure)) > 0.1  # auto exposure: not the nominal one
    planned = render_noise_ratio(samples, AUTO_EXPOSURE_FILL * m.sensor.full_well)
    assert c["render_noise_ratio_peak_max"] == pytest.approx(planned, rel=1e-6)
    assert c["render_noise_ratio_peak_max"] <= m.render.noise_fraction and c["render_noise_target"] == m.render.noise_fraction
    assert c["render_noise_ratio_max"] <= c["render_noise_ratio_peak_max"] * 1.05  # Lambert: brightest ~ I/F = p
    assert c["limiting_magnitude_v_max"] == pytest.approx(
        limiting_magnitude(m.instrument, c["exposure_s_max"], diffraction_factor=m.sensor.psf_diffraction_factor))
    # the scene selected stars down to the limit of the longest exposure auto can choose: not brighter
    scene = records["scene"].entry.result
    assert scene["limiting_magnitude_v"] >= c["limiting_magnitude_v_max"] - 1e-9
    html = "".join(h for _, h in default_graph().stages["compose"].report(_ctx(project, records), records["compose"].entry))
    assert "render noise / shot noise" in html and "met" in html


def _ctx(project, records):
    from pipeline.cache import Cache
    from pipeline.jobs import CancelToken, Progress
    from pipeline.stage import StageContext

    entry = records["compose"].entry
    return StageContext(project, Cache(entry.path.parents[2]), entry.key,
                        {"scene": records["scene"].entry, "render": records["render"].entry}, Progress(), CancelToken())
