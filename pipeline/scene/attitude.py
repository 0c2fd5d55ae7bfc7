"""Attitude conversions: rotation matrices, quaternions, angle-axis, and the camera-axis conventions.

One rotation, three spellings (all float64):

* a matrix ``R`` (rows),
* a unit quaternion ``q = [w, x, y, z]`` (scalar first) with ``R`` given by the standard (Hamilton,
  SPICE ``q2m``) formula, i.e. ``R`` rotates a vector by ``2 acos(w)`` about ``(x, y, z)``,
* an angle-axis ``[angle, x, y, z]``: ``R`` rotates a vector by ``angle`` about the axis (right-handed).

What ``R`` maps is stated separately (``scene.attitude``): ``icrf_to_camera`` means ``v_cam = R v_icrf``
(Orekit's ``Attitude.getRotation().applyTo``, SPICE's C-matrix); ``camera_to_icrf`` means
``v_icrf = R v_cam`` (the columns of ``R`` are the camera axes in ICRF).

Camera axes (``scene.camera_axes``) are converted to this project's camera frame (OpenCV: +z boresight,
+x right, +y down) by a fixed matrix: Blender/OpenGL cameras look along -z with +y up; SISPO 0.2.0's
``spacecraft.angleaxis`` describes a camera with +x forward and +z up, which SISPO turned into Blender's
axes with the quaternion ``Rotation(0.5, 0.5, -0.5, -0.5)`` (sispo/sim/sim.py:296-310 at tag 0.2.0).
"""

from __future__ import annotations

import math

import numpy as np

# rows: the project's (OpenCV) camera axes written in the other convention's axes
OPENCV_FROM_AXES = {
    "opencv": np.eye(3),
    "blender": np.diag([1.0, -1.0, -1.0]),
    # sispo +x (boresight) -> opencv +z, sispo +z (up) -> opencv -y, sispo +y (left) -> opencv -x
    "sispo": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
}


class AttitudeError(ValueError):
    """An attitude that is not a rotation (one line, names what is wrong)."""


def matrix_from_quaternion(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``[w, x, y, z]`` (standard formula; accepts (..., 4))."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = np.moveaxis(q, -1, 0)
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


def quaternion_from_matrix(R) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (w >= 0) of rotation matrices (..., 3, 3) (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k, m in enumerate(flat):
        tr = np.trace(m)
        cand = np.array([tr, m[0, 0], m[1, 1], m[2, 2]])
        i = int(np.argmax(cand))
        if i == 0:
            w = 0.5 * math.sqrt(1.0 + tr)
            q = [w, (m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w)]
        elif i == 1:
            x = 0.5 * math.sqrt(1.0 + 2 * m[0, 0] - tr)
            q = [(m[2, 1] - m[1, 2]) / (4 * x), x, (m[0, 1] + m[1, 0]) / (4 * x), (m[0, 2] + m[2, 0]) / (4 * x)]
        elif i == 2:
            y = 0.5 * math.sqrt(1.0 + 2 * m[1, 1] - tr)
            q = [(m[0, 2] - m[2, 0]) / (4 * y), (m[0, 1] + m[1, 0]) / (4 * y), y, (m[1, 2] + m[2, 1]) / (4 * y)]
        else:
            z = 0.5 * math.sqrt(1.0 + 2 * m[2, 2] - tr)
            q = [(m[1, 0] - m[0, 1]) / (4 * z), (m[0, 2] + m[2, 0]) / (4 * z), (m[1, 2] + m[2, 1]) / (4 * z), z]
        q = np.asarray(q)
        out[k] = q if q[0] >= 0 else -q
    return out.reshape(R.shape[:-2] + (4,))


def matrix_from_angle_axis(angle: float, axis) -> np.ndarray:
    """Matrix rotating vectors by ``angle`` [rad] about ``axis`` (normalised here; a zero axis is an error)."""
    a = np.asarray(axis, dtype=np.float64)
    norm = float(np.linalg.norm(a))
    if not norm > 0 or not math.isfinite(norm):
        raise AttitudeError(f"angle-axis: the axis {list(a)} has no direction")
    a = a / norm
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def check_rotation(R, what: str, tol: float = 1e-6) -> np.ndarray:
    """``R`` as float64 after checking it is a proper rotation (orthonormal within ``tol``, det +1)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise AttitudeError(f"{what}: expected a finite 3x3 matrix")
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > tol:
        raise AttitudeError(f"{what}: not a rotation matrix (|R R^T - I| = {err:.2g} > {tol:g})")
    if np.linalg.det(R) < 0:
        raise AttitudeError(f"{what}: determinant -1 (a reflection, not a rotation: check the axis order)")
    return R


def unit_quaternion(q, what: str, tol: float = 1e-3) -> np.ndarray:
    """``q`` normalised, after checking its norm is within ``tol`` of 1 (a far-off norm means a wrong input)."""
    q = np.asarray(q, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or abs(norm - 1.0) > tol:
        raise AttitudeError(f"{what}: |q| = {norm:.6g}, expected a unit quaternion [w, x, y, z]")
    return q / norm


def camera_from_icrf(R, attitude: str, axes: str) -> np.ndarray:
    """The project's ``R_cam_from_icrf`` (OpenCV camera) from a rotation given in ``attitude``/``axes`` terms."""
    R = np.asarray(R, dtype=np.float64)
    if attitude == "camera_to_icrf":
        R = R.T
    elif attitude != "icrf_to_camera":
        raise ValueError(f"unknown attitude convention {attitude!r}")
    return OPENCV_FROM_AXES[axes] @ R


def state_attitude(state, attitude: str, axes: str, where: str) -> np.ndarray | None:
    """``R_cam_from_icrf`` of one :class:`~pipeline.project.schema.StateFrame`, or None when it gives none."""
    if state.camera_matrix is not None:
        R = check_rotation(state.camera_matrix, f"{where}.camera_matrix")
    elif state.camera_quaternion is not None:
        R = matrix_from_quaternion(unit_quaternion(state.camera_quaternion, f"{where}.camera_quaternion"))
    elif state.camera_angle_axis is not None:
        angle, *axis = state.camera_angle_axis
        R = matrix_from_angle_axis(angle, axis)
    else:
        return None
    return camera_from_icrf(R, attitude, axes)
