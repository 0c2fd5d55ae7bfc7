"""Import of the predecessor's definition.json (SISPO 0.1.0 and 0.2.0, the seven files published with them).

The references are SISPO's own code at each tag (SISPO-developers/sispo, file:line in
pipeline/project/legacy.py) re-derived here independently with scipy's rotations: Orekit/Hipparchus
FRAME_TRANSFORM Euler angles ZYZ (ra, 90 deg - dec, zlra) give the ICRF -> body matrix
``(Rz(ra) Ry(90 - dec) Rz(zlra))^T`` (active, intrinsic); a FixedRate attitude turns the body frame by
+w t about its own z; Blender applied 0.1.0's VECTOR_OPERATOR axis, i.e. the transpose.
"""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline import cli
from pipeline.project import load_project
from pipeline.project.legacy import HARD_CODED_AREA_CM2, LegacyError, detect_version, import_definition
from pipeline.scene.compute import build_scene
from pipeline.scene.orbit import state_from_elements

from conftest import FIXTURES

LEGACY = FIXTURES / "legacy"
V010 = LEGACY / "sispo-0.1.0" / "definition.json"
V020 = {p.stem: p for p in sorted((LEGACY / "sispo-0.2.0").glob("*.json"))}
SEVEN = [V010] + list(V020.values())
AU = 149_597_870_700.0
DAY = 86400.0


def _cli(argv) -> tuple[int, str]:
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = cli.main(argv)
    return code, err.getvalue()


def test_the_seven_published_files_are_there():
    assert len(SEVEN) == 7 and sorted(V020) == ["definition", "definition_opengl", "oneshot_67p",
                                               "oneshot_67p_opengl", "oneshot_itokawa", "oneshot_itokawa_opengl"]
    assert "GPL-3" in (LEGACY / "README.md").read_text()


@pytest.mark.parametrize("path", SEVEN, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_each_published_file_imports_with_exit_0_and_validates(tmp_path, path):
    out = tmp_path / "imported.sispo"
    code, err = _cli(["import-sispo", str(path), "-o", str(out)])
    assert code == 0, err
    project = load_project(out)  # the written file loads and validates
    assert "error" not in err and err.count("warning:") >= 20
    # every key is converted or warned about: the import refuses any key it did not read
    # (test_no_equivalent_is_an_error), so a clean import read them all
    table = build_scene(project.model)
    assert np.all(np.isfinite(table.arrays["R_cam_from_body"]))


def test_version_is_detected_from_the_keys_and_can_be_forced(tmp_path):
    assert detect_version(json.loads(V010.read_text()))[0] == "0.1.0"
    for p in V020.values():
        assert detect_version(json.loads(p.read_text()))[0] == "0.2.0"
    data = json.loads(V010.read_text())
    data.pop("flags")
    path = tmp_path / "definition.json"
    path.write_text(json.dumps(data))
    with pytest.raises(LegacyError, match="--from-version"):
        import_definition(path)
    project, _ = import_definition(path, version="0.1.0")
    assert project.model.body.rotation_period == -8133.48
    project, _ = import_definition(path, version="0.2.0")  # read the 0.2.0 way: rotation_rate in 'deg/s' * 2
    assert project.model.body.rotation_period == pytest.approx(180.0 / 8133.48)
    data["options"] = []
    data["flags"] = []
    path.write_text(json.dumps(data))
    with pytest.raises(LegacyError, match="keys of SISPO 0.1.0 .* and of 0.2.0"):
        import_definition(path)


def test_dates_are_tdb():
    project, warnings = import_definition(V010)
    m = project.model
    assert m.orbit.epoch.text == "2017-08-19T00:00:00 TDB"
    # closest approach is SISPO's encounter_date (TDB) shifted by the offset's along-track part
    jd_tdb = 2457981.0  # 2017-08-15T12:00:00 TDB
    assert abs((m.encounter.date.jd1 + m.encounter.date.jd2) - jd_tdb) * DAY < 2.0
    assert any("TDB" in w and "not UTC" in w for w in warnings)


def test_0_1_0_rotation_as_coded_and_as_intended():
    m = import_definition(V010)[0].model
    assert m.body.rotation_period == -8133.48 and m.body.pole_dec == pytest.approx(math.pi / 2)
    table = build_scene(m)
    for k in (0, 60, 119):
        dt = (table.arrays["tdb_jd1"][k] - m.orbit.epoch.jd1 + table.arrays["tdb_jd2"][k] - m.orbit.epoch.jd2) * DAY
        # Orekit: ICRF -> body = Rz(w dt) passive; Blender used its vector-operator axis: the transpose
        orekit = Rotation.from_rotvec([0, 0, 2 * math.pi / 8133.48 * dt]).as_matrix().T
        assert np.allclose(table.arrays["R_body_from_icrf"][k], orekit.T, atol=1e-9)
    intended = import_definition(V010, as_intended=True)[0].model
    assert intended.body.rotation_period == 8133.48


def test_0_2_0_rotation_rate_times_2pi_over_180():
    m, warnings = import_definition(V020["definition"])
    assert m.model.body.rotation_period == pytest.approx(18000.0)  # 0.01 * 2 pi / 180 rad/s
    assert any("18000 s" in w and "36000 s" in w for w in warnings)
    assert import_definition(V020["definition"], as_intended=True)[0].model.body.rotation_period == pytest.approx(36000.0)
    model = m.model
    table = build_scene(model)
    dt = (table.arrays["tdb_jd1"][0] - model.orbit.epoch.jd1 + table.arrays["tdb_jd2"][0] - model.orbit.epoch.jd2) * DAY
    w = 0.01 * 2 * math.pi / 180
    # Rotation(ZYZ, FRAME_TRANSFORM, RA=0, 90 deg - Dec(0), ZLRA=0) then +w dt about the body's z
    init = Rotation.from_euler("ZYZ", [0.0, math.pi / 2, 0.0]).as_matrix().T
    expected = Rotation.from_rotvec([0, 0, w * dt]).as_matrix().T @ init
    assert np.allclose(table.arrays["R_body_from_icrf"][0], expected, atol=1e-9)


def test_orbit_frame_as_coded_and_as_intended():
    assert import_definition(V010)[0].model.orbit.frame == "icrf"
    assert import_definition(V010, as_intended=True)[0].model.orbit.frame == "ecliptic_j2000"


def test_hard_coded_aperture_area_is_reproduced_and_the_psf_kept():
    from pipeline.render.photometry import psf_sigma_px

    m, warnings = import_definition(V010)
    inst = m.model.instrument
    assert math.pi * (inst.aperture / 2) ** 2 == pytest.approx(HARD_CODED_AREA_CM2 * 1e-4, rel=1e-12)
    assert HARD_CODED_AREA_CM2 == pytest.approx(1.8548, abs=1e-4)  # ((2 cm)^2 - (1.28 cm)^2) pi/4
    # SISPO's PSF: 2 * 0.45 lambda f / (aperture_d pix) with aperture_d = 4 cm
    sispo_sigma = 2 * 0.45 * 550e-9 * 0.230 / (0.04 * 3.45e-6)
    assert psf_sigma_px(inst, m.model.sensor.psf_diffraction_factor) == pytest.approx(sispo_sigma, rel=1e-12)
    assert any("0.1476 x" in w for w in warnings)
    assert import_definition(V010, as_intended=True)[0].model.instrument.aperture == pytest.approx(0.04)


def test_0_1_0_flyby_geometry_is_sispos():
    """SISPO: spacecraft at d * (-r_hat) from the body at encounter_date, relative velocity -v_rel v_hat."""
    m = import_definition(V010)[0].model
    table = build_scene(m)
    d, v_rel = 1e5, 1e4
    o = m.orbit
    jd_enc = 2457981.0
    dt0 = (jd_enc - (o.epoch.jd1 + o.epoch.jd2)) * DAY
    r, v = state_from_elements(o.a, o.e, o.i, o.omega, o.Omega, o.M, 1.3271244e20, dt0)  # ICRF elements
    r_hat, v_hat = r / np.linalg.norm(r), v / np.linalg.norm(v)
    t_sispo = np.linspace(-60.0, 60.0, 120)
    expected = d * -r_hat + np.outer(t_sispo, -v_rel * v_hat)
    got = table.arrays["rel_r_m"]
    assert np.abs(got - expected).max() < 1e-3  # metres
    t_frames = ((table.arrays["tdb_jd1"] - jd_enc) + table.arrays["tdb_jd2"]) * DAY
    assert np.abs(t_frames - t_sispo).max() < 1e-4


def _off_axis_deg(table) -> float:
    return table.facts["boresight_off_body_deg_max"]


@pytest.mark.parametrize("name,dist_km,pole", [("oneshot_67p", 156.553, (69.54, 64.11, 162.976134)),
                                               ("oneshot_itokawa", 7.9893, (0.0, 90.0, 0.0))])
def test_oneshot_states_and_attitudes(name, dist_km, pole):
    m = import_definition(V020[name])[0].model
    assert m.scene.kind == "states" and len(m.scene.states) == 1
    table = build_scene(m)
    a = table.arrays
    assert a["distance_m"][0] == pytest.approx(dist_km * 1e3, rel=1e-4)
    # the published files were made (sim.py blend_to_icrf) to look at the body: within 0.4 deg
    assert _off_axis_deg(table) < 0.4
    data = json.loads(V020[name].read_text())
    angle, *axis = data["simulation"]["spacecraft"]["angleaxis"]
    icrf_from_sispo = Rotation.from_rotvec(angle * np.asarray(axis) / np.linalg.norm(axis)).as_matrix()
    # SISPO camera: +x forward, +z up  ->  this project's +z boresight, -y up
    assert np.allclose(a["R_cam_from_icrf"][0][2], icrf_from_sispo[:, 0], atol=1e-12)
    assert np.allclose(-a["R_cam_from_icrf"][0][1], icrf_from_sispo[:, 2], atol=1e-12)
    ra, dec, zlra = (math.radians(x) for x in pole)
    body = Rotation.from_euler("ZYZ", [ra, math.pi / 2 - dec, zlra]).as_matrix().T
    assert np.allclose(a["R_body_from_icrf"][0], body, atol=1e-12)
    assert m.reconstruction.enabled is False


def test_hostile_definition_reports_every_problem_at_once(tmp_path):
    data = json.loads(V020["definition"].read_text())
    sim = data["simulation"]
    sim["instrument"]["res"] = ["a", "b"]
    sim["timesampler_mode"] = None
    sim["exposure"] = "fast"
    sim["frames"] = float("inf")
    sim["sssb"]["att"] = [1, 2]
    data["name"] = "bad\ud800name"
    data["compression"] = ["png"]
    path = tmp_path / "definition.json"
    path.write_text(json.dumps(data))  # writes Infinity and the \ud800 escape, as a hostile file would
    with pytest.raises(LegacyError) as info:
        import_definition(path)
    problems = info.value.problems
    for key in ("instrument.res.0", "instrument.res.1", "exposure = 'fast'", "frames = inf", "sssb.att",
                "timesampler_mode = null",
                "definition.name", "definition.compression"):
        assert any(key in p for p in problems), (key, problems)
    code, err = _cli(["import-sispo", str(path), "-o", str(tmp_path / "x.sispo")])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "problems" in err
    assert not (tmp_path / "x.sispo").exists()


@pytest.mark.parametrize("edit,why", [
    (lambda d: d["simulation"].update(warp_drive=1), "simulation.warp_drive"),
    (lambda d: d["compression"].update(algo="gif"), "compression.algo"),
    (lambda d: d["simulation"].update(timesampler_mode=7), "timesampler_mode"),
    (lambda d: d["simulation"]["sssb"].pop("trj"), "trj"),
    (lambda d: d["simulation"]["instrument"].update(res=[5]), "res"),
    (lambda d: d["simulation"].update(simulation=None, sssb=None), "sssb"),
    (lambda d: d.update(simulation=[]), "expected an object"),
    (lambda d: d["simulation"].update(encounter_date={"year": 2017}), "encounter_date.month"),
    (lambda d: d["simulation"]["sssb"]["model"].update(scale=2), "model.scale"),
    (lambda d: d["reconstruction"].update(mvs_threads=8), "reconstruction.mvs_threads"),
])
def test_no_equivalent_is_an_error(tmp_path, edit, why):
    data = json.loads(V010.read_text())
    edit(data)
    path = tmp_path / "definition.json"
    path.write_text(json.dumps(data))
    with pytest.raises(LegacyError, match=why):
        import_definition(path)


def test_cli_import_writes_a_loadable_project_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / "imported.sispo"
    assert cli.main(["import-sispo", str(V010), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: simulation.sssb.att.rotation_rate" in err
    assert load_project(out).model.sampling.frames == 120
    before = out.read_text()
    assert cli.main(["import-sispo", str(V010), "-o", str(out)]) == 2
    assert out.read_text() == before
    assert cli.main(["import-sispo", str(V010), "-o", str(out), "--overwrite", "--as-intended"]) == 0
    assert (tmp_path / "imported.sispo.bak").read_text() == before
    assert load_project(out).model.orbit.frame == "ecliptic_j2000"


def test_cli_import_of_garbage_exits_2(tmp_path, capsys):
    bad = tmp_path / "definition.json"
    bad.write_text("{not json")
    assert cli.main(["import-sispo", str(bad), "-o", str(tmp_path / "x.sispo")]) == 2
    assert "not a JSON file" in capsys.readouterr().err
    assert not (tmp_path / "x.sispo").exists()
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    code, err = _cli(["import-sispo", str(deep), "-o", str(tmp_path / "y.sispo")])
    assert code == 2 and len(err.strip().splitlines()) == 1


def reduced(project, size: int = 48, frames: int = 3):
    """The imported project at ``size`` px (same field of view), ``frames`` frames, few samples, a small mesh."""
    m = project.model
    scale = max(m.instrument.width, m.instrument.height) / size
    changes = {"instrument.width": max(8, round(m.instrument.width / scale)),
               "instrument.height": max(8, round(m.instrument.height / scale)),
               "instrument.pixel_pitch": f"{m.instrument.pixel_pitch * scale!r} m",
               "render.samples": 4, "render.noise_check": False, "body.max_faces": 2000}
    if m.scene.kind == "flyby":
        times = m.sampling.times
        if times:
            pick = [times[0], times[len(times) // 2], times[-1]][:frames]
            changes.update({"sampling.times": [f"{t!r} s" for t in pick]})
        changes["sampling.frames"] = frames
    return project.with_changes(changes)


@pytest.mark.slow
@pytest.mark.parametrize("path", SEVEN, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_each_published_file_runs_reduced_through_scene_render_compose(tmp_path, path):
    from pipeline.batch import run_batch

    out = tmp_path / "imported.sispo"
    project, _ = import_definition(path, out)
    reduced(project).save(out)
    outcome = run_batch(out, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", stages=["compose"])
    assert outcome.status == "ok", outcome.runs[0].error
    n = load_project(out).model.sampling.frames
    composed = sorted((tmp_path / "o" / "stages" / "compose" / "items").glob("f*/science.png"))
    assert len(composed) == n


# issue #14: hostile definitions (wrong types anywhere) end in exit 0 or exit 2 with one line, never a traceback
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_HOSTILE = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True),
                     st.text(max_size=8), st.sampled_from(["fast", "\ud800", "a\x00b", "1e999"]),
                     st.lists(st.sampled_from(["a", 1, None]), max_size=3), st.dictionaries(st.text(max_size=3),
                                                                                            st.integers(), max_size=2))


def _paths(node, prefix=()):
    for key, value in node.items():
        yield prefix + (key,)
        if isinstance(value, dict):
            yield from _paths(value, prefix + (key,))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.integers(0, 6), choice=st.integers(0, 10_000), value=_HOSTILE, delete=st.booleans())
def test_hostile_definitions_fail_cleanly(tmp_path_factory, which, choice, value, delete):
    data = json.loads(SEVEN[which].read_text())
    paths = list(_paths(data))
    path = paths[choice % len(paths)]
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    folder = tmp_path_factory.mktemp("hostile")
    src = folder / "definition.json"
    src.write_text(json.dumps(data))
    code, err = _cli(["import-sispo", str(src), "-o", str(folder / "out.sispo")])
    assert "Traceback" not in err
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
        assert not (folder / "out.sispo").exists()
    else:
        load_project(folder / "out.sispo")
