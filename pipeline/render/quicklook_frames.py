"""Batch rendering with the quick-look engine (``render.engine = "quicklook"``): same items, same EXR layout.

Each chunk creates its own renderer on its own thread (an EGL context belongs to the thread that made
it) and writes the ``ViewLayer.Combined`` RGBA layer of the Cycles frames, full frame, so the compose
stage treats both engines alike.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from .job import RenderSetup


def render_frames(setup: RenderSetup, frames: list[dict], out: dict[str, Path], token,
                  on_frame: Callable[[str, dict], None], on_fail: Callable[[str, str], None]) -> None:
    """Render the frame specs ``frames`` with OpenGL into ``out[id]`` (EXR); report each as it finishes.

    ``on_frame(id, facts)`` gets the frame's facts (its item result); ``on_fail(id, message)`` a frame
    that raised while the others go on.
    """
    from .images import write_exr
    from .quicklook import QuickLookFrame, QuickLookRenderer

    renderer = QuickLookRenderer(setup.vertices, setup.faces)  # full mesh: a product, not a preview
    device = f"OpenGL: {renderer.gl_renderer}"
    setup.device_used = device
    try:
        for spec in frames:
            token.check()
            start = time.perf_counter()
            try:
                frame = QuickLookFrame(np.array(spec["cam_pos_m"]), np.array(spec["R_body_from_cam"]),
                                       np.array(spec["sun_dir"]))
                radiance, alpha = renderer.render(frame, setup.width, setup.height, setup.focal_px,
                                                  setup.width / 2, setup.height / 2, setup.reflectance,
                                                  setup.albedo, setup.roughness)
                rgba = np.dstack([radiance, radiance, radiance, alpha]).astype(np.float32)
                write_exr(out[spec["id"]], {"ViewLayer.Combined": rgba})
            except Exception as exc:  # one frame failing must not lose the others
                on_fail(spec["id"], f"{type(exc).__name__}: {exc}")
                continue
            on_frame(spec["id"], {"seconds": time.perf_counter() - start, "crop": None, "samples": None,
                                  "zoom": None, "body_centre_px": None, "engine": "quicklook", "device": device})
    finally:
        renderer.release()
