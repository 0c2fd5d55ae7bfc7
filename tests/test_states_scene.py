"""Explicit-state scenes: the three attitude spellings agree, conventions are what the docs say, bad input fails.

Reference: scipy's Rotation (independent of pipeline.scene.attitude) for quaternion/angle-axis/matrix
equivalence; the geometry is checked against hand-built states (camera 10 km from the body on +x).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.project import ProjectError
from pipeline.project.io import project_from_raw
from pipeline.scene.compute import build_scene

BODY_R = [1.5e11, 2.0e10, -3.0e9]
BASE = {
    "schema_version": 1,
    "body": {"name": "b", "diameter": "500 m"},
    "scene": {"kind": "states", "states": []},
    "instrument": {"width": 64, "height": 48, "pixel_pitch": "10 um", "focal_length": "100 mm", "aperture": "2 cm"},
    "reconstruction": {"enabled": False},
}


def _state(**extra) -> dict:
    s = {"epoch": "2020-01-01T00:00:00 TDB", "body_position": [f"{x!r} m" for x in BODY_R],
         "sc_position": [f"{x + (1e4 if k == 0 else 0.0)!r} m" for k, x in enumerate(BODY_R)]}
    s.update(extra)
    return s


def _project(states, tmp_path, **scene):
    raw = copy.deepcopy(BASE)
    raw["scene"].update(states=states, **scene)
    return project_from_raw(raw, tmp_path / "p.sispo")


def test_a_states_scene_needs_no_orbit_or_encounter_and_points_at_the_body(tmp_path):
    p = _project([_state(), _state(epoch="2020-01-01T00:00:10 TDB")], tmp_path)
    assert p.model.orbit is None and p.model.sampling.frames == 2
    a = build_scene(p.model).arrays
    assert np.allclose(a["t_s"], [0.0, 10.0])
    assert np.allclose(a["distance_m"], 1e4)
    assert np.allclose(a["R_cam_from_icrf"][0][2], [-1.0, 0.0, 0.0])  # boresight from +x towards the body
    assert np.allclose(a["cam_pos_body_m"][0], a["R_body_from_icrf"][0] @ [1e4, 0, 0])


def test_matrix_quaternion_and_angle_axis_give_the_same_camera(tmp_path):
    rot = Rotation.from_rotvec([0.3, -1.1, 0.7])
    R = rot.as_matrix()
    x, y, z, w = rot.as_quat()  # scipy: scalar last
    angle = float(np.linalg.norm(rot.as_rotvec()))
    axis = rot.as_rotvec() / angle
    spellings = [{"camera_matrix": R.tolist()}, {"camera_quaternion": [w, x, y, z]},
                 {"camera_angle_axis": [f"{math.degrees(angle)!r} deg", *axis]}]
    for attitude, expected in (("icrf_to_camera", R), ("camera_to_icrf", R.T)):
        got = [build_scene(_project([_state(**s)], tmp_path, attitude=attitude).model).arrays["R_cam_from_icrf"][0]
               for s in spellings]
        for g in got:
            assert np.allclose(g, expected, atol=1e-12)


def test_camera_axes_conventions(tmp_path):
    # a Blender camera (-z forward, +y up) whose axes are the ICRF axes looks along -z_ICRF with +y_ICRF up
    a = build_scene(_project([_state(camera_matrix=np.eye(3).tolist())], tmp_path, camera_axes="blender")
                    .model).arrays
    assert np.allclose(a["R_cam_from_icrf"][0][2], [0, 0, -1]) and np.allclose(a["R_cam_from_icrf"][0][1], [0, -1, 0])
    # a SISPO camera (+x forward, +z up)
    a = build_scene(_project([_state(camera_matrix=np.eye(3).tolist())], tmp_path, camera_axes="sispo")
                    .model).arrays
    assert np.allclose(a["R_cam_from_icrf"][0][2], [1, 0, 0]) and np.allclose(a["R_cam_from_icrf"][0][1], [0, 0, -1])


def test_body_attitude_per_state_overrides_the_rotation_model(tmp_path):
    s = _state(body_pole_ra="30 deg", body_pole_dec="60 deg", body_prime_meridian="10 deg")
    a = build_scene(_project([s], tmp_path).model).arrays
    # IAU: R3(W) R1(90 - dec) R3(90 + ra) (passive) = transpose of the active intrinsic ZXZ rotation
    active = Rotation.from_euler("ZXZ", [math.radians(90 + 30), math.radians(30), math.radians(10)]).as_matrix()
    assert np.allclose(a["R_body_from_icrf"][0], active.T, atol=1e-12)


@pytest.mark.parametrize("extra,why", [
    ({"camera_matrix": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "reflection"),
    ({"camera_matrix": [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]}, "not a rotation matrix"),
    ({"camera_quaternion": [1.0, 0.1, 0.0, 0.0]}, "unit quaternion"),
    ({"camera_angle_axis": ["10 deg", 0, 0, 0]}, "no direction"),
    ({"camera_matrix": np.eye(3).tolist(), "camera_quaternion": [1, 0, 0, 0]}, "one camera attitude"),
    ({"body_pole_ra": "1 deg"}, "go together"),
])
def test_bad_attitudes_are_refused_at_validation(tmp_path, extra, why):
    with pytest.raises(ProjectError, match=why):
        _project([_state(**extra)], tmp_path)


def test_states_out_of_order_and_missing_sections_are_refused(tmp_path):
    with pytest.raises(ProjectError, match="time order"):
        _project([_state(epoch="2020-01-01T00:00:10 TDB"), _state()], tmp_path)
    with pytest.raises(ProjectError, match="at least one"):
        _project([], tmp_path)
    raw = copy.deepcopy(BASE)
    raw["scene"] = {"kind": "flyby"}
    raw["sampling"] = {"duration": "10 s", "frames": 2}
    with pytest.raises(ProjectError, match="orbit: required"):
        project_from_raw(raw, tmp_path / "p.sispo")


def test_a_camera_inside_the_body_is_a_scene_error(tmp_path):
    from pipeline.scene.compute import SceneError

    s = _state(sc_position=[f"{x + (100.0 if k == 0 else 0.0)!r} m" for k, x in enumerate(BODY_R)])
    with pytest.raises(SceneError, match="inside the body"):
        build_scene(_project([s], tmp_path).model)
