"""Star field: cone search against a brute-force scan, gnomonic projection, poles and RA wrap-around.

Reference for the projection: the gnomonic (tangent-plane) standard coordinates
xi = cos d sin(a - a0) / cos c, eta = (cos d0 sin d - sin d0 cos d cos(a - a0)) / cos c,
cos c = sin d0 sin d + cos d0 cos d cos(a - a0) (Calabretta & Greisen 2002, A&A 395, 1077, TAN).
V from Gaia G and BP-RP: Riello et al. 2021, A&A 649, A3, table C.2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.scene.stars import g_minus_v, load_catalogue, stars_in_view

W, H, F = 640, 512, 700.0  # ~49 x 40 deg field


def _camera(ra_deg: float, dec_deg: float, roll_east: bool = True) -> np.ndarray:
    """R_icrf_from_cam for boresight (ra, dec): +x = west (-east), +y = south (-north), i.e. north up, east left."""
    a, d = math.radians(ra_deg), math.radians(dec_deg)
    z = np.array([math.cos(d) * math.cos(a), math.cos(d) * math.sin(a), math.sin(d)])
    east = np.array([-math.sin(a), math.cos(a), 0.0])
    north = np.cross(z, east)
    return np.column_stack([-east, -north, z])


def _brute_force(R: np.ndarray) -> set[int]:
    cat = load_catalogue()
    cam = cat.xyz @ R
    ok = cam[:, 2] > 0
    u = W / 2 + F * cam[ok, 0] / cam[ok, 2]
    v = H / 2 + F * cam[ok, 1] / cam[ok, 2]
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    return set(cat.source_id[ok][inside].tolist())


@pytest.mark.parametrize("ra,dec", [(0.0, 0.0), (359.99, 10.0), (0.01, -20.0), (123.4, 89.999), (200.0, -90.0),
                                    (279.23, 38.78), (45.0, 60.0)])
def test_cone_search_equals_brute_force(ra, dec):
    R = _camera(ra, dec)
    found = stars_in_view(R, W, H, F, W / 2, H / 2)
    assert set(found.source_id.tolist()) == _brute_force(R)
    assert len(found) > 100  # a 49 x 40 deg field always holds hundreds of G < 10 stars
    assert np.all(np.diff(found.g) >= 0)


def test_projection_matches_gnomonic_formula_across_ra_zero():
    ra0, dec0 = 0.0, 5.0
    found = stars_in_view(_camera(ra0, dec0), W, H, F, W / 2, H / 2)
    cat = load_catalogue()
    index = {sid: k for k, sid in enumerate(cat.source_id.tolist())}
    k = np.array([index[s] for s in found.source_id.tolist()])
    a, d = cat.ra_rad[k], cat.dec_rad[k]
    a0, d0 = math.radians(ra0), math.radians(dec0)
    cos_c = math.sin(d0) * np.sin(d) + math.cos(d0) * np.cos(d) * np.cos(a - a0)
    xi = np.cos(d) * np.sin(a - a0) / cos_c
    eta = (math.cos(d0) * np.sin(d) - math.sin(d0) * np.cos(d) * np.cos(a - a0)) / cos_c
    np.testing.assert_allclose(found.u, W / 2 - F * xi, atol=1e-8)  # east to the left
    np.testing.assert_allclose(found.v, H / 2 - F * eta, atol=1e-8)  # north up
    assert np.any(np.degrees(a) > 350) and np.any(np.degrees(a) < 10)  # the field straddles RA = 0


def test_pixel_convention_centre_is_half_integer():
    cat = load_catalogue()
    k = int(np.argmin(cat.g[cat.source_id > 0]))
    k = np.flatnonzero(cat.source_id > 0)[k]
    R = _camera(math.degrees(cat.ra_rad[k]), math.degrees(cat.dec_rad[k]))
    found = stars_in_view(R, 101, 101, 1000.0, 50.5, 50.5)
    first = list(found.source_id).index(cat.source_id[k])
    assert found.u[first] == pytest.approx(50.5, abs=1e-9) and found.v[first] == pytest.approx(50.5, abs=1e-9)


def test_known_bright_stars_have_plausible_v():
    cat = load_catalogue()
    # Vega (HIP 91262, V = 0.03) and Deneb (HIP 102098, V = 1.25) come from Hipparcos: V ~ Hp within 0.1 mag
    for hip, v_ref in ((91262, 0.03), (102098, 1.25)):
        k = np.flatnonzero(cat.source_id == -hip)
        assert k.size == 1 and abs(cat.v[k[0]] - v_ref) < 0.1


def test_g_minus_v_polynomial_and_clipping():
    assert g_minus_v(0.0) == pytest.approx(-0.02704)
    x = 1.0
    assert g_minus_v(x) == pytest.approx(-0.02704 + 0.01424 - 0.2156 + 0.01426)
    assert g_minus_v(9.0) == g_minus_v(5.0) and g_minus_v(-3.0) == g_minus_v(-0.5)


def test_narrow_field_pointing_at_empty_sky_returns_empty_arrays():
    found = stars_in_view(_camera(10.0, 10.0), 8, 8, 1e6, 4.0, 4.0)  # 1.6 arcsec field
    assert len(found) == 0 and found.u.shape == (0,)
