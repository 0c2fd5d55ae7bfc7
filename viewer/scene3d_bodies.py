"""A multiple system's secondaries in the 3D fly-by view (no Qt): their poses in the view's frame.

The view is in ICRF axes centred on the primary (:mod:`viewer.scene3d`); a secondary's mesh (its own body
frame, metres) is placed at frame ``k`` by the scene stage's ``R_sec_from_icrf`` and ``sec_r_m``. The meshes
travel with the scene arrays under :data:`MESHES` (only for a multiple system), so the view needs no other
argument.
"""

from __future__ import annotations

import numpy as np

MESHES = "secondary_meshes"  # arrays key: list of (vertices, faces), one per secondary, [[bodies]] order
COLOUR = "#9fb4c7"


def secondary_matrix(arrays: dict, k: int, j: int) -> np.ndarray:
    """4x4 transform secondary ``j`` body-fixed -> ICRF centred on the primary at frame ``k``."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(arrays["R_sec_from_icrf"][k, j]).T
    m[:3, 3] = np.asarray(arrays["sec_r_m"][k, j], dtype=np.float64)
    return m


def secondaries(arrays: dict) -> list:
    """The secondaries' meshes carried by the arrays (empty for one body)."""
    return list(arrays.get(MESHES, ()))
