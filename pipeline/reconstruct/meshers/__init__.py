"""Meshers: the registry (:data:`MESHERS`) and the interface every mesher implements.

A mesher turns points with oriented normals into a surface. Adding one is one new module in this package
that registers it (see :mod:`pipeline.registry`); ``reconstruction.mesh`` accepts every registered name and
``"none"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from ...registry import Backend, Registry


class Mesher(Backend):
    """Base of the meshers (``name``: the value of ``reconstruction.mesh``; ``title``: what the progress
    line says; fewer than ``min_points`` points give no mesh, with a note)."""

    title: ClassVar[str] = "mesh"
    min_points: ClassVar[int] = 20

    def mesh(self, points, normals, work: Path, cfg):
        """A ``trimesh.Trimesh`` of the surface through ``points`` (model frame), or None when it made none.

        ``normals`` are unit normals facing the cameras, ``work`` a folder of its own, ``cfg`` the
        reconstruction section.
        """
        raise NotImplementedError

    def watertight(self, work: Path, cfg):
        """The closed surface before trimming, when the mesher makes one (after :meth:`mesh` in the same
        ``work`` folder), else None: a separate, labelled product, never the scored mesh."""
        return None


MESHERS: Registry[Mesher] = Registry("mesher", __name__)
