"""The quick-look engine (``render.engine = "quicklook"``): OpenGL, direct light only (see :mod:`..quicklook`)."""

from __future__ import annotations

from . import ENGINES, RenderEngine


class QuickLookEngine(RenderEngine):
    """moderngl rasteriser of the truth mesh with the reflectance law; no albedo texture, no shadows of bounces."""

    name = "quicklook"
    version = 2  # 2: vertex normals, filtered shadow map with normal offset, back faces culled
    libraries = ("moderngl",)

    def note(self, model) -> str:
        return ("quick-look engine (OpenGL): direct light only, no albedo texture, full mesh; measured against "
                "converged Cycles frames (docs/render.md, benchmarks/bench_quicklook.py; tests/test_quicklook.py "
                "checks silhouette IoU >= 0.99, mean per-pixel error over lit pixels <= 5 %, flux <= 2 %)")

    def summary(self, setup) -> dict:
        """No Monte Carlo samples; the device is the OpenGL renderer the frames reported (e.g. llvmpipe)."""
        return {"samples": None,
                "samples_why": "none: OpenGL rasteriser, one shading sample per pixel at its centre (no render noise)",
                **({"device": setup.device_used} if setup.device_used else {})}

    def render(self, setup, frames, out, token, on_frame, on_fail) -> None:
        from ..quicklook_frames import render_frames

        render_frames(setup, frames, out, token, on_frame, on_fail)


ENGINES.register(QuickLookEngine)
