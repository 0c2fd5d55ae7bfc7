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
    """The frame table of an explicit-state scene (``scene.kind = 'states'``).

    Raises
    ------
    SceneError
        When a camera sits inside the body (closer to its centre than the volume-equivalent radius).
    """
    scene = model.scene
    states = scene.states
    epoch0 = scene.epoch or states[0].epoch
    t = np.array([s.epoch.seconds_since(epoch0) for s in states], dtype=np.float64)
    cams = [state_attitude(s, scene.attitude, scene.camera_axes, f"scene.states[{k}]") for k, s in enumerate(states)]
    bodies = [body_from_icrf(s.body_pole_ra, s.body_pole_dec, s.body_prime_meridian)
              if s.body_pole_ra is not None else None for s in states]
    return frame_table(
        model, epoch0, t, np.array([s.epoch.jd1 for s in states]), np.array([s.epoch.jd2 for s in states]),
        np.array([s.sc_position for s in states], dtype=np.float64),
        np.array([s.sc_velocity for s in states], dtype=np.float64),
        np.array([s.body_position for s in states], dtype=np.float64),
        np.array([s.body_velocity for s in states], dtype=np.float64),
        cams, bodies, [s.epoch.text for s in states], kind="states", where="scene.states")


def frame_table(model, epoch0, t, jd1, jd2, sc_r, sc_v, body_r, body_v, cams, bodies, labels, kind: str,
                where: str, notes: list[str] = ()) -> SceneTable:
    """The frame table from per-frame states; ``cams``/``bodies``: given ``R_cam_from_icrf``/``R_body_from_icrf``
    per frame, or None (boresight on the body centre; the ``[body]`` rotation model)."""
    body, smp = model.body, model.sampling
    n = t.size
    rel_r, rel_v = sc_r - body_r, sc_v - body_v
    radius = 0.5 * body.diameter
    distance = np.linalg.norm(rel_r, axis=-1)
    inside = np.flatnonzero(distance <= radius)
    if inside.size:
        k = int(inside[0])
        raise SceneError(f"{where}[{k}]: the spacecraft is {distance[k]:g} m from the body centre, inside the "
                         f"body (volume-equivalent radius {radius:g} m)")
    if np.any(np.linalg.norm(body_r, axis=-1) == 0):
        raise SceneError(f"{where}: a body at the Sun's centre has no Sun direction")
    R_nominal = np.empty((n, 3, 3))
    pointed = 0
    for k in range(n):
        R = cams[k]
        if R is None:
            R = camera_from_icrf(-rel_r[k:k + 1], rel_v[k:k + 1])[0]
            pointed += 1
        R_nominal[k] = R
    theta, jitter = pointing_errors(n, model.pointing)
    R_cam = apply_errors(R_nominal, theta)
    epoch_rot = body.rotation_epoch or epoch0
    R_body = body_rotation(body, epoch_rot, t + epoch0.seconds_since(epoch_rot))
    for k in range(n):
        if bodies[k] is not None:
            R_body[k] = bodies[k]
    sun_dir = unit(-body_r)
    arrays = {
        "t_s": t, "exposure_s": np.full_like(t, smp.exposure), "tdb_jd1": jd1, "tdb_jd2": jd2,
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
    inst = model.instrument
    half_fov = math.degrees(math.atan(0.5 * math.hypot(inst.width, inst.height) * inst.pixel_pitch
                                      / inst.focal_length))
    warnings = list(notes)
    missed = np.flatnonzero(off > half_fov)
    if missed.size:
        warnings.append(f"{missed.size} of {n} frames have the body centre outside the field of view "
                        f"(boresight {off.max():.3g} deg from it, half diagonal {half_fov:.3g} deg)")
    facts = {
        "scene_kind": kind,
        "closest_approach_m": float(distance[k_min]), "closest_approach_tdb": labels[k_min],
        "min_sampled_distance_m": float(distance.min()), "frames": n,
        "heliocentric_distance_au": float(np.linalg.norm(body_r[k_min]) / AU_M),
        "phase_at_ca_deg": float(math.degrees(phase_angle(sun_dir[k_min], -to_body[k_min]))),
        "boresight_off_body_deg_max": float(off.max()),
        "frames_pointed_at_body": pointed,
        **size_facts(model, arrays),
        "warnings": warnings,
    }
    return SceneTable(arrays, facts)


def build_ccsds_scene(model, directory) -> SceneTable:
    """The frame table of a scene from CCSDS files (``scene.kind = 'oem'``): ``[sampling]`` times around
    ``scene.epoch``, states from the OEMs, attitudes from the AEMs (or pointing / the rotation model)."""
    from pathlib import Path

    from ..timescales import astropy_time
    from .ccsds import CcsdsError, interpolate_attitude, interpolate_states, parse_aem, parse_oem
    from .sampling import frame_times

    scene, smp = model.scene, model.sampling
    if directory is None:
        raise SceneError("scene.kind = 'oem': the project's folder is needed to read its files")
    epoch0 = scene.epoch
    t = frame_times(smp.mode, smp.duration, smp.frames, smp.slowmotion_factor, smp.times)
    notes: list[str] = []

    def read(name: str, parser, what: str):
        path = Path(directory) / getattr(scene, name)
        try:
            text = path.read_text("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"scene.{name} = {getattr(scene, name)!r}: cannot read it ({exc.__class__.__name__})") from None
        try:
            data = parser(text, f"scene.{name}")
        except CcsdsError as exc:
            raise SceneError(str(exc)) from None
        notes.extend(data.notes)
        return data

    try:
        sc = read("sc_oem", parse_oem, "spacecraft")
        bd = read("body_oem", parse_oem, "body")
        sc_r, sc_v = interpolate_states(sc, epoch0.jd1, epoch0.jd2, t, "scene.sc_oem")
        body_r, body_v = interpolate_states(bd, epoch0.jd1, epoch0.jd2, t, "scene.body_oem")
        cams = [None] * t.size
        if scene.camera_aem:
            att = read("camera_aem", parse_aem, "camera")
            R = interpolate_attitude(att, epoch0.jd1, epoch0.jd2, t, "scene.camera_aem")
            cams = [camera_from_icrf_given(R[k], scene.camera_axes) for k in range(t.size)]
        bodies = [None] * t.size
        if scene.body_aem:
            att = read("body_aem", parse_aem, "body")
            R = interpolate_attitude(att, epoch0.jd1, epoch0.jd2, t, "scene.body_aem")
            bodies = list(R)
    except CcsdsError as exc:
        raise SceneError(str(exc)) from None
    time_cls = astropy_time()
    jd2 = epoch0.jd2 + t / 86400.0
    labels = list(time_cls(np.full_like(t, epoch0.jd1), jd2, format="jd", scale="tdb").isot)
    return frame_table(model, epoch0, t, np.full_like(t, epoch0.jd1), jd2, sc_r, sc_v, body_r, body_v, cams,
                       bodies, [f"{x} TDB" for x in labels], kind="oem", where="scene", notes=notes)


def camera_from_icrf_given(R_b_from_icrf: np.ndarray, axes: str) -> np.ndarray:
    """This project's ``R_cam_from_icrf`` from an AEM's ICRF -> camera-frame rotation in ``axes`` terms."""
    from .attitude import OPENCV_FROM_AXES

    return OPENCV_FROM_AXES[axes] @ R_b_from_icrf


def build_spice_scene(model, directory) -> SceneTable:
    """The frame table of a scene from SPICE kernels (``scene.kind = 'spice'``): ``[sampling]`` times around
    ``scene.epoch``; SPK states, CK/FK attitudes (or pointing / the rotation model); see :mod:`.spice`."""
    from .sampling import frame_times
    from .spice import SpiceSceneError, et_of, spice_states

    scene, smp = model.scene, model.sampling
    if directory is None:
        raise SceneError("scene.kind = 'spice': the project's folder is needed to read its kernels")
    epoch0 = scene.epoch
    t = frame_times(smp.mode, smp.duration, smp.frames, smp.slowmotion_factor, smp.times)
    jd2 = epoch0.jd2 + t / 86400.0
    jd1 = np.full_like(t, epoch0.jd1)
    try:
        sc_r, sc_v, body_r, body_v, R_cam, R_body = spice_states(scene, directory, et_of(jd1, jd2))
    except SpiceSceneError as exc:
        raise SceneError(str(exc)) from None
    from .attitude import OPENCV_FROM_AXES

    cams = [None] * t.size if R_cam is None else [OPENCV_FROM_AXES[scene.camera_axes] @ R for R in R_cam]
    bodies = [None] * t.size if R_body is None else list(R_body)
    from ..timescales import astropy_time

    labels = list(astropy_time()(jd1, jd2, format="jd", scale="tdb").isot)
    return frame_table(model, epoch0, t, jd1, jd2, sc_r, sc_v, body_r, body_v, cams, bodies,
                       [f"{x} TDB" for x in labels], kind="spice", where="scene",
                       notes=["SPICE J2000 taken as ICRF (NAIF's convention); geometric states (no light time)"])
