"""Alignment of a reconstruction to the truth's body-fixed frame: a similarity x_body = s A x_model + T.

Plain Umeyama on camera centres is degenerate on a straight fly-by (collinear centres leave the roll
about the track free), so the rotation comes from the camera *orientations*: each registered camera
gives A_k = R_body,k^T R_model,k, averaged on SO(3) with outliers dropped; scale and translation then
follow from the centres by linear least squares (well posed for collinear centres). ICP on the surface
(exact point-to-triangle correspondences, trimmed) refines the similarity; Umeyama (1991, IEEE TPAMI
13(4)) solves each ICP step.
"""

from __future__ import annotations

import numpy as np


def project_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to M (Frobenius norm)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] of (..., 3, 3) rotation matrices."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.arctan2(0.5 * np.linalg.norm(skew, axis=-1), (tr - 1.0) / 2.0)  # accurate near 0 (arccos is not)


def from_cameras(R_model: np.ndarray, centres_model: np.ndarray, R_body: np.ndarray,
                 centres_body: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, A, T) from matched cameras: rotations model->camera and body->camera, centres."""
    A_k = np.einsum("kji,kjl->kil", R_body, R_model)  # R_body^T R_model per camera
    A = project_so3(A_k.sum(axis=0))
    for _ in range(3):  # drop cameras whose orientation disagrees (a mis-registered frame)
        err = rotation_angle(np.einsum("ji,kjl->kil", A, A_k))
        keep = err <= max(3.0 * np.median(err), 1e-9)
        A = project_so3(A_k[keep].sum(axis=0))
    y = centres_model @ A.T
    yc, bc = y - y.mean(axis=0), centres_body - centres_body.mean(axis=0)
    denom = float((yc * yc).sum())
    s = float((yc * bc).sum() / denom) if denom > 0 else 1.0
    T = centres_body.mean(axis=0) - s * y.mean(axis=0)
    return s, A, T


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity dst ~ s R src + t (Umeyama 1991)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    R = U @ D @ Vt
    var = (xs * xs).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


def apply(s: float, A: np.ndarray, T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """x_body = s A x + T for rows of ``points``."""
    return s * points @ A.T + T


def icp(points: np.ndarray, truth, s: float, A: np.ndarray, T: np.ndarray, iterations: int = 60,
        trim: float = 0.9, max_points: int = 5_000, seed: int = 0, tol: float = 1e-3,
        exact_below: float = np.inf, abs_tol: float = 1e-4) -> tuple[float, np.ndarray, np.ndarray, dict]:
    """Refine the rotation and translation of (s, A, T) by trimmed rigid ICP against the truth surface.

    Each step pairs the points (model frame) with their exact closest points on ``truth`` (a
    MeshDistance) and fits a rigid motion to the ``trim`` share with the smallest distances. The scale
    stays the camera-based one: with a free scale, one-sided ICP of a partial model shrinks it onto a
    patch of the surface. Correspondences of points farther than ``exact_below`` from the surface may be
    approximate (any nearby surface point pulls a far-off model in as well, and much faster). It stops
    when the trimmed rms changes by less than ``tol`` of itself plus ``abs_tol`` [m] (a model already on
    the surface would otherwise chase rounding for every iteration).
    """
    rng = np.random.default_rng(seed)
    pts = points if len(points) <= max_points else points[rng.choice(len(points), max_points, replace=False)]
    history = []
    it = 0
    for it in range(iterations):
        cur = apply(s, A, T, pts)
        d, q, _ = truth.query(cur, exact_below=exact_below)
        keep = d <= np.quantile(d, trim)
        history.append(float(np.sqrt(np.mean(d[keep] ** 2))))
        if keep.sum() < 6:
            break
        _, dR, dt = rigid(cur[keep], q[keep])
        A, T = dR @ A, dR @ T + dt
        if len(history) > 1 and abs(history[-2] - history[-1]) <= tol * history[-1] + abs_tol:
            break
    return s, A, T, {"iterations": it + 1, "rms_first_m": history[0] if history else None,
                     "rms_last_m": history[-1] if history else None}


def rigid(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares rigid motion dst ~ R src + t (Umeyama without scale)."""
    _, R, _ = umeyama(src, dst)
    return 1.0, R, dst.mean(axis=0) - R @ src.mean(axis=0)


def camera_errors(s: float, A: np.ndarray, T: np.ndarray, R_model: np.ndarray, centres_model: np.ndarray,
                  R_body: np.ndarray, centres_body: np.ndarray) -> dict:
    """Per-camera position error [m] and rotation error [deg] after alignment."""
    pos = np.linalg.norm(apply(s, A, T, centres_model) - centres_body, axis=1)
    R_est = np.einsum("kij,lj->kil", R_model, A)  # R_model A^T: body -> camera
    rot = np.degrees(rotation_angle(np.einsum("kji,kjl->kil", R_est, R_body)))
    return {"position_error_m_mean": float(pos.mean()), "position_error_m_max": float(pos.max()),
            "rotation_error_deg_mean": float(rot.mean()), "rotation_error_deg_max": float(rot.max()),
            "per_frame": [{"position_m": float(p), "rotation_deg": float(r)} for p, r in zip(pos, rot)]}
