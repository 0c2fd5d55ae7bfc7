"""Batch rendering with the quick-look engine (``render.engine = "quicklook"``): same items, same EXR layout.

Each chunk creates its own renderer on its own thread (an EGL context belongs to the thread that made
it) and writes ``frame.exr`` with the ``ViewLayer.Combined`` RGBA layer of the Cycles frames, full
frame, so the compose stage treats both engines alike.
"""

from __future__ import annotations

import time

import numpy as np


def render_chunk(ctx, prep: dict, items: list[str], commit, fail) -> None:
    """Render ``items`` with OpenGL and commit each frame as it finishes."""
    from .images import write_exr
    from .job import model_albedo
    from .quicklook import QuickLookFrame, QuickLookRenderer

    inst, body = ctx.model.instrument, ctx.model.body
    focal_px = inst.focal_length / inst.pixel_pitch
    renderer = QuickLookRenderer(*prep["mesh"])
    try:
        for item in items:
            ctx.token.check()
            spec = prep["specs"][item]
            folder = ctx.cache.new_folder(item)
            if spec.get("crop") == "empty":
                commit(item, folder, {"empty": True, "samples": 0})
                continue
            start = time.perf_counter()
            try:
                frame = QuickLookFrame(np.array(spec["cam_pos_m"]), np.array(spec["R_body_from_cam"]),
                                       np.array(spec["sun_dir"]))
                radiance, alpha = renderer.render(frame, inst.width, inst.height, focal_px, inst.width / 2,
                                                  inst.height / 2, body.reflectance, model_albedo(body),
                                                  body.roughness)
                rgba = np.dstack([radiance, radiance, radiance, alpha]).astype(np.float32)
                write_exr(folder / "frame.exr", {"ViewLayer.Combined": rgba})
            except Exception as exc:  # one frame failing must not lose the others
                fail(item, f"{type(exc).__name__}: {exc}")
                continue
            commit(item, folder, {"seconds": time.perf_counter() - start, "crop": None, "samples": 0,
                                  "zoom": None, "body_centre_px": None, "engine": "quicklook"})
    finally:
        renderer.release()
