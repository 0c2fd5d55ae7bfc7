"""The compose stage with ``[optics]``: off means the same keys and byte-identical products; on, each frame
carries the distorted, vignetted, blurred and glared image and its measured cost."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.project import ProjectError, load_project
from pipeline.render.images import read_exr_layer
from pipeline.stage import compute_key
from pipeline.stages import default_graph

SMALL = {"sampling.frames": 2, "sampling.duration": "4 s", "render.engine": "quicklook", "render.noise_check": False}
OFF_BUT_WRITTEN = {"optics.enabled": False, "optics.k1": -0.3, "optics.vignetting": "cos4",
                   "optics.psf_edge_sigma": "2 px", "optics.glare": True}
ON = {"optics.enabled": True, "optics.k1": -10.0, "optics.p1": 1e-3, "optics.vignetting": "cos4",
      "optics.psf_centre_sigma": "0.5 px", "optics.psf_edge_sigma": "2 px", "optics.glare": True,
      "optics.glare_exclusion_angle": "180 deg", "optics.glare_pst": 1e-4}


def keys(project) -> dict:
    graph, out = default_graph(), {}
    for name in ("scene", "render", "compose"):
        stage = graph.stages[name]
        out[name] = compute_key(stage, project, {d: out[d] for d in stage.depends_on})
    return out


def test_optics_off_keeps_the_compose_key_and_on_changes_it(quick_copy):
    project = load_project(quick_copy)
    graph = default_graph()
    assert "optics" not in graph.stages["compose"].params(project.model)
    assert keys(project.with_changes(OFF_BUT_WRITTEN)) == keys(project)
    on = keys(project.with_changes(ON))
    assert on["compose"] != keys(project)["compose"] and on["render"] == keys(project)["render"]


def test_a_folding_distortion_is_refused_when_the_project_is_read(quick_copy):
    with pytest.raises(ProjectError, match="fold the field"):
        load_project(quick_copy).with_changes({"optics.enabled": True, "optics.k1": -10.0, "optics.k2": -100.0,
                                               "instrument.focal_length": "5 mm"})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    import shutil

    from conftest import EXAMPLES

    root = tmp_path_factory.mktemp("optics_compose")
    out = {}
    for label, changes, cache in (("absent", {}, "c1"), ("off", OFF_BUT_WRITTEN, "c2"), ("on", ON, "c1")):
        folder = root / label
        folder.mkdir()
        path = folder / "quick.sispo"
        shutil.copy(EXAMPLES / "quick.sispo", path)
        load_project(path).with_changes({**SMALL, **changes}).save(path)
        outcome = run_batch(path, cache_dir=root / cache, out_dir=folder / "out", stages=["compose"])
        assert outcome.status == "ok", outcome.runs[0].error
        out[label] = folder / "out"
    return out


def compose_files(out):
    items = out / "stages" / "compose" / "items"
    return {str(p.relative_to(items)): p.read_bytes() for p in sorted(items.rglob("*")) if p.is_file()}


def test_optics_off_gives_byte_identical_compose_products(runs):
    a, b = compose_files(runs["absent"]), compose_files(runs["off"])
    assert a and a.keys() == b.keys()
    assert all(a[name] == b[name] for name in a)
    ka, kb = ({s["name"]: s["key"] for s in json.loads((runs[x] / "manifest.json").read_text())["stages"]}
              for x in ("absent", "off"))
    assert ka == kb


def test_optics_on_changes_the_frames_and_records_its_cost(runs):
    s = json.loads((runs["on"] / "summary.json").read_text())["stages"]["compose"]["optics"]
    assert s["wall_s_mean"] > 0 and s["cpu_s_mean"] >= 0 and s["glare_frames"] == 2
    assert "optics" not in json.loads((runs["absent"] / "summary.json").read_text())["stages"]["compose"]
    plain = read_exr_layer(runs["absent"] / "stages" / "compose" / "items" / "f0000" / "expected_e.exr", "Y")
    lens = read_exr_layer(runs["on"] / "stages" / "compose" / "items" / "f0000" / "expected_e.exr", "Y")
    assert lens.shape == plain.shape and not np.array_equal(lens, plain)
    assert float(np.median(lens)) > float(np.median(plain))  # the glare veil covers the sky
    report = (runs["on"] / "report.html").read_text()
    assert "Camera optics" in report and "cost per frame" in report


CHANGED = {"k1": -1.0, "k2": 0.5, "k3": 2.0, "p1": 1e-4, "p2": -1e-4, "vignetting": "cos4",
           "vignetting_profile": [["0 deg", 1.0], ["3 deg", 0.9]], "psf_centre_sigma": "0.7 px",
           "psf_edge_sigma": "1.1 px", "psf_exponent": 3.0, "glare": True, "glare_pst": 1e-5,
           "glare_reference_angle": "5 deg", "glare_slope": 3.0, "glare_exclusion_angle": "60 deg",
           "glare_gradient": 0.2}


def test_every_optics_field_enters_the_compose_key_when_on(quick_copy):
    from pipeline.project.schema import Optics

    assert sorted(CHANGED) == sorted(n for n in Optics.model_fields if n != "enabled")
    on = load_project(quick_copy).with_changes({"optics.enabled": True})
    base = keys(on)["compose"]
    for name, value in CHANGED.items():
        assert keys(on.with_changes({f"optics.{name}": value}))["compose"] != base, name


def test_the_optics_models_version_enters_the_key_only_when_on(quick_copy, monkeypatch):
    from pipeline.render import optics

    project = load_project(quick_copy)
    on = project.with_changes({"optics.enabled": True})
    before_on, before_off = keys(on)["compose"], keys(project)["compose"]
    monkeypatch.setattr(optics, "OPTICS_VERSION", optics.OPTICS_VERSION + 1)
    assert keys(on)["compose"] != before_on and keys(project)["compose"] == before_off
