"""Numba kernels of :mod:`pipeline.evaluate.distance`: a bounding-volume hierarchy over triangles and an
exact nearest-triangle query (imported lazily: compiling costs a few seconds once, then the cache on disk).

The hierarchy is implicit: triangles sorted along a Morton (Z-order) curve of their centroids, grouped
``LEAF`` to a leaf, leaves padded to a power of two and paired up level by level (heap layout, root 0,
children 2i+1 and 2i+2). Each node stores the axis-aligned box of every vertex of its triangles, so the
box distance is a true lower bound and pruning loses nothing: the answer is the exact minimum over all
faces (Ericson, *Real-Time Collision Detection* (2005), 5.1.5 for one triangle, 5.1.3 for a box).
"""

from __future__ import annotations

import numpy as np
from numba import njit

LEAF = 4  # triangles per leaf: 4 tested one after another beat deeper trees in bench_distance.py
STACK = 128  # enough for a tree of 2**63 leaves with the near child always visited first


def _morton(points: np.ndarray) -> np.ndarray:
    """63-bit Morton codes (21 bits per axis) of points in their bounding box."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / np.maximum(hi - lo, 1e-300) * (2 ** 21 - 1)).astype(np.uint64)
    code = np.zeros(len(points), np.uint64)
    for bit in range(21):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return code


def build(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Face order, node boxes (lo, hi; each (nodes, 3)) and the index of the first leaf of the tree.

    Leaf ``i`` (node ``first_leaf + i``) holds the sorted faces ``order[i*LEAF:(i+1)*LEAF]``; empty
    padding leaves get an inverted box (lo = +inf, hi = -inf), which no query enters.
    """
    tri = vertices[faces]  # (m, 3, 3)
    m = len(faces)
    order = np.argsort(_morton(tri.mean(axis=1)), kind="stable")
    n_leaves = max(1, -(-m // LEAF))
    width = 1 << int(np.ceil(np.log2(n_leaves))) if n_leaves > 1 else 1
    first_leaf = width - 1
    lo = np.full((2 * width - 1, 3), np.inf)
    hi = np.full((2 * width - 1, 3), -np.inf)
    padded = np.full(n_leaves * LEAF, -1, np.int64)
    padded[:m] = order
    slots = padded.reshape(n_leaves, LEAF)
    tri_lo = np.where((slots >= 0)[..., None], tri.min(axis=1)[np.maximum(slots, 0)], np.inf)
    tri_hi = np.where((slots >= 0)[..., None], tri.max(axis=1)[np.maximum(slots, 0)], -np.inf)
    lo[first_leaf:first_leaf + n_leaves] = tri_lo.min(axis=1)
    hi[first_leaf:first_leaf + n_leaves] = tri_hi.max(axis=1)
    start, count = first_leaf, width
    while count > 1:  # parents of one level from their two children
        parent = (start - 1) // 2
        lo[parent:parent + count // 2] = np.minimum(lo[start:start + count:2], lo[start + 1:start + count:2])
        hi[parent:parent + count // 2] = np.maximum(hi[start:start + count:2], hi[start + 1:start + count:2])
        start, count = parent, count // 2
    return order.astype(np.int64), lo, hi, first_leaf


@njit(cache=True, inline="always", error_model="numpy")
def _closest(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point on triangle abc to p (Ericson 5.1.5, scalar form)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3) if d1 != d3 else 0.0  # d1 == d3 only if a == b
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6) if d2 != d6 else 0.0  # d2 == d6 only if a == c
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        e = (d4 - d3) + (d5 - d6)
        w = (d4 - d3) / e if e != 0.0 else 0.0  # e == 0 only if b == c
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    total = va + vb + vc
    if total == 0.0:  # degenerate (zero-area) face outside every vertex/edge region: take vertex a
        return ax, ay, az
    denom = 1.0 / total
    v, w = vb * denom, vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@njit(cache=True, inline="always", error_model="numpy")
def _box_d2(px, py, pz, lo, hi, node):
    """Squared distance from p to a node's box (inf for an empty box)."""
    if lo[node, 0] > hi[node, 0]:
        return np.inf
    dx = max(lo[node, 0] - px, 0.0, px - hi[node, 0])
    dy = max(lo[node, 1] - py, 0.0, py - hi[node, 1])
    dz = max(lo[node, 2] - pz, 0.0, pz - hi[node, 2])
    return dx * dx + dy * dy + dz * dz


@njit(cache=True, nogil=True, error_model="numpy")
def query(points, vertices, faces, order, lo, hi, first_leaf, leaf, out_d, out_q, out_f):
    """Exact nearest face of every point: fills distance, closest point and face index.

    Runs without the GIL: callers split the points over threads (compiling a ``parallel=True``
    kernel took ~20 s against ~3 s for this one).
    """
    n = points.shape[0]
    m = order.shape[0]
    stack = np.empty(STACK, np.int64)
    stack_d = np.empty(STACK)  # box distance of each stacked node, so it is not computed twice
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.inf
        bq0, bq1, bq2 = 0.0, 0.0, 0.0
        bf = -1
        stack[0], stack_d[0] = 0, 0.0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if stack_d[top] >= best:  # the bound may have tightened since the node was pushed
                continue
            if node >= first_leaf:
                s0 = (node - first_leaf) * leaf
                for k in range(s0, min(m, s0 + leaf)):
                    f = order[k]
                    a, bb, c = faces[f, 0], faces[f, 1], faces[f, 2]
                    qx, qy, qz = _closest(px, py, pz, vertices[a, 0], vertices[a, 1], vertices[a, 2],
                                          vertices[bb, 0], vertices[bb, 1], vertices[bb, 2],
                                          vertices[c, 0], vertices[c, 1], vertices[c, 2])
                    d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                    if d2 < best:
                        best, bq0, bq1, bq2, bf = d2, qx, qy, qz, f
                continue
            left, right = 2 * node + 1, 2 * node + 2
            dl = _box_d2(px, py, pz, lo, hi, left)
            dr = _box_d2(px, py, pz, lo, hi, right)
            if dl > dr:  # near child on top of the stack: visited first, tightens the bound early
                left, right, dl, dr = right, left, dr, dl
            if dr < best:
                stack[top], stack_d[top] = right, dr
                top += 1
            if dl < best:
                stack[top], stack_d[top] = left, dl
                top += 1
        out_d[i] = np.sqrt(best)
        out_q[i, 0], out_q[i, 1], out_q[i, 2] = bq0, bq1, bq2
        out_f[i] = bf
