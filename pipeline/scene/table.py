"""The frame table shared by every scene kind: its container, and the columns derived from the states.

Kept apart from :mod:`pipeline.scene.compute` (fly-by) and :mod:`pipeline.scene.states` (explicit
states) so both build the same table without importing each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import body_from_icrf, phase_angle, unit


class SceneError(ValueError):
    """The scenario is impossible (e.g. closest approach inside the body)."""


@dataclass
class SceneTable:
    """Per-frame arrays (see :data:`COLUMNS`) and scalar facts of the encounter."""

    arrays: dict[str, np.ndarray]
    facts: dict[str, float | str]


def body_rotation(body, epoch_rot, seconds_from_epoch_rot: np.ndarray) -> np.ndarray:
    """``R_body_from_icrf`` of the body's rotation model at TDB seconds from ``epoch_rot`` (its W0 epoch)."""
    w = body.prime_meridian + 2.0 * math.pi * np.asarray(seconds_from_epoch_rot, dtype=np.float64) / body.rotation_period
    return body_from_icrf(body.pole_ra, body.pole_dec, w)


def derived_columns(model, arrays: dict) -> dict:
    """Complete a frame table from its states (``body_r_m``, ``rel_r_m``, ``R_cam_from_icrf``,
    ``R_body_from_icrf``, ...): the body-fixed views, distance, phase, apparent size and GSD.

    Shared by every scene kind so that later stages see the same columns whatever gave the states.
    """
    inst, body = model.instrument, model.body
    radius = 0.5 * body.diameter
    rel_r, R_body, sun_dir = arrays["rel_r_m"], arrays["R_body_from_icrf"], arrays["sun_dir"]
    distance = np.linalg.norm(rel_r, axis=-1)
    focal_px = inst.focal_length / inst.pixel_pitch
    arrays.update({
        "R_cam_from_body": arrays["R_cam_from_icrf"] @ np.swapaxes(R_body, -1, -2),
        "cam_pos_body_m": np.einsum("nij,nj->ni", R_body, rel_r),
        "sun_dir_body": np.einsum("nij,nj->ni", R_body, sun_dir),
        "distance_m": distance, "phase_rad": phase_angle(sun_dir, unit(rel_r)),
        "apparent_diameter_px": 2.0 * np.arcsin(np.minimum(1.0, radius / distance)) * focal_px,
        "gsd_m": (distance - radius) / focal_px,
    })
    return arrays


def size_facts(model, arrays: dict) -> dict:
    """Facts on the body's apparent size over the frames."""
    inst = model.instrument
    d = arrays["apparent_diameter_px"]
    return {
        "max_apparent_diameter_px": float(d.max()), "min_apparent_diameter_px": float(d.min()),
        "body_fills_frame_frames": int(np.sum(d >= min(inst.width, inst.height))),
        "sub_pixel_frames": int(np.sum(d < 1.0)),
    }
