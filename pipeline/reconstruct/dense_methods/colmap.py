"""``colmap``: COLMAP's PatchMatch stereo needs a CUDA build of pycolmap and a GPU.

Without CUDA the run stops with one line naming the CPU methods (never a silent substitution). With
CUDA, PatchMatch through pycolmap is not wired in yet: SGBM runs and the result says so.
"""

from __future__ import annotations

from . import DENSE_METHODS
from .sgbm import SGBM


class ColmapPatchMatch(SGBM):
    """COLMAP PatchMatch on a CUDA build; refused on a CPU build."""

    name = "colmap"
    libraries = ("opencv-contrib-python-headless", "pycolmap")

    def unavailable(self) -> str | None:
        import pycolmap

        if not pycolmap.has_cuda:
            return ("dense = 'colmap' needs a CUDA build of pycolmap (this one has none): use dense = "
                    "'patchmatch' (multi-view stereo on the CPU) or 'sgbm'")
        return None

    def points(self, model, images, intr, cfg, token, notes):
        reason = self.unavailable()
        if reason:
            raise RuntimeError(reason)
        notes.append("dense = 'colmap': COLMAP's PatchMatch is not wired in; used SGBM on the CPU instead.")
        return super().points(model, images, intr, cfg, token, notes)


DENSE_METHODS.register(ColmapPatchMatch)
