"""Per-frame scene geometry from a validated project (no I/O).

All quantities are float64 SI in ICRF unless named otherwise; the table's
keys and units are listed in :data:`COLUMNS` (also written to the stage's
``frames.json`` so the file documents itself).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .geometry import (b_plane_direction, camera_from_icrf, flyby_relative, phase_angle,
                       radec_to_unit, to_icrf, unit)
from .orbit import state_from_elements
from .pointing import apply_errors, pointing_errors
from .sampling import frame_times
from .satellites import COLUMNS as SECONDARY_COLUMNS, barycentre_offset, secondary_columns, secondary_states
from .states import build_ccsds_scene, build_spice_scene, build_states_scene
from .table import SceneError, SceneTable, body_rotation, derived_columns, size_facts

__all__ = ["COLUMNS", "SceneError", "SceneTable", "build_scene", "build_flyby_scene"]

COLUMNS = {
    "t_s": "time from closest approach [s, TDB] (mid-exposure)",
    "exposure_s": "exposure time of the frame [s]",
    "tdb_jd1, tdb_jd2": "two-part TDB Julian date of the frame",
    "body_r_m, body_v_mps": "body heliocentric position [m] and velocity [m/s], ICRF",
    "sc_r_m, sc_v_mps": "spacecraft heliocentric position and velocity, ICRF",
    "rel_r_m, rel_v_mps": "spacecraft minus body, ICRF (formed in float64 before any float32)",
    "sun_dir": "unit vector body -> Sun, ICRF",
    "R_cam_from_icrf": "3x3 rotation ICRF -> camera (+z boresight, +x right, +y down), pointing errors applied",
    "R_cam_from_icrf_nominal": "3x3 rotation ICRF -> camera as commanded (boresight exactly on the body centre)",
    "pointing_error_rad": "error rotation vector in camera axes [rad] (actual = nominal @ Rot(error))",
    "jitter_rate_radps": "angular rate of the line of sight during the exposure, camera axes [rad/s]",
    "R_body_from_icrf": "3x3 rotation ICRF -> body-fixed",
    "R_cam_from_body": "3x3 rotation body-fixed -> camera",
    "cam_pos_body_m": "camera centre in the body-fixed frame [m]",
    "sun_dir_body": "unit vector body -> Sun in the body-fixed frame",
    "distance_m": "camera - body centre distance [m]",
    "phase_rad": "Sun-body-camera phase angle [rad]",
    "apparent_diameter_px": "angular diameter of the volume-equivalent sphere [px]",
    "gsd_m": "ground sample distance at the sub-camera point [m/px]",
}
# a multiple system ([[bodies]]) adds SECONDARY_COLUMNS (pipeline.scene.satellites.COLUMNS)


def approach_direction(enc, body_v_icrf: np.ndarray) -> np.ndarray:
    """Unit approach direction from the encounter settings."""
    if enc.approach == "body_velocity":
        return unit(body_v_icrf)
    if enc.approach == "vector":
        return unit(np.asarray(enc.approach_vector, dtype=np.float64))
    return radec_to_unit(enc.approach_ra, enc.approach_dec)


def build_scene(model, directory=None) -> SceneTable:
    """Compute the per-frame geometry of a project (a fly-by, explicit states, or CCSDS files: ``scene.kind``;
    ``directory`` is the project's folder, where the files of a 'oem' scene are).

    Raises
    ------
    SceneError
        When closest approach lies inside the body.
    """
    if model.scene.kind == "states":
        table = build_states_scene(model)
    elif model.scene.kind == "oem":
        table = build_ccsds_scene(model, directory)
    elif model.scene.kind == "spice":
        table = build_spice_scene(model, directory)
    else:
        return build_flyby_scene(model)
    if model.secondaries:  # a multiple system: the secondaries' orbits about the primary, their attitudes
        secondary_columns(model, table.arrays, *secondary_states(model, table.arrays["t_s"]))
    return table


def build_flyby_scene(model) -> SceneTable:
    """The B-plane fly-by of ``[orbit]`` + ``[encounter]`` sampled by ``[sampling]``."""
    orbit, enc, smp, body = model.orbit, model.encounter, model.sampling, model.body
    radius = 0.5 * body.diameter
    if enc.distance <= radius:
        raise SceneError(f"encounter.distance = {enc.distance:g} m is inside the body "
                         f"(volume-equivalent radius {radius:g} m)")
    t = frame_times(smp.mode, smp.duration, smp.frames, smp.slowmotion_factor, smp.times)
    dt_epoch = enc.date.seconds_since(orbit.epoch) + t
    r_el, v_el = state_from_elements(orbit.a, orbit.e, orbit.i, orbit.omega, orbit.Omega, orbit.M, orbit.mu, dt_epoch)
    body_r, body_v = to_icrf(r_el, orbit.frame), to_icrf(v_el, orbit.frame)
    r_ca, v_ca = state_from_elements(orbit.a, orbit.e, orbit.i, orbit.omega, orbit.Omega, orbit.M, orbit.mu,
                                     enc.date.seconds_since(orbit.epoch))
    body_r_ca, body_v_ca = to_icrf(r_ca, orbit.frame), to_icrf(v_ca, orbit.frame)
    sun_ca = unit(-body_r_ca)
    u = approach_direction(enc, body_v_ca)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        b_dir = b_plane_direction(u, sun_ca, enc.side, enc.b_plane_angle)
    rel_r, rel_v = flyby_relative(t, u, b_dir, enc.distance, enc.speed)
    sun_dir = unit(-body_r)
    secondaries = secondary_states(model, t) if model.secondaries else None
    aim = rel_r  # the nominal boresight: on the primary's centre, or on the system's barycentre
    if model.pointing.target == "barycentre" and secondaries is not None:
        aim = rel_r - barycentre_offset(model, secondaries[0])
    R_nominal = camera_from_icrf(-aim, rel_v)
    theta, jitter = pointing_errors(t.size, model.pointing)
    R_cam = apply_errors(R_nominal, theta)
    epoch_rot = body.rotation_epoch or enc.date
    R_body = body_rotation(body, epoch_rot, enc.date.seconds_since(epoch_rot) + t)
    jd2 = enc.date.jd2 + t / 86400.0
    arrays = {
        "t_s": t, "exposure_s": np.full_like(t, smp.exposure), "tdb_jd1": np.full_like(t, enc.date.jd1), "tdb_jd2": jd2,
        "body_r_m": body_r, "body_v_mps": body_v, "sc_r_m": body_r + rel_r, "sc_v_mps": body_v + rel_v,
        "rel_r_m": rel_r, "rel_v_mps": rel_v, "sun_dir": sun_dir,
        "R_cam_from_icrf": R_cam, "R_cam_from_icrf_nominal": R_nominal, "pointing_error_rad": theta,
        "jitter_rate_radps": jitter, "R_body_from_icrf": R_body,
    }
    derived_columns(model, arrays)
    if secondaries is not None:
        secondary_columns(model, arrays, *secondaries)
    facts = {
        "closest_approach_m": float(enc.distance), "closest_approach_tdb": enc.date.text,
        "min_sampled_distance_m": float(arrays["distance_m"].min()), "frames": int(t.size),
        "heliocentric_distance_au": float(np.linalg.norm(body_r_ca) / 149_597_870_700.0),
        "phase_at_ca_deg": float(math.degrees(phase_angle(sun_ca, b_dir))),
        **size_facts(model, arrays),
        "warnings": [str(w.message) for w in caught],
    }
    return SceneTable(arrays, facts)
