"""Multiple systems ([[bodies]], schema 2): the one-body case unchanged, secondaries' orbits, attitudes,
barycentre pointing and eclipse geometry."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from pipeline.cache import Cache
from pipeline.project import load_project
from pipeline.project.validate import ProjectError
from pipeline.scene.compute import build_scene
from pipeline.scene.satellites import eclipse_events, period_s, primary_sun, secondary_states, shadow_geometry
from pipeline.staleness import stage_states
from pipeline.stages import default_graph

from conftest import EXAMPLES, FIXTURES

# quick.sispo's stage keys on main at 1cea47a, before schema 2: a one-body project keeps them
QUICK_KEYS_BEFORE = {"scene": "219b5042474bffd46ace4b6eebbf373572c7143eb71ce2bae212e3ae7e1713f6",
                     "render": "04bdcd4f375140b47e230aa4d862d8ea7e09521c62ecc6f706d84a2891ee21ba"}

SECONDARY = '''
[[bodies]]
name = "Moon"
diameter = "160 m"
axis_ratios = [0.85, 0.7]
seed = 3
albedo = 0.2

[bodies.orbit]
a = "1.19 km"
period = "11.92 h"
'''


def keys(path, tmp_path) -> dict:
    states = stage_states(load_project(path), default_graph(), Cache(tmp_path / "empty-cache"))
    return {name: s.key for name, s in states.items()}


def as_bodies_form(text: str) -> str:
    """The same one-body project with its [body] written as the primary of [[bodies]]."""
    return text.replace("[body]\n", '[[bodies]]\nrole = "primary"\n', 1)


def test_one_body_keys_unchanged_in_every_form(tmp_path):
    text = (EXAMPLES / "quick.sispo").read_text()
    forms = {"v2 [body]": text, "v1 [body]": text.replace("schema_version = 2", "schema_version = 1"),
             "v2 [[bodies]]": as_bodies_form(text)}
    found = {}
    for label, content in forms.items():
        path = tmp_path / f"{label.replace(' ', '_').replace('[', '').replace(']', '')}.sispo"
        path.write_text(content)
        found[label] = keys(path, tmp_path)
    assert found["v2 [body]"] == found["v1 [body]"] == found["v2 [[bodies]]"]
    assert {k: found["v2 [body]"][k] for k in QUICK_KEYS_BEFORE} == QUICK_KEYS_BEFORE
    # self-test: a secondary does change them
    (tmp_path / "two.sispo").write_text(as_bodies_form(text) + SECONDARY)
    assert keys(tmp_path / "two.sispo", tmp_path)["scene"] != found["v2 [body]"]["scene"]


def test_one_body_scene_arrays_byte_identical(tmp_path):
    text = (EXAMPLES / "quick.sispo").read_text()
    (tmp_path / "a.sispo").write_text(text.replace("schema_version = 2", "schema_version = 1"))
    (tmp_path / "b.sispo").write_text(as_bodies_form(text))
    a = build_scene(load_project(tmp_path / "a.sispo").model).arrays
    b = build_scene(load_project(tmp_path / "b.sispo").model).arrays
    assert sorted(a) == sorted(b) and not any(k.startswith("sec_") for k in a)
    assert all(a[k].tobytes() == b[k].tobytes() for k in a)


def test_v1_and_v2_fixtures_same_primary():
    v1, v2 = load_project(FIXTURES / "schema" / "v1.sispo"), load_project(FIXTURES / "schema" / "v2.sispo")
    assert v1.migrations and not v2.migrations
    assert v1.body == v2.body and v1.bodies == [v1.body]
    assert [b.name for b in v2.bodies] == ["Didymos", "Dimorphos"]
    moon = v2.model.secondaries[0]
    assert moon.orbit.a == 1190.0 and moon.orbit.period == pytest.approx(11.92 * 3600) and moon.synchronous


def project_text(extra: str = SECONDARY, primary_role: bool = True) -> str:
    text = (EXAMPLES / "quick.sispo").read_text()
    return (as_bodies_form(text) if primary_role else text) + extra


@pytest.mark.parametrize("mutate,why", [
    (lambda t: t.replace('role = "primary"\n', ""), "exactly one entry with role = 'primary'"),
    (lambda t: t + '\n[[bodies]]\nrole = "primary"\nname = "b2"\ndiameter = "1 km"\n', "exactly one entry"),
    (lambda t: t.replace('[bodies.orbit]\na = "1.19 km"\nperiod = "11.92 h"\n', ""), "needs an [bodies.orbit]"),
    (lambda t: t.replace('period = "11.92 h"', 'period = "11.92 h"\ngm = "36 m3/s2"'), "period or gm, not both"),
    (lambda t: t.replace('a = "1.19 km"', 'a = "0.3 km"'), "would touch"),
    (lambda t: t.replace('name = "Moon"', 'name = "Moon"\nalbedoo = 0.1'), "did you mean 'bodies[1].albedo'"),
    (lambda t: t.replace("schema_version = 2", "schema_version = 1"), "schema_version 2 table"),
    (lambda t: t.replace("[sampling]", '[pointing]\ntarget = "centre"\n\n[sampling]'), "pointing.target"),
])
def test_bad_multiple_systems_refused_with_one_line(tmp_path, mutate, why):
    path = tmp_path / "p.sispo"
    path.write_text(mutate(project_text()))
    with pytest.raises(ProjectError, match=re.escape(why)) as err:
        load_project(path)
    assert "\n" not in str(err.value)


def test_body_table_with_secondaries_only(tmp_path):
    """[body] as the primary and [[bodies]] with only secondaries is the same system."""
    (tmp_path / "a.sispo").write_text(project_text())
    (tmp_path / "b.sispo").write_text(project_text(primary_role=False))
    a, b = load_project(tmp_path / "a.sispo"), load_project(tmp_path / "b.sispo")
    assert a.body == b.body and a.model.secondaries == b.model.secondaries
    both = project_text().replace("[[bodies]]\nrole = \"primary\"", "[body]\n[[bodies]]\nrole = \"primary\"", 1)
    (tmp_path / "c.sispo").write_text(both)
    with pytest.raises(ProjectError, match="give the primary once"):
        load_project(tmp_path / "c.sispo")


def load_two(tmp_path, extra: str = "", changes: dict | None = None):
    path = tmp_path / "two.sispo"
    path.write_text(project_text(SECONDARY + extra))
    project = load_project(path)
    return project.with_changes(changes) if changes else project


def test_circular_orbit_kepler_and_synchronous_attitude(tmp_path):
    m = load_two(tmp_path, changes={"sampling.frames": 9, "sampling.duration": "5 h"}).model
    a = build_scene(m).arrays
    r, v, R = a["sec_r_m"][:, 0], a["sec_v_mps"][:, 0], a["R_sec_from_icrf"][:, 0]
    P = 11.92 * 3600.0
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1190.0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 2 * math.pi * 1190.0 / P, rtol=1e-12)
    # the orbit's angle advances by 2 pi t / P (circular: uniform motion)
    angle = np.arccos(np.clip(np.einsum("ni,i->n", r, r[0]) / 1190.0 ** 2, -1, 1))
    t = a["t_s"] - a["t_s"][0]
    np.testing.assert_allclose(angle, 2 * math.pi * t / P, atol=1e-7)  # arccos near 0: ~1e-8
    # in the primary's equator (frame 'primary_equator', i = 0): r is perpendicular to the primary's pole
    pole = np.array([math.cos(m.body.pole_dec) * math.cos(m.body.pole_ra),
                     math.cos(m.body.pole_dec) * math.sin(m.body.pole_ra), math.sin(m.body.pole_dec)])
    np.testing.assert_allclose(r @ pole, 0.0, atol=1e-9)
    # synchronous: body +x towards the primary at every frame, +z along the orbit normal
    np.testing.assert_allclose(np.einsum("nj,nj->n", R[:, 0, :], -r / 1190.0), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[:, 2, :] @ pole, 1.0, atol=1e-12)
    # in the primary's body frame the secondary is where the ICRF position says
    np.testing.assert_allclose(a["sec_pos_body_m"][:, 0], np.einsum("nij,nj->ni", a["R_body_from_icrf"], r),
                               atol=1e-9)


def test_period_from_gm_is_keplers_third_law(tmp_path):
    gm = 4 * math.pi ** 2 * 1190.0 ** 3 / (11.92 * 3600.0) ** 2
    path = tmp_path / "gm.sispo"
    path.write_text(project_text(SECONDARY.replace('period = "11.92 h"', f'gm = "{gm!r} m3/s2"')))
    m = load_project(path).model
    assert period_s(m.secondaries[0].orbit) == pytest.approx(11.92 * 3600.0, rel=1e-12)


def test_barycentre_pointing(tmp_path):
    m = load_two(tmp_path, changes={"sampling.frames": 3, "pointing.target": "barycentre"}).model
    a = build_scene(m).arrays
    w = (160.0 ** 3) / (160.0 ** 3 + 780.0 ** 3)
    bary = w * a["sec_r_m"][:, 0]
    np.testing.assert_allclose(a["barycentre_rel_m"], bary, rtol=1e-12)
    # the nominal boresight passes through the barycentre, not through the primary's centre
    to_bary = bary - a["rel_r_m"]
    boresight = a["R_cam_from_icrf_nominal"][:, 2, :]
    np.testing.assert_allclose(np.einsum("ni,ni->n", boresight, to_bary / np.linalg.norm(to_bary, axis=-1)[:, None]),
                               1.0, atol=1e-13)
    primary = build_scene(load_two(tmp_path, changes={"sampling.frames": 3}).model).arrays
    assert not np.allclose(primary["R_cam_from_icrf_nominal"], a["R_cam_from_icrf_nominal"], atol=1e-9)


def test_eclipse_events_are_on_the_shadow_axis(tmp_path):
    m = load_project(FIXTURES / "schema" / "v2.sispo").model
    P = period_s(m.secondaries[0].orbit)
    events = eclipse_events(m, 0.0, 2 * P)
    assert len(events) == 2  # one per orbit for this geometry (Sun 7 deg from the orbit plane)
    e = events[0]
    assert events[1]["t_mid_s"] - e["t_mid_s"] == pytest.approx(P, rel=2e-3)  # synodic ~ sidereal over 4 days
    assert e["t_start_s"] < e["t_mid_s"] < e["t_end_s"]
    for t, inside in ((e["t_mid_s"], True), (e["t_start_s"] - 60.0, False), (e["t_end_s"] + 60.0, False),
                      (e["t_mid_s"] + P / 4, False)):
        r, _, _ = secondary_states(m, np.array([t]))
        s, d = primary_sun(m, np.array([t]))
        behind, rho = shadow_geometry(r, s, d)
        clear = 0.5 * m.body.diameter - behind[0, 0] * 6.957e8 / d[0] - rho[0, 0] - 0.5 * m.secondaries[0].diameter
        assert (behind[0, 0] > 0 and clear > 0) == inside, t
    # totality of a 160 m moon crossing a 780 m umbra at 0.174 m/s: at most (780 - 160) / v
    v = 2 * math.pi * 1190.0 / P
    assert e["t_end_s"] - e["t_start_s"] <= (780.0 - 160.0) / v * 1.001


def test_render_specs_cover_every_body_and_never_zoom(tmp_path):
    """The render window holds both projected bodies; a system is not zoomed even when far (sub-pixel)."""
    import trimesh

    from pipeline.render.job import frame_specs, projected_box

    model = load_two(tmp_path, changes={"sampling.frames": 5, "sampling.duration": "4000 s"}).model
    a = build_scene(model).arrays
    sphere = trimesh.creation.icosphere(2)
    primary = np.asarray(sphere.vertices) * 390.0
    moon = np.asarray(sphere.vertices) * 80.0
    specs = frame_specs(model, a, primary, 4, [moon])
    inst = model.instrument
    f = inst.focal_length / inst.pixel_pitch
    assert a["apparent_diameter_px"].min() < 4.0  # the far frames would be zoomed for one body
    for k, spec in enumerate(specs):
        assert not spec.get("zoom") and len(spec["secondaries"]) == 1
        box = spec["crop"]
        moon_now = moon @ a["R_body_from_sec"][k, 0].T + a["sec_pos_body_m"][k, 0]
        for pts in (primary, moon_now):
            u0, v0, u1, v1 = projected_box(pts, a["cam_pos_body_m"][k], a["R_cam_from_body"][k], f,
                                           inst.width / 2, inst.height / 2)
            if box is not None and not (u1 < 0 or v1 < 0 or u0 > inst.width or v0 > inst.height):
                assert box[0] <= max(u0, 0) and box[1] <= max(v0, 0) and box[2] >= min(u1, inst.width) \
                    and box[3] >= min(v1, inst.height), (k, box)
    one = frame_specs(model, a, primary, 4)  # the same frames as one body: zoomed where sub-pixel
    assert any(s.get("zoom") for s in one)


def test_names_in_keys_of_a_system(tmp_path):
    """The primary's name stays cosmetic in the [[bodies]] form; a secondary's labels its products (keyed)."""
    base = project_text()
    variants = {"base": base, "primary renamed": base.replace('name = "Didymos (small test)"', 'name = "Other"', 1),
                "secondary renamed": base.replace('name = "Moon"', 'name = "Other moon"')}
    found = {}
    for label, text in variants.items():
        path = tmp_path / f"{label.replace(' ', '_')}.sispo"
        path.write_text(text)
        found[label] = keys(path, tmp_path)
    assert found["primary renamed"] == found["base"]
    assert found["secondary renamed"]["scene"] != found["base"]["scene"]


def test_validate_lists_each_body_in_si(capsys):
    from pipeline import cli

    assert cli.main(["validate", str(EXAMPLES / "hera_didymos_dimorphos.sispo")]) == 0
    out = capsys.readouterr().out
    assert "  body: Didymos (primary), diameter 780 m\n" in out
    # 1.19 km and 11.92 h as written -> SI
    assert "  body: Dimorphos (secondary), diameter 160 m, a = 1190 m, period 42912 s\n" in out
    assert cli.main(["validate", str(EXAMPLES / "quick.sispo")]) == 0
    assert len([ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  body: ")]) == 1


def test_validate_gives_the_period_from_gm(tmp_path, capsys):
    from pipeline import cli

    text = (EXAMPLES / "hera_didymos_dimorphos.sispo").read_text()
    text = text.replace('period = "11.92 h" ', 'gm = "35.7837 m^3/s^2"')
    path = tmp_path / "gm.sispo"
    path.write_text(text)
    assert cli.main(["validate", str(path)]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "Dimorphos" in ln)
    # Kepler's third law: T = 2 pi sqrt(a^3 / GM) = 2 pi sqrt(1190^3 / 35.7837) s
    expected = 2 * math.pi * math.sqrt(1190.0 ** 3 / 35.7837)
    period = float(re.search(r"period ([0-9.e+]+) s \(from gm\)", line).group(1))
    assert period == pytest.approx(expected, rel=1e-5)
