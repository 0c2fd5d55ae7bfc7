"""Scene stage: per-frame fly-by geometry.

Writes ``frames.npz`` (float64 arrays, keys in
:data:`pipeline.scene.compute.COLUMNS`), ``frames.csv`` (the scalar columns
with TDB and UTC time stamps) and ``scene.json`` (column documentation and
encounter facts).
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

from ..graph import Stage, StageContext, section_params
from .. import report as rep


class SceneStage(Stage):
    """Orbit propagation, fly-by geometry, sampling, rotation and pointing."""

    name = "scene"
    title = "Scene geometry"
    STAGE_VERSION = 2
    depends_on = ()

    def params(self, model) -> dict:
        """Orbit, encounter, sampling, the body's size and rotation, and the camera geometry."""
        inst = section_params(model.instrument)
        return {
            "orbit": section_params(model.orbit),
            "encounter": section_params(model.encounter),
            "sampling": section_params(model.sampling),
            "body": section_params(model.body, exclude=("albedo", "albedo_convention", "reflectance", "shape_file")),
            "instrument": {k: inst[k] for k in ("width", "height", "pixel_pitch", "focal_length")},
        }

    def input_files(self, project) -> dict[str, Path]:
        """The shape model file (shipped or the user's), hashed by content."""
        from ..scene.shapes import shape_source

        source = shape_source(project.model.body, project.directory)
        return {"shape": source} if source is not None and source.is_file() else {}

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        import numpy as np

        from ..scene.compute import COLUMNS, build_scene
        from ..scene.shapes import build_truth, write_ply
        from ..timescales import astropy_time

        table = build_scene(ctx.model)
        a = table.arrays
        np.savez(folder / "frames.npz", **a)
        ctx.progress.message(self.name, "truth shape")
        ctx.token.check()
        truth = build_truth(ctx.model.body, ctx.project.directory, float(a["gsd_m"].min()))
        write_ply(truth, folder / "truth.ply")
        extent = truth.vertices.max(axis=0) - truth.vertices.min(axis=0)
        table.facts.update({
            "truth_vertices": int(len(truth.vertices)), "truth_faces": int(len(truth.faces)),
            "truth_extent_m": [float(x) for x in extent],
            "truth_max_radius_m": float(np.linalg.norm(truth.vertices, axis=1).max()),
            "truth_notes": truth.notes,
        })
        if table.facts["truth_max_radius_m"] >= ctx.model.encounter.distance:
            table.facts["warnings"].append("closest approach is within the body's largest radius: the spacecraft "
                                           "may pass through the surface")
        time_cls = astropy_time()
        utc = time_cls(a["tdb_jd1"], a["tdb_jd2"], format="jd", scale="tdb").utc.isot
        buffer = io.StringIO()
        buffer.write("frame,t_s,tdb_jd,utc,distance_m,phase_deg,apparent_diameter_px,gsd_m\n")
        for i in range(a["t_s"].size):
            buffer.write(f"{i},{a['t_s'][i]!r},{a['tdb_jd1'][i] + a['tdb_jd2'][i]:.10f},{utc[i]},"
                         f"{a['distance_m'][i]!r},{math.degrees(a['phase_rad'][i])!r},"
                         f"{a['apparent_diameter_px'][i]!r},{a['gsd_m'][i]!r}\n")
        (folder / "frames.csv").write_text(buffer.getvalue())
        (folder / "scene.json").write_text(json.dumps({"columns": COLUMNS, "facts": table.facts}, indent=1))
        return table.facts

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        import numpy as np

        data = np.load(entry.file("frames.npz"))
        facts = entry.result
        t = data["t_s"]
        fig = rep.new_figure(9.0, 2.8)
        panels = (("distance_m", 1e-3, "distance [km]"), ("phase_rad", 180.0 / math.pi, "phase angle [deg]"),
                  ("apparent_diameter_px", 1.0, "apparent diameter [px]"))
        for k, (key, scale, label) in enumerate(panels, start=1):
            ax = fig.add_subplot(1, 3, k)
            ax.plot(t, data[key] * scale, ".-", ms=3, lw=1)
            ax.set_xlabel("time from closest approach [s]")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        rows = [["closest approach", f"{facts['closest_approach_m'] / 1e3:.6g} km at {facts['closest_approach_tdb']}"],
                ["minimum sampled distance", f"{facts['min_sampled_distance_m'] / 1e3:.9g} km"],
                ["heliocentric distance", f"{facts['heliocentric_distance_au']:.6f} au"],
                ["phase angle at CA", f"{facts['phase_at_ca_deg']:.3f} deg"],
                ["apparent diameter", f"{facts['min_apparent_diameter_px']:.1f} - {facts['max_apparent_diameter_px']:.1f} px"],
                ["frames filling the image / sub-pixel", f"{facts['body_fills_frame_frames']} / {facts['sub_pixel_frames']}"]]
        rows += [["truth mesh", f"{facts['truth_faces']} faces, extent "
                  + " x ".join(f"{x:.0f}" for x in facts["truth_extent_m"]) + " m (truth.ply)"]]
        rows += [["truth note", n] for n in facts.get("truth_notes", [])]
        rows += [["warning", w] for w in facts.get("warnings", [])]
        return [(self.title, rep.table(["quantity", "value"], rows) + rep.img_tag(rep.figure_png(fig), "geometry"))]
