"""The coma in the compose stage: off costs nothing (same keys, byte-identical products); on, it adds its
radiance in the frames' units before the sensor and dims the nucleus by exp(-τ)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.project import load_project
from pipeline.render.images import read_exr_layer

SMALL = {"sampling.frames": 2, "sampling.duration": "4 s", "stars.enabled": False, "sensor.psf": "none",
         "sensor.read_noise": "0 e-", "render.samples": 4, "instrument.width": 160, "instrument.height": 128,
         "body.max_faces": 20000, "reconstruction.enabled": False, "evaluation.enabled": False}
COMA = {"coma.enabled": True, "coma.afrho": "5 m",
        "coma.jets": [{"latitude": "20 deg", "longitude": "40 deg", "opening_angle": "40 deg", "strength": 0.5}]}


def _keys(out: Path) -> dict:
    return {s["name"]: s["key"] for s in json.loads((out / "manifest.json").read_text())["stages"]}


def _run(path: Path, cache: Path, out: Path) -> Path:
    outcome = run_batch(path, cache_dir=cache, out_dir=out, stages=["compose"])
    assert outcome.status == "ok", outcome.runs[0].error
    return out


def _compose_files(out: Path) -> dict[str, bytes]:
    root = out / "stages" / "compose"
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_coma_off_keeps_keys_and_products_and_on_adds_the_coma(quick_copy, tmp_path):
    load_project(quick_copy).with_changes(SMALL).save(quick_copy)
    plain = _run(quick_copy, tmp_path / "c1", tmp_path / "plain")
    written_off = quick_copy.with_name("off.sispo")
    written_off.write_text(quick_copy.read_text() + '\n[coma]\nenabled = false\nafrho = "3 m"\n')
    off = _run(written_off, tmp_path / "c2", tmp_path / "off")  # a separate cache: recomputed, not reused
    assert _keys(plain) == _keys(off)
    files = _compose_files(plain)
    assert any(n.endswith("science.png") for n in files) and files == _compose_files(off)

    project = load_project(quick_copy).with_changes(COMA)
    on_path = quick_copy.with_name("on.sispo")
    project.save(on_path)
    on = _run(on_path, tmp_path / "c1", tmp_path / "on")
    keys_on, keys_plain = _keys(on), _keys(plain)
    assert keys_on["compose"] != keys_plain["compose"]
    assert {k: v for k, v in keys_on.items() if k != "compose"} == {k: v for k, v in keys_plain.items() if k != "compose"}

    # the expected electrons are (nucleus x exp(-tau) + coma) x the compose stage's radiometric factor
    from pipeline.cache import Cache
    from pipeline.render.coma import apply_coma, coma_frame, nucleus_depth
    from pipeline.render.images import full_frame
    from pipeline.render.photometry import pixel_reference_flux
    from pipeline.scene.shapes import read_ply

    m = load_project(on_path).model
    arrays = dict(np.load(on / "stages" / "scene" / "frames.npz"))
    mesh = read_ply(on / "stages" / "scene" / "truth.ply")
    summary = json.loads((on / "summary.json").read_text())["stages"]
    assert summary["compose"]["coma_cost_s_per_frame"] > 0
    report = (on / "report.html").read_text()
    assert "dust coma" in report and "s per frame" in report  # what was added and its cost per frame
    r_h = float(np.linalg.norm(np.load(on / "stages" / "scene" / "frames.npz")["body_r_m"][0])) / 149_597_870_700.0
    assert summary["compose"]["coma_rh_au_min"] == pytest.approx(r_h, rel=1e-3)
    render = Cache(tmp_path / "c1").get(keys_on["render"])
    for k in range(2):
        item = f"f{k:04d}"
        e_on = read_exr_layer(on / "stages" / "compose" / "items" / item / "expected_e.exr", "Y").astype(np.float64)
        e_off = read_exr_layer(plain / "stages" / "compose" / "items" / item / "expected_e.exr", "Y").astype(np.float64)
        rate = math.pi * pixel_reference_flux(float(np.linalg.norm(arrays["body_r_m"][k])), m.instrument) \
            * m.instrument.quantum_efficiency * m.sampling.exposure
        facts = render.item(item).result
        radiance, alpha = full_frame(render.item(item).file("frame.exr"), facts, 160, 128)
        np.testing.assert_allclose(e_off, radiance * rate, rtol=1e-6)  # off: the rendered radiance itself
        frame, coma_facts = apply_coma(radiance, alpha, m, arrays, k, mesh, facts.get("crop"))
        np.testing.assert_allclose(e_on, frame * rate, rtol=1e-5)
        sky, body = alpha == 0, alpha == 1
        assert sky.any() and body.any() and (e_on[sky] > 0).all()
        # the frame is nucleus x exp(-tau) + coma, with 0 < tau << 1 on the nucleus and no dimming elsewhere
        f_px = m.instrument.focal_length / m.instrument.pixel_pitch
        pos, R = arrays["cam_pos_body_m"][k], arrays["R_cam_from_body"][k]
        depth = nucleus_depth(mesh[0], mesh[1], pos, R, f_px, 160, 128, facts.get("crop"))
        out = coma_frame(m.coma, pos, R, arrays["sun_dir_body"][k], m.body.diameter / 2, f_px, 160, 128,
                         depth=depth, alpha=alpha)
        np.testing.assert_allclose(frame, radiance * out["transmission"] + out["radiance"], rtol=1e-12)
        t_body = out["transmission"][body & np.isfinite(depth)]
        assert t_body.size and (t_body < 1.0).all() and (t_body > 0.9).all()
        assert (out["transmission"][sky & ~np.isfinite(depth)] == 1.0).all()
        assert 0 < coma_facts["coma_tau_max"] < 0.1


CHANGED = {"afrho": "2 m", "dust_albedo": 0.08, "phase_function": "henyey_greenstein", "hg_g": 0.3,
           "jets": [{"latitude": "10 deg", "longitude": "20 deg", "opening_angle": "25 deg", "strength": 0.4}],
           "jet_method": "march", "jet_samples": 64}


def test_every_coma_field_enters_the_compose_key_when_on(quick_copy):
    from pipeline.project.schema import Coma, Jet
    from pipeline.stage import compute_key
    from pipeline.stages import default_graph

    def keys(project):
        graph, out = default_graph(), {}
        for name in ("scene", "render", "compose"):
            stage = graph.stages[name]
            out[name] = compute_key(stage, project, {d: out[d] for d in stage.depends_on})
        return out

    assert sorted(CHANGED) == sorted(n for n in Coma.model_fields if n != "enabled")
    plain = load_project(quick_copy)
    assert keys(plain.with_changes({"coma.enabled": False, "coma.afrho": "3 m"})) == keys(plain)
    on = plain.with_changes({"coma.enabled": True, "coma.jets": [{"latitude": "0 deg"}]})
    base = keys(on)
    assert base["compose"] != keys(plain)["compose"] and base["render"] == keys(plain)["render"]
    for name, value in CHANGED.items():
        assert keys(on.with_changes({f"coma.{name}": value}))["compose"] != base["compose"], name
    for name, value in {"latitude": "5 deg", "longitude": "5 deg", "opening_angle": "10 deg", "strength": 2.0}.items():
        assert name in Jet.model_fields
        jets = [{"latitude": "0 deg", name: value}] if name != "latitude" else [{name: value}]
        assert keys(on.with_changes({"coma.jets": jets}))["compose"] != base["compose"], name
