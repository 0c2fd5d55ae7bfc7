"""Two-body propagation from Keplerian elements, vectorised float64.

Elliptic (0 <= e < 1, a > 0) and hyperbolic (e > 1, a < 0 with a = -q/(e-1))
orbits, any mean anomaly. Kepler's equation is solved by Newton iterations
written so that no digits are lost where they usually are:

* near e = 1 and small anomalies, ``E - e sin E`` is evaluated as
  ``(E - sin E) + (1 - e) sin E`` with a series for ``E - sin E``
  (and the hyperbolic analogue ``(sinh H - H) + (e - 1) sinh H``);
* ``cos E - e`` and ``1 - e cos E`` use ``1 - cos E = 2 sin^2(E/2)``;
* elliptic mean anomalies are reduced to [-pi, pi] before solving, so
  |M| ~ 1e4 rad costs only the rounding of the reduction itself.

References: Danby, *Fundamentals of Celestial Mechanics* (2nd ed., 1988),
ch. 6 (starting values); Vallado, *Fundamentals of Astrodynamics and
Applications* (4th ed.), algorithms 2 and 4 (hyperbolic anomaly, perifocal
to inertial rotation).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

TWO_PI = 2.0 * math.pi


def _x_minus_sin(x: np.ndarray) -> np.ndarray:
    """``x - sin(x)`` without cancellation for small |x| (series to x^17)."""
    x = np.asarray(x, dtype=np.float64)
    small = np.abs(x) < 0.5
    out = np.where(small, 0.0, x - np.sin(x))
    xs = np.where(small, x, 0.0)
    x2 = xs * xs
    term = xs * x2 / 6.0
    acc = term.copy()
    for k in range(2, 10):  # terms x^(2k+1)/(2k+1)! with alternating signs
        term = -term * x2 / ((2 * k) * (2 * k + 1))
        acc = acc + term
    return np.where(small, acc, out)


def _sinh_minus_x(x: np.ndarray) -> np.ndarray:
    """``sinh(x) - x`` without cancellation for small |x|."""
    x = np.asarray(x, dtype=np.float64)
    small = np.abs(x) < 0.5
    out = np.where(small, 0.0, np.sinh(np.where(small, 0.0, x)) - x)
    xs = np.where(small, x, 0.0)
    x2 = xs * xs
    term = xs * x2 / 6.0
    acc = term.copy()
    for k in range(2, 10):
        term = term * x2 / ((2 * k) * (2 * k + 1))
        acc = acc + term
    return np.where(small, acc, out)


def reduce_angle(m: np.ndarray) -> np.ndarray:
    """Reduce angles to [-pi, pi]; angles already inside are returned untouched (keeps tiny M exact)."""
    m = np.asarray(m, dtype=np.float64)
    return np.where(np.abs(m) <= math.pi, m, np.remainder(m + math.pi, TWO_PI) - math.pi)


def solve_kepler_elliptic(mean_anomaly: np.ndarray, e: float, tol: float = 1e-15, max_iter: int = 60) -> np.ndarray:
    """Eccentric anomaly E in [-pi, pi] with E - e sin E = M (M reduced first)."""
    m = reduce_angle(mean_anomaly)
    one_minus_e = 1.0 - e
    # Danby's starting value E0 = M + 0.85 e sign(sin M) converges for all e < 1
    big = m + 0.85 * e * np.sign(np.sin(m))
    # for small e the plain M + e sin M start is already close
    E = np.where(e < 0.3, m + e * np.sin(m), big)
    for _ in range(max_iter):
        f = _x_minus_sin(E) + one_minus_e * np.sin(E) - m
        fp = one_minus_e + 2.0 * e * np.sin(0.5 * E) ** 2  # 1 - e cos E
        fpp = e * np.sin(E)
        # Halley step, falling back to Newton where the Halley denominator is poor
        denom = fp - 0.5 * f * fpp / fp
        step = np.where(np.abs(denom) > 0.5 * np.abs(fp), f / denom, f / fp)
        E = np.clip(E - step, -math.pi - 1.0, math.pi + 1.0)
        if np.all(np.abs(step) <= tol * np.maximum(1.0, np.abs(E))):
            break
    return E


def solve_kepler_hyperbolic(mean_anomaly: np.ndarray, e: float, tol: float = 1e-15, max_iter: int = 200) -> np.ndarray:
    """Hyperbolic anomaly H with e sinh H - H = M."""
    m = np.asarray(mean_anomaly, dtype=np.float64)
    e_minus_1 = e - 1.0
    # start: asinh-like guess, log form for large |M| (Vallado alg. 4)
    H = np.where(np.abs(m) > 6.0 * e, np.sign(m) * np.log(2.0 * np.abs(m) / e + 1.8), np.arcsinh(m / e))
    if e_minus_1 < 1e-2:
        # near e = 1 and small M the cubic term dominates, M ~ (e-1) H + H^3/6; cbrt(6M) lies on
        # the convex side of the root, so Newton converges monotonically from it
        H = np.where(np.abs(m) < 1.0, np.cbrt(6.0 * m), H)
    for _ in range(max_iter):
        f = _sinh_minus_x(H) + e_minus_1 * np.sinh(H) - m
        fp = e_minus_1 + 2.0 * e * np.sinh(0.5 * H) ** 2  # e cosh H - 1
        step = f / fp
        step = np.clip(step, -1.0, 1.0)  # damp steps that would overshoot the exponential
        H = H - step
        if np.all(np.abs(step) <= tol * np.maximum(1.0, np.abs(H))):
            break
    return H


def _rotation_perifocal(i: float, omega: float, Omega: float) -> np.ndarray:
    """Matrix from the perifocal frame (P, Q, W) to the frame of the elements."""
    co, so = math.cos(Omega), math.sin(Omega)
    cw, sw = math.cos(omega), math.sin(omega)
    ci, si = math.cos(i), math.sin(i)
    return np.array([
        [co * cw - so * sw * ci, -co * sw - so * cw * ci, so * si],
        [so * cw + co * sw * ci, -so * sw + co * cw * ci, -co * si],
        [sw * si, cw * si, ci],
    ])


def check_elements(a_m: float, e: float, i_rad: float, omega_rad: float, Omega_rad: float, M0_rad: float,
                   mu_m3s2: float) -> None:
    """Validate elements; warn when angles look like degrees passed as radians.

    Raises
    ------
    ValueError
        For e < 0, e = 1, i outside [0, pi], a inconsistent with e, mu <= 0.
    """
    if not all(math.isfinite(x) for x in (a_m, e, i_rad, omega_rad, Omega_rad, M0_rad, mu_m3s2)):
        raise ValueError("orbital elements must be finite")
    if e < 0:
        raise ValueError(f"e = {e}: expected e >= 0")
    if e == 1.0:
        raise ValueError("e = 1: parabolic orbits have no semi-major axis; use e = 1 +/- 1e-9")
    if not 0.0 <= i_rad <= math.pi:
        raise ValueError(f"i = {i_rad} rad: expected 0 <= i <= pi")
    if e < 1 and a_m <= 0:
        raise ValueError(f"a = {a_m} m with e = {e}: an ellipse needs a > 0")
    if e > 1 and a_m >= 0:
        raise ValueError(f"a = {a_m} m with e = {e}: a hyperbola needs a < 0 (a = -q/(e-1))")
    if mu_m3s2 <= 0:
        raise ValueError(f"mu = {mu_m3s2}: expected mu > 0")
    for name, value in (("omega", omega_rad), ("Omega", Omega_rad)):
        if abs(value) > TWO_PI:
            warnings.warn(f"{name} = {value:g} rad exceeds 2*pi: was it given in degrees?", stacklevel=3)


def state_from_elements(a_m, e, i_rad, omega_rad, Omega_rad, M0_rad, mu_m3s2, dt_s):
    """Position and velocity from Keplerian elements after ``dt_s`` seconds.

    Parameters
    ----------
    a_m : float
        Semi-major axis [m]; negative for hyperbolic orbits (a = -q/(e-1)).
    e : float
        Eccentricity, 0 <= e (e != 1).
    i_rad, omega_rad, Omega_rad : float
        Inclination, argument of periapsis, longitude of ascending node [rad].
    M0_rad : float
        Mean anomaly at the epoch of the elements [rad]; any magnitude.
    mu_m3s2 : float
        Gravitational parameter of the central body [m^3 s^-2].
    dt_s : float or array_like
        Time since the epoch [s] (TDB).

    Returns
    -------
    r_m, v_mps : ndarray, shape (..., 3)
        Position [m] and velocity [m/s] in the frame of the elements.
    """
    a_m, e, i_rad, omega_rad, Omega_rad, M0_rad, mu_m3s2 = map(
        float, (a_m, e, i_rad, omega_rad, Omega_rad, M0_rad, mu_m3s2))
    check_elements(a_m, e, i_rad, omega_rad, Omega_rad, M0_rad, mu_m3s2)
    dt = np.asarray(dt_s, dtype=np.float64)
    abs_a = abs(a_m)
    n = math.sqrt(mu_m3s2 / abs_a ** 3)
    if e < 1.0:
        # reduce M0 and n*dt separately so that neither large term loses the other's digits
        m = reduce_angle(reduce_angle(M0_rad) + reduce_angle(n * dt))
        E = solve_kepler_elliptic(m, e)
        s_half2 = 2.0 * np.sin(0.5 * E) ** 2  # 1 - cos E
        sin_e = np.sin(E)
        root = math.sqrt((1.0 - e) * (1.0 + e))
        x = abs_a * ((1.0 - e) - s_half2)
        y = abs_a * root * sin_e
        denom = (1.0 - e) + e * s_half2  # 1 - e cos E
        vx = -abs_a * n * sin_e / denom
        vy = abs_a * n * root * (1.0 - s_half2) / denom
    else:
        m = M0_rad + n * dt
        H = solve_kepler_hyperbolic(m, e)
        c_half2 = 2.0 * np.sinh(0.5 * H) ** 2  # cosh H - 1
        sinh_h = np.sinh(H)
        root = math.sqrt((e - 1.0) * (e + 1.0))
        x = abs_a * ((e - 1.0) - c_half2)
        y = abs_a * root * sinh_h
        denom = (e - 1.0) + e * c_half2  # e cosh H - 1
        vx = -abs_a * n * sinh_h / denom
        vy = abs_a * n * root * (1.0 + c_half2) / denom
    rot = _rotation_perifocal(i_rad, omega_rad, Omega_rad)
    r = np.stack([x, y, np.zeros_like(x)], axis=-1) @ rot.T
    v = np.stack([vx, vy, np.zeros_like(vx)], axis=-1) @ rot.T
    return r, v
