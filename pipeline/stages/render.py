"""Render stage: Cycles frames rendered by worker processes, one cache item per frame.

Frames go to ``python -m pipeline.render.worker`` in chunks of ``render.chunk_size`` (scene and BVH
built once per chunk); each finished frame is committed to the cache at once, so a killed run loses
no finished frame. A worker that crashes or hangs (``render.frame_timeout`` per frame) has its
unfinished frames retried once in a new worker; frames that fail again are reported with the
worker's error while the others go on. Cancel terminates the worker's process group.

Per frame: ``frame.exr`` (multilayer float32: ``ViewLayer.Combined`` RGBA radiance per unit solar
irradiance [sr^-1], plus ``ViewLayer.Depth`` / ``ViewLayer.Normal`` when ``render.passes`` asks; the
crop window is in the item result) unless the body is out of view.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

from .. import report as rep
from ..graph import Stage, StageContext, section_params

class RenderStage(Stage):
    """Physically based frames with Blender Cycles."""

    name = "render"
    title = "Render"
    STAGE_VERSION = 5
    depends_on = ("scene",)

    def __init__(self):
        self._prepared: dict[str, dict] = {}
        self._lock = threading.Lock()

    def params(self, model) -> dict:
        """Renderer settings, surface, and what the automatic sample count depends on."""
        body = model.body
        return {
            "render": section_params(model.render),
            "surface": {"albedo": body.albedo, "convention": body.albedo_convention, "model": body.reflectance,
                        "roughness": body.roughness, "variation": body.albedo_variation, "seed": body.seed},
            "noise_basis": {"exposure": model.sampling.exposure, "qe": model.instrument.quantum_efficiency,
                            "aperture": model.instrument.aperture},
        }

    def items(self, ctx: StageContext) -> list[str]:
        return [f"f{k:04d}" for k in range(ctx.model.sampling.frames)]

    def chunk_size(self, ctx: StageContext) -> int:
        return ctx.model.render.chunk_size

    def _prepare(self, ctx: StageContext) -> dict:
        """Mesh arrays, convex hull and per-frame specs, once per stage run (shared by chunks)."""
        with self._lock:
            if ctx.key in self._prepared:
                return self._prepared[ctx.key]
            import numpy as np
            from scipy.spatial import ConvexHull

            from ..render.job import auto_samples, frame_specs, model_albedo
            from ..scene.shapes import read_ply

            scene = ctx.upstream["scene"]
            arrays = dict(np.load(scene.file("frames.npz")))
            verts, faces = read_ply(scene.file("truth.ply"))
            folder = ctx.cache.new_folder("render-inputs")
            np.save(folder / "vertices.npy", verts)
            np.save(folder / "faces.npy", faces)
            hull = verts[ConvexHull(verts).vertices]
            d_sun = float(np.linalg.norm(arrays["body_r_m"][arrays["t_s"].size // 2]))
            if ctx.model.render.samples == "auto":
                samples, why = auto_samples(ctx.model, d_sun)
            else:
                samples, why = int(ctx.model.render.samples), "set in the project"
            radius = 0.5 * ctx.model.body.diameter
            inst = ctx.model.instrument
            prepared = {
                "folder": folder, "mesh": (verts, faces), "samples": samples, "samples_why": why,
                "specs": {s["id"]: s for s in frame_specs(ctx.model, arrays, hull, samples)},
                "job": {
                    "scene_unit_m": radius, "max_radius_m": float(np.linalg.norm(verts, axis=1).max()),
                    "mesh": {"vertices": str(folder / "vertices.npy"), "faces": str(folder / "faces.npy")},
                    "material": {"model": ctx.model.body.reflectance, "albedo": model_albedo(ctx.model.body),
                                 "roughness": ctx.model.body.roughness, "variation": ctx.model.body.albedo_variation,
                                 "seed": ctx.model.body.seed},
                    "render": {"samples": samples, "max_bounces": ctx.model.render.max_bounces,
                               "denoise": ctx.model.render.denoise, "device": _device(ctx.model.render.device),
                               "adaptive_threshold": ctx.model.render.adaptive_threshold,
                               "passes": list(ctx.model.render.passes),
                               "threads": max(1, (os.cpu_count() or 1) // max(1, ctx.jobs))},
                    "camera": {"width": inst.width, "height": inst.height, "focal_mm": inst.focal_length * 1e3,
                               "pitch_mm": inst.pixel_pitch * 1e3},
                    "zoom_size_px": 48,
                },
            }
            self._prepared[ctx.key] = prepared
            return prepared

    def release(self, ctx: StageContext) -> None:
        """Drop this run's prepared inputs (mesh copies in the cache's temp folder, frame specs)."""
        import shutil

        with self._lock:
            prep = self._prepared.pop(ctx.key, None)
        if prep is not None:
            shutil.rmtree(prep["folder"], ignore_errors=True)

    def run_chunk(self, ctx: StageContext, items: list[str], commit, fail) -> None:
        import shutil

        from ..render.job import launch_worker

        prep = self._prepare(ctx)
        if ctx.model.render.engine == "quicklook":
            from ..render.quicklook_frames import render_chunk

            return render_chunk(ctx, prep, items, commit, fail)
        pending = list(items)
        errors: dict[str, str] = {}
        for attempt in (1, 2):
            folders = {}
            frames = []
            for item in pending:
                spec = dict(prep["specs"][item])
                folder = ctx.cache.new_folder(item)
                folders[item] = folder
                if spec.get("crop") == "empty":
                    commit(item, folder, {"empty": True, "samples": 0})
                    continue
                spec["out"] = str(folder / "frame.exr")
                frames.append(spec)
            if not frames:
                return
            finished: set[str] = set()

            def on_line(line: str) -> None:
                parts = line.split(" ", 2)
                if parts[0] == "FRAME" and len(parts) >= 3 and parts[1] in folders:
                    item = parts[1]
                    spec = prep["specs"][item]
                    finished.add(item)
                    commit(item, folders[item], {"seconds": float(parts[2]), "crop": spec.get("crop"),
                                                 "samples": spec["samples"], "zoom": spec.get("zoom"),
                                                 "body_centre_px": spec.get("body_centre_px"),
                                                 "device": prep.get("device_used")})
                elif parts[0] == "ERROR" and len(parts) >= 3:
                    errors[parts[1]] = parts[2]
                elif parts[0] == "NOTE" and len(parts) >= 3 and parts[1] == "device":
                    prep["device_used"] = parts[2]

            timeout = 60.0 + len(frames) * ctx.model.render.frame_timeout
            result = launch_worker(prep["job"], frames, prep["folder"], ctx.token, timeout, on_line)
            pending = [f["id"] for f in frames if f["id"] not in finished]
            for item in pending:  # unfinished frames get fresh folders on the retry
                shutil.rmtree(folders[item], ignore_errors=True)
            ctx.token.check()
            if not pending:
                return
            why = "timed out" if result.timed_out else f"exit code {result.returncode}"
            tail = result.stderr.strip().splitlines()[-1:] if result.stderr.strip() else []
            for item in pending:
                errors.setdefault(item, f"worker {why}" + (f": {tail[0]}" if tail else ""))
        for item in pending:
            fail(item, f"{errors[item]} (after one retry)")

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        prep = self._prepare(ctx)
        secs = [e.result["seconds"] for e in items.values() if "seconds" in e.result]
        crops = [e.result["crop"] for e in items.values() if e.result.get("crop")]
        inst = ctx.model.instrument
        area = [((c[2] - c[0]) * (c[3] - c[1])) / (inst.width * inst.height) for c in crops]
        check = None
        if ctx.model.render.noise_check and ctx.model.render.engine == "cycles":
            from ..render.noise_check import measure

            ctx.progress.message(self.name, "render noise check")
            check = measure(ctx, prep, folder)
        return {
            "noise_check": check,
            "frames": len(items), "samples": prep["samples"], "samples_why": prep["samples_why"],
            "empty_frames": sum(1 for e in items.values() if e.result.get("empty")),
            "zoomed_frames": sum(1 for e in items.values() if e.result.get("zoom")),
            "seconds_per_frame_mean": sum(secs) / len(secs) if secs else 0.0,
            "seconds_per_frame_max": max(secs) if secs else 0.0,
            "rendered_area_fraction_mean": sum(area) / len(area) if area else 1.0,
            "denoised": bool(ctx.model.render.denoise),
            # from the items: on a cluster the chunks (and the device notes) ran in other processes
            "device": next((e.result["device"] for e in items.values() if e.result.get("device")),
                           prep.get("device_used", "not reported")),
            "note": ("quick-look engine (OpenGL): direct light only, no albedo texture; measured against Cycles "
                     "(tests/test_quicklook.py): silhouette IoU >= 0.99, mean error over lit pixels <= 5 %, "
                     "integrated flux <= 2 % for Lambert" if ctx.model.render.engine == "quicklook" else
                     "denoising alters noise statistics" if ctx.model.render.denoise else ""),
            "engine": ctx.model.render.engine,
        }

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        from ..render.images import frame_strip

        r = entry.result
        rows = [["frames", f"{r['frames']} ({r['empty_frames']} out of view, {r['zoomed_frames']} sub-pixel zoomed)"],
                ["samples per pixel", r["samples_why"]],
                ["time per frame", f"mean {r['seconds_per_frame_mean']:.2f} s, max {r['seconds_per_frame_max']:.2f} s"],
                ["rendered area", f"{100 * r['rendered_area_fraction_mean']:.1f} % of the frame (crop to the body)"],
                ["device", r.get("device", "")]]
        if r.get("note"):
            rows.append(["note", r["note"]])
        check = r.get("noise_check")
        if check:
            last = check["points"][-1]
            rows.append(["measured render noise", f"{100 * last['noise_rel']:.2f} % at {last['spp']} spp"
                         + (f" (shot noise {100 * check['shot_noise_rel']:.2f} %, target "
                            f"{100 * check['target_rel']:.2f} %)" if check.get("target_rel") else "")])
        strip = frame_strip(ctx.cache, entry, ctx.model.instrument)
        html = rep.table(["quantity", "value"], rows) + (rep.img_tag(strip, "frames") if strip else "")
        if check:
            from ..render.noise_check import figure

            html += rep.img_tag(figure(check), "render noise against time")
        return [(self.title, html)]


def _device(choice: str) -> str:
    """The worker resolves 'AUTO' and 'GPU' to an available GPU backend, else the CPU (it reports which)."""
    return choice
