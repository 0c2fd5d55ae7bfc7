"""Pointing errors: a constant bias, per-frame random errors and a jitter rate, all seeded.

The nominal camera looks at the body centre (see :mod:`pipeline.scene.geometry`).
The actual camera is the nominal one rotated by a small rotation vector
``theta = (theta_x, theta_y, 0)`` expressed in camera axes:
``R_icrf<-cam,actual = R_icrf<-cam,nominal @ Rot(theta)``. A rotation about +x
moves the scene along image y, one about +y along image x. Jitter is a
per-frame angular rate (random direction in the image plane, the given
magnitude) for the renderer's smear model.
"""

from __future__ import annotations

import numpy as np


def rotation_from_vector(theta: np.ndarray) -> np.ndarray:
    """Rodrigues rotation matrices for rotation vectors ``theta`` (..., 3) [rad]."""
    theta = np.asarray(theta, dtype=np.float64)
    angle = np.linalg.norm(theta, axis=-1)[..., None, None]
    k = np.zeros(theta.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -theta[..., 2], theta[..., 1], -theta[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = theta[..., 2], -theta[..., 1], theta[..., 0]
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def pointing_errors(frames: int, pointing) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame error rotation vectors (n, 3) [rad] and jitter rates (n, 3) [rad/s], camera axes."""
    rng = np.random.default_rng(pointing.seed)
    theta = np.zeros((frames, 3))
    theta[:, 0] = pointing.bias_x + pointing.random_sigma * rng.standard_normal(frames)
    theta[:, 1] = pointing.bias_y + pointing.random_sigma * rng.standard_normal(frames)
    direction = rng.uniform(0.0, 2.0 * np.pi, frames)
    jitter = np.zeros((frames, 3))
    jitter[:, 0], jitter[:, 1] = pointing.jitter_rate * np.cos(direction), pointing.jitter_rate * np.sin(direction)
    return theta, jitter


def apply_errors(R_cam_from_icrf_nominal: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Actual ICRF -> camera rotations from nominal ones and error rotation vectors."""
    return np.swapaxes(rotation_from_vector(theta), -1, -2) @ R_cam_from_icrf_nominal
