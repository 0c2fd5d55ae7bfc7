"""PatchMatch multi-view stereo on the CPU (``patchmatch``): :func:`pipeline.reconstruct.mvs.patchmatch`."""

from __future__ import annotations

from . import DENSE_METHODS, DenseMethod


class PatchMatch(DenseMethod):
    """Per-view depth and normal maps (numba PatchMatch), geometric consistency, fusion with normals."""

    name = "patchmatch"
    title = "multi-view stereo (PatchMatch)"
    version = 1
    libraries = ("numba", "opencv-contrib-python-headless")

    def points(self, model, images, intr, cfg, token, notes):
        from ..mvs import patchmatch

        points, view, normals, facts = patchmatch(
            model, images, intr, sources=cfg.mvs_sources, iterations=cfg.mvs_iterations, level=cfg.mvs_level,
            baseline_rad=cfg.dense_baseline, seed=cfg.seed, token=token)
        if facts.get("skipped"):
            notes.append("PatchMatch skipped " + ", ".join(f"{v} views ({k})" for k, v in facts["skipped"].items()) + ".")
        return points, view, facts, normals


DENSE_METHODS.register(PatchMatch)
