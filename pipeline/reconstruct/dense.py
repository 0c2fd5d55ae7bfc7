"""CPU dense stereo: OpenCV semi-global matching on rectified frame pairs with the recovered poses.

For each registered frame the partner is the later frame whose viewing direction (from the sparse
cloud's centre) differs by closest to ``dense_baseline`` (10 degrees by default). A narrow-angle camera looking at a
body far away sees disparities of hundreds of pixels and, after rectification, the body moved off the
frame; so the rectified principal points are chosen per image to put the sparse cloud's centre in the
middle of both rectified frames, which makes the disparity search range small and known from the sparse
points. SGBM's own left-right check (``disp12MaxDiff``) rejects inconsistent pixels; a box gate on the
sparse cloud and a two-pair support test during voxel fusion remove the rest.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .frames import Intrinsics

MAX_FUSED = 400_000  # fused points at most: Poisson and normals cost grow with them, detail does not


def choose_pairs(centres: np.ndarray, centre: np.ndarray, baseline_rad: float, max_pairs: int,
                 max_scale: float = 1.25) -> list[tuple[int, int]]:
    """Index pairs (i, j), j > i in frame order, whose view directions differ by about ``baseline_rad``
    and whose distances to the body differ by at most ``max_scale``.

    The distance test matters on a fly-by: far from closest approach the view direction turns slowly,
    and the frame at the wanted angle can be several times nearer (measured on the Didymos example:
    600 km paired with 170 km), a change of scale that rectification cannot remove and that gave
    disparity spans of thousands of pixels.
    """
    rel = centres - centre
    dist = np.linalg.norm(rel, axis=1)
    dirs = rel / dist[:, None]
    pairs = []
    for i in range(len(dirs) - 1):
        ang = np.arccos(np.clip(dirs[i + 1:] @ dirs[i], -1.0, 1.0))
        ratio = dist[i + 1:] / dist[i]
        cost = np.where((ratio <= max_scale) & (ratio >= 1.0 / max_scale), np.abs(ang - baseline_rad), np.inf)
        j = int(np.argmin(cost))
        if np.isfinite(cost[j]) and 0.4 * baseline_rad <= ang[j] <= 2.5 * baseline_rad:
            pairs.append((i, i + 1 + j))
    if len(pairs) > max_pairs:
        keep = np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int)
        pairs = [pairs[k] for k in sorted(set(keep))]
    return pairs


def facing_points(points: np.ndarray, view_dirs: np.ndarray | None, centres: list[np.ndarray],
                  min_cos: float = 0.5, min_points: int = 20) -> np.ndarray:
    """The sparse points observed from the side of every camera centre in ``centres``.

    A fly-by's sparse cloud covers both hemispheres (before and after closest approach); the far side's
    points, and gross outliers seen from elsewhere, widened a pair's disparity search past SGBM's
    limits (measured on the Didymos example: 74 of 88 pairs skipped, spans of 400-6000 px for a body
    1000 px across). All points when fewer than ``min_points`` qualify.
    """
    if view_dirs is None or len(points) == 0:
        return points
    keep = np.ones(len(points), bool)
    for c in centres:
        to_cam = c - points
        to_cam /= np.maximum(np.linalg.norm(to_cam, axis=1, keepdims=True), 1e-30)
        keep &= np.einsum("ij,ij->i", to_cam, view_dirs) >= min_cos
    return points[keep] if keep.sum() >= min_points else points


def _rectify(intr: Intrinsics, Ri, ti, Rj, tj, points: np.ndarray):
    """Rectification of pair (i, j) centred on the sparse points; None when it cannot be made.

    ``points`` should be those seen from the pair's side (:func:`facing_points`).
    """
    import cv2

    K = _opencv_k(intr)
    R_rel = Rj @ Ri.T
    T_rel = tj - R_rel @ ti
    size = (intr.width, intr.height)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(K, np.zeros(5), K, np.zeros(5), size, R_rel, T_rel, flags=0, alpha=-1)
    f = float(P1[0, 0])
    x1 = (R1 @ (Ri @ points.T + ti[:, None])).T
    x2 = (R2 @ (Rj @ points.T + tj[:, None])).T
    if np.any(x1[:, 2] <= 0) or np.any(x2[:, 2] <= 0):
        return None
    u1, v1 = f * x1[:, 0] / x1[:, 2], f * x1[:, 1] / x1[:, 2]
    u2 = f * x2[:, 0] / x2[:, 2]
    baseline = float(-P2[0, 3] / P2[0, 0])  # camera j sits at +baseline along the rectified x of camera i
    cx1 = (intr.width - 1) / 2.0 - float(np.median(u1))
    cx2 = (intr.width - 1) / 2.0 - float(np.median(u2))
    cy = (intr.height - 1) / 2.0 - float(np.median(v1))
    disp = (u1 + cx1) - (u2 + cx2)
    return {"R1": R1, "R2": R2, "f": f, "cx1": cx1, "cx2": cx2, "cy": cy, "baseline": baseline,
            # 5-95 %: a few sparse outliers along the line of sight (common with weak-perspective SfM
            # cameras) would otherwise widen the search past SGBM's limits (measured: 1-99 % spanned 970 px)
            "disp_range": (float(np.percentile(disp, 5)), float(np.percentile(disp, 95)))}


def _opencv_k(intr: Intrinsics) -> np.ndarray:
    """K in OpenCV's pixel convention (centre of the top-left pixel at 0, not 0.5 as in COLMAP)."""
    K = intr.matrix.copy()
    K[0, 2] -= 0.5
    K[1, 2] -= 0.5
    return K


def _remap(image: np.ndarray, intr: Intrinsics, R: np.ndarray, f: float, cx: float, cy: float) -> np.ndarray:
    import cv2

    P = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    mx, my = cv2.initUndistortRectifyMap(_opencv_k(intr), np.zeros(5), R, P, (intr.width, intr.height), cv2.CV_32FC1)
    return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def pair_points(left: np.ndarray, right: np.ndarray, intr: Intrinsics, Ri, ti, Rj, tj, points: np.ndarray,
                max_points: int = 150_000, view_dirs: np.ndarray | None = None,
                levels: tuple[int, ...] = (0,)) -> tuple[np.ndarray, dict]:
    """3D points (model frame) from one stereo pair; returns (points (n, 3), facts).

    ``view_dirs`` (the sparse points' mean viewing directions) restricts the disparity search to the
    points seen from this pair's side. ``levels`` are the pyramid levels SGBM runs at (0: full
    resolution, 1: half, ...); each gives up to ``max_points`` points.
    """
    import cv2

    facing = facing_points(points, view_dirs, [-Ri.T @ ti, -Rj.T @ tj])
    rect = _rectify(intr, Ri, ti, Rj, tj, facing)
    if rect is None:
        return np.zeros((0, 3)), {"skipped": "sparse points behind a camera", "reason": "behind"}
    if rect["baseline"] < 0:  # make the left image the one with the larger rectified x
        return pair_points(right, left, intr, Rj, tj, Ri, ti, facing, max_points, levels=levels)
    lo, hi = rect["disp_range"]
    span = hi - lo
    margin = max(16.0, 0.5 * span)
    min_disp = int(math.floor(lo - margin))
    num_disp = int(16 * math.ceil((hi - lo + 2 * margin) / 16.0))
    if num_disp > min(512, intr.width // 2):
        return np.zeros((0, 3)), {"skipped": f"disparity range {num_disp} px too wide", "reason": "range"}
    f, cy = rect["f"], rect["cy"]
    left_r = _remap(left, intr, rect["R1"], f, rect["cx1"], cy)
    right_r = _remap(right, intr, rect["R2"], f, rect["cx2"], cy)
    found, pixels = [], 0
    for level in levels:
        try:
            xs, ys, disp = _level_disparities(left_r, right_r, min_disp, num_disp, level, max_points)
        except cv2.error as exc:
            return np.zeros((0, 3)), {"skipped": f"SGBM: {str(exc).strip().splitlines()[-1]}", "reason": "sgbm"}
        pixels += len(xs)
        found.append((xs, ys, disp))
    xs, ys, disp = (np.concatenate(a) for a in zip(*found))
    d = disp - (rect["cx1"] - rect["cx2"])
    ok = d > 1e-3
    xs, ys, d = xs[ok], ys[ok], d[ok]
    z = f * rect["baseline"] / d
    rect_pts = np.stack([(xs - rect["cx1"]) * z / f, (ys - cy) * z / f, z], axis=1)
    cam = rect_pts @ rect["R1"]  # rectified -> camera i (R1 maps camera i to rectified)
    model = (cam - ti) @ Ri  # camera i -> model frame
    return model, {"pixels": pixels, "disparities": num_disp}


def _level_disparities(left_r: np.ndarray, right_r: np.ndarray, min_disp: int, num_disp: int, level: int,
                       max_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SGBM on a rectified pair at pyramid ``level``: valid pixels' full-resolution x, y and disparity.

    CLAHE first: on a sunny-side view the albedo texture spans a few grey levels, and SGBM's matches
    there were a median 127 m off (Didymos example, exact poses, frames 58/59); with CLAHE (clip 4,
    tiles of about 80 px) 3.2 m, and 56 % instead of 22 % within 1 % R. A pyramid level k keeps the
    pixel (i, j) of level 0's (2^k i, 2^k j) (OpenCV's pyrDown) and scales disparities by 2^k.
    """
    import cv2

    a, b = left_r, right_r
    for _ in range(level):
        a, b = cv2.pyrDown(a), cv2.pyrDown(b)
    scale = 2 ** level
    tiles = int(np.clip(round(a.shape[1] / 80), 2, 64))
    clahe = cv2.createCLAHE(clipLimit=4.0, tileGridSize=(tiles, tiles))
    lo = int(math.floor(min_disp / scale))
    count = max(16, int(16 * math.ceil(num_disp / scale / 16.0)))
    block = 5
    sgbm = cv2.StereoSGBM_create(minDisparity=lo, numDisparities=count, blockSize=block,
                                 P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=60, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    disp = sgbm.compute(clahe.apply(a), clahe.apply(b)).astype(np.float32) / 16.0
    ys, xs = np.nonzero((disp > lo) & (a > 8))
    if len(xs) > max_points:
        keep = np.random.default_rng(level).choice(len(xs), max_points, replace=False)
        ys, xs = ys[keep], xs[keep]
    return scale * xs.astype(np.float64), scale * ys.astype(np.float64), scale * disp[ys, xs].astype(np.float64)


def box_gate(points: np.ndarray, sparse: np.ndarray, grow: float = 0.25) -> np.ndarray:
    """Mask of points inside the sparse cloud's robust box grown by ``grow`` of its size."""
    lo, hi = np.percentile(sparse, 1, axis=0), np.percentile(sparse, 99, axis=0)
    pad = grow * (hi - lo).max()
    return np.all((points >= lo - pad) & (points <= hi + pad), axis=1)


def fuse(clouds: list[np.ndarray], views: list[np.ndarray], voxel: float, min_support: int) -> tuple[np.ndarray, np.ndarray]:
    """Voxel fusion: mean point and view direction per voxel seen by at least ``min_support`` pairs."""
    if not clouds:
        return np.zeros((0, 3)), np.zeros((0, 3))
    pts = np.concatenate(clouds)
    view = np.concatenate([np.broadcast_to(v, c.shape) for c, v in zip(clouds, views)])
    pair = np.concatenate([np.full(len(c), k) for k, c in enumerate(clouds)])
    cells = np.floor((pts - pts.min(axis=0)) / voxel).astype(np.int64)
    _, cell_id = np.unique(cells, axis=0, return_inverse=True)
    cell_id = cell_id.ravel()
    n_cells = int(cell_id.max()) + 1
    support = np.zeros(n_cells, np.int64)
    _, first = np.unique(cell_id * (len(clouds) + 1) + pair, return_index=True)
    np.add.at(support, cell_id[first], 1)
    count = np.bincount(cell_id, minlength=n_cells).astype(float)
    mean = np.stack([np.bincount(cell_id, pts[:, a], n_cells) for a in range(3)], axis=1) / count[:, None]
    vmean = np.stack([np.bincount(cell_id, view[:, a], n_cells) for a in range(3)], axis=1)
    keep = support >= min_support
    vmean = vmean[keep]
    return mean[keep], vmean / np.maximum(np.linalg.norm(vmean, axis=1, keepdims=True), 1e-30)


def dense_cloud(model: dict, images: Path, intr: Intrinsics, cfg, token, progress=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Fused dense points and unit view directions (model frame) from SGBM pairs; plus facts.

    ``model`` is :func:`pipeline.reconstruct.sfm.model_arrays` of the chosen sparse model.
    """
    import cv2

    sparse = model["points"]
    if len(sparse) < 10 or len(model["names"]) < 2:
        return np.zeros((0, 3)), np.zeros((0, 3)), {"pairs": 0, "note": "too few sparse points or frames"}
    centre = np.median(sparse, axis=0)
    pairs = choose_pairs(model["centres"], centre, cfg.dense_baseline, cfg.dense_max_pairs)
    clouds, views, skipped, reasons = [], [], 0, {}
    footprints = []
    for k, (i, j) in enumerate(pairs):
        token.check()
        left = cv2.imread(str(images / f"{model['names'][i]}.png"), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(images / f"{model['names'][j]}.png"), cv2.IMREAD_GRAYSCALE)
        pts, facts = pair_points(left, right, intr, model["R"][i], model["t"][i], model["R"][j], model["t"][j], sparse,
                                 view_dirs=model.get("view_dir"), levels=tuple(sorted(set(cfg.dense_levels))))
        if "skipped" in facts:
            skipped += 1
            reasons[facts["reason"]] = reasons.get(facts["reason"], 0) + 1
            continue
        pts = pts[box_gate(pts, sparse)]
        if len(pts):
            clouds.append(pts)
            direction = model["centres"][i] - pts.mean(axis=0)
            views.append(direction / np.linalg.norm(direction))
            footprints.append(np.linalg.norm(model["centres"][i] - centre) / intr.f_px)
        if progress:
            progress(k + 1, len(pairs))
    raw = int(sum(len(c) for c in clouds))
    if not clouds:
        return np.zeros((0, 3)), np.zeros((0, 3)), {"pairs": len(pairs), "skipped": skipped, "skip_reasons": reasons,
                                                    "raw_points": 0}
    voxel = 1.5 * float(np.median(footprints))
    support = 2 if len(clouds) >= 3 else 1
    points, view = fuse(clouds, views, voxel, support)
    while len(points) > MAX_FUSED:  # a surface's point count falls as 1 / voxel^2
        voxel *= 1.05 * math.sqrt(len(points) / MAX_FUSED)
        points, view = fuse(clouds, views, voxel, support)
    return points, view, {"pairs": len(pairs), "skipped": skipped, "skip_reasons": reasons, "raw_points": raw,
                          "fused_points": int(len(points)), "voxel": voxel}
