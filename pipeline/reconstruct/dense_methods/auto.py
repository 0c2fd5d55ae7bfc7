"""``auto``: PatchMatch when its measured cost fits ``dense_budget``, SGBM otherwise.

The benchmark (benchmarks/bench_reconstruct.py, docs/reconstruction.md) measures PatchMatch's mesh as the
better one wherever both ran (quick.sispo: F 0.73 against 0.47), and SGBM as one to two orders of
magnitude faster. So ``auto`` runs PatchMatch on one reference view (the middle frame), extrapolates its
time per body pixel to every view's body pixels, and runs PatchMatch on all views when the estimate fits
the budget, SGBM otherwise; the estimate and the choice are in the facts and a note.
"""

from __future__ import annotations

import time

from . import DENSE_METHODS, DenseMethod
from .patchmatch import PatchMatch
from .sgbm import SGBM


class Auto(DenseMethod):
    """The choice between :class:`PatchMatch` and :class:`SGBM` by measured cost."""

    name = "auto"
    title = "dense stereo (auto: PatchMatch or SGBM)"
    version = 1
    libraries = ("numba", "opencv-contrib-python-headless")

    def points(self, model, images, intr, cfg, token, notes):
        from ..mvs import patchmatch

        n = len(model["names"])
        probe = {}
        if n >= 2:
            started = time.monotonic()
            _, _, _, probe = patchmatch(model, images, intr, sources=cfg.mvs_sources, iterations=cfg.mvs_iterations,
                                        level=cfg.mvs_level, baseline_rad=cfg.dense_baseline, seed=cfg.seed,
                                        token=token, views=[n // 2])
            probe_s = time.monotonic() - started
            per_pixel = probe.get("photometric_s", probe_s) / max(probe.get("pixels", 0), 1)
            estimate = per_pixel * probe.get("total_pixels", 0)
        else:
            estimate = float("inf")
        choice = PatchMatch() if estimate <= cfg.dense_budget else SGBM()
        notes.append(f"dense = 'auto': PatchMatch estimated at {estimate:.0f} s from one view (budget "
                     f"{cfg.dense_budget:.0f} s): ran {choice.name}.")
        points, view, facts, *normals = choice.points(model, images, intr, cfg, token, notes)
        facts = {**facts, "auto": {"estimate_s": estimate, "budget_s": cfg.dense_budget, "chosen": choice.name}}
        return (points, view, facts, *normals)


DENSE_METHODS.register(Auto)
