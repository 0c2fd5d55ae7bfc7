"""A multiple system's secondaries masked out of the primary's reconstruction (truth silhouettes).

Each frame's mask is the secondary's silhouette as the simulated camera saw it, rasterised from its truth
mesh at its true pose (the scene stage's ``sec_pos_body_m`` / ``R_body_from_sec``): where the secondary is
nearer the camera than the primary its whole silhouette, where it is behind only the part outside the
primary's silhouette (the primary is what the camera saw there). The mask is grown by ``grow_px`` so that the
secondary's PSF-blurred edge goes too. Pinhole projection: with ``[optics]`` distortion the silhouettes are
off by the distortion's displacement, which ``grow_px`` must then cover.
"""

from __future__ import annotations

import numpy as np

GROW_PX = 3


SUPERSAMPLE = 4


def _silhouette(points_cam: np.ndarray, faces: np.ndarray, f_px: float, cx: float, cy: float, width: int,
                height: int) -> np.ndarray:
    """Silhouette (bool (h, w)) of a mesh in camera coordinates: the pixels it covers at least half of.

    Rasterised at :data:`SUPERSAMPLE` x the resolution inside the mesh's projected box (OpenCV fills every
    sub-pixel a triangle touches, a fattening of one sub-pixel only) and reduced by coverage >= 1/2.
    """
    import cv2

    mask = np.zeros((height, width), dtype=bool)
    z = points_cam[:, 2]
    if np.any(z <= 0):  # a body reaching behind the camera: its silhouette is unbounded, mask the frame
        mask[:] = True
        return mask
    u = cx + f_px * points_cam[:, 0] / z
    v = cy + f_px * points_cam[:, 1] / z
    x0, y0 = max(0, int(np.floor(u.min())) - 1), max(0, int(np.floor(v.min())) - 1)
    x1, y1 = min(width, int(np.ceil(u.max())) + 1), min(height, int(np.ceil(v.max())) + 1)
    if x1 <= x0 or y1 <= y0:
        return mask
    s = SUPERSAMPLE
    fine = np.zeros(((y1 - y0) * s, (x1 - x0) * s), dtype=np.uint8)
    # sub-pixel (m, n) of the window covers [m, m + 1) / s: its centre at (m + 0.5) / s; 4 fractional bits
    uv = np.stack([(u - x0) * s - 0.5, (v - y0) * s - 0.5], axis=-1)
    cv2.fillPoly(fine, list(np.rint(uv[faces] * 16.0).astype(np.int32)), 1, lineType=cv2.LINE_8, shift=4)
    cover = fine.reshape(y1 - y0, s, x1 - x0, s).mean(axis=(1, 3))
    mask[y0:y1, x0:x1] = cover >= 0.5
    return mask


def secondary_masks(arrays: dict, primary: tuple, secondaries: list, intr, names: list[str],
                    grow_px: int = GROW_PX) -> dict[str, np.ndarray]:
    """Per frame name (``f0012``), the boolean mask of the pixels showing a secondary.

    Parameters
    ----------
    arrays : dict
        The scene stage's frame table (with the secondaries' columns).
    primary : (vertices, faces)
        The primary's truth mesh (body frame, [m]).
    secondaries : list of (vertices, faces)
        Each secondary's truth mesh (its own body frame, [m]), in ``[[bodies]]`` order.
    intr : Intrinsics
        The camera (pinhole focal length and principal point in pixels).
    """
    import cv2

    out = {}
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1)) if grow_px else None
    for name in names:
        k = int(name[1:])
        R, c = arrays["R_cam_from_body"][k], arrays["cam_pos_body_m"][k]
        view = (intr.f_px, intr.cx, intr.cy, intr.width, intr.height)
        primary_sil = None
        mask = np.zeros((intr.height, intr.width), dtype=bool)
        for j, (v, f) in enumerate(secondaries):
            p, Rs = arrays["sec_pos_body_m"][k, j], arrays["R_body_from_sec"][k, j]
            sil = _silhouette((v @ Rs.T + p - c) @ R.T, f, *view)
            if np.linalg.norm(p - c) > np.linalg.norm(c):  # behind the primary: the primary hides part of it
                if primary_sil is None:
                    primary_sil = _silhouette((primary[0] - c) @ R.T, primary[1], *view)
                sil &= ~primary_sil
            mask |= sil
        if kernel is not None and mask.any():
            mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
        out[name] = mask
    return out
