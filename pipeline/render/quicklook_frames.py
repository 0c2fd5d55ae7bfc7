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
    from .images import INDEX_CHANNEL, body_number, write_exr
    from .quicklook import QuickLookFrame, QuickLookRenderer

    from .quicklook import QuickLookBody

    bodies = [QuickLookBody(b.vertices, b.faces, b.reflectance, b.albedo, b.roughness) for b in setup.secondaries]
    renderer = QuickLookRenderer(setup.vertices, setup.faces, secondaries=bodies)  # full mesh: a product
    device = f"OpenGL: {renderer.gl_renderer}"
    setup.device_used = device
    try:
        for spec in frames:
            token.check()
            start = time.perf_counter()
            try:
                poses = tuple((np.array(b["pos_m"]), np.array(b["R_primary_from_sec"]))
                              for b in spec.get("secondaries", []))
                frame = QuickLookFrame(np.array(spec["cam_pos_m"]), np.array(spec["R_body_from_cam"]),
                                       np.array(spec["sun_dir"]), poses)
                radiance, alpha = renderer.render(frame, setup.width, setup.height, setup.focal_px,
                                                  setup.width / 2, setup.height / 2, setup.reflectance,
                                                  setup.albedo, setup.roughness)
                rgba = np.dstack([radiance, radiance, radiance, alpha]).astype(np.float32)
                layers = {"ViewLayer.Combined": rgba}
                if setup.secondaries:  # which body each pixel shows, as Cycles' object index pass
                    layers[INDEX_CHANNEL] = body_number(renderer.body_index, alpha)
                write_exr(out[spec["id"]], layers)
            except Exception as exc:  # one frame failing must not lose the others
                on_fail(spec["id"], f"{type(exc).__name__}: {exc}")
                continue
            on_frame(spec["id"], {"seconds": time.perf_counter() - start, "crop": None, "samples": None,
                                  "zoom": None, "body_centre_px": None, "engine": "quicklook", "device": device})
    finally:
        renderer.release()
