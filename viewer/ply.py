"""Reading binary PLY files with named per-vertex scalars (e.g. ``error_m``) into pyvista meshes (no Qt).

VTK's PLY reader keeps only positions, normals and colours; the evaluate stage writes its scores as
extra float vertex properties, so this reader keeps every vertex property as point data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "<i2", "int16": "<i2",
          "ushort": "<u2", "uint16": "<u2", "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
          "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8"}


def read_ply_arrays(path: str | Path) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """Vertex properties by name and triangle indices (None without faces) of a binary little-endian PLY.

    Raises
    ------
    ValueError
        For ASCII or big-endian files, or faces that are not all triangles.
    """
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    elements: list[tuple[str, int, list]] = []
    for line in data[:end].decode("ascii").splitlines():
        words = line.split()
        if words[:1] == ["format"] and words[1] != "binary_little_endian":
            raise ValueError(f"{path}: PLY format {words[1]} not read here (binary_little_endian only)")
        if words[:1] == ["element"]:
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"]:
            elements[-1][2].append(words[1:])
    offset, vertices, faces = end, {}, None
    for name, count, props in elements:
        if props and props[0][0] == "list":
            _, count_type, index_type, _ = props[0]
            dtype = np.dtype([("n", _TYPES[count_type]), ("idx", _TYPES[index_type], (3,))])
            block = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
            if count and not np.all(block["n"] == 3):
                raise ValueError(f"{path}: only triangle faces are read")
            faces = block["idx"].astype(np.int64)
        else:
            dtype = np.dtype([(p[1], _TYPES[p[0]]) for p in props])
            block = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
            if name == "vertex":
                vertices = {p[1]: np.asarray(block[p[1]]) for p in props}
        offset += dtype.itemsize * count
    return vertices, faces


def ply_mesh(path: str | Path):
    """A pyvista ``PolyData`` with every vertex property other than x, y, z as point data."""
    import pyvista as pv

    from .scene3d import faces_to_vtk

    props, faces = read_ply_arrays(path)
    points = np.column_stack([props["x"], props["y"], props["z"]]).astype(np.float64)
    mesh = pv.PolyData(points, faces_to_vtk(faces)) if faces is not None and len(faces) else pv.PolyData(points)
    for name, values in props.items():
        if name not in ("x", "y", "z"):
            mesh.point_data[name] = values.astype(np.float64)
    return mesh
