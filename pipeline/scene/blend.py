"""Meshes from ``.blend`` files (``body.shape_file = "x.blend"``, ``body.shape_object = "Name"``).

Blender files can only be read by Blender, so the reading runs in a worker process
(:mod:`pipeline.scene.blend_worker`, started the way the Cycles render worker is: this interpreter,
``-m``, the package on ``PYTHONPATH``, :func:`pipeline.jobs.run_process`). Nothing here imports
``bpy``; the GUI and the stages only see arrays.

The result is the object's evaluated mesh (modifiers applied) in world coordinates (its
``matrix_world``: parents and constraints included), triangulated; from there it is treated exactly
like an OBJ (:func:`pipeline.scene.shapes.shape_from_arrays`).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

# how a .blend file starts: uncompressed, gzip (Blender < 3.0 with compression) or zstd (3.0 and later)
BLEND_MAGIC = (b"BLENDER", b"\x1f\x8b", b"\x28\xb5\x2f\xfd")
READ_TIMEOUT_S = 300.0  # opening a large file and evaluating its modifiers; a hang is stopped, never waited on

PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # put on the worker's PYTHONPATH
_memo: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


class BlendError(ValueError):
    """A .blend file, or an object in it, that cannot be a body (one line, for the user)."""


def is_blend_path(path: str | os.PathLike | None) -> bool:
    """Whether a shape file name is a Blender file (by its suffix)."""
    return path is not None and Path(str(path)).suffix.lower() == ".blend"


def check_blend_header(path: Path) -> None:
    """Refuse a file that does not start like a .blend file (cheap: 7 bytes, no Blender)."""
    with open(path, "rb") as handle:
        head = handle.read(8)
    if not head.startswith(BLEND_MAGIC):
        raise BlendError(f"{path.name}: not a .blend file (it does not start with a Blender file header)")


def read_blend_mesh(path: str | os.PathLike, object_name: str | None,
                    timeout_s: float = READ_TIMEOUT_S) -> tuple[np.ndarray, np.ndarray]:
    """World-space vertices (float64, Blender units) and triangles of one mesh object of a .blend file.

    Parameters
    ----------
    path : path-like
        The .blend file.
    object_name : str or None
        Name of the object (``bpy.data.objects`` key). None or empty: raises, listing the mesh objects.
    timeout_s : float
        Wall-clock limit of the worker.

    Returns
    -------
    vertices, faces : ndarray
        (n, 3) float64 and (m, 3) int64.

    Raises
    ------
    BlendError
        One line: not a .blend file, object not found (the mesh objects listed), not a mesh, no faces,
        or the worker failed.
    """
    from ..jobs import run_process

    path = Path(path)
    check_blend_header(path)
    stat = path.stat()
    memo_key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns, object_name or "")
    if memo_key in _memo:  # the project check and the scene stage in one process read it once
        v, f = _memo[memo_key]
        return v.copy(), f.copy()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]))
    with tempfile.TemporaryDirectory(prefix="sispo-blend-") as tmp:
        out = Path(tmp) / "mesh.npz"
        result = run_process([sys.executable, "-m", f"{__package__}.blend_worker", str(path), object_name or "",
                              str(out)], timeout_s=timeout_s, env=env)
        lines = result.stdout.splitlines()
        errors = [line[len("ERROR "):] for line in lines if line.startswith("ERROR ")]
        if errors:
            raise BlendError(f"{path.name}: {errors[-1]}")
        if result.timed_out:
            raise BlendError(f"{path.name}: reading it with Blender took longer than {timeout_s:g} s")
        if result.returncode != 0 or not out.is_file():
            tail = (result.stderr.strip().splitlines() or [f"exit status {result.returncode}"])[-1]
            raise BlendError(f"{path.name}: the Blender reader failed ({tail})")
        with np.load(out) as data:
            vertices = np.asarray(data["vertices"], dtype=np.float64)
            faces = np.asarray(data["faces"], dtype=np.int64)
    _memo[memo_key] = (vertices, faces)
    return vertices.copy(), faces.copy()
