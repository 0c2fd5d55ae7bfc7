"""PatchMatch multi-view stereo on the CPU (numba), in the style of COLMAP's and ACMM's.

Per reference view (every registered frame):

* **source views**: the ``K`` frames whose viewing direction of the body differs from the reference's by
  closest to ``dense_baseline`` (the triangulation angle) among those at a similar distance (ratio
  <= 1.25, the scale; as for the SGBM pairs);
* **hypotheses**: per pixel a depth and a normal (a plane in the reference camera), drawn at random in
  the depth range of the sparse points seen from that side and on the hemisphere facing the camera;
* **photometric cost**: ``1 - NCC``, bilateral-weighted (colour and distance weights from the reference
  patch, as COLMAP's) over a (2r+1)^2 window warped into each source view by the plane; the cost of a
  hypothesis is the mean of the best ``ceil(K/2)`` source costs (occlusion and specular views drop out);
* **propagation**: red-black checkerboard (ACMM): one colour's pixels try the planes of 8 neighbours of
  the other colour (at distance 1 and 3), each plane transferred to the pixel's ray; then **random
  refinement**: a random plane and perturbations of depth and normal whose size halves per iteration;
* **geometric consistency**: a pixel is kept when its point, projected into at least ``min(2, K)`` of its
  source views, meets their depth maps within 1 px forward-backward and 1 % of the depth (COLMAP's
  fusion thresholds);
* **fusion**: the consistent pixels of all views as points with normals and view directions, merged per
  voxel of about one pixel footprint; each fused point keeps the number of views that saw it (its
  visibility).

Memory is bounded by one view: the reference and source frames (float32) plus the state (depth,
normal, cost: 20 bytes per pixel); the finished depth and normal maps go to a scratch folder and only a
reference's sources are read back for the consistency test. For 1280 x 1024 at full resolution and
``K = 4``: 5 frames x 5.2 MB + 26 MB state, about 55 MB, whatever the number of frames (state measured
by :func:`state_bytes`).

All randomness is a counter-based hash of (seed, view, iteration, pixel, draw): the maps are the same
for any number of threads.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from numba import njit, prange  # this module is imported only when PatchMatch runs

WINDOW_RADIUS = 3  # px: a 7 x 7 window ...
WINDOW_STEP = 1  # ... every pixel (49 samples). 9 x 9 every 2nd pixel (25) halved the cost but, on the
# 53-px test sphere, doubled the depth error (0.044 -> 0.068 px of disparity) and fused 94.9 % (< 95 %)
SIGMA_COLOUR = 0.2  # bilateral weight: intensity differences in [0, 1] units
SIGMA_SPATIAL = 3.0  # px
MAX_COST = 0.6  # 1 - NCC above this is not a match (NCC < 0.4)
GEOM_PX = 1.0  # forward-backward reprojection error [px] of the consistency test
GEOM_DEPTH = 0.01  # relative depth difference of the consistency test
MAX_SCALE = 1.25  # source distance / reference distance at most (and at least its inverse)
MIN_ANGLE = math.radians(1.0)  # sources closer in angle than this add no depth information


# ---------------------------------------------------------------------------------------------- kernels

@njit(cache=True, inline="always")
def _hash(a, b, c, d, e):
    """A float in [0, 1) from five integers (splitmix64 over their combination)."""
    x = np.uint64(a) * np.uint64(0x9E3779B97F4A7C15)
    for v in (b, c, d, e):
        x ^= np.uint64(v) + np.uint64(0x9E3779B97F4A7C15) + (x << np.uint64(6)) + (x >> np.uint64(2))
        x ^= x >> np.uint64(30)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x *= np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
    return float(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _ray(u, v, f, cx, cy):
    return (u + 0.5 - cx) / f, (v + 0.5 - cy) / f, 1.0


@njit(cache=True)
def _random_normal(rx, ry, rz, h1, h2):
    """A unit normal facing the camera (n . ray < 0), from two uniform numbers."""
    z = 2.0 * h1 - 1.0
    phi = 2.0 * math.pi * h2
    s = math.sqrt(max(0.0, 1.0 - z * z))
    nx, ny, nz = s * math.cos(phi), s * math.sin(phi), z
    if nx * rx + ny * ry + nz * rz > 0:
        nx, ny, nz = -nx, -ny, -nz
    return nx, ny, nz


@njit(cache=True)
def _bilinear(img, x, y):
    """Bilinear sample at index coordinates (x, y); -1 outside the image."""
    h, w = img.shape
    if x < 0.0 or y < 0.0 or x > w - 1.0 or y > h - 1.0:
        return -1.0
    x0, y0 = int(x), int(y)
    x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
    ax, ay = x - x0, y - y0
    return ((1 - ax) * (1 - ay) * img[y0, x0] + ax * (1 - ay) * img[y0, x1]
            + (1 - ax) * ay * img[y1, x0] + ax * ay * img[y1, x1])


@njit(cache=True)
def _plane_cost(ref_vals, weights, offs, u, v, depth, nx, ny, nz, srcs, R, t, f, cx, cy, nbest, costs):
    """Aggregated 1 - NCC of the plane (depth at pixel (u, v), normal n) over the source views."""
    rx, ry, rz = _ray(u, v, f, cx, cy)
    c = depth * (nx * rx + ny * ry + nz * rz)  # n . X_p
    if c >= 0.0:
        return 2.0
    n_src = srcs.shape[0]
    n_s = offs.shape[0]
    sw = 0.0
    sr = 0.0
    srr = 0.0
    for q in range(n_s):
        sw += weights[q]
        sr += weights[q] * ref_vals[q]
        srr += weights[q] * ref_vals[q] * ref_vals[q]
    mr = sr / sw
    var_r = srr / sw - mr * mr
    if var_r < 1e-5:
        return 2.0
    pts = np.empty((n_s, 3))  # the window's points on the plane, shared by the sources
    for q in range(n_s):
        qx, qy, qz = _ray(u + offs[q, 0], v + offs[q, 1], f, cx, cy)
        den = nx * qx + ny * qy + nz * qz
        if den >= -1e-12:
            return 2.0
        s = c / den
        pts[q, 0], pts[q, 1], pts[q, 2] = qx * s, qy * s, qz * s
    for k in range(n_src):
        ss = 0.0
        sss = 0.0
        srs = 0.0
        bad = False
        for q in range(n_s):
            X, Y, Z = pts[q, 0], pts[q, 1], pts[q, 2]
            zs = R[k, 2, 0] * X + R[k, 2, 1] * Y + R[k, 2, 2] * Z + t[k, 2]
            if zs <= 0.0:
                bad = True
                break
            xs = R[k, 0, 0] * X + R[k, 0, 1] * Y + R[k, 0, 2] * Z + t[k, 0]
            ys = R[k, 1, 0] * X + R[k, 1, 1] * Y + R[k, 1, 2] * Z + t[k, 1]
            val = _bilinear(srcs[k], f * xs / zs + cx - 0.5, f * ys / zs + cy - 0.5)
            if val < 0.0:
                bad = True
                break
            w = weights[q]
            ss += w * val
            sss += w * val * val
            srs += w * ref_vals[q] * val
        if bad:
            costs[k] = 2.0
            continue
        ms = ss / sw
        var_s = sss / sw - ms * ms
        if var_s < 1e-5:
            costs[k] = 2.0
            continue
        ncc = (srs / sw - mr * ms) / math.sqrt(var_r * var_s)
        costs[k] = 1.0 - ncc
    # mean of the nbest smallest costs (a partial selection sort on a handful of values)
    total = 0.0
    for b in range(nbest):
        m = b
        for k in range(b + 1, n_src):
            if costs[k] < costs[m]:
                m = k
        tmp = costs[b]
        costs[b] = costs[m]
        costs[m] = tmp
        total += costs[b]
    return total / nbest


@njit(cache=True)
def _ref_patch(ref, u, v, offs, ref_vals, weights, sigma_c, sigma_s):
    """The reference patch's values and bilateral weights; False when it leaves the image or the body."""
    h, w = ref.shape
    centre = ref[v, u]
    for q in range(offs.shape[0]):
        x, y = u + offs[q, 0], v + offs[q, 1]
        if x < 0 or y < 0 or x >= w or y >= h:
            return False
        val = ref[y, x]
        ref_vals[q] = val
        dc = val - centre
        weights[q] = math.exp(-dc * dc / (2 * sigma_c * sigma_c)
                              - (offs[q, 0] ** 2 + offs[q, 1] ** 2) / (2 * sigma_s * sigma_s))
    return True


@njit(cache=True, parallel=True)
def _init(mask, depth, normal, cost, ref, srcs, R, t, f, cx, cy, dmin, dmax, offs, nbest, seed, view,
          sigma_c, sigma_s):
    h, w = mask.shape
    for v in prange(h):
        ref_vals = np.empty(offs.shape[0])
        weights = np.empty(offs.shape[0])
        costs = np.empty(srcs.shape[0])
        for u in range(w):
            if not mask[v, u]:
                cost[v, u] = 2.0
                continue
            pix = v * w + u
            d = dmin + (dmax - dmin) * _hash(seed, view, 0, pix, 0)
            rx, ry, rz = _ray(u, v, f, cx, cy)
            nx, ny, nz = _random_normal(rx, ry, rz, _hash(seed, view, 0, pix, 1), _hash(seed, view, 0, pix, 2))
            depth[v, u] = d
            normal[v, u, 0], normal[v, u, 1], normal[v, u, 2] = nx, ny, nz
            if _ref_patch(ref, u, v, offs, ref_vals, weights, sigma_c, sigma_s):
                cost[v, u] = _plane_cost(ref_vals, weights, offs, u, v, d, nx, ny, nz, srcs, R, t, f, cx, cy,
                                         nbest, costs)
            else:
                cost[v, u] = 2.0


@njit(cache=True, parallel=True)
def _sweep(mask, depth, normal, cost, ref, srcs, R, t, f, cx, cy, dmin, dmax, offs, nbest, seed, view, it,
           colour, sigma_c, sigma_s):
    """One half-sweep: the pixels of one checkerboard colour propagate from the other, then refine."""
    h, w = mask.shape
    nbr = np.array([[0, -1], [0, 1], [-1, 0], [1, 0], [0, -3], [0, 3], [-3, 0], [3, 0]])
    scale = 0.5 ** (it + 1)
    for v in prange(h):
        ref_vals = np.empty(offs.shape[0])
        weights = np.empty(offs.shape[0])
        costs = np.empty(srcs.shape[0])
        for u in range((v + colour) % 2, w, 2):
            if not mask[v, u]:
                continue
            if not _ref_patch(ref, u, v, offs, ref_vals, weights, sigma_c, sigma_s):
                continue
            rx, ry, rz = _ray(u, v, f, cx, cy)
            best = cost[v, u]
            bd = depth[v, u]
            bx, by, bz = normal[v, u, 0], normal[v, u, 1], normal[v, u, 2]
            for k in range(nbr.shape[0]):  # propagation: neighbours' planes on this pixel's ray
                uu, vv = u + nbr[k, 0], v + nbr[k, 1]
                if uu < 0 or vv < 0 or uu >= w or vv >= h or not mask[vv, uu]:
                    continue
                nx, ny, nz = normal[vv, uu, 0], normal[vv, uu, 1], normal[vv, uu, 2]
                qx, qy, qz = _ray(uu, vv, f, cx, cy)
                den = nx * rx + ny * ry + nz * rz
                if den >= -1e-12:
                    continue
                d = depth[vv, uu] * (nx * qx + ny * qy + nz * qz) / den
                if nx == bx and ny == by and nz == bz and abs(d - bd) <= 1e-9 * bd:
                    continue  # the plane this pixel already holds (converged regions share planes)
                if d < dmin or d > dmax:
                    continue
                c = _plane_cost(ref_vals, weights, offs, u, v, d, nx, ny, nz, srcs, R, t, f, cx, cy, nbest, costs)
                if c < best:
                    best, bd, bx, by, bz = c, d, nx, ny, nz
            pix = v * w + u
            for k in range(6):  # refinement: random; depth, normal, both perturbed; depth, both at 1/8 the size
                base = 3 + 6 * k
                step = scale if k < 4 else scale / 8.0
                if k == 0:
                    d = dmin + (dmax - dmin) * _hash(seed, view, it + 1, pix, base)
                    nx, ny, nz = _random_normal(rx, ry, rz, _hash(seed, view, it + 1, pix, base + 1),
                                                _hash(seed, view, it + 1, pix, base + 2))
                else:
                    d = bd
                    nx, ny, nz = bx, by, bz
                    if k != 2:
                        d = bd + (dmax - dmin) * step * (2 * _hash(seed, view, it + 1, pix, base) - 1)
                        if d < dmin or d > dmax:
                            continue
                    if k != 1 and k != 4:
                        px, py, pz = _random_normal(rx, ry, rz, _hash(seed, view, it + 1, pix, base + 1),
                                                    _hash(seed, view, it + 1, pix, base + 2))
                        nx, ny, nz = bx + step * px, by + step * py, bz + step * pz
                        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
                        nx, ny, nz = nx / norm, ny / norm, nz / norm
                        if nx * rx + ny * ry + nz * rz >= 0:
                            continue
                c = _plane_cost(ref_vals, weights, offs, u, v, d, nx, ny, nz, srcs, R, t, f, cx, cy, nbest, costs)
                if c < best:
                    best, bd, bx, by, bz = c, d, nx, ny, nz
            cost[v, u] = best
            depth[v, u] = bd
            normal[v, u, 0], normal[v, u, 1], normal[v, u, 2] = bx, by, bz


# ---------------------------------------------------------------------------------------------- driver

_WARM = []


def _warm(offs: np.ndarray) -> None:
    """Compile (or load from numba's cache) the kernels on a tiny problem once per process, so that the
    measured times, and the ``auto`` method's estimate from them, are the kernels' and not the compiler's."""
    if _WARM:
        return
    m = np.ones((12, 12), bool)
    img = np.random.default_rng(0).random((12, 12))
    d, nrm, c = np.ones((12, 12)), np.zeros((12, 12, 3)), np.full((12, 12), 2.0)
    args = (img, img[None].copy(), np.eye(3)[None], np.zeros((1, 3)) + [0.1, 0, 0], 10.0, 6.0, 6.0, 1.0, 2.0,
            offs, 1, 0, 0)
    _init(m, d, nrm, c, *args, SIGMA_COLOUR, SIGMA_SPATIAL)
    _sweep(m, d, nrm, c, *args, 0, 0, SIGMA_COLOUR, SIGMA_SPATIAL)
    _WARM.append(True)


def state_bytes(width: int, height: int, sources: int) -> int:
    """Bytes held while one view is computed: reference + sources (float32), depth, normal, cost (float32)."""
    return width * height * (4 * (1 + sources) + 4 + 12 + 4)


def select_sources(centres: np.ndarray, centre: np.ndarray, target_rad: float, count: int) -> list[np.ndarray]:
    """Per view, the indices of up to ``count`` source views: triangulation angle closest to ``target_rad``
    (at least :data:`MIN_ANGLE`, at most 3x the target) among views at a similar distance (scale)."""
    rel = centres - centre
    dist = np.linalg.norm(rel, axis=1)
    dirs = rel / dist[:, None]
    out = []
    for i in range(len(centres)):
        ang = np.arccos(np.clip(dirs @ dirs[i], -1.0, 1.0))
        ratio = dist / dist[i]
        ok = (ang >= MIN_ANGLE) & (ang <= 3 * target_rad) & (ratio <= MAX_SCALE) & (ratio >= 1 / MAX_SCALE)
        ok[i] = False
        idx = np.nonzero(ok)[0]
        out.append(idx[np.argsort(np.abs(ang[idx] - target_rad), kind="stable")][:count])
    return out


def _load(images: Path, name: str, level: int) -> np.ndarray:
    import cv2

    img = cv2.imread(str(images / f"{name}.png"), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(images / f"{name}.png")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    scale = 1.0 / float(np.iinfo(img.dtype).max) if img.dtype.kind in "ui" else 1.0
    img = img.astype(np.float32) * np.float32(scale)
    if level:
        h, w = img.shape
        img = cv2.resize(img, (w >> level, h >> level), interpolation=cv2.INTER_AREA)
    return img


def depth_range(points: np.ndarray, R: np.ndarray, t: np.ndarray, centre_cam: np.ndarray, view_dirs) -> tuple:
    """Depth range of the sparse points seen from this camera's side, with a margin of 10 % of the span."""
    from .dense import facing_points

    pts = facing_points(points, view_dirs, [centre_cam])
    z = pts @ R[2] + t[2]
    z = z[z > 0]
    if len(z) < 3:
        return None
    lo, hi = np.percentile(z, 1), np.percentile(z, 99)
    pad = 0.1 * (hi - lo) + 1e-6 * hi
    return float(max(lo - pad, 1e-6)), float(hi + pad)


def patchmatch(model: dict, images: Path, intr, *, sources: int = 4, iterations: int = 3, level: int = 0,
               baseline_rad: float = math.radians(10.0), seed: int = 0, token=None, max_points: int = 400_000,
               min_intensity: float = 2.0 / 255.0, keep_maps: dict | None = None, views=None):
    """PatchMatch MVS of a posed model: fused points, unit view directions, normals and facts.

    Parameters
    ----------
    model : dict
        :func:`pipeline.reconstruct.sfm.model_arrays` (names, R, t, centres, points, view_dir).
    images : Path
        Folder of ``<name>.png`` frames (the body on black: pixels darker than ``min_intensity`` are
        not reconstructed).
    intr : pipeline.reconstruct.frames.Intrinsics
        The pinhole camera (COLMAP convention: pixel centres at +0.5).
    sources, iterations, level : int
        Source views per reference, propagation + refinement iterations, pyramid level (0: full size).
    keep_maps : dict, optional
        Filled with ``name -> (depth, normal, cost, consistent)`` at the working level (tests).
    views : sequence of int, optional
        Reference views to compute (default: all); the others still serve as sources' images.

    Returns
    -------
    points (n, 3), view (n, 3), normals (n, 3), facts : dict
    """
    names = list(model["names"])
    n = len(names)
    empty = np.zeros((0, 3))
    if n < 2 or len(model["points"]) < 3:
        return empty, empty, empty, {"views": n, "note": "too few frames or sparse points"}
    scale = 2.0 ** -level
    f, cx, cy = intr.f_px * scale, intr.cx * scale, intr.cy * scale
    h, w = intr.height >> level, intr.width >> level
    centre = np.median(model["points"], axis=0)
    src_of = select_sources(model["centres"], centre, baseline_rad, sources)
    offs = np.array([(dx, dy) for dy in range(-WINDOW_RADIUS, WINDOW_RADIUS + 1, WINDOW_STEP)
                     for dx in range(-WINDOW_RADIUS, WINDOW_RADIUS + 1, WINDOW_STEP)], np.int64)
    _warm(offs)
    started = time.monotonic()
    facts = {"views": n, "level": level, "sources": sources, "iterations": iterations, "window": 2 * WINDOW_RADIUS + 1,
             "state_bytes_per_view": state_bytes(w, h, sources), "skipped": {}}
    ranges, cache = {}, {}
    pixels = 0
    with tempfile.TemporaryDirectory(prefix="sispo-mvs-") as scratch:
        scratch = Path(scratch)
        for i in (range(n) if views is None else views):
            if token is not None:
                token.check()
            if len(src_of[i]) == 0:
                facts["skipped"]["no source view"] = facts["skipped"].get("no source view", 0) + 1
                continue
            rng = depth_range(model["points"], model["R"][i], model["t"][i], model["centres"][i],
                              model.get("view_dir"))
            if rng is None:
                facts["skipped"]["no sparse point in front"] = facts["skipped"].get("no sparse point in front", 0) + 1
                continue
            ranges[i] = rng
            ref = _load(images, names[i], level)
            srcs = np.stack([_load(images, names[j], level) for j in src_of[i]])
            R = np.stack([model["R"][j] @ model["R"][i].T for j in src_of[i]])
            t = np.stack([model["t"][j] - R[k] @ model["t"][i] for k, j in enumerate(src_of[i])])
            mask = ref > min_intensity
            pixels += int(mask.sum())
            depth = np.zeros((h, w))
            normal = np.zeros((h, w, 3))
            cost = np.full((h, w), 2.0)
            nbest = max(1, math.ceil(len(src_of[i]) / 2))
            args = (ref.astype(np.float64), srcs.astype(np.float64), R, t, f, cx, cy, rng[0], rng[1], offs, nbest,
                    seed, i)
            _init(mask, depth, normal, cost, *args, SIGMA_COLOUR, SIGMA_SPATIAL)
            for it in range(iterations):
                for colour in (0, 1):
                    _sweep(mask, depth, normal, cost, *args, it, colour, SIGMA_COLOUR, SIGMA_SPATIAL)
            depth[cost > MAX_COST] = 0.0
            np.save(scratch / f"d{i}.npy", depth.astype(np.float32))
            np.save(scratch / f"n{i}.npy", normal.astype(np.float32))
            if keep_maps is not None:
                cache[i] = cost
        facts["photometric_s"] = time.monotonic() - started
        started = time.monotonic()
        clouds, views, normals_out = [], [], []
        for i in ranges:
            depth = np.load(scratch / f"d{i}.npy").astype(np.float64)
            normal = np.load(scratch / f"n{i}.npy").astype(np.float64)
            consistent = _consistency(depth, i, src_of[i], scratch, model, f, cx, cy, ranges)
            if views is not None and not any(j in ranges for j in src_of[i]):
                consistent = depth > 0  # a probe of one view: no source map to check against
            if keep_maps is not None:
                keep_maps[names[i]] = (depth, normal, cache[i], consistent)
            v, u = np.nonzero(consistent)
            if not len(u):
                continue
            rays = np.stack([(u + 0.5 - cx) / f, (v + 0.5 - cy) / f, np.ones(len(u))], axis=1)
            cam = rays * depth[v, u][:, None]
            Ri, ti = model["R"][i], model["t"][i]
            world = (cam - ti) @ Ri
            clouds.append(world)
            normals_out.append(normal[v, u] @ Ri)
            to_cam = model["centres"][i] - world
            views.append(to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True))
        facts["consistency_s"] = time.monotonic() - started
    facts["pixels"] = pixels
    facts["total_pixels"] = int(sum(int((_load(images, nm, level) > min_intensity).sum()) for nm in names)) \
        if views is not None else pixels
    raw = int(sum(len(c) for c in clouds))
    facts["consistent_pixels"] = raw
    if not raw:
        return empty, empty, empty, facts
    footprint = float(np.median([ranges[i][0] + ranges[i][1] for i in ranges])) / 2.0 / f
    pts, view, nrm, support = fuse_points(clouds, views, normals_out, footprint)
    while len(pts) > max_points:
        footprint *= 1.05 * math.sqrt(len(pts) / max_points)
        pts, view, nrm, support = fuse_points(clouds, views, normals_out, footprint)
    facts.update(fused_points=int(len(pts)), voxel=footprint, visibility_median=float(np.median(support)))
    return pts, view, nrm, facts


def _consistency(depth, i, sources, scratch: Path, model, f, cx, cy, ranges) -> np.ndarray:
    """Pixels of view ``i`` whose point meets at least min(2, sources) source depth maps (see module)."""
    h, w = depth.shape
    v, u = np.nonzero(depth > 0)
    count = np.zeros(len(u), np.int64)
    rays = np.stack([(u + 0.5 - cx) / f, (v + 0.5 - cy) / f, np.ones(len(u))], axis=1)
    cam_i = rays * depth[v, u][:, None]
    Ri, ti = model["R"][i], model["t"][i]
    world = (cam_i - ti) @ Ri
    used = 0
    for j in sources:
        if j not in ranges:
            continue
        used += 1
        dj = np.load(scratch / f"d{j}.npy", mmap_mode="r")
        cam_j = world @ model["R"][j].T + model["t"][j]
        z = cam_j[:, 2]
        uj = f * cam_j[:, 0] / np.maximum(z, 1e-12) + cx - 0.5
        vj = f * cam_j[:, 1] / np.maximum(z, 1e-12) + cy - 0.5
        ui, vi = np.rint(uj).astype(np.int64), np.rint(vj).astype(np.int64)
        inside = (z > 0) & (ui >= 0) & (vi >= 0) & (ui < w) & (vi < h)
        d_back = np.zeros(len(u))
        d_back[inside] = dj[vi[inside], ui[inside]]
        ok = inside & (d_back > 0)
        # the source's point at that pixel, back into view i
        rays_j = np.stack([(ui + 0.5 - cx) / f, (vi + 0.5 - cy) / f, np.ones(len(u))], axis=1)
        back = ((rays_j * d_back[:, None] - model["t"][j]) @ model["R"][j]) @ Ri.T + ti
        zb = back[:, 2]
        ub = f * back[:, 0] / np.where(ok, zb, 1.0) + cx - 0.5
        vb = f * back[:, 1] / np.where(ok, zb, 1.0) + cy - 0.5
        err = np.hypot(ub - u, vb - v)
        rel = np.abs(zb - cam_i[:, 2]) / cam_i[:, 2]
        count += ok & (err < GEOM_PX) & (rel < GEOM_DEPTH)
    need = min(2, used)
    out = np.zeros((h, w), bool)
    if need:
        out[v[count >= need], u[count >= need]] = True
    return out


def fuse_points(clouds, views, normals, voxel: float):
    """Mean point, view direction and normal per voxel, and how many views saw it (its visibility)."""
    pts = np.concatenate(clouds)
    view = np.concatenate(views)
    nrm = np.concatenate(normals)
    which = np.concatenate([np.full(len(c), k) for k, c in enumerate(clouds)])
    cells = np.floor((pts - pts.min(axis=0)) / voxel).astype(np.int64)
    _, cell = np.unique(cells, axis=0, return_inverse=True)
    cell = cell.ravel()
    m = int(cell.max()) + 1
    count = np.bincount(cell, minlength=m).astype(float)
    mean = np.stack([np.bincount(cell, pts[:, a], m) for a in range(3)], axis=1) / count[:, None]
    vsum = np.stack([np.bincount(cell, view[:, a], m) for a in range(3)], axis=1)
    nsum = np.stack([np.bincount(cell, nrm[:, a], m) for a in range(3)], axis=1)
    _, first = np.unique(cell * (len(clouds) + 1) + which, return_index=True)
    support = np.bincount(cell[first], minlength=m)
    unit = lambda a: a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-30)  # noqa: E731
    return mean, unit(vsum), unit(nsum), support
