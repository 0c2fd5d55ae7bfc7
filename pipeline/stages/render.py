"""Render stage: frames of the truth mesh by the project's engine, one cache item per frame.

Frames go to the engine (:mod:`pipeline.render.engines`: Cycles worker processes, the OpenGL quick-look)
in chunks of ``render.chunk_size``; each finished frame is committed to the cache at once, so a killed
run loses no finished frame, and a frame that fails is reported while the others go on.

Per frame: :data:`FRAME_EXR` (multilayer float32: ``ViewLayer.Combined`` RGBA radiance per unit solar
irradiance [sr^-1], plus ``ViewLayer.Depth`` / ``ViewLayer.Normal`` when ``render.passes`` asks) unless
the body is out of view; the item result has the render window (``crop``) and the box of the body's
pixels (``body_box``).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

from .. import report as rep
from ..registry import backend_key
from ..render.engines import ENGINES
from ..stage import Stage, StageContext, section_params
from .scene import frame_arrays, secondary_meshes, truth_mesh

FRAME_EXR = "frame.exr"


def rendered_frame(item, instrument):
    """Radiance per unit irradiance and alpha of a render item entry, placed in the full frame."""
    from ..render.images import full_frame

    return full_frame(item.file(FRAME_EXR), item.result, instrument.width, instrument.height)


class RenderStage(Stage):
    """Frames of the truth mesh by the project's render engine (:mod:`pipeline.render.engines`)."""

    name = "render"
    title = "Render"
    STAGE_VERSION = 6  # 6: items carry the body's pixel box
    depends_on = ("scene",)
    item_outputs = {FRAME_EXR: "multilayer float32 EXR: ViewLayer.Combined RGBA radiance per unit solar irradiance "
                               "[1/sr] (+ Depth / Normal passes); cropped to the item result's crop window; absent "
                               "when the body is out of view"}

    def params(self, model) -> dict:
        """Renderer settings, the engine (its version and library), surface, and what the automatic sample
        count depends on."""
        body = model.body
        return {
            "render": section_params(model.render),
            "engine": backend_key(ENGINES.get(model.render.engine)),
            "surface": {"albedo": body.albedo, "convention": body.albedo_convention, "model": body.reflectance,
                        "roughness": body.roughness, "variation": body.albedo_variation, "seed": body.seed},
            "noise_basis": {"exposure": model.sampling.exposure, "qe": model.instrument.quantum_efficiency,
                            "aperture": model.instrument.aperture,
                            # auto exposure: samples planned for the brightest pixel at 0.8 x full well
                            **({"auto_exposure_full_well": model.sensor.full_well}
                               if model.sensor.exposure_mode == "auto" else {})},
            # a multiple system: each secondary's surface (its shape and poses come in the scene's key)
            **({"secondary_surfaces": [{"albedo": b.albedo, "convention": b.albedo_convention, "model": b.reflectance,
                                        "roughness": b.roughness, "variation": b.albedo_variation, "seed": b.seed}
                                       for b in model.secondaries]} if model.secondaries else {}),
        }

    def items(self, ctx: StageContext) -> list[str]:
        return [f"f{k:04d}" for k in range(ctx.model.sampling.frames)]

    def chunk_size(self, ctx: StageContext) -> int:
        """``render.chunk_size``; ``"auto"``: the frames split evenly over the jobs running at once, so each
        worker pays its fixed cost (Blender start-up, mesh, BVH: ~18 CPU-s on the Didymos mesh) once per
        run instead of once per 8 frames."""
        size = ctx.model.render.chunk_size
        if size == "auto":
            return max(1, math.ceil(ctx.model.sampling.frames / max(1, ctx.concurrency)))
        return int(size)

    def prepare(self, ctx: StageContext):
        """Mesh arrays (copied for the workers), convex hull and per-frame specs (shared by the chunks)."""
        from ..render.job import render_setup

        scene = ctx.upstream["scene"]
        verts, faces = truth_mesh(scene)
        folder = ctx.cache.new_folder("render-inputs")
        try:
            setup = render_setup(ctx.model, frame_arrays(scene), verts, faces, folder, ctx.threads,
                                 secondary_meshes(scene))
            ENGINES.get(ctx.model.render.engine).prepare(setup)
            return setup
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    def release(self, ctx: StageContext, state) -> None:
        """The engine's per-run resources, then this run's prepared inputs (mesh copies in the cache's temp folder)."""
        try:
            ENGINES.get(ctx.model.render.engine).release(state)
        finally:
            shutil.rmtree(state.folder, ignore_errors=True)

    def item_work(self, ctx: StageContext, items: list[str]) -> dict[str, float]:
        """Pixel-samples of each frame's render window (the far frames of a fly-by are a few pixels, the
        closest ones most of the work: an unweighted ETA was 345 s for a run of 660 s)."""
        from ..render.job import frame_work

        prep = ctx.state
        return {item: frame_work(prep.specs[item], prep.width, prep.height) for item in items}

    def run_chunk(self, ctx: StageContext, items: list[str], commit, fail) -> None:
        """Frames out of view are committed empty; the engine renders the others, committed as they finish.

        Each frame's result carries the box of its body pixels (``body_box``, alpha > 0.5, in the full
        frame; ``[]`` when none), measured once here for the stages downstream.
        """
        from ..boxes import EMPTY, to_json

        prep = ctx.state
        folders, frames = {}, []
        for item in items:
            folders[item] = ctx.cache.new_folder(item)
            if prep.specs[item].get("crop") is EMPTY:
                commit(item, folders[item], {"empty": True, "samples": 0, "body_box": to_json(EMPTY)})
            else:
                frames.append(prep.specs[item])
        if not frames:
            return

        def finished(item: str, facts: dict) -> None:
            commit(item, folders[item], {**facts, "body_box": self._body_box(folders[item] / FRAME_EXR, facts,
                                                                              ctx.model.instrument)})

        def failed(item: str, message: str) -> None:
            shutil.rmtree(folders[item], ignore_errors=True)
            fail(item, message)

        engine = ENGINES.get(ctx.model.render.engine)
        engine.render(prep, frames, {f["id"]: folders[f["id"]] / FRAME_EXR for f in frames}, ctx.token, finished,
                      failed)

    @staticmethod
    def _body_box(path: Path, facts: dict, instrument) -> list:
        from ..boxes import mask_box, to_json
        from ..render.images import full_frame

        alpha = full_frame(path, facts, instrument.width, instrument.height)[1]
        return to_json(mask_box(alpha > 0.5))

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        prep = ctx.state
        secs = [e.result["seconds"] for e in items.values() if "seconds" in e.result]
        crops = [e.result["crop"] for e in items.values() if e.result.get("crop")]
        inst = ctx.model.instrument
        area = [((c[2] - c[0]) * (c[3] - c[1])) / (inst.width * inst.height) for c in crops]
        engine = ENGINES.get(ctx.model.render.engine)
        check = None
        if ctx.model.render.noise_check and engine.noise_check:
            import numpy as np

            from ..render.job import planned_exposure
            from ..render.noise_check import measure

            ctx.progress.message(self.name, "render noise check")
            arrays = frame_arrays(ctx.upstream["scene"])
            d_sun = float(np.linalg.norm(arrays["body_r_m"][arrays["t_s"].size // 2]))
            check = measure(prep, arrays, ctx.model.instrument, planned_exposure(ctx.model, d_sun),
                            ctx.model.render.noise_fraction, folder, ctx.token)
        system = {}
        if ctx.model.secondaries:  # a multiple system is never zoomed: say how many frames are sub-pixel
            import numpy as np

            from ..render.job import SUBPIXEL_PX

            diameters = frame_arrays(ctx.upstream["scene"])["apparent_diameter_px"]
            system = {"multiple_system": {
                # the secondaries' names (in the keys); the primary's is cosmetic, so not in a product
                "secondaries": [b.name for b in ctx.model.secondaries],
                "subpixel_frames": int(np.sum(diameters < SUBPIXEL_PX))}}
        return {
            **system,
            "noise_check": check,
            "frames": len(items), "samples": prep.samples, "samples_why": prep.samples_why,
            "empty_frames": sum(1 for e in items.values() if e.result.get("empty")),
            "zoomed_frames": sum(1 for e in items.values() if e.result.get("zoom")),
            "seconds_per_frame_mean": sum(secs) / len(secs) if secs else 0.0,
            "seconds_per_frame_max": max(secs) if secs else 0.0,
            "rendered_area_fraction_mean": sum(area) / len(area) if area else 1.0,
            "denoised": bool(ctx.model.render.denoise),
            # from the items: on a cluster the chunks (and the device notes) ran in other processes
            "device": next((e.result["device"] for e in items.values() if e.result.get("device")),
                           prep.device_used or "not reported"),
            "note": engine.note(ctx.model),
            "engine": ctx.model.render.engine,
            # an engine that samples nothing or ran elsewhere says so (quick-look: no spp, its GL device)
            **engine.summary(prep),
        }

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        from ..render.images import pick_names, strip_png

        r = entry.result
        rows = [["frames", f"{r['frames']} ({r['empty_frames']} out of view, {r['zoomed_frames']} sub-pixel zoomed)"],
                ["samples per pixel", r["samples_why"]] if r.get("samples") is not None else
                ["sampling", r["samples_why"]],
                ["time per frame", f"mean {r['seconds_per_frame_mean']:.2f} s, max {r['seconds_per_frame_max']:.2f} s"],
                ["rendered area", f"{100 * r['rendered_area_fraction_mean']:.1f} % of the frame (crop to the body)"],
                ["device", r.get("device", "")]]
        if r.get("note"):
            rows.append(["note", r["note"]])
        small = r.get("multiple_system", {}).get("subpixel_frames", 0)
        if small:
            from ..render.job import SUBPIXEL_PX

            rows.append(["warning", f"{small} frames with the primary below {SUBPIXEL_PX:g} px across: a multiple system is not "
                         "zoomed, so their flux is sampled by the pixel box filter at the samples above (noisier "
                         "than the one-body sub-pixel path)"])
        if ctx.model.secondaries:
            rows.append(["multiple system", f"{ctx.model.body.name} + " + ", ".join(b.name for b in ctx.model.secondaries)
                         + ": every body with its own surface, mutual shadows and occultations, body numbers in the "
                           "object-index channel; render window over the whole system, no sub-pixel zoom (cost "
                           "against the primary alone: benchmarks/bench_binary.py, docs/render.md)"])
        check = r.get("noise_check")
        if check:
            last = check["points"][-1]
            rows.append(["measured render noise", f"{100 * last['noise_rel']:.2f} % at {last['spp']} spp"
                         + (f" (shot noise {100 * check['shot_noise_rel']:.2f} %, target "
                            f"{100 * check['target_rel']:.2f} %)" if check.get("target_rel") else "")])
        inst = ctx.model.instrument
        names = pick_names(entry.item_names())
        strip = strip_png([rendered_frame(entry.item(n), inst)[0] for n in names], names,
                          inst.height / inst.width) if names else None
        html = rep.table(["quantity", "value"], rows) + (rep.img_tag(strip, "frames") if strip else "")
        if check:
            from ..render.noise_check import excess_warning, figure

            warning = excess_warning(check)
            if warning:
                html += f"<p class='failed'>Warning: {rep.escape(warning)}</p>"
            html += rep.img_tag(figure(check), "render noise against time")
        return [(self.title, html)]
