"""Alignment through shared feature tracks: a reconstruction against the triangulation from exact poses.

Every model of a stage run comes from the same COLMAP database, so a 3D point of an SfM model and a
point of the exact-pose triangulation that share 2D observations (image name, keypoint index) are the
same surface point. A robust similarity between those pairs aligns the SfM *structure* to the body
frame even when its cameras are poorly determined: under weak perspective (narrow field of view, body
far away) SfM camera poses can be off by hundreds of metres and tenths of a degree while the structure
is as accurate as the exact-pose triangulation (measured on the 320x256 test fly-by: 5.4 m median error
either way, against 86 m after the camera-based alignment).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .align import umeyama


def _observations(rec) -> dict[tuple[str, int], int]:
    names = {image_id: rec.image(image_id).name for image_id in rec.reg_image_ids()}
    out = {}
    for pid, point in rec.points3D.items():
        for el in point.track.elements:
            if el.image_id in names:
                out[(names[el.image_id], el.point2D_idx)] = pid
    return out


def common_points(src_dir: Path, ref_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Corresponding 3D points (src model frame, reference frame) through shared observations."""
    import pycolmap

    src, ref = pycolmap.Reconstruction(str(src_dir)), pycolmap.Reconstruction(str(ref_dir))
    ref_obs = _observations(ref)
    votes: dict[int, list[int]] = {}
    for key, pid in _observations(src).items():
        if key in ref_obs:
            votes.setdefault(pid, []).append(ref_obs[key])
    a, b = [], []
    for pid, cands in votes.items():
        best = max(set(cands), key=cands.count)
        a.append(np.asarray(src.points3D[pid].xyz))
        b.append(np.asarray(ref.points3D[best].xyz))
    return np.array(a).reshape(-1, 3), np.array(b).reshape(-1, 3)


def from_tracks(src_dir: Path, ref_dir: Path, rounds: int = 6) -> dict | None:
    """Similarity (s, A, T) mapping the src model onto the reference, with outliers (3x median) dropped.

    Returns None with fewer than 6 common points.
    """
    a, b = common_points(src_dir, ref_dir)
    if len(a) < 6:
        return None
    return mirror_check(a, b, rounds)


def mirror_check(a: np.ndarray, b: np.ndarray, rounds: int = 6) -> dict:
    """Robust similarity b ~ s A a + T between corresponding points, and whether ``a`` is a mirror image.

    A depth-reversed (mirror) model -- the weak-perspective ambiguity of a narrow field of view -- fits
    the reference far better with a reflection than with any rotation: ``mirrored`` when the reflected
    fit's median residual is below half the proper one. Any reflection will do (a reflection composed
    with a rotation is every other reflection), so the model's z is negated.
    """
    s, A, T, resid, keep = _robust(a, b, rounds)
    mirror = _robust(a * np.array([1.0, 1.0, -1.0]), b, rounds)
    mirror_median = float(np.median(mirror[3][mirror[4]]))
    proper_median = float(np.median(resid[keep]))
    return {"s": float(s), "A": A, "T": T, "common_points": int(len(a)), "inliers": int(keep.sum()),
            "residual_median_m": proper_median, "mirror_residual_median_m": mirror_median,
            "mirrored": bool(mirror_median < 0.5 * proper_median)}


def _robust(a: np.ndarray, b: np.ndarray, rounds: int):
    keep = np.ones(len(a), bool)
    for _ in range(rounds):
        s, A, T = umeyama(a[keep], b[keep])
        resid = np.linalg.norm(s * a @ A.T + T - b, axis=1)
        keep = resid <= max(3.0 * np.median(resid), 1e-12)
    return s, A, T, resid, keep
