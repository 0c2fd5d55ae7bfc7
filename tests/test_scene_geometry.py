"""Fly-by geometry, frames, rotation and sampling (scene stage, first part).

References: J2000 obliquity 84381.448" (IAU 1976, JPL Horizons "ecliptic"); the ecliptic north pole is
at RA 270 deg, Dec 90 deg - eps in equatorial coordinates (spherical astronomy, e.g. Green 1985 ch. 2).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from pipeline.project import load_project
from pipeline.scene.compute import build_scene
from pipeline.scene.geometry import (OBLIQUITY_J2000_RAD, b_plane_direction, body_from_icrf, camera_from_icrf,
                                     radec_to_unit, to_icrf, unit_to_radec)
from pipeline.scene.sampling import frame_times

from conftest import EXAMPLES


def _didymos(**changes):
    project = load_project(EXAMPLES / "didymos_flyby.sispo")
    return project.with_changes(changes).model if changes else project.model


def test_closest_approach_exactly_at_requested_date_and_distance():
    table = build_scene(_didymos(**{"sampling.frames": 121}))
    a = table.arrays
    k = int(np.argmin(np.abs(a["t_s"])))
    assert a["t_s"][k] == 0.0
    assert a["distance_m"][k] == pytest.approx(50e3, abs=1e-6)
    # time of the true minimum of |b + v u t|: t* = -(r.v)/(v.v)
    r0, v0 = a["rel_r_m"][k], a["rel_v_mps"][k]
    assert abs(-np.dot(r0, v0) / np.dot(v0, v0)) < 1e-6
    assert a["tdb_jd1"][k] + a["tdb_jd2"][k] == 2457981.0  # 2017-08-15T12:00:00 TDB
    assert np.all(a["distance_m"] >= 50e3 - 1e-6)
    assert np.linalg.norm(a["rel_v_mps"], axis=1) == pytest.approx(1e4, rel=1e-14)


def test_ecliptic_pole_in_icrf():
    ra, dec = unit_to_radec(to_icrf(np.array([0.0, 0.0, 1.0]), "ecliptic_j2000"))
    assert math.degrees(ra) == pytest.approx(270.0, abs=1e-12)
    assert dec == pytest.approx(math.pi / 2 - OBLIQUITY_J2000_RAD, abs=1e-15)


@pytest.mark.parametrize("ra_deg,dec_deg", [(0.0, 0.0), (359.9999999, 12.0), (1e-7, -30.0), (180.0, 89.9999999),
                                            (90.0, -89.9999999), (270.0, 45.0)])
def test_radec_round_trip_across_wrap_and_near_poles(ra_deg, dec_deg):
    ra, dec = unit_to_radec(radec_to_unit(math.radians(ra_deg), math.radians(dec_deg)))
    assert math.degrees(dec) == pytest.approx(dec_deg, abs=1e-9)
    diff = (math.degrees(ra) - ra_deg + 180.0) % 360.0 - 180.0
    assert abs(diff) < (1e-9 / max(1e-12, math.cos(math.radians(dec_deg))))


def test_sides_of_the_b_plane():
    u = np.array([1.0, 0.0, 0.0])
    sun = np.array([0.6, 0.8, 0.0])
    sunny = b_plane_direction(u, sun, "with_sunnyside")
    term = b_plane_direction(u, sun, "with_terminator")
    assert np.dot(sunny, u) == pytest.approx(0, abs=1e-15) and np.dot(term, u) == pytest.approx(0, abs=1e-15)
    np.testing.assert_allclose(sunny, [0, 1, 0], atol=1e-15)
    assert np.dot(term, sun) == pytest.approx(0.0, abs=1e-15)  # terminator pass: phase 90 deg at CA
    mid = b_plane_direction(u, sun, "b_plane_angle", math.radians(45))
    np.testing.assert_allclose(mid, (sunny + term) / math.sqrt(2), atol=1e-15)


def test_approach_parallel_to_sun_warns_and_falls_back():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        b = b_plane_direction(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), "with_sunnyside")
    assert any("parallel" in str(w.message) for w in caught)
    assert np.linalg.norm(b) == pytest.approx(1.0) and abs(b[2]) < 1e-12


def test_camera_looks_at_body_and_is_right_handed():
    table = build_scene(_didymos())
    a = table.arrays
    R = a["R_cam_from_icrf"]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    look = np.einsum("nij,nj->ni", R, -a["rel_r_m"]) / a["distance_m"][:, None]
    np.testing.assert_allclose(look, np.tile([0, 0, 1.0], (len(look), 1)), atol=1e-14)
    vel_cam = np.einsum("nij,nj->ni", R, a["rel_v_mps"])
    assert np.all(vel_cam[:, 0] > 0) and np.allclose(vel_cam[:, 1], 0, atol=1e-9)  # roll convention


def test_body_rotation_pole_and_period():
    ra, dec, period = math.radians(310.0), math.radians(-84.0), 2.26 * 3600
    w = 2 * math.pi * np.array([0.0, 0.25, 1.0])
    R = body_from_icrf(ra, dec, w)
    pole_icrf = np.swapaxes(R, 1, 2) @ np.array([0, 0, 1.0])
    np.testing.assert_allclose(pole_icrf, np.tile(radec_to_unit(ra, dec), (3, 1)), atol=1e-15)
    np.testing.assert_allclose(R[2], R[0], atol=1e-14)  # one full turn
    table = build_scene(_didymos())
    turned = np.degrees(2 * math.pi * 120.0 / period)
    R_b = table.arrays["R_body_from_icrf"]
    angle = np.degrees(np.arccos((np.trace(R_b[-1] @ R_b[0].T) - 1) / 2))
    assert angle == pytest.approx(turned, rel=1e-9)  # a 2.26 h rotator turns 5.3 deg in 120 s


def test_sampling_modes():
    lin = frame_times("linear", 120.0, 5)
    np.testing.assert_array_equal(lin, [-60, -30, 0, 30, 60])
    assert frame_times("linear", 120.0, 1).tolist() == [0.0]
    sinh = frame_times("sinh", 120.0, 201, slowmotion_factor=10.0)
    assert sinh[0] == pytest.approx(-60) and sinh[-1] == pytest.approx(60) and sinh[100] == 0.0
    density_ratio = (sinh[-1] - sinh[-2]) / (sinh[101] - sinh[100])
    assert density_ratio == pytest.approx(10.0, rel=2e-2)
    assert frame_times("list", 0.0, 3, times_s=[5.0, -1.0, 0.0]).tolist() == [-1.0, 0.0, 5.0]
    with pytest.raises(ValueError):
        frame_times("linear", 0.0, 3)


def test_closest_approach_inside_body_is_a_clear_error():
    from pipeline.project import ProjectError

    with pytest.raises(ProjectError, match="inside the body"):  # refused by validation, before the scene stage
        build_scene(_didymos(**{"encounter.distance": "300 m"}))


def test_sub_pixel_and_frame_filling_bodies_are_flagged():
    far = build_scene(_didymos(**{"encounter.distance": "500000 km"})).facts
    assert far["sub_pixel_frames"] == 120 and far["max_apparent_diameter_px"] < 1
    near = build_scene(_didymos(**{"encounter.distance": "1 km", "encounter.speed": "10 m/s"})).facts
    assert near["body_fills_frame_frames"] == 120


def test_utc_date_is_converted_not_mixed():
    tdb = build_scene(_didymos()).arrays
    utc = build_scene(_didymos(**{"encounter.date": "2017-08-15T12:00:00 UTC"})).arrays
    shift_s = ((utc["tdb_jd1"][0] - tdb["tdb_jd1"][0]) + (utc["tdb_jd2"][0] - tdb["tdb_jd2"][0])) * 86400
    assert shift_s == pytest.approx(69.184, abs=2e-3)
    moved = np.linalg.norm(utc["body_r_m"][0] - tdb["body_r_m"][0])
    assert moved == pytest.approx(69.184 * np.linalg.norm(tdb["body_v_mps"][0]), rel=1e-3)  # ~1500 km for Didymos


def test_one_frame_scenario():
    table = build_scene(_didymos(**{"sampling.frames": 1}))
    assert table.arrays["t_s"].tolist() == [0.0]
    assert table.arrays["distance_m"][0] == pytest.approx(50e3, abs=1e-6)
    assert table.arrays["exposure_s"][0] == 1e-3


def test_hyperbolic_body_orbit_runs():
    model = _didymos(**{"orbit.e": 1.5, "orbit.a": "-2 au", "sampling.frames": 121})
    a = build_scene(model).arrays
    assert np.all(np.isfinite(a["body_r_m"])) and a["distance_m"].min() == pytest.approx(50e3, abs=1e-6)
