"""Which part of the truth surface the mission observed: lit and seen by at least one camera.

A surface sample counts as observed in a frame when it faces the camera, projects inside the image, is
not hidden by nearer surface (occlusion) and faces the Sun without surface between it and the Sun
(shadow). Occlusion and shadow are tested with z-buffers of the dense samples themselves: a camera
ray and a Sun ray through each raster cell, ``raster`` cells across the body (perspective for the
camera, orthographic for the Sun). The tolerance of the depth test is two cells, the resolution of
the test; the samples must be dense enough to cover every cell (the raster is reduced when they are not).
"""

from __future__ import annotations

import numpy as np


def _zbuffer_front(u: np.ndarray, v: np.ndarray, depth: np.ndarray, cell: float, tol) -> np.ndarray:
    """Mask of points within ``tol`` (scalar or per point) of the nearest depth in their (u, v) cell."""
    iu = np.floor((u - u.min()) / cell).astype(np.int64)
    iv = np.floor((v - v.min()) / cell).astype(np.int64)
    key = iu * (iv.max() + 1) + iv
    nearest = np.full(int(key.max()) + 1, np.inf)
    np.minimum.at(nearest, key, depth)
    return depth <= nearest[key] + tol


def effective_raster(n_samples: int, raster: int, per_cell: float = 6.0) -> int:
    """Raster size such that a visible hemisphere of ``n_samples`` puts ~``per_cell`` samples in a cell."""
    return int(max(8, min(raster, np.sqrt(n_samples / 2.0 / per_cell / (np.pi / 4.0)))))


def lit_mask(points: np.ndarray, normals: np.ndarray, sun_dir: np.ndarray, raster: int, extent: float) -> np.ndarray:
    """Samples facing the Sun and not shadowed (orthographic z-buffer along the Sun direction)."""
    s = sun_dir / np.linalg.norm(sun_dir)
    a = np.cross(s, [0.0, 0.0, 1.0] if abs(s[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(s, a)
    cell = extent / raster
    cos = normals @ s
    front = _zbuffer_front(points @ a, points @ b, -(points @ s), cell, _slope_tolerance(cell, cos))
    return front & (cos > 0.0)


def _slope_tolerance(cell_m: float, cos: np.ndarray) -> np.ndarray:
    """Depth tolerance: two cells, grown where the surface is seen at a grazing angle (depth varies
    by about cell / cos(incidence) across one cell there)."""
    return 2.0 * cell_m / np.maximum(np.abs(cos), 0.05)


def seen_mask(points: np.ndarray, normals: np.ndarray, R_cam_from_body: np.ndarray, centre: np.ndarray,
              intr, raster: int, extent: float) -> np.ndarray:
    """Samples facing the camera, inside its image and not occluded (perspective z-buffer)."""
    cam = (points - centre) @ R_cam_from_body.T
    z = cam[:, 2]
    ahead = z > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ahead, intr.f_px * cam[:, 0] / z + intr.cx, -1.0)
        v = np.where(ahead, intr.f_px * cam[:, 1] / z + intr.cy, -1.0)
    inside = ahead & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    to_cam = centre - points
    cos = np.einsum("ij,ij->i", normals, to_cam) / np.linalg.norm(to_cam, axis=1)
    facing = cos > 0.0
    out = inside & facing
    if not out.any():
        return out
    distance = float(np.linalg.norm(centre))
    cell_m = extent / raster
    # angular cell: the body's size over the raster at its distance (independent of the image pixels)
    ang = cell_m / distance
    front = _zbuffer_front(cam[out, 0] / z[out], cam[out, 1] / z[out], z[out], ang, _slope_tolerance(cell_m, cos[out]))
    out[np.nonzero(out)[0][~front]] = False
    return out


def observed(points: np.ndarray, normals: np.ndarray, scene: dict, frames: list[int], intr,
             raster: int) -> tuple[np.ndarray, np.ndarray]:
    """(observed, seen) masks over ``frames``: observed = seen and lit in the same frame."""
    extent = float(np.ptp(points, axis=0).max())
    raster = effective_raster(len(points), raster)
    seen_any = np.zeros(len(points), bool)
    obs_any = np.zeros(len(points), bool)
    for k in frames:
        seen = seen_mask(points, normals, scene["R_cam_from_body"][k], scene["cam_pos_body_m"][k], intr, raster, extent)
        seen_any |= seen
        if seen.any():
            lit = lit_mask(points, normals, scene["sun_dir_body"][k], raster, extent)
            obs_any |= seen & lit
    return obs_any, seen_any
