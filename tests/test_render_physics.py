"""Cycles validation at small size (real renders): phase curves, flat plate, float32 scale, noise floor.

References:
* Lambert sphere disk-integrated brightness: F/E = rho (R/D)^2 (2/(3 pi)) [sin a + (pi - a) cos a]
  (e.g. Russell 1916; Lester et al. 1979);
* Lommel-Seeliger sphere: F/E = (w/8) (R/D)^2 [1 - sin(a/2) tan(a/2) ln cot(a/4)] (Hapke 2012, eq. 9.?),
  normalised to w/8 at zero phase (a Lommel-Seeliger sphere has geometric albedo w/8);
* a Lambertian plate: radiance / irradiance = rho cos(i) / pi.
Pixel solid angle: (pitch / f)^2 = 1e-8 sr.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from render_helpers import camera_looking_along_y, run_job, sphere, sun_at_phase

PIXEL_SR = 1e-8
PHASES = [0, 30, 60, 90, 120]


def _lambert(a):
    return (2 / (3 * math.pi)) * (math.sin(a) + (math.pi - a) * math.cos(a))


def _lommel_seeliger(a):
    if a == 0:
        return 1 / 8
    return (1 / 8) * (1 - math.sin(a / 2) * math.tan(a / 2) * math.log(1 / math.tan(a / 4)))


@pytest.mark.parametrize("model,law", [("lambert", _lambert), ("lommel_seeliger", _lommel_seeliger)])
def test_sphere_phase_curve_within_1_percent(tmp_path, model, law):
    v, f = sphere(1000.0)
    pos, R = camera_looking_along_y(3e5)
    frames = [{"cam_pos_m": pos, "R_body_from_cam": R, "sun_dir": sun_at_phase(a)} for a in PHASES]
    images = run_job(tmp_path, v, f, frames, model=model)
    for alpha, img in zip(PHASES, images):
        flux = img[..., 0].sum() * PIXEL_SR
        expected = (1000 / 3e5) ** 2 * law(math.radians(alpha))
        assert flux == pytest.approx(expected, rel=0.01), (model, alpha)


def test_self_test_wrong_sun_direction_fails(tmp_path):
    """The phase-curve check must reject an image lit from the wrong side."""
    v, f = sphere(1000.0, level=5)
    pos, R = camera_looking_along_y(3e5)
    img = run_job(tmp_path, v, f, [{"cam_pos_m": pos, "R_body_from_cam": R, "sun_dir": sun_at_phase(120)}])[0]
    flux = img[..., 0].sum() * PIXEL_SR
    assert abs(flux / ((1000 / 3e5) ** 2 * _lambert(math.radians(30))) - 1) > 0.5


@pytest.mark.parametrize("incidence_deg", [0, 45, 70])
def test_flat_plate_radiance(tmp_path, incidence_deg):
    # a 2 km square plate in the x-z plane facing the camera (normal -y)
    v = np.array([[-1000, 0, -1000], [1000, 0, -1000], [1000, 0, 1000], [-1000, 0, 1000]], dtype=float)
    f = np.array([[0, 2, 1], [0, 3, 2]])
    pos, R = camera_looking_along_y(1e5)
    i = math.radians(incidence_deg)
    img = run_job(tmp_path, v, f, [{"cam_pos_m": pos, "R_body_from_cam": R,
                                    "sun_dir": [math.sin(i), -math.cos(i), 0.0]}], albedo=0.3, samples=16)[0]
    centre = img[40:56, 40:56, 0]
    assert centre.mean() == pytest.approx(0.3 * math.cos(i) / math.pi, rel=0.005)


@pytest.mark.parametrize("radius_m,distance_m", [(500.0, 5e4), (500.0, 4e5), (5000.0, 5e4), (5000.0, 4e5)])
def test_float32_scales_render_clean(tmp_path, radius_m, distance_m):
    """1 km and 10 km bodies at 50 km and 400 km: correct flux, no fireflies, no speckle in the interior."""
    v, f = sphere(radius_m)
    pos, R = camera_looking_along_y(distance_m)
    size = 96 if radius_m / distance_m * 1e4 < 40 else 160
    img = run_job(tmp_path, v, f, [{"cam_pos_m": pos, "R_body_from_cam": R, "sun_dir": sun_at_phase(30)}],
                  size=size, samples=16)[0]
    lum = img[..., 0]
    r_px = radius_m / distance_m * 1e4
    if r_px < size / 2 - 2:
        assert lum.sum() * PIXEL_SR == pytest.approx((radius_m / distance_m) ** 2 * _lambert(math.radians(30)), rel=0.01)
    assert lum.max() <= 1.0 / math.pi * 1.001  # nothing brighter than a plate facing the Sun: no fireflies
    # interior pixels vary smoothly: no precision stripes or speckle (deviation from a 3x3 median is
    # far below the signal; faceting of the level-6 icosphere alone is below 1 %)
    from scipy.ndimage import binary_erosion, median_filter

    interior = binary_erosion(img[..., 3] > 0.999, iterations=2) & (lum > 0.2 * lum.max())
    assert interior.sum() > 50
    deviation = np.abs(lum - median_filter(lum, size=3))[interior]
    assert deviation.max() < 0.03 * lum[interior].mean()
