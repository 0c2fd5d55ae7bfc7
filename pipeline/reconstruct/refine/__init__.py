"""Refiners: the registry (:data:`REFINERS`) and the interface every refiner implements.

A refiner improves the stereo mesh of the chosen model after meshing, from the received frames
(:mod:`.shading`: the multi-image photoclinometry core; :mod:`.photoclinometry` registers it as
``"photoclinometry"``). Adding one is one new module in this package that registers it (see
:mod:`pipeline.registry`); ``reconstruction.refine`` accepts every registered name and ``"none"``.
"""

from __future__ import annotations

from typing import ClassVar

from ...registry import Backend, Registry


class Refiner(Backend):
    """Base of the refiners (``name``: the value of ``reconstruction.refine``; ``title``: the progress line)."""

    title: ClassVar[str] = "mesh refinement"

    def refine(self, verts, faces, model: dict, frames: dict, sun_cam: dict, intr, cfg, body, token, say):
        """Refine a mesh; returns ``(vertices, per-vertex scalars, facts)`` (vertices None when nothing ran).

        ``verts``/``faces``: the stereo mesh (model frame); ``model``: the chosen model's arrays
        (:func:`pipeline.reconstruct.sfm.model_arrays`); ``frames``: frame name -> received image file;
        ``sun_cam``: frame name -> unit vector towards the Sun in that camera's frame (from the known
        attitude); ``intr``: :class:`pipeline.reconstruct.frames.Intrinsics`; ``cfg`` the reconstruction
        section, ``body`` the body section (its reflectance law); ``say`` a one-line progress callback.
        ``facts["accepted"]`` says whether the refined mesh passed the refiner's observable check (else the
        stereo mesh stays the result); ``facts["note"]`` says why in one line.
        """
        raise NotImplementedError


REFINERS: Registry[Refiner] = Registry("refiner", __name__)
