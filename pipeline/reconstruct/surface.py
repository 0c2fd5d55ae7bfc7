"""From points to a surface: oriented normals, Poisson meshing (pycolmap), trimming and exports."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def oriented_normals(points: np.ndarray, view_dir: np.ndarray, k: int = 16) -> np.ndarray:
    """PCA normals from the ``k`` nearest neighbours, each flipped to face its observing cameras."""
    from scipy.spatial import cKDTree

    k = int(min(k, len(points)))
    _, idx = cKDTree(points).query(points, k=k)
    nbrs = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbrs, nbrs)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    flip = np.einsum("ij,ij->i", normals, view_dir) < 0
    normals[flip] *= -1.0
    return normals


def write_scalar_ply(path: Path, points: np.ndarray, normals: np.ndarray | None = None,
                     scalars: dict[str, np.ndarray] | None = None, faces: np.ndarray | None = None) -> None:
    """Binary PLY of points (float64 x, y, z; float32 normals and named per-vertex scalars; optional faces)."""
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    scalars = scalars or {}
    fields += [(name, "<f4") for name in scalars]
    data = np.zeros(len(points), dtype=fields)
    data["x"], data["y"], data["z"] = np.asarray(points, float).T
    if normals is not None:
        data["nx"], data["ny"], data["nz"] = np.asarray(normals).T
    for name, values in scalars.items():
        data[name] = values
    props = "".join(f"property {'double' if t == '<f8' else 'float'} {n}\n" for n, t in fields)
    face_header = f"element face {len(faces)}\nproperty list uchar int vertex_indices\n" if faces is not None else ""
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{props}{face_header}end_header\n"
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(data.tobytes())
        if faces is not None:
            packed = np.zeros(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
            packed["n"], packed["idx"] = 3, faces
            handle.write(packed.tobytes())


def point_spacing(points: np.ndarray) -> float:
    """Median distance of a point to its nearest neighbour."""
    from scipy.spatial import cKDTree

    return float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))


def auto_depth(points: np.ndarray) -> int:
    """Poisson octree depth whose cells are about two point spacings across the cloud's extent."""
    extent = float(np.ptp(points, axis=0).max())
    return int(np.clip(np.ceil(np.log2(max(extent / (2.0 * max(point_spacing(points), 1e-12)), 2.0))), 6, 11))


def poisson(points: np.ndarray, normals: np.ndarray, work: Path, depth: int | None, threads: int = -1):
    """Screened Poisson surface (pycolmap); returns a trimesh.Trimesh or None when it produced nothing."""
    import pycolmap
    import trimesh

    depth = auto_depth(points) if depth is None else depth
    work.mkdir(parents=True, exist_ok=True)
    # Poisson works in a unit-free octree; centring and scaling avoid float32 loss on metric coordinates.
    centre = points.mean(axis=0)
    scale = float(np.abs(points - centre).max()) or 1.0
    src, dst = work / "poisson_in.ply", work / "poisson_out.ply"
    write_scalar_ply(src, (points - centre) / scale, normals)
    options = pycolmap.PoissonMeshingOptions(depth=depth, trim=0.0, color=False, num_threads=threads)
    pycolmap.poisson_meshing(src, dst, options)
    if not dst.exists():
        return None
    mesh = trimesh.load(dst, process=False, force="mesh")
    if len(mesh.faces) == 0:
        return None
    return trimesh.Trimesh(np.asarray(mesh.vertices, float) * scale + centre, np.asarray(mesh.faces), process=False)


def trim(mesh, points: np.ndarray, factor: float = 3.0, min_component: float = 0.1):
    """Drop faces far from every input point (Poisson's unsupported surface) and small islands.

    A face is kept when its centroid lies within ``factor`` x the points' median neighbour spacing of
    some point; then connected components smaller than ``min_component`` of the largest are removed.
    """
    import trimesh
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    spacing = float(np.median(tree.query(points, k=2)[0][:, 1]))
    dist = tree.query(mesh.triangles_center, k=1)[0]
    kept = mesh.faces[dist <= factor * max(spacing, 1e-12)]
    if len(kept) == 0:
        return None
    out = trimesh.Trimesh(mesh.vertices, kept, process=True)
    labels = trimesh.graph.connected_component_labels(out.face_adjacency, node_count=len(out.faces))
    sizes = np.bincount(labels)
    keep = sizes[labels] >= min_component * sizes.max()
    if not keep.all():
        out = trimesh.Trimesh(out.vertices, out.faces[keep], process=True)
        out.remove_unreferenced_vertices()
    return out


def simplify(mesh, max_faces: int, work: Path):
    """QEM decimation (pycolmap) to at most ``max_faces`` faces; the mesh itself when already small."""
    import pycolmap
    import trimesh

    if len(mesh.faces) <= max_faces:
        return mesh
    work.mkdir(parents=True, exist_ok=True)
    src, dst = work / "simplify_in.ply", work / "simplify_out.ply"
    centre = mesh.vertices.mean(axis=0)
    write_scalar_ply(src, mesh.vertices - centre, faces=mesh.faces)
    pycolmap.simplify_mesh(src, dst, pycolmap.MeshSimplificationOptions(target_face_ratio=max_faces / len(mesh.faces),
                                                                        interpolate_colors=False))
    out = trimesh.load(dst, process=False, force="mesh")
    return trimesh.Trimesh(np.asarray(out.vertices, float) + centre, np.asarray(out.faces), process=True)


def export_mesh(mesh, folder: Path, stem: str = "mesh") -> list[str]:
    """Write ``stem``.ply, .obj and .glb; returns the file names."""
    names = []
    for ext in ("ply", "obj", "glb"):
        path = folder / f"{stem}.{ext}"
        mesh.export(path)
        names.append(path.name)
    return names
