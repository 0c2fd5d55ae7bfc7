"""Dust coma and jets (pipeline/render/coma.py): the validations of issue 20 item 1.

References
----------
* A'Hearn et al. 1984, AJ 89, 579, eq. 1: ``Afρ = (2 Δ r_h)² / ρ · F_c / F_sun`` (r_h in au, Δ and ρ in the
  same unit): the coma flux inside an aperture of radius ρ is ``F_c / E_sun(r_h) = Afρ ρ / (4 Δ²)``.
* A steady 1/r² coma seen from afar: surface brightness ∝ 1/ρ (column density ∫ ds / (ρ² + s²) = π / ρ).
* Shadow: the umbra of a sphere of radius R under a Sun at infinity is the cylinder behind it; a line of
  sight perpendicular to the Sun direction at sky offset (x, y) behind it loses
  ``∫_{-h}^{h} dz / (ρ² + z²) = 2 atan(h / ρ) / ρ`` with h = sqrt(R² - y²), ρ² = x² + y².
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.project.schema import Coma
from pipeline.render.coma import coma_frame, nucleus_depth, phase_ratio, segment_column
from pipeline.scene.compute import build_scene

W = H = 400
F_PX = 50_000.0  # narrow field: the observer is far (Δ >> ρ), as Afρ assumes
DIST = 1.0e7
CAM = np.array([0.0, 0.0, -DIST])  # camera on -z, looking along +z (OpenCV axes = body axes)


def _radius_px():
    y, x = np.mgrid[0:H, 0:W] + 0.5
    return np.hypot(x - W / 2, y - H / 2)


def test_pure_coma_surface_brightness_falls_as_one_over_rho():
    L = coma_frame(Coma(enabled=True, afrho="10 m"), CAM, np.eye(3), [1.0, 0.0, 0.0], 0.0, F_PX, W, H)["radiance"]
    r = _radius_px()
    edges = np.arange(4.0, 196.0, 4.0)
    rho = np.array([r[(r >= a) & (r < a + 4)].mean() for a in edges])  # mean radius of each annulus
    mean = np.array([L[(r >= a) & (r < a + 4)].mean() for a in edges])  # azimuthal average
    slope = np.polyfit(np.log(rho), np.log(mean), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.01)
    # and the level: L = Afρ / (8 π ρ) per unit irradiance [1/sr] at each pixel centre
    level = 10.0 / (8 * math.pi * r / F_PX * DIST)
    expected = np.array([level[(r >= a) & (r < a + 4)].mean() for a in edges])
    np.testing.assert_allclose(mean, expected, rtol=0.01)


@pytest.mark.parametrize("afrho", ["1 m", "10 m", "250 cm"])
@pytest.mark.parametrize("aperture_px", [60, 100, 180])
def test_aperture_flux_is_the_afrho_flux(afrho, aperture_px):
    coma = Coma(enabled=True, afrho=afrho)
    L = coma_frame(coma, CAM, np.eye(3), [0.0, 1.0, 0.0], 0.0, F_PX, W, H)["radiance"]
    omega = (1.0 / F_PX) ** 2  # pixel solid angle [sr]
    flux = L[_radius_px() <= aperture_px].sum() * omega  # per unit irradiance at the comet
    rho = aperture_px / F_PX * DIST
    assert flux == pytest.approx(coma.afrho * rho / (4.0 * DIST**2), rel=0.01)


def test_the_nucleus_shadow_removes_the_column_behind_it():
    R = 1000.0
    sun = [1.0, 0.0, 0.0]  # phase 90 deg: the shadow lies in the sky plane on -x
    lit = coma_frame(Coma(enabled=True), CAM, np.eye(3), sun, R, F_PX, W, H)["radiance"]
    free = coma_frame(Coma(enabled=True), CAM, np.eye(3), sun, 0.0, F_PX, W, H)["radiance"]
    row, col = 200, 190  # pixel centre at sky offset x = -1900 m, y = +100 m
    x, y = (col + 0.5 - W / 2) / F_PX * DIST, (row + 0.5 - H / 2) / F_PX * DIST
    rho, h = math.hypot(x, y), math.sqrt(R * R - y * y)
    expected = 1.0 - (2.0 * math.atan(h / rho) / rho) / (math.pi / rho)
    assert lit[row, col] / free[row, col] == pytest.approx(expected, rel=1e-4)
    assert lit[row, W - 1 - col] / free[row, W - 1 - col] == pytest.approx(1.0, abs=1e-12)  # Sun side: no shadow


def test_segment_column_is_the_arctangent_integral():
    b, s0 = np.array([3.0, 1e-9, 200.0]), np.array([10.0, 5.0, -40.0])
    s1, s2 = np.array([0.0, 0.0, 0.0]), np.array([7.0, 4.0, np.inf])
    expected = [(math.atan((7 - 10) / 3.0) - math.atan(-10 / 3.0)) / 3.0, 1.0 / (5.0 - 4.0) - 1.0 / 5.0,
                (math.pi / 2 - math.atan(40 / 200.0)) / 200.0]
    np.testing.assert_allclose(segment_column(b, s0, s1, s2), expected, rtol=1e-9)


def test_phase_ratio_is_one_at_zero_phase_and_henyey_greenstein_elsewhere():
    assert phase_ratio(0.0, "henyey_greenstein", 0.7) == pytest.approx(1.0)
    assert phase_ratio(1.0, "none") == 1.0
    g = 0.5  # at 90 deg phase the scattering angle is 90 deg: (1+g^2)^-1.5 over the back-scatter (1+g)^-3
    assert phase_ratio(math.pi / 2, "henyey_greenstein", g) == pytest.approx((1 + g) ** 3 / (1 + g * g) ** 1.5)
    assert phase_ratio(math.radians(150), "henyey_greenstein", g) > 5  # forward scattering brightens


def _sphere(radius: float, level: int = 5):
    trimesh = pytest.importorskip("trimesh")
    s = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(s.vertices), np.asarray(s.faces)


def test_nucleus_depth_is_the_ray_distance_to_the_surface():
    R, dist, f, n = 1000.0, 10_000.0, 1200.0, 256
    V, Fc = _sphere(R)
    cam = np.array([0.0, 0.0, -dist])
    depth = nucleus_depth(V, Fc, cam, np.eye(3), f, n, n)
    from pipeline.render.coma import pixel_rays

    d = pixel_rays(np.eye(3), n, n, f)
    s0 = -(d @ cam)
    b2 = cam @ cam - s0**2
    exact = np.where(b2 < R * R, s0 - np.sqrt(np.maximum(R * R - b2, 0.0)), np.inf)
    inner = b2 < (0.95 * R) ** 2  # away from the limb, where the facets' chord error is small
    assert np.isfinite(depth[inner]).all()
    # level-5 icosphere: facets ~ 0.04 R across, chord sagitta below 0.3 % of R
    np.testing.assert_allclose(depth[inner], exact[inner], atol=3e-3 * R)
    assert np.isinf(depth[b2 > (1.01 * R) ** 2]).all()
    # inside the render window the same depths (the window only bounds the work)
    window = (60, 70, 200, 190)
    cropped = nucleus_depth(V, Fc, cam, np.eye(3), f, n, n, window)
    np.testing.assert_array_equal(cropped[70:190, 60:200], depth[70:190, 60:200])
    assert np.isinf(cropped[:70]).all() and np.isinf(cropped[:, 200:]).all()


def test_the_coma_in_front_dims_the_nucleus_by_its_optical_depth():
    R, f, n = 1000.0, 200_000.0, 64  # the centre pixels see the sub-camera point of the sphere
    V, Fc = _sphere(R)
    coma = Coma(enabled=True, afrho="10 m", dust_albedo=0.04)
    depth = nucleus_depth(V, Fc, CAM, np.eye(3), f, n, n)
    out = coma_frame(coma, CAM, np.eye(3), [0.0, 0.0, -1.0], R, f, n, n, depth=depth,
                     alpha=np.isfinite(depth).astype(float))
    # Sun behind the camera (phase 0): in and out along the same radial line, each ∫ ds/r² = 1/R, τ = fρ/(2π R)
    k_tau = 10.0 / (4 * 0.04) / (2 * math.pi)
    centre = out["transmission"][n // 2, n // 2]
    assert centre == pytest.approx(math.exp(-2 * k_tau / R), rel=2e-3)  # facet depth error ~ 0.1 %
    assert out["tau_max"] > 2 * k_tau / R  # oblique paths near the limb are longer
    assert (out["transmission"][~np.isfinite(depth)] == 1.0).all()


def test_coma_behind_the_nucleus_is_hidden():
    R, f, n = 1000.0, 200_000.0, 64
    V, Fc = _sphere(R)
    depth = nucleus_depth(V, Fc, CAM, np.eye(3), f, n, n)
    sun = [0.0, 0.0, -1.0]
    on = coma_frame(Coma(enabled=True), CAM, np.eye(3), sun, R, f, n, n, depth=depth, alpha=np.ones((n, n)))
    free = coma_frame(Coma(enabled=True), CAM, np.eye(3), sun, 0.0, f, n, n)
    c = n // 2
    # only the coma between the camera and the surface: ∫_{-D}^{-R} ds/s² ≈ 1/R, against π/b for the whole line
    expected = 10.0 / (8 * math.pi**2) * (1.0 / R - 1.0 / DIST)
    assert on["radiance"][c, c] == pytest.approx(expected, rel=2e-3)
    # the whole line at b = 25 m from the centre would give π/b: the nucleus hides ~99 % of it
    assert on["radiance"][c, c] < 0.02 * free["radiance"][c, c]


STATES_BODY = [0.0, 0.0, -1.5e11]  # the Sun on +z (ICRF) seen from the body


def _pole_on_states(period_h: float, times_s):
    """A camera 10 km above the body's north pole (pole = ICRF +z), fixed in ICRF, at several epochs."""
    from pipeline.project.io import project_from_raw
    states = []
    for t in times_s:
        stamp = f"2024-01-01T{int(t // 3600):02d}:{int(t % 3600 // 60):02d}:{t % 60:06.3f} TDB"
        states.append({"epoch": stamp, "body_position": [f"{x!r} m" for x in STATES_BODY],
                       "sc_position": [f"{x + (1e4 if k == 2 else 0.0)!r} m" for k, x in enumerate(STATES_BODY)],
                       "sc_velocity": ["1 m/s", "0 m/s", "0 m/s"]})
    raw = {"schema_version": 1,
           "body": {"name": "b", "diameter": "500 m", "pole_ra": "0 deg", "pole_dec": "90 deg",
                    "rotation_period": f"{period_h} h", "rotation_epoch": "2024-01-01T00:00:00 TDB"},
           "scene": {"kind": "states", "states": states},
           "instrument": {"width": 128, "height": 128, "pixel_pitch": "10 um", "focal_length": "3 mm",
                          "aperture": "1 mm"},
           "reconstruction": {"enabled": False}}
    return project_from_raw(raw, "p.sispo").model


def test_exact_jets_are_the_limit_of_the_ray_march():
    from pipeline.render.coma import jet_columns, jet_columns_exact, pixel_rays

    jets = Coma(enabled=True, jets=[
        {"latitude": "30 deg", "longitude": "20 deg", "opening_angle": "30 deg", "strength": 0.3},
        {"latitude": "-60 deg", "longitude": "200 deg", "opening_angle": "70 deg", "strength": 1.0}]).jets
    cam = np.array([3000.0, -8000.0, 2000.0])  # looking at the body, Sun at 37 deg from +z: shadow in view
    z = -cam / np.linalg.norm(cam)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    d = pixel_rays(np.array([x, np.cross(z, x), z]), 48, 36, 30.0).reshape(-1, 3)
    sun, cut = np.array([0.6, 0.0, 0.8]), np.full(len(d), np.inf)
    lit_e, all_e = jet_columns_exact(cam, d, 0.0, cut, sun, 1000.0, jets)
    lit_m, all_m = jet_columns(cam, d, 0.0, cut, sun, 1000.0, jets, 4096)
    seen = all_e > 0.05 * all_e.max()
    assert seen.sum() > 100 and (lit_e < all_e - 1e-12).any()  # the shadow darkens part of the jets
    # the march converges to the exact columns (its error: one sample's weight where a ray grazes a cone)
    assert np.median(np.abs(all_m[seen] / all_e[seen] - 1)) < 1e-3
    assert np.max(np.abs(all_m[seen] / all_e[seen] - 1)) < 0.02
    np.testing.assert_allclose(lit_m.sum(), lit_e.sum(), rtol=1e-4)
    np.testing.assert_allclose(all_m.sum(), all_e.sum(), rtol=1e-4)


@pytest.mark.parametrize("method", ["exact", "march"])
def test_a_jet_turns_with_the_nucleus(method):
    period_h = 4.0
    model = _pole_on_states(period_h, [0.0, 3600.0])  # a quarter of the period apart
    a = build_scene(model).arrays
    jet = Coma(enabled=True, jet_samples=64, jet_method=method,
               jets=[{"latitude": "0 deg", "longitude": "0 deg", "opening_angle": "20 deg", "strength": 2.0}])
    plain = Coma(enabled=True)
    f_px = model.instrument.focal_length / model.instrument.pixel_pitch
    angles = []
    for k in range(2):
        args = (a["cam_pos_body_m"][k], a["R_cam_from_body"][k], a["sun_dir_body"][k], 250.0, f_px, 128, 128)
        extra = coma_frame(jet, *args)["radiance"] - coma_frame(plain, *args)["radiance"]
        assert extra.min() >= -1e-15 and extra.max() > 0
        y, x = np.mgrid[0:128, 0:128] + 0.5
        angles.append(math.degrees(math.atan2(-((y - 64) * extra).sum(), ((x - 64) * extra).sum())))
    # seen from above the north pole a prograde body turns counter-clockwise on the sky: with image y down
    # the position angle atan2(-y, x) grows by 360 deg x dt / P
    turn = (angles[1] - angles[0]) % 360.0
    assert turn == pytest.approx(90.0, abs=1.0)


def test_a_coma_around_a_multiple_system_is_refused(quick_copy):
    from pipeline.project import ProjectError, load_project

    moon = {"name": "moon", "role": "secondary", "diameter": "160 m",
            "orbit": {"a": "1.19 km", "period": "11.92 h"}}
    binary = load_project(quick_copy).with_changes({"bodies": [moon]})
    assert binary.model.secondaries  # a valid binary without a coma
    with pytest.raises((ProjectError, ValueError), match="coma"):
        binary.with_changes({"coma.enabled": True})


def test_the_report_flags_an_optically_thick_coma():
    from pipeline.render.coma import report_text

    facts = {"coma_share_mean": 0.2, "coma_cost_s_per_frame": 0.4, "coma_cpu_s_per_frame": 0.3}
    thin = report_text(Coma(enabled=True), {**facts, "coma_tau_max": 0.06})
    thick = report_text(Coma(enabled=True, afrho="100 m"), {**facts, "coma_tau_max": 0.64})
    assert "0.4 s per frame" in thin and "WARNING" not in thin
    assert "WARNING" in thick and "optically thin" in thick
