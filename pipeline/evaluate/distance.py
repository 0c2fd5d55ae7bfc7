"""Exact point-to-triangle distances to a mesh (not vertex-to-vertex).

The closest point on one triangle follows Ericson, *Real-Time Collision Detection* (2005), 5.1.5
(Voronoi regions of vertices, edges and face). Two methods find the closest triangle, both exact:

``"bvh"`` (default)
    A bounding-volume hierarchy over the faces, queried by compiled Numba code on all cores
    (:mod:`pipeline.evaluate.distance_kernels`): boxes are lower bounds, so the pruning loses nothing.
``"kdtree"``
    NumPy only: a k-d tree on triangle centroids and a bound that makes the answer exact: a triangle
    whose centroid is at distance D from the query and whose vertices lie within r of its centroid is at
    least D - r away. Faces are grouped by r (classes a factor of 4 apart) so one large face does not
    loosen the bound for all others; a query whose k nearest centroids do not prove the minimum widens
    its search. Kept as the independent reference of ``benchmarks/bench_distance.py`` and the tests.
"""

from __future__ import annotations

import numpy as np

from ..cpus import usable_cpus

CHUNK = 20_000


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points on triangles (a, b, c) to points p; all arrays (..., 3), broadcast together.

    The region tests work on the scalar barycentric parameters (s, t) of ``a + s ab + t ac`` so only the
    final point is formed in 3D (the 3-vector selects were most of the time of the evaluation).
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("...i,...i", ab, ap), np.einsum("...i,...i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("...i,...i", ab, bp), np.einsum("...i,...i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("...i,...i", ab, cp), np.einsum("...i,...i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    tiny = 1e-300
    with np.errstate(invalid="ignore", divide="ignore"):
        total = va + vb + vc
        denom = 1.0 / np.where(np.abs(total) > tiny, total, tiny)
        s, t = vb * denom, vc * denom  # interior of the face
        e = (d4 - d3) + (d5 - d6)
        w = (d4 - d3) / np.where(e != 0, e, tiny)
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)  # edge BC
        s, t = np.where(m, 1.0 - w, s), np.where(m, w, t)
        w = d2 / np.where(d2 - d6 != 0, d2 - d6, tiny)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)  # edge AC
        s, t = np.where(m, 0.0, s), np.where(m, w, t)
        m = (d6 >= 0) & (d5 <= d6)  # vertex C
        s, t = np.where(m, 0.0, s), np.where(m, 1.0, t)
        w = d1 / np.where(d1 - d3 != 0, d1 - d3, tiny)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)  # edge AB
        s, t = np.where(m, w, s), np.where(m, 0.0, t)
        m = (d3 >= 0) & (d4 <= d3)  # vertex B
        s, t = np.where(m, 1.0, s), np.where(m, 0.0, t)
        m = (d1 <= 0) & (d2 <= 0)  # vertex A
        s, t = np.where(m, 0.0, s), np.where(m, 0.0, t)
    return a + ab * s[..., None] + ac * t[..., None]


class MeshDistance:
    """Exact unsigned/signed distances from points to one triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64 array [m]
    faces : (m, 3) int array
    k : int
        Nearest centroids tried first by the ``"kdtree"`` method.
    method : {"bvh", "kdtree"}
        How the closest face is found (both exact; see the module docstring).
    """

    METHODS = ("bvh", "kdtree")

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, k: int = 8, method: str = "bvh"):
        if method not in self.METHODS:
            raise ValueError(f"unknown distance method {method!r}; choose one of {self.METHODS}")
        self.method = method
        self.vertices = np.ascontiguousarray(vertices, np.float64)
        self.faces = np.ascontiguousarray(faces, np.int64)
        tri = self.vertices[self.faces]
        self.edge_max = float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max()) if len(tri) else 0.0
        self._vtree = None
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        if method == "bvh":
            from . import distance_kernels

            self._bvh = distance_kernels.build(self.vertices, self.faces)
        else:
            self._build_kdtree(tri, k)

    def _build_kdtree(self, tri: np.ndarray, k: int) -> None:
        from scipy.spatial import cKDTree

        self.centroids = tri.mean(axis=1)
        radius = np.linalg.norm(tri - self.centroids[:, None, :], axis=2).max(axis=1)
        base = max(float(np.median(radius)), 1e-300)
        cls = np.maximum(0, np.ceil(np.log(np.maximum(radius, base) / base) / np.log(4.0))).astype(int)
        self.groups = []
        for c in np.unique(cls):
            idx = np.nonzero(cls == c)[0]
            self.groups.append((idx, cKDTree(self.centroids[idx]), float(radius[idx].max()), min(k, len(idx))))

    def _exact(self, pts: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Best of candidate faces (n, k) for each point: distance, closest point, face index."""
        tri = self.vertices[self.faces[cand]]
        q = closest_on_triangles(pts[:, None, :], tri[..., 0, :], tri[..., 1, :], tri[..., 2, :])
        d = np.linalg.norm(q - pts[:, None, :], axis=2)
        j = np.argmin(d, axis=1)
        rows = np.arange(len(pts))
        return d[rows, j], q[rows, j], cand[rows, j]

    def _group(self, pts: np.ndarray, idx: np.ndarray, tree, r_max: float, k: int):
        """Exact nearest face of one radius class: k nearest centroids, widened until the bound holds."""
        n = len(pts)
        d, q, f = np.full(n, np.inf), np.zeros((n, 3)), np.zeros(n, np.int64)
        todo = np.arange(n)
        while len(todo):
            kk = min(k, len(idx))
            dc, nn = tree.query(pts[todo], k=kk, workers=-1)
            dc, nn = dc.reshape(len(todo), -1), nn.reshape(len(todo), -1)
            d[todo], q[todo], f[todo] = self._exact(pts[todo], idx[nn])
            if kk == len(idx):
                break
            bound = dc[:, -1] - r_max  # no face outside the k nearest centroids is nearer than this
            todo = todo[d[todo] > bound]
            k *= 4
        return d, q, f

    def query(self, points: np.ndarray, exact_below: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance [m], closest point (n, 3) and face index of each point.

        Distances are exact; with ``exact_below``, a point whose nearest vertex is farther than
        ``exact_below`` + the longest edge gets the distance to that vertex (at most one edge length above
        the exact value; far points of a grossly wrong model are otherwise slow to prove).
        """
        points = np.asarray(points, np.float64)
        n = len(points)
        best_d = np.full(n, np.inf)
        best_q = np.zeros((n, 3))
        best_f = np.zeros(n, np.int64)
        near = np.ones(n, bool)
        if np.isfinite(exact_below) and n:
            dv, iv = self._vertex_tree().query(points, k=1, workers=-1)
            near = dv <= exact_below + self.edge_max
            best_d[~near], best_q[~near] = dv[~near], self.vertices[iv[~near]]
            best_f[~near] = self._vertex_face[iv[~near]]
        points_all, index = points, np.nonzero(near)[0]
        points = points_all[index]
        n = len(points)
        near_d, near_q, near_f = np.full(n, np.inf), np.zeros((n, 3)), np.zeros(n, np.int64)
        self._query_exact(points, near_d, near_q, near_f)
        best_d[index], best_q[index], best_f[index] = near_d, near_q, near_f
        return best_d, best_q, best_f

    def _vertex_tree(self):
        from scipy.spatial import cKDTree

        if getattr(self, "_vtree", None) is None:
            self._vtree = cKDTree(self.vertices)
            self._vertex_face = np.zeros(len(self.vertices), np.int64)
            self._vertex_face[self.faces.ravel()] = np.repeat(np.arange(len(self.faces)), 3)
        return self._vtree

    def _query_exact(self, points, best_d, best_q, best_f) -> None:
        """Fill the best distance, point and face of each point (exact)."""
        if self.method == "bvh":
            from . import distance_kernels

            if len(points) and len(self.faces):
                order, lo, hi, first_leaf = self._bvh
                # queries in Z-order: neighbours walk the same nodes one after another (2x on 20k points)
                z = np.argsort(distance_kernels._morton(points), kind="stable")
                pts = np.ascontiguousarray(points[z])
                d, q, f = np.empty(len(points)), np.empty((len(points), 3)), np.empty(len(points), np.int64)

                def part(sl: slice) -> None:  # the kernel releases the GIL: one contiguous share per thread
                    distance_kernels.query(pts[sl], self.vertices, self.faces, order, lo, hi, first_leaf,
                                           distance_kernels.LEAF, d[sl], q[sl], f[sl])

                threads = min(usable_cpus(), max(1, len(pts) // 2000))
                if threads > 1:
                    from concurrent.futures import ThreadPoolExecutor

                    bounds = np.linspace(0, len(pts), threads + 1).astype(int)
                    with ThreadPoolExecutor(threads) as pool:
                        list(pool.map(part, [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]))
                else:
                    part(slice(None))
                best_d[z], best_q[z], best_f[z] = d, q, f
            return
        n = len(points)
        for start in range(0, n, CHUNK):
            sl = slice(start, min(n, start + CHUNK))
            pts = points[sl]
            cur_d, cur_q, cur_f = best_d[sl], best_q[sl], best_f[sl]
            for idx, tree, r_max, k in self.groups:  # smallest faces first
                todo = np.arange(len(pts))
                if np.isfinite(cur_d).any():  # skip points this class cannot improve (bound from one centroid)
                    dc1 = tree.query(pts, k=1, workers=-1)[0]
                    todo = np.nonzero(dc1 - r_max < cur_d)[0]
                if not len(todo):
                    continue
                d, q, f = self._group(pts[todo], idx, tree, r_max, k)
                better = d < cur_d[todo]
                rows = todo[better]
                cur_d[rows], cur_q[rows], cur_f[rows] = d[better], q[better], f[better]

    def signed(self, points: np.ndarray, exact_below: float = np.inf) -> np.ndarray:
        """Signed distance [m]: positive outside (along the closest face's normal), negative inside.

        The sign comes from the closest face's normal; near edges and vertices of a sharp crease it can
        be wrong for points very close to the surface (the magnitude is exact either way).
        """
        d, q, f = self.query(points, exact_below)
        side = np.einsum("ij,ij->i", np.asarray(points, float) - q, self.normals[f])
        return np.where(side < 0, -d, d)


def brute_force_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Reference distances by testing every face (O(n m)); for tests on small meshes."""
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, float)):
        q = closest_on_triangles(p[None, :], tri[:, 0], tri[:, 1], tri[:, 2])
        out[i] = np.linalg.norm(q - p, axis=1).min()
    return out
