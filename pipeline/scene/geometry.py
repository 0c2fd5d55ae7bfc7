"""Frames, fly-by geometry, body rotation and camera pointing (float64, SI).

Conventions
-----------
* World frame: ICRF (equatorial J2000 axes), heliocentric, metres.
* Ecliptic J2000 -> ICRF: rotation about +x by the J2000 obliquity
  eps = 84381.448 arcsec (IAU 1976, as used by JPL Horizons for "ecliptic").
* Fly-by: the spacecraft's position relative to the body is
  ``r(t) = b + v u (t - t_ca)`` with ``u`` the unit approach direction and
  ``b`` perpendicular to ``u`` with ``|b| = d``, so the minimum distance is
  exactly ``d`` at exactly ``t_ca``. ``b`` lies in the B-plane (normal ``u``):
  ``with_sunnyside`` points ``b`` to the Sun's projection on the B-plane (the
  spacecraft passes over the lit hemisphere), ``with_terminator`` along
  ``u x s`` (over the terminator), ``b_plane_angle`` rotates from the sunny
  side towards the terminator side by the given angle. When ``u`` is within
  1e-9 rad of the Sun direction the projection is undefined: the ICRF north
  pole's projection is used instead (the ecliptic pole if ``u`` is polar) and
  a warning is issued.
* Camera: +z boresight (towards the body centre), +x right, +y down (OpenCV).
  Roll: +x is the component of the spacecraft's velocity relative to the body
  perpendicular to the boresight, so the body's apparent motion against the
  stars is along -x.
* Body rotation (IAU WGCCRE style): pole (alpha0, delta0) in ICRF, prime
  meridian W(t) = W0 + 2 pi (t - t0) / P; ``R_body_from_icrf =
  R3(W) R1(pi/2 - delta0) R3(pi/2 + alpha0)`` with passive rotations Rk.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

OBLIQUITY_J2000_RAD = 84381.448 / 3600.0 * math.pi / 180.0


def passive_rotation(axis: int, angle) -> np.ndarray:
    """Passive (frame) rotation matrices about x (0), y (1) or z (2); ``angle`` may be an array."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    if axis == 0:
        rows = [[one, zero, zero], [zero, c, s], [zero, -s, c]]
    elif axis == 1:
        rows = [[c, zero, -s], [zero, one, zero], [s, zero, c]]
    else:
        rows = [[c, s, zero], [-s, c, zero], [zero, zero, one]]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


ICRF_FROM_ECLIPTIC = passive_rotation(0, -OBLIQUITY_J2000_RAD)


def to_icrf(vectors: np.ndarray, frame: str) -> np.ndarray:
    """Express vectors given in ``frame`` ('ecliptic_j2000' or 'icrf') in ICRF."""
    if frame == "icrf":
        return np.asarray(vectors, dtype=np.float64)
    if frame == "ecliptic_j2000":
        return np.asarray(vectors, dtype=np.float64) @ ICRF_FROM_ECLIPTIC.T
    raise ValueError(f"unknown frame {frame!r}")


def unit(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def radec_to_unit(ra_rad: float, dec_rad: float) -> np.ndarray:
    """Unit vector of right ascension / declination (ICRF)."""
    return np.array([math.cos(dec_rad) * math.cos(ra_rad), math.cos(dec_rad) * math.sin(ra_rad), math.sin(dec_rad)])


def unit_to_radec(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RA in [0, 2 pi) from atan2 (correct in every quadrant and at RA = 0) and Dec in [-pi/2, pi/2]."""
    u = np.asarray(u, dtype=np.float64)
    ra = np.mod(np.arctan2(u[..., 1], u[..., 0]), 2.0 * math.pi)
    dec = np.arctan2(u[..., 2], np.hypot(u[..., 0], u[..., 1]))
    return ra, dec


def b_plane_direction(approach: np.ndarray, sun_dir: np.ndarray, side: str, angle_rad: float = 0.0) -> np.ndarray:
    """Unit impact-parameter direction in the B-plane (normal ``approach``).

    Parameters
    ----------
    approach : (3,) array
        Unit direction of the spacecraft's velocity relative to the body.
    sun_dir : (3,) array
        Unit direction from the body to the Sun.
    side : {'with_sunnyside', 'with_terminator', 'b_plane_angle'}
        See module notes.
    angle_rad : float
        Angle from the sunny side towards the terminator side for ``'b_plane_angle'``.
    """
    u = unit(approach)
    proj = sun_dir - np.dot(sun_dir, u) * u
    if np.linalg.norm(proj) < 1e-9:
        warnings.warn("approach direction is parallel to the Sun direction: the sunny side is undefined; "
                      "using the projection of the ICRF north pole as the reference side", stacklevel=2)
        ref = np.array([0.0, 0.0, 1.0])
        if abs(np.dot(ref, u)) > 1.0 - 1e-9:
            ref = ICRF_FROM_ECLIPTIC @ np.array([0.0, 0.0, 1.0])
        proj = ref - np.dot(ref, u) * u
    sunny = unit(proj)
    term = unit(np.cross(u, sunny))
    if side == "with_sunnyside":
        angle_rad = 0.0
    elif side == "with_terminator":
        angle_rad = math.pi / 2.0
    elif side != "b_plane_angle":
        raise ValueError(f"unknown side {side!r}")
    return math.cos(angle_rad) * sunny + math.sin(angle_rad) * term


def flyby_relative(t_from_ca_s: np.ndarray, approach: np.ndarray, b_dir: np.ndarray, distance_m: float,
                   speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """Spacecraft position and velocity relative to the body: r = d b + v u t, float64."""
    t = np.asarray(t_from_ca_s, dtype=np.float64)[..., None]
    r = distance_m * b_dir + speed_mps * approach * t
    v = np.broadcast_to(speed_mps * approach, r.shape).copy()
    return r, v


def body_from_icrf(pole_ra_rad: float, pole_dec_rad: float, w_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices ICRF -> body-fixed for prime-meridian angles ``w_rad`` (shape (..., 3, 3))."""
    fixed = passive_rotation(0, math.pi / 2.0 - pole_dec_rad) @ passive_rotation(2, math.pi / 2.0 + pole_ra_rad)
    return passive_rotation(2, w_rad) @ fixed


def camera_from_icrf(boresight: np.ndarray, right_hint: np.ndarray) -> np.ndarray:
    """Rotation ICRF -> camera with +z = boresight, +x = ``right_hint`` made perpendicular, +y = z x x."""
    z = unit(boresight)
    x = right_hint - np.sum(right_hint * z, axis=-1, keepdims=True) * z
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        # velocity along the line of sight (only far from CA): fall back to ICRF north for the roll
        fallback = np.cross(z, np.array([0.0, 0.0, 1.0]))
        x = np.where(norm < 1e-12, fallback, x)
        norm = np.linalg.norm(x, axis=-1, keepdims=True)
    x = x / norm
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-2)


def phase_angle(sun_dir: np.ndarray, observer_dir: np.ndarray) -> np.ndarray:
    """Sun-body-observer angle [rad] from unit vectors (atan2 form, accurate near 0 and pi)."""
    cross = np.linalg.norm(np.cross(sun_dir, observer_dir), axis=-1)
    dot = np.sum(sun_dir * observer_dir, axis=-1)
    return np.arctan2(cross, dot)
