"""Navigation knowledge: seeded errors of the known camera poses (pipeline/scene/navigation.py)."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pipeline.project.io import project_from_raw
from pipeline.scene.compute import build_scene
from pipeline.scene.navigation import knowledge

EXAMPLE = Path(__file__).resolve().parents[1] / "resources" / "examples" / "quick.sispo"


def _project(nav: dict | None):
    """quick.sispo with its [navigation] table replaced by ``nav`` (None: no table at all)."""
    raw = tomllib.loads(EXAMPLE.read_text("utf-8"))
    raw.pop("navigation", None)
    if nav is not None:
        raw["navigation"] = nav
    return project_from_raw(copy.deepcopy(raw), EXAMPLE)


@pytest.fixture(scope="module")
def arrays():
    return build_scene(_project(None).model).arrays


def test_a_navigation_table_turns_it_on_and_its_absence_leaves_it_off():
    assert not _project(None).model.navigation.enabled
    assert _project({"position_sigma": "2 km"}).model.navigation.enabled
    assert not _project({"enabled": False}).model.navigation.enabled


def test_zero_sigmas_give_the_true_poses(arrays):
    k = knowledge(arrays, _project({"attitude_sigma": "0 arcsec", "position_sigma": "0 m"}).model.navigation)
    np.testing.assert_array_equal(k.R_cam_from_body, arrays["R_cam_from_body"])
    np.testing.assert_array_equal(k.cam_pos_body_m, arrays["cam_pos_body_m"])


def test_the_errors_follow_their_sigmas(arrays):
    nav = _project({"attitude_sigma": "10 arcsec", "position_sigma": "0 m", "position_noise": "50 m"}).model.navigation
    k = knowledge(arrays, nav)
    n = len(arrays["t_s"])
    # rotations stay orthonormal
    eye = np.einsum("nij,nkj->nik", k.R_cam_from_body, k.R_cam_from_body)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(3), eye.shape), atol=1e-12)
    # attitude: the angle of a 3-axis Gaussian error has RMS sigma*sqrt(3); 40 frames -> ~11 % standard error
    rms = np.sqrt(np.mean(k.attitude_error_rad ** 2))
    assert rms == pytest.approx(nav.attitude_sigma * np.sqrt(3), rel=0.35)
    # the recorded error is the angle between known and true
    rel = np.einsum("nji,njk->nik", k.R_cam_from_body, arrays["R_cam_from_body"])
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    np.testing.assert_allclose(angle, k.attitude_error_rad, atol=1e-9)
    assert np.sqrt(np.mean(k.position_error_m ** 2)) == pytest.approx(50 * np.sqrt(3), rel=0.35)
    assert k.position_error_m.shape == (n,)


def test_the_orbit_determination_error_is_one_offset_for_the_fly_by(arrays):
    nav = _project({"position_sigma": "1 km", "attitude_sigma": "0 arcsec", "seed": 5}).model.navigation
    k = knowledge(arrays, nav)
    offsets = k.cam_pos_body_m - arrays["cam_pos_body_m"]
    np.testing.assert_allclose(offsets, np.broadcast_to(offsets[0], offsets.shape), atol=1e-6)
    again = knowledge(arrays, nav)
    np.testing.assert_array_equal(again.cam_pos_body_m, k.cam_pos_body_m)  # seeded
    other = knowledge(arrays, _project({"position_sigma": "1 km", "seed": 6}).model.navigation)
    assert not np.allclose(other.cam_pos_body_m, k.cam_pos_body_m)


def test_along_track_error_lies_along_the_relative_velocity(arrays):
    nav = _project({"position_sigma": "0 m", "along_track_sigma": "1 km", "attitude_sigma": "0 arcsec"}).model.navigation
    k = knowledge(arrays, nav)
    offset = k.cam_pos_body_m[0] - arrays["cam_pos_body_m"][0]
    i = int(np.argmin(np.abs(arrays["t_s"])))
    v = arrays["R_body_from_icrf"][i] @ arrays["rel_v_mps"][i]
    cos = abs(offset @ v) / np.linalg.norm(offset) / np.linalg.norm(v)
    assert cos == pytest.approx(1.0, abs=1e-9)
