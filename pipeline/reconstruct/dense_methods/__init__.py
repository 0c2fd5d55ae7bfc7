"""Dense methods: the registry (:data:`DENSE_METHODS`) and the interface every method implements.

A dense method turns the chosen sparse model and the prepared frames into a point cloud with viewing
directions (for the normals' orientation). Adding one is one new module in this package that registers
it (see :mod:`pipeline.registry`); ``reconstruction.dense`` accepts every registered name and ``"none"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from ...registry import Backend, Registry


class DenseMethod(Backend):
    """Base of the dense methods (``name``: the value of ``reconstruction.dense``; ``title``: what the
    progress line says while it runs)."""

    title: ClassVar[str] = "dense stereo"

    def unavailable(self) -> str | None:
        """Why this method cannot run here (one line), checked before the stage starts; None when it can."""
        return None

    def points(self, model: dict, images: Path, intr, cfg, token, notes: list[str]):
        """``(points (n, 3), view directions (n, 3), facts)`` in the model frame, optionally followed by
        the points' unit normals (n, 3) when the method estimates them (else PCA normals are used).

        ``model`` holds the chosen model's arrays (:func:`pipeline.reconstruct.sfm.model_arrays`), ``images``
        the prepared frames, ``cfg`` the reconstruction section; append plain-language notes to ``notes``.
        """
        raise NotImplementedError


DENSE_METHODS: Registry[DenseMethod] = Registry("dense method", __name__)
