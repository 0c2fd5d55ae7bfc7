"""Two-body propagation against an independent 50-digit mpmath solution of Kepler's equation.

Reference: Kepler's equation solved with mpmath.findroot at 50 significant digits, positions and
velocities from the textbook perifocal formulas (Vallado, 4th ed., algs. 2/4 and eq. 2-92..2-97).
Tolerances from the issue: position <= max(1 mm, 1e-11 scale) in ordinary cases, <= 1e-9 scale for
|e - 1| < 1e-3 or |M| >= 100 (scale = a for ellipses, |r| for hyperbolae).
"""

from __future__ import annotations

import math
import warnings

import mpmath as mp
import numpy as np
import pytest

from pipeline.scene.orbit import state_from_elements

MU = 1.32712440018e20
A = 2.46e11


def _reference(a, e, i, w, O, M0, mu, dt):
    mp.mp.dps = 50
    a, e, i, w, O, M0, mu, dt = (mp.mpf(x) for x in (a, e, i, w, O, M0, mu, dt))
    n = mp.sqrt(mu / abs(a) ** 3)
    M = M0 + n * dt
    if e < 1:
        M = M - 2 * mp.pi * mp.floor((M + mp.pi) / (2 * mp.pi))
        E = mp.findroot(lambda E: E - e * mp.sin(E) - M, M + 0.85 * e * mp.sign(mp.sin(M)) if e > 0.5 else M,
                        tol=mp.mpf(10) ** -45, maxsteps=1000)
        x, y = a * (mp.cos(E) - e), a * mp.sqrt(1 - e * e) * mp.sin(E)
        d = 1 - e * mp.cos(E)
        vx, vy = -a * n * mp.sin(E) / d, a * n * mp.sqrt(1 - e * e) * mp.cos(E) / d
    else:
        H0 = mp.asinh(M / e) if abs(M) < 6 * e else mp.sign(M) * mp.log(2 * abs(M) / e + mp.mpf(1.8))
        H = mp.findroot(lambda H: e * mp.sinh(H) - H - M, H0, tol=mp.mpf(10) ** -45, maxsteps=1000)
        aa = abs(a)
        x, y = aa * (e - mp.cosh(H)), aa * mp.sqrt(e * e - 1) * mp.sinh(H)
        d = e * mp.cosh(H) - 1
        vx, vy = -aa * n * mp.sinh(H) / d, aa * n * mp.sqrt(e * e - 1) * mp.cosh(H) / d
    cO, sO, cw, sw, ci, si = mp.cos(O), mp.sin(O), mp.cos(w), mp.sin(w), mp.cos(i), mp.sin(i)
    R = mp.matrix([[cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si],
                   [sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si],
                   [sw * si, cw * si, ci]])
    r, v = R * mp.matrix([x, y, 0]), R * mp.matrix([vx, vy, 0])
    return np.array([float(c) for c in r]), np.array([float(c) for c in v])


ECCENTRICITIES = [0.0, 1e-12, 0.38, 0.9, 0.99, 0.999999, 1.000001, 1.5, 20.0]
ANOMALIES = [1e-9, 0.3, math.pi - 1e-7, math.pi, 2.5, 1e4, -1e4]
INCLINATIONS = [0.0, 0.7, math.pi]


@pytest.mark.parametrize("e", ECCENTRICITIES)
@pytest.mark.parametrize("M", ANOMALIES)
@pytest.mark.parametrize("inc", INCLINATIONS)
def test_position_and_velocity_match_mpmath(e, M, inc):
    a = A if e < 1 else -A * 0.3
    r, v = state_from_elements(a, e, inc, 0.5, 1.2, M, MU, 0.0)
    r_ref, v_ref = _reference(a, e, inc, 0.5, 1.2, M, MU, 0.0)
    scale = a if e < 1 else float(np.linalg.norm(r_ref))
    hard = abs(e - 1) < 1e-3 or abs(M) >= 100
    limit = 1e-9 * scale if hard else max(1e-3, 1e-11 * scale)
    assert np.linalg.norm(r - r_ref) <= limit
    vscale = float(np.linalg.norm(v_ref))
    assert np.linalg.norm(v - v_ref) <= (1e-9 if hard else 1e-11) * vscale + 1e-9


def test_vectorised_dt_matches_scalar_calls():
    dt = np.linspace(-3e7, 3e7, 7)
    r, v = state_from_elements(A, 0.38, 0.06, 5.57, 1.28, 3.43, MU, dt)
    assert r.shape == (7, 3) and v.shape == (7, 3)
    for k, t in enumerate(dt):
        r1, v1 = state_from_elements(A, 0.38, 0.06, 5.57, 1.28, 3.43, MU, t)
        np.testing.assert_allclose(r[k], r1, rtol=1e-14)


def test_energy_and_angular_momentum_conserved_over_many_orbits():
    dt = np.linspace(0, 50 * 2 * math.pi * math.sqrt(A**3 / MU), 101)
    r, v = state_from_elements(A, 0.9, 0.3, 1.0, 2.0, 0.1, MU, dt)
    energy = 0.5 * np.sum(v * v, axis=1) - MU / np.linalg.norm(r, axis=1)
    np.testing.assert_allclose(energy, -MU / (2 * A), rtol=1e-11)
    h = np.linalg.norm(np.cross(r, v), axis=1)
    np.testing.assert_allclose(h, math.sqrt(MU * A * (1 - 0.81)), rtol=1e-11)


@pytest.mark.parametrize("args,why", [
    ((A, -0.1, 0, 0, 0, 0), "e >= 0"), ((A, 1.0, 0, 0, 0, 0), "parabolic"), ((A, 0.5, 4.0, 0, 0, 0), "0 <= i <= pi"),
    ((-A, 0.5, 0, 0, 0, 0), "a > 0"), ((A, 1.5, 0, 0, 0, 0), "a < 0"),
])
def test_invalid_elements(args, why):
    with pytest.raises(ValueError, match=why):
        state_from_elements(*args, MU, 0.0)


def test_degrees_given_as_radians_warns():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state_from_elements(A, 0.3, 0.1, 319.3, 73.2, 0.0, MU, 0.0)
    assert any("degrees" in str(w.message) for w in caught)
