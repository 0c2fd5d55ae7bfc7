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
FACET_PX = 2.0  # facet edge [px] the level of detail aims at (see docs/render.md for what it costs)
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
        from .quicklook import decimate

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
            from .quicklook import vertex_normals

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
