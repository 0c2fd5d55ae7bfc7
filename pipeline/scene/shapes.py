"""Ground-truth shapes in the body-fixed frame (metres): procedural, imported or shipped.

Body-fixed frame: origin at the centre of mass of the uniform-density mesh,
axes as given (procedural shapes: long axis x, short axis z). Every shape is
scaled so that its volume-equivalent diameter equals ``body.diameter``.

Procedural shapes are an icosphere of the chosen subdivision displaced
radially (so the mesh stays watertight) by an ellipsoid with the given axis
ratios, multi-octave relief, craters with a cumulative size-frequency law
N(>D) ~ D^-2 (a bowl of depth 0.2 D with a raised rim, the simple-crater
profile of Pike 1977), and boulders with N(>D) ~ D^-3. Everything is drawn
from ``numpy.random.default_rng(seed)``: same seed, same mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..resources import resource_dir

RESOURCE_DIR = resource_dir("shapes")
SHIPPED = {"steins": "steins.obj", "toutatis": "4179toutatis.obj", "gaspra": "951gaspra.obj"}
ICOSAHEDRON_EDGE = 1.0514622242382672  # edge of the unit-circumradius icosahedron


@dataclass
class TruthShape:
    """A truth mesh with provenance notes."""

    vertices: np.ndarray  # (n, 3) float64 [m], body-fixed
    faces: np.ndarray  # (m, 3) int64
    notes: list[str]

    def to_trimesh(self):
        """As a ``trimesh.Trimesh`` (no processing)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def volume_equivalent_radius(self) -> float:
        """Radius of the sphere of equal volume [m]."""
        return (3.0 * abs(self.to_trimesh().volume) / (4.0 * math.pi)) ** (1.0 / 3.0)


def subdivisions_for(diameter_m: float, gsd_m: float, max_faces: int, facet_px: float = 0.5) -> tuple[int, str]:
    """Icosphere level whose edges are <= ``facet_px`` pixels at closest approach, capped by ``max_faces``.

    Returns the level and a sentence saying which rule decided it.
    """
    radius = 0.5 * diameter_m
    target = facet_px * gsd_m
    level = 0
    while ICOSAHEDRON_EDGE * radius / 2**level > target and level < 12:
        level += 1
    cap = 0
    while 20 * 4 ** (cap + 1) <= max_faces:
        cap += 1
    if level > cap:
        edge_px = ICOSAHEDRON_EDGE * radius / 2**cap / gsd_m
        return cap, (f"{20 * 4**cap} faces (memory cap {max_faces}); facets are {edge_px:.2f} px at closest "
                     f"approach instead of {facet_px} px")
    return level, f"{20 * 4**level} faces: facets <= {facet_px} px at closest approach"


def _noise(unit: np.ndarray, rng: np.random.Generator, octaves: int = 5, waves: int = 24) -> np.ndarray:
    """Smooth random field on the sphere: sums of plane waves with random directions and phases."""
    field = np.zeros(len(unit))
    for octave in range(octaves):
        freq = 2.0 * 2.0**octave
        dirs = rng.normal(size=(waves, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        phase = rng.uniform(0, 2 * math.pi, waves)
        field += np.cos(freq * unit @ dirs.T + phase).sum(axis=1) / math.sqrt(waves) / 2.0**octave
    return field / 1.5


def _power_law(rng: np.random.Generator, n: int, d_min: float, d_max: float, slope: float) -> np.ndarray:
    """Diameters with cumulative N(>D) ~ D^-slope between d_min and d_max (inverse transform)."""
    u = rng.uniform(size=n)
    a, b = d_min**-slope, d_max**-slope
    return (a - u * (a - b)) ** (-1.0 / slope)


def _add_features(unit: np.ndarray, radius: float, rng: np.random.Generator, count: int, d_min: float,
                  d_max: float, slope: float, profile) -> np.ndarray:
    """Sum of radial offsets [m] of ``count`` circular features with a power-law size distribution."""
    from scipy.spatial import cKDTree

    offset = np.zeros(len(unit))
    if count == 0 or d_max <= d_min:
        return offset
    tree = cKDTree(unit)
    centres = rng.normal(size=(count, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    sizes = _power_law(rng, count, d_min, d_max, slope)
    for centre, size in zip(centres, sizes):
        reach = 1.6 * size / radius  # angular reach of the profile (rim included)
        idx = np.asarray(tree.query_ball_point(centre, 2.0 * math.sin(min(reach, math.pi) / 2)), dtype=np.int64)
        if idx.size:
            s = np.arccos(np.clip(unit[idx] @ centre, -1.0, 1.0)) * radius / (0.5 * size)  # distance / feature radius
            offset[idx] += profile(s, size)
    return offset


def _crater(s: np.ndarray, d: float) -> np.ndarray:
    """Simple crater: parabolic bowl of depth 0.2 D inside, rim of 0.04 D decaying outside."""
    inside = 0.2 * d * (s**2 - 1.0) + 0.04 * d
    outside = 0.04 * d * np.exp(-((s - 1.0) / 0.35) ** 2)
    return np.where(s < 1.0, inside, outside)


def _boulder(s: np.ndarray, d: float) -> np.ndarray:
    """Boulder: a Gaussian mound of height 0.5 D."""
    return 0.5 * d * np.exp(-2.0 * s**2)


def procedural_shape(diameter_m: float, axis_ratios: tuple[float, float], seed: int, subdivisions: int,
                     relief: float = 0.06, craters: int = 150, boulders: int = 300) -> TruthShape:
    """A deterministic, watertight, cratered and bouldered body (see module notes)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    unit = np.asarray(sphere.vertices, dtype=np.float64)
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    b, c = axis_ratios
    # ellipsoid radius along each unit direction, semi-axes (1, b, c) before scaling
    ell = 1.0 / np.sqrt(unit[:, 0] ** 2 + (unit[:, 1] / b) ** 2 + (unit[:, 2] / c) ** 2)
    radius = 0.5 * diameter_m
    r = radius * ell * (1.0 + relief * _noise(unit, rng))
    edge = ICOSAHEDRON_EDGE * radius / 2**subdivisions
    r += _add_features(unit, radius, rng, craters, max(3 * edge, 0.03 * radius), 0.4 * radius, 2.0, _crater)
    r += _add_features(unit, radius, rng, boulders, max(2 * edge, 0.004 * radius), 0.03 * radius, 3.0, _boulder)
    r = np.maximum(r, 0.05 * radius)
    shape = TruthShape(unit * r[:, None], np.asarray(sphere.faces, dtype=np.int64),
                       [f"procedural: seed {seed}, icosphere level {subdivisions}, {craters} craters, "
                        f"{boulders} boulders, relief {relief:g}"])
    return normalise(shape, diameter_m)


def _boundary_loops(faces: np.ndarray) -> list[list[int]]:
    """Closed loops of boundary edges, oriented opposite to their faces (hole orientation)."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.ravel()] == 1]
    nxt: dict[int, list[int]] = {}
    for a, b in boundary:
        nxt.setdefault(int(b), []).append(int(a))  # walk the hole: b -> a
    loops = []
    while nxt:
        start = next(iter(nxt))
        loop, v = [start], start
        while True:
            targets = nxt.get(v)
            if not targets:
                break
            w = targets.pop()
            if not targets:
                del nxt[v]
            if w == start:
                break
            loop.append(w)
            v = w
        loops.extend(sub for sub in _split_at_pinches(loop) if len(sub) >= 3)
    return loops


def _split_at_pinches(loop: list[int]) -> list[list[int]]:
    """Split a boundary walk that passes a vertex twice (holes touching at a vertex) into simple loops."""
    out, stack, seen = [], [], {}
    for v in loop:
        if v in seen:
            start = seen[v]
            out.append(stack[start:])
            for w in stack[start + 1:]:
                seen.pop(w, None)
            stack = stack[: start + 1]
        else:
            seen[v] = len(stack)
            stack.append(v)
    out.append(stack)
    return out


def repair(vertices: np.ndarray, faces: np.ndarray, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Merge duplicate vertices, drop degenerate faces, close holes with centroid fans; notes what was done."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True)  # merges duplicates, removes degenerate faces
    if len(mesh.vertices) < len(vertices):
        notes.append(f"merged {len(vertices) - len(mesh.vertices)} duplicate vertices")
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    loops = _boundary_loops(f)
    if loops:
        new_v, new_f = [v], [f]
        n = len(v)
        for loop in loops:
            new_v.append(v[loop].mean(axis=0, keepdims=True))
            ring = np.asarray(loop)
            new_f.append(np.column_stack([ring, np.roll(ring, -1), np.full(len(ring), n)]))
            n += 1
        v, f = np.concatenate(new_v), np.concatenate(new_f)
        notes.append(f"closed {len(loops)} holes ({sum(map(len, loops))} boundary edges) with centroid fans")
    fixed = trimesh.Trimesh(v, f, process=False)
    trimesh.repair.fix_normals(fixed)
    if not fixed.is_watertight:
        notes.append("mesh is still not watertight after repair: volumes and inside tests are approximate")
    return np.asarray(fixed.vertices, dtype=np.float64), np.asarray(fixed.faces, dtype=np.int64)


def normalise(shape: TruthShape, diameter_m: float) -> TruthShape:
    """Move the origin to the centre of mass (uniform density) and scale to the volume-equivalent diameter."""
    mesh = shape.to_trimesh()
    if mesh.volume < 0:
        mesh.invert()
    centre = np.asarray(mesh.center_mass) if mesh.is_watertight else mesh.vertices.mean(axis=0)
    v = np.asarray(mesh.vertices) - centre
    r_eq = (3.0 * abs(mesh.volume) / (4.0 * math.pi)) ** (1.0 / 3.0)
    scale = 0.5 * diameter_m / r_eq
    return TruthShape(v * scale, np.asarray(mesh.faces, dtype=np.int64),
                      shape.notes + [f"scaled by {scale:.6g} to a volume-equivalent diameter of {diameter_m:g} m"])


def mesh_problem(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Why a mesh cannot be a body's surface (``""`` when it can): non-finite vertices or no volume.

    Checked on the faces' vertices after :func:`repair` (so mixed face winding, which repair fixes,
    is not a problem); a flat, a one-face or a line mesh has no volume.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if faces.ndim != 2 or len(faces) == 0:
        return "mesh has no faces"
    index, inverse = np.unique(faces, return_inverse=True)
    used, faces = vertices[index], inverse.reshape(faces.shape)  # only the vertices faces use
    bad = int(np.count_nonzero(~np.isfinite(used).all(axis=1)))
    if bad:
        return f"mesh has {bad} vertices with NaN or infinite coordinates"
    if len(faces) < 4:
        return f"mesh has no volume ({len(faces)} face{'s' if len(faces) != 1 else ''}; a closed surface needs 4 or more)"
    v, f = repair(used, faces, [])
    extent = np.ptp(v, axis=0)
    import trimesh

    with np.errstate(all="ignore"):  # a flat mesh divides by its zero volume inside trimesh
        volume = abs(trimesh.Trimesh(v, f, process=False).volume)
    if not np.all(extent > 0) or not volume > 1e-9 * float(np.prod(extent)):
        return f"mesh has no volume (enclosed volume {volume:.3g} for a box of {' x '.join(f'{x:.3g}' for x in extent)})"
    return ""


def load_shape(path: str | Path, unit_m: float, diameter_m: float | None,
               object_name: str | None = None) -> TruthShape:
    """Import an OBJ/PLY/STL/glTF mesh (trimesh) or a .blend object, repair it and express it in metres.

    Parameters
    ----------
    path : path-like
        Mesh file; a ``.blend`` file is read by Blender in a worker process
        (:func:`pipeline.scene.blend.read_blend_mesh`: the object's world transform and modifiers applied).
    unit_m : float
        Length of one file unit in metres (1000 for kilometres).
    diameter_m : float or None
        Volume-equivalent diameter to scale to; None keeps the file's size.
    object_name : str, optional
        The mesh object of a ``.blend`` file.
    """
    from .blend import is_blend_path, read_blend_mesh

    if is_blend_path(path):
        vertices, faces = read_blend_mesh(path, object_name)
        return shape_from_arrays(vertices, faces, f"{Path(path).name} object {object_name!r}", unit_m, diameter_m)
    import trimesh

    loaded = trimesh.load(str(path), force="mesh", process=False)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"{Path(path).name}: no triangle mesh found")
    return shape_from_arrays(np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces),
                             Path(path).name, unit_m, diameter_m)


def shape_from_arrays(vertices: np.ndarray, faces: np.ndarray, label: str, unit_m: float,
                      diameter_m: float | None) -> TruthShape:
    """The truth shape of an imported triangle mesh: checked, repaired, in metres, centred and scaled.

    The one path every imported mesh takes (OBJ and the other trimesh formats, and .blend objects),
    so they give the same truth-mesh products.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    notes = [f"imported {label}: {len(vertices)} vertices, {len(faces)} faces"]
    problem = mesh_problem(vertices, np.asarray(faces))
    if problem:
        raise ValueError(f"{label}: {problem}")
    v, f = repair(vertices * unit_m, np.asarray(faces), notes)
    shape = TruthShape(v, f, notes)
    if diameter_m is None:
        diameter_m = 2.0 * shape.volume_equivalent_radius
    return normalise(shape, diameter_m)


def shipped_shape_path(name: str) -> Path:
    """Path of a shipped shape model (``steins``, ``toutatis``, ``gaspra``)."""
    return RESOURCE_DIR / SHIPPED[name]


def write_ply(shape: TruthShape, path: str | Path) -> None:
    """Binary little-endian PLY of the truth mesh (vertices in metres, float64)."""
    header = ("ply\nformat binary_little_endian 1.0\ncomment SISPO Studio truth mesh, body-fixed frame, metres\n"
              f"element vertex {len(shape.vertices)}\nproperty double x\nproperty double y\nproperty double z\n"
              f"element face {len(shape.faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.zeros(len(shape.faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    faces["n"], faces["idx"] = 3, shape.faces
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(np.ascontiguousarray(shape.vertices, dtype="<f8").tobytes())
        handle.write(faces.tobytes())


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (float64) and faces (int32) of a PLY written by :func:`write_ply`."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").split("\n")
    nv = int(next(x for x in header if x.startswith("element vertex")).split()[-1])
    nf = int(next(x for x in header if x.startswith("element face")).split()[-1])
    verts = np.frombuffer(data, dtype="<f8", count=3 * nv, offset=end).reshape(nv, 3)
    faces = np.frombuffer(data, dtype=[("n", "u1"), ("idx", "<i4", (3,))], count=nf, offset=end + 24 * nv)["idx"]
    return verts, np.ascontiguousarray(faces)


def shape_source(body, project_dir: Path) -> Path | None:
    """The mesh file a body uses (shipped or user file), or None for procedural shapes."""
    if body.shape == "procedural":
        return None
    if body.shape == "file":
        path = Path(body.shape_file)
        return path if path.is_absolute() else (project_dir / path)
    return shipped_shape_path(body.shape)


def build_truth(body, project_dir: Path, gsd_at_ca_m: float) -> TruthShape:
    """The truth shape of a project's body (procedural resolution chosen from the closest-approach GSD)."""
    source = shape_source(body, project_dir)
    if source is None:
        level, why = subdivisions_for(body.diameter, gsd_at_ca_m, body.max_faces)
        shape = procedural_shape(body.diameter, tuple(body.axis_ratios), body.seed, level, body.relief,
                                 body.craters, body.boulders)
        shape.notes.append(why)
        return shape
    if not source.is_file():
        raise FileNotFoundError(f"body.shape_file: {source.name} not found beside the project")
    unit = 1000.0 if (body.shape != "file" or body.shape_unit == "km") else 1.0
    return load_shape(source, unit, body.diameter, getattr(body, "shape_object", None))
