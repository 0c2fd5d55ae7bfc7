"""Secondaries of a multiple system (``[[bodies]]``): Keplerian orbits about the primary, attitudes, eclipses.

Conventions
-----------
* A secondary moves on a two-body Keplerian orbit about the primary's centre (:mod:`.orbit`), with
  ``GM = 4 pi^2 a^3 / P^2`` when the period is given. The primary stays on its own trajectory (the scene's
  body states): its reflex motion about the barycentre, ``m2 / (m1 + m2) x a`` (about 10 m for
  Didymos-Dimorphos), is neglected; the barycentre is used only as a pointing target.
* Masses for the barycentre: equal bulk densities, so ``m_k`` is proportional to the cube of the
  volume-equivalent diameter.
* Frames: ``orbit.frame = 'primary_equator'`` refers the elements to the primary's equator (the inertial
  frame of its pole: x towards the ascending node of its equator on the ICRF equator, z along the pole),
  ``'icrf'`` to the ICRF equator and equinox.
* Synchronous rotation: the secondary's body-fixed +x axis points to the primary and +z along the orbit
  normal (r x v), so the same face always looks at the primary (Dimorphos after DART to first order);
  otherwise its own rotation model (pole, W0 at ``rotation_epoch``, ``rotation_period``) as for the primary.
* Eclipses: the primary's shadow as a cone of the Sun's angular radius (umbra narrowing, penumbra widening
  behind the primary), both bodies as their volume-equivalent spheres (:func:`eclipse_events`).
"""

from __future__ import annotations

import math

import numpy as np

from .geometry import body_from_icrf, unit
from .orbit import state_from_elements

SUN_RADIUS_M = 6.957e8  # IAU 2015 Resolution B3 nominal solar radius


def period_s(orbit) -> float:
    """Orbital period [s]: given, or from ``gm`` by Kepler's third law."""
    if orbit.period is not None:
        return float(orbit.period)
    return 2.0 * math.pi * math.sqrt(orbit.a ** 3 / orbit.gm)


def icrf_from_orbit_frame(primary, orbit) -> np.ndarray:
    """Rotation from the frame the elements refer to into ICRF (3x3)."""
    if orbit.frame == "icrf":
        return np.eye(3)
    # the primary's equatorial frame: body_from_icrf at W = 0 is exactly the node-pole frame
    return body_from_icrf(primary.pole_ra, primary.pole_dec, 0.0).T


def scene_epoch(model):
    """The scene's t = 0 epoch: the encounter date (fly-by) or ``scene.epoch`` (default the first state's)."""
    if model.scene.kind == "flyby":
        return model.encounter.date
    if model.scene.kind == "states":
        return model.scene.epoch or model.scene.states[0].epoch
    return model.scene.epoch


def secondary_states(model, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and velocities of the secondaries relative to the primary (ICRF) and their attitudes.

    Parameters
    ----------
    model : ProjectModel
        A project with ``[[bodies]]`` secondaries.
    t_s : (n,) array
        Frame times [s, TDB] from :func:`scene_epoch`.

    Returns
    -------
    r, v : (n, k, 3) arrays
        Secondary centre minus primary centre [m] and its rate [m/s], ICRF.
    R : (n, k, 3, 3) array
        ``R_sec_from_icrf`` of each secondary.
    """
    from .table import body_rotation

    t = np.asarray(t_s, dtype=np.float64)
    epoch0 = scene_epoch(model)
    primary, secs = model.body, model.secondaries
    r = np.empty((t.size, len(secs), 3))
    v = np.empty_like(r)
    R = np.empty((t.size, len(secs), 3, 3))
    for k, sec in enumerate(secs):
        orb = sec.orbit
        period = period_s(orb)
        mu = 4.0 * math.pi ** 2 * orb.a ** 3 / period ** 2
        dt = t + (epoch0.seconds_since(orb.epoch) if orb.epoch is not None else 0.0)
        r_el, v_el = state_from_elements(orb.a, orb.e, orb.i, orb.omega, orb.Omega, orb.M, mu, dt)
        Q = icrf_from_orbit_frame(primary, orb)
        r[:, k], v[:, k] = r_el @ Q.T, v_el @ Q.T
        if sec.synchronous:
            x = unit(-r[:, k])
            z = unit(np.cross(r[:, k], v[:, k]))
            y = np.cross(z, x)
            R[:, k] = np.stack([x, y, z], axis=-2)
        else:
            epoch_rot = sec.rotation_epoch or epoch0
            R[:, k] = body_rotation(sec, epoch_rot, t + epoch0.seconds_since(epoch_rot))
    return r, v, R


def mass_fractions(model) -> np.ndarray:
    """Mass of each body over the system's (primary first), equal bulk densities assumed."""
    d3 = np.array([b.diameter ** 3 for b in model.all_bodies], dtype=np.float64)
    return d3 / d3.sum()


def barycentre_offset(model, r_sec: np.ndarray) -> np.ndarray:
    """Barycentre minus primary centre [m] (n, 3), from the secondaries' relative positions (n, k, 3)."""
    w = mass_fractions(model)[1:]
    return np.einsum("k,nki->ni", w, r_sec)


def secondary_columns(model, arrays: dict, r: np.ndarray, v: np.ndarray, R: np.ndarray) -> dict:
    """Add the secondaries' columns to a frame table (only for a multiple system; see :data:`COLUMNS`)."""
    R_body = arrays["R_body_from_icrf"]
    arrays.update({
        "sec_r_m": r, "sec_v_mps": v, "R_sec_from_icrf": R,
        # in the primary's body-fixed frame, where the renderers place every mesh
        "sec_pos_body_m": np.einsum("nij,nkj->nki", R_body, r),
        "R_body_from_sec": np.einsum("nij,nkjl->nkil", R_body, np.swapaxes(R, -1, -2)),
        "barycentre_rel_m": barycentre_offset(model, r),
    })
    return arrays


COLUMNS = {
    "sec_r_m, sec_v_mps": "secondaries (frame, body, xyz): centre minus primary centre [m] and rate [m/s], ICRF",
    "R_sec_from_icrf": "secondaries' rotations ICRF -> their body-fixed frames (frame, body, 3, 3)",
    "sec_pos_body_m": "secondaries' centres in the primary's body-fixed frame [m] (frame, body, xyz)",
    "R_body_from_sec": "rotations secondary body-fixed -> primary body-fixed (frame, body, 3, 3)",
    "barycentre_rel_m": "system barycentre minus primary centre [m], ICRF (equal densities)",
}


def shadow_geometry(r_sec: np.ndarray, sun_dir: np.ndarray, sun_distance_m: np.ndarray) -> tuple:
    """Distance behind the primary along the anti-Sun line and distance from that line of each secondary.

    Returns ``(behind, rho)`` [m]: ``behind > 0`` on the night side.
    """
    s = unit(sun_dir)[:, None, :]
    behind = -np.sum(r_sec * s, axis=-1)
    rho = np.linalg.norm(r_sec + behind[..., None] * s, axis=-1)
    return behind, rho


def umbra_clearance(model, k: int, behind, rho, sun_distance_m) -> np.ndarray:
    """Umbral radius at the secondary minus its distance from the axis and its radius [m]: > 0 means the
    volume-equivalent sphere of secondary ``k`` is wholly in the primary's umbra."""
    alpha = SUN_RADIUS_M / np.asarray(sun_distance_m, dtype=np.float64)  # Sun's angular radius [rad]
    r1, r2 = 0.5 * model.body.diameter, 0.5 * model.secondaries[k].diameter
    umbra = r1 - np.maximum(behind, 0.0) * alpha
    return np.where(behind > 0, umbra - rho - r2, -np.inf)


def eclipse_events(model, t_from_s: float, t_to_s: float, k: int = 0, step_s: float | None = None,
                   arrays: dict | None = None) -> list[dict]:
    """Total eclipses of secondary ``k`` by the primary between two scene times (volume-equivalent spheres).

    The orbit is sampled at ``step_s`` (default 1/2000 of the period), the middle of each eclipse (closest
    approach to the shadow axis) refined by golden-section search to 1 ms, and its totality start and end
    by bisection of :func:`umbra_clearance`. The Sun direction and distance are the primary's heliocentric
    state at the frames' linear interpolation (:func:`primary_sun`).

    Returns
    -------
    list of dict
        ``t_mid_s``, ``t_start_s``, ``t_end_s`` (totality, scene seconds), ``rho_min_m``.
    """
    sec = model.secondaries[k]
    step = step_s or period_s(sec.orbit) / 2000.0
    t = np.arange(t_from_s, t_to_s + step, step)

    def clearance(times):
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        r, _, _ = secondary_states(model, times)
        s, d = primary_sun(model, times, arrays)
        behind, rho = shadow_geometry(r[:, k:k + 1], s, d)
        return umbra_clearance(model, k, behind, rho, d[:, None])[:, 0], rho[:, 0], behind[:, 0]

    c, rho, behind = clearance(t)
    events = []
    inside = c > 0
    starts = np.flatnonzero(inside & ~np.r_[False, inside[:-1]])
    for i0 in starts:
        i1 = i0
        while i1 + 1 < t.size and inside[i1 + 1]:
            i1 += 1
        lo, hi = t[max(i0 - 1, 0)], t[min(i1 + 1, t.size - 1)]
        # middle: the minimum of rho on the night side (golden section on a unimodal bracket)
        g = (math.sqrt(5.0) - 1.0) / 2.0
        a, b = lo, hi
        while b - a > 1e-3:
            x1, x2 = b - g * (b - a), a + g * (b - a)
            if clearance(x1)[1][0] < clearance(x2)[1][0]:
                b = x2
            else:
                a = x1
        mid = 0.5 * (a + b)

        def edge(outside, inner):
            for _ in range(60):
                m = 0.5 * (outside + inner)
                if clearance(m)[0][0] > 0:
                    inner = m
                else:
                    outside = m
            return 0.5 * (outside + inner)

        events.append({"t_mid_s": mid, "t_start_s": edge(lo, mid), "t_end_s": edge(hi, mid),
                       "rho_min_m": float(clearance(mid)[1][0])})
    return events


def primary_sun(model, t_s: np.ndarray, arrays: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit primary -> Sun direction (n, 3) and heliocentric distance [m] (n,) at scene times ``t_s``.

    Fly-by scenes propagate the primary's heliocentric orbit; the other kinds interpolate the frame table
    ``arrays`` linearly (sufficient over an eclipse: the Sun direction turns by ~1e-7 rad/s at 1 au).
    """
    from .geometry import to_icrf

    t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
    if model.scene.kind != "flyby":
        if arrays is None:
            raise ValueError("primary_sun: a non-fly-by scene needs its frame table (arrays)")
        r = np.stack([np.interp(t, arrays["t_s"], arrays["body_r_m"][:, i]) for i in range(3)], axis=-1)
    else:
        o, enc = model.orbit, model.encounter
        r_el, _ = state_from_elements(o.a, o.e, o.i, o.omega, o.Omega, o.M, o.mu, enc.date.seconds_since(o.epoch) + t)
        r = to_icrf(r_el, o.frame)
    d = np.linalg.norm(r, axis=-1)
    return -r / d[:, None], d
