"""Scenes from explicit states (``scene.kind = 'states'``): one frame per given state.

Each state gives the spacecraft and body heliocentric ICRF positions (and velocities) at an epoch, the
camera attitude (matrix, quaternion or angle-axis; see :mod:`pipeline.scene.attitude`) or none (then the
boresight is on the body centre, +x along the relative velocity, as in a fly-by), and optionally the
body's attitude (pole RA/Dec and prime-meridian angle at that epoch; otherwise the ``[body]`` rotation
model with W0 at ``body.rotation_epoch``, default ``scene.epoch``). The frame table has the same columns
as a fly-by's (:data:`pipeline.scene.compute.COLUMNS`), so every later stage works unchanged; ``t_s`` is
the time from ``scene.epoch`` (default: the first state's epoch).
"""

from __future__ import annotations

import math

import numpy as np

from .attitude import state_attitude
from .table import SceneError, SceneTable, body_rotation, derived_columns, size_facts
from .geometry import body_from_icrf, camera_from_icrf, phase_angle, unit
from .pointing import apply_errors, pointing_errors

AU_M = 149_597_870_700.0


def build_states_scene(model) -> SceneTable:
    """The frame table of an explicit-state scene.

    Raises
    ------
    SceneError
        When a camera sits inside the body (closer to its centre than the volume-equivalent radius).
    """
    scene, body, smp = model.scene, model.body, model.sampling
    states = scene.states
    n = len(states)
    epoch0 = scene.epoch or states[0].epoch
    t = np.array([s.epoch.seconds_since(epoch0) for s in states], dtype=np.float64)
    sc_r = np.array([s.sc_position for s in states], dtype=np.float64)
    body_r = np.array([s.body_position for s in states], dtype=np.float64)
    sc_v = np.array([s.sc_velocity for s in states], dtype=np.float64)
    body_v = np.array([s.body_velocity for s in states], dtype=np.float64)
    rel_r, rel_v = sc_r - body_r, sc_v - body_v
    radius = 0.5 * body.diameter
    distance = np.linalg.norm(rel_r, axis=-1)
    inside = np.flatnonzero(distance <= radius)
    if inside.size:
        k = int(inside[0])
        raise SceneError(f"scene.states[{k}]: the spacecraft is {distance[k]:g} m from the body centre, inside the "
                         f"body (volume-equivalent radius {radius:g} m)")
    if np.any(np.linalg.norm(body_r, axis=-1) == 0):
        raise SceneError("scene.states: a body at the Sun's centre has no Sun direction")
    R_nominal = np.empty((n, 3, 3))
    pointed = []
    for k, s in enumerate(states):
        R = state_attitude(s, scene.attitude, scene.camera_axes, f"scene.states[{k}]")
        if R is None:
            R = camera_from_icrf(-rel_r[k:k + 1], rel_v[k:k + 1])[0]
            pointed.append(k)
        R_nominal[k] = R
    theta, jitter = pointing_errors(n, model.pointing)
    R_cam = apply_errors(R_nominal, theta)
    epoch_rot = body.rotation_epoch or epoch0
    R_body = body_rotation(body, epoch_rot, np.array([s.epoch.seconds_since(epoch_rot) for s in states]))
    for k, s in enumerate(states):
        if s.body_pole_ra is not None:
            R_body[k] = body_from_icrf(s.body_pole_ra, s.body_pole_dec, s.body_prime_meridian)
    sun_dir = unit(-body_r)
    arrays = {
        "t_s": t, "exposure_s": np.full_like(t, smp.exposure),
        "tdb_jd1": np.array([s.epoch.jd1 for s in states]), "tdb_jd2": np.array([s.epoch.jd2 for s in states]),
        "body_r_m": body_r, "body_v_mps": body_v, "sc_r_m": sc_r, "sc_v_mps": sc_v,
        "rel_r_m": rel_r, "rel_v_mps": rel_v, "sun_dir": sun_dir,
        "R_cam_from_icrf": R_cam, "R_cam_from_icrf_nominal": R_nominal, "pointing_error_rad": theta,
        "jitter_rate_radps": jitter, "R_body_from_icrf": R_body,
    }
    derived_columns(model, arrays)
    k_min = int(np.argmin(distance))
    # angle between the boresight and the body centre: a given attitude may not look at the body at all
    to_body = unit(-rel_r)
    off = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", R_cam[:, 2, :], to_body), -1.0, 1.0)))
    half_fov = math.degrees(math.atan(0.5 * math.hypot(model.instrument.width, model.instrument.height)
                                      * model.instrument.pixel_pitch / model.instrument.focal_length))
    warnings = []
    missed = np.flatnonzero(off > half_fov)
    if missed.size:
        warnings.append(f"{missed.size} of {n} frames have the body centre outside the field of view "
                        f"(boresight {off.max():.3g} deg from it, half diagonal {half_fov:.3g} deg)")
    facts = {
        "scene_kind": "states",
        "closest_approach_m": float(distance[k_min]), "closest_approach_tdb": states[k_min].epoch.text,
        "min_sampled_distance_m": float(distance.min()), "frames": n,
        "heliocentric_distance_au": float(np.linalg.norm(body_r[k_min]) / AU_M),
        "phase_at_ca_deg": float(math.degrees(phase_angle(sun_dir[k_min], to_body[k_min] * -1.0))),
        "boresight_off_body_deg_max": float(off.max()),
        "frames_pointed_at_body": len(pointed),
        **size_facts(model, arrays),
        "warnings": warnings,
    }
    return SceneTable(arrays, facts)
