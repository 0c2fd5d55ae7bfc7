"""Level of detail for the quick-look: a chain of decimated copies of the truth mesh, chosen per frame
from the body's apparent size.

Why: on a software rasteriser (Mesa llvmpipe) the quick-look's cost is set by the triangles it shades
(vertex work is single-threaded there, ~0.2 us per triangle), not by the pixels. A 1.3M-face body that
spans 430 px puts ~7 facets in each pixel; facets much smaller than a pixel change nothing in a
one-sample-per-pixel preview, so the renderer draws the coarsest copy whose facets still stay below
``facet_px`` pixels on a side.

The rule (:func:`faces_for`): about half of a closed body's facets are visible and they cover its
projected disc (pi D^2 / 4 for an apparent diameter of D px), so facets of edge e px (area sqrt(3)/4 e^2)
need N = 2 (pi D^2 / 4) / (sqrt(3)/4 e^2) = 2 pi D^2 / (sqrt(3) e^2) faces in all. D comes from the
bounding radius, which overestimates it for an elongated body, so the choice errs towards detail.

Levels halve the face count from the full mesh down to :data:`MIN_FACES`, each decimated from the one
above by vertex clustering (:func:`pipeline.render.quicklook.decimate`); they are built when first asked
for and kept per mesh hash (:func:`mesh_hash`), so a scene re-opened with the same mesh, or a second
renderer, reuses them. The measured price in agreement with Cycles is in docs/render.md
(``benchmarks/bench_quicklook.py``).
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict

import numpy as np

MIN_FACES = 4_000
FACET_PX = 1.5  # facet edge [px] the level of detail aims at: the coarsest kept within the error goal at 0-100 deg
# phase (mean per-pixel error <= 2 % against Cycles; docs/render.md has what coarser facets cost and buy)
_KEEP = 3  # meshes whose chains stay in memory (least recently used dropped first)


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Content hash of a mesh (shapes and bytes of float64 vertices and int64 faces)."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    h = hashlib.blake2b(digest_size=16)
    h.update(repr((v.shape, f.shape)).encode())
    h.update(v.tobytes())
    h.update(f.tobytes())
    return h.hexdigest()


def faces_for(apparent_px: float, facet_px: float = FACET_PX) -> int:
    """Faces a closed body of apparent diameter ``apparent_px`` needs for facets of ``facet_px`` px a side."""
    d = max(float(apparent_px), 0.0)
    return int(math.ceil(2.0 * math.pi * d * d / (math.sqrt(3.0) * facet_px * facet_px)))


def apparent_px(radius_m: float, distance_m: float, focal_px: float) -> float:
    """Apparent diameter [px] of a sphere of ``radius_m`` at ``distance_m`` (centre) for a pinhole camera."""
    if distance_m <= radius_m:
        return math.inf  # the camera is inside the bounding sphere: all the detail there is
    return 2.0 * focal_px * math.tan(math.asin(radius_m / distance_m))


class LodChain:
    """Decimated copies of one mesh, level 0 the mesh itself, each level about half the one above.

    Parameters
    ----------
    vertices, faces : numpy.ndarray
        The full mesh (any unit; the levels keep it).
    min_faces : int
        No level is made below this many faces.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, min_faces: int = MIN_FACES):
        self.key = mesh_hash(vertices, faces)
        self._levels: list[tuple[np.ndarray, np.ndarray]] = [(np.asarray(vertices, dtype=np.float64),
                                                              np.asarray(faces, dtype=np.int64))]
        self.min_faces = int(min_faces)
        self._lock = threading.Lock()
        self._orientation: int | None = None
        self._sums: list[np.ndarray] = []  # area-weighted normal sums per level
        self.decimations = 0  # levels built by this chain (0 when every level asked for came from the cache)

    @property
    def full_faces(self) -> int:
        """Faces of the full mesh."""
        return len(self._levels[0][1])

    def level(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and faces of level ``k`` (clamped to the coarsest level allowed), built when first asked."""
        return self._levels[self.clamp(k)]

    def clamp(self, k: int) -> int:
        """Level ``k`` if it can exist (building it and those above), else the coarsest level."""
        with self._lock:
            while len(self._levels) <= k:
                v, f = self._levels[-1]
                target = len(f) // 2
                if target < self.min_faces:
                    break
                dv, df, vmap = decimate(v, f, target, return_map=True)
                if len(df) >= len(f):  # the clustering cannot go further
                    break
                self._levels.append((dv, df))
                merged = np.zeros((len(dv), 3))
                np.add.at(merged, vmap, self._normal_sums(len(self._levels) - 2))
                self._sums.append(merged)
                self.decimations += 1
            return max(0, min(int(k), len(self._levels) - 1))

    def _normal_sums(self, k: int) -> np.ndarray:
        """Area-weighted normal sums at the vertices of level ``k`` (level 0: of its faces)."""
        if not self._sums:
            v, f = self._levels[0]
            self._sums.append(vertex_normals(v, f, normalise=False))
        return self._sums[k]

    def normals(self, k: int) -> np.ndarray:
        """Unit vertex normals of level ``k`` (winding orientation): at level 0 the area-weighted normal of the
        faces around each vertex, at a coarser level the area-weighted normal of all the full-mesh faces
        merged into each vertex, so a coarse facet shades like the average of the fine ones it replaces."""
        k = self.clamp(k)
        with self._lock:
            n = self._normal_sums(k) if k == 0 else self._sums[k]
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def orientation(self) -> int:
        """+1 when the full mesh is closed and wound counter-clockwise seen from outside, -1 when clockwise,
        0 when it is open or inconsistently wound (then back faces cannot be skipped). Computed once."""
        if self._orientation is None:
            v, f = self._levels[0]
            n = np.int64(len(v))
            directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
            key = np.sort(directed[:, 0] * n + directed[:, 1])
            reverse = directed[:, 1] * n + directed[:, 0]
            unique = key.size == 0 or bool((key[1:] != key[:-1]).all())  # no directed edge twice
            pos = np.searchsorted(key, reverse)
            closed = bool((pos < key.size).all()) and bool((key[np.minimum(pos, key.size - 1)] == reverse).all())
            volume = float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()) / 6.0
            self._orientation = (1 if volume > 0 else -1) if unique and closed and volume != 0 else 0
        return self._orientation

    def level_for(self, apparent_px_: float, facet_px: float = FACET_PX) -> int:
        """The coarsest level with at least :func:`faces_for` faces (level 0 when none is coarse enough)."""
        need = faces_for(apparent_px_, facet_px)
        if need >= self.full_faces:
            return 0
        # level k has about full / 2^k faces: the deepest k with full / 2^k >= need
        k = int(math.floor(math.log2(self.full_faces / max(need, 1))))
        k = self.clamp(k)
        while k > 0 and len(self.level(k)[1]) < need:  # clustering lands near, not on, the target
            k -= 1
        return k

    def built_levels(self) -> int:
        """Levels built so far (level 0 included)."""
        return len(self._levels)


def decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int, return_map: bool = False,
             quadric: bool = True) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex-clustering decimation (Rossignac & Borrel 1993) to about ``target_faces`` triangles.

    Vertices are merged per cubic cell (cell size from the mean edge length and the reduction wanted);
    collapsed and duplicate faces are dropped. With ``quadric`` each cell's vertex is placed where it
    minimises the summed squared distance to the planes of the faces around the merged vertices
    (Lindstrom 2000, "Out-of-core simplification of large polygonal models"), pulled gently towards their
    mean where those planes leave it free, instead of at the mean, which would shrink convex relief and fill
    craters by up to a cell. ``return_map`` adds the new index of every old vertex.
    """
    vertices, faces = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    if len(faces) <= target_faces:
        return (vertices, faces, np.arange(len(vertices))) if return_map else (vertices, faces)
    edges = np.linalg.norm(vertices[faces[:, 0]] - vertices[faces[:, 1]], axis=1)
    cell = float(edges.mean()) * math.sqrt(len(faces) / max(target_faces, 1))
    keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    if keys.max() < 2**21:  # one int64 per cell: a 1-D unique is much faster than a row-wise one
        keys = (keys[:, 0] << 42) | (keys[:, 1] << 21) | keys[:, 2]
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    m = counts.size
    merged = np.stack([np.bincount(inverse, vertices[:, i], minlength=m) for i in range(3)], axis=1) / counts[:, None]
    if quadric:
        merged = _quadric_positions(vertices, faces, inverse, merged, cell)
    new = inverse[faces]
    keep = (new[:, 0] != new[:, 1]) & (new[:, 1] != new[:, 2]) & (new[:, 0] != new[:, 2])
    new = new[keep]
    srt = np.sort(new, axis=1).astype(np.int64)
    if m < 2**21:
        _, first = np.unique((srt[:, 0] << 42) | (srt[:, 1] << 21) | srt[:, 2], return_index=True)
    else:
        _, first = np.unique(srt, axis=0, return_index=True)
    return (merged, new[np.sort(first)], inverse) if return_map else (merged, new[np.sort(first)])


def _quadric_positions(vertices: np.ndarray, faces: np.ndarray, inverse: np.ndarray, mean: np.ndarray,
                       cell: float) -> np.ndarray:
    """Per cell, argmin of sum_f area_f (n_f . x - d_f)^2 + w |x - mean|^2, kept inside the cell's reach."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    cross = np.cross(v1 - v0, v2 - v0)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    n = cross / np.maximum(2.0 * area, 1e-300)[:, None]
    d = np.einsum("ij,ij->i", n, v0)
    m = mean.shape[0]
    A = np.zeros((m, 3, 3))
    b = np.zeros((m, 3))
    for corner in range(3):  # each face's plane goes to the cells of its three corners
        c = inverse[faces[:, corner]]
        for i in range(3):
            b[:, i] += np.bincount(c, area * n[:, i] * d, minlength=m)
            for j in range(i, 3):
                A[:, i, j] += np.bincount(c, area * n[:, i] * n[:, j], minlength=m)
    A[:, 1, 0], A[:, 2, 0], A[:, 2, 1] = A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]
    w = 1e-3 * np.trace(A, axis1=1, axis2=2)[:, None] + 1e-300  # regularisation: pulls free directions to the mean
    x = np.linalg.solve(A + w[:, :, None] * np.eye(3), (b + w * mean)[:, :, None])[:, :, 0]
    far = np.linalg.norm(x - mean, axis=1) > cell  # an ill-posed cell (e.g. a thin sliver): keep the mean
    x[far] = mean[far]
    return x


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, normalise: bool = True) -> np.ndarray:
    """Area-weighted vertex normals (orientation of the faces' winding; unit, or sums of twice the areas)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length: twice the area
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], face_n)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300) if normalise else n


_CHAINS: OrderedDict[str, LodChain] = OrderedDict()
_CHAINS_LOCK = threading.Lock()


def lod_chain(vertices: np.ndarray, faces: np.ndarray, min_faces: int = MIN_FACES) -> LodChain:
    """The :class:`LodChain` of this mesh, shared per mesh hash (its levels are built once per process)."""
    key = mesh_hash(vertices, faces)
    with _CHAINS_LOCK:
        chain = _CHAINS.get(key)
        if chain is not None and chain.min_faces == int(min_faces):
            _CHAINS.move_to_end(key)
            return chain
        chain = LodChain(vertices, faces, min_faces)
        _CHAINS[key] = chain
        while len(_CHAINS) > _KEEP:
            _CHAINS.popitem(last=False)
        return chain
