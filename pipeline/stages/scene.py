"""Scene stage: per-frame fly-by geometry, truth shape, star field and trajectory export.

Its products (:attr:`SceneStage.outputs`, documented in ``scene.json`` too): the per-frame table
(:data:`FRAMES`, :data:`FRAMES_CSV`), the truth mesh (:data:`TRUTH`), the stars in view
(:data:`STARS`) and the trajectory (:data:`TRAJECTORY`). The truth shape is cached as its own entry
keyed by what it depends on (body parameters, mesh level, file content), so an edit of the encounter
reuses an expensive procedural mesh.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
from pathlib import Path

from .. import report as rep
from ..cache import stage_key
from ..stage import Stage, StageContext, section_params

FRAMES = "frames.npz"
FRAMES_CSV = "frames.csv"
TRUTH = "truth.ply"
STARS = "stars.npz"
TRAJECTORY = "trajectory.oem"
ATTITUDE = "attitude.aem"
SCENE_JSON = "scene.json"
OEM_OBJECT_NAME = "SPACECRAFT"  # with OBJECT_ID = SISPO-SC; the project's name is cosmetic (not in the key)

TRUTH_VERSION = 1


def frame_arrays(entry) -> dict:
    """The per-frame arrays (:data:`FRAMES`) of a scene entry, loaded into memory."""
    import numpy as np

    with np.load(entry.file(FRAMES)) as data:
        return dict(data)


def star_table(entry) -> dict | None:
    """The stars in view (:data:`STARS`) of a scene entry, or None when stars were off."""
    import numpy as np

    path = entry.file(STARS)
    if not path.exists():
        return None
    with np.load(path) as data:
        return dict(data)


def truth_mesh(entry):
    """The truth mesh (:data:`TRUTH`) of a scene entry: vertices [m] (n, 3) and faces (m, 3)."""
    from ..scene.shapes import read_ply

    return read_ply(entry.file(TRUTH))


def secondary_truth_name(k: int) -> str:
    """File name of the truth mesh of secondary ``k`` (0-based, file order of ``[[bodies]]``)."""
    return f"truth_secondary_{k + 1}.ply"


def secondary_meshes(entry) -> list:
    """The secondaries' truth meshes of a scene entry (each body-fixed, [m]); empty for one body."""
    from ..scene.shapes import read_ply

    return [read_ply(entry.file(s["file"])) for s in entry.result.get("secondaries", [])]


def body_params(body, exclude: tuple[str, ...]) -> dict:
    """Key parameters of the body section; ``shape_object`` only when set.

    The file's content is in the key through its hash (:meth:`SceneStage.input_files`), the object
    read from a .blend file through ``shape_object``; a project without it keeps the keys it had
    before the field existed, so no cached scene is recomputed for nothing.
    """
    params = section_params(body, exclude=exclude)
    if params.get("shape_object") is None:
        params.pop("shape_object", None)
    return params


def pointing_params(pointing) -> dict:
    """Key parameters of the pointing section; ``target`` only when it is not the primary (the meaning every
    project had before the field existed, so their keys stay)."""
    params = section_params(pointing)
    if params.get("target") == "primary":
        params.pop("target")
    return params


def secondary_params(body) -> dict:
    """Key parameters of a secondary of ``[[bodies]]``: its body fields (name included: it labels its
    products), role, orbit and rotation; surface fields too (they also key the render stage)."""
    params = body_params(body, ("shape_file",))
    return params


class SceneStage(Stage):
    """Orbit propagation, fly-by geometry, sampling, rotation, pointing, truth shape and stars."""

    name = "scene"
    title = "Scene geometry"
    STAGE_VERSION = 5  # 5: attitude.aem (the camera attitude, CCSDS AEM); 4: trajectory.oem without project name
    depends_on = ()
    outputs = {
        FRAMES: "float64 per-frame arrays, keys in pipeline.scene.compute.COLUMNS (SI, body-fixed and ICRF)",
        FRAMES_CSV: "scalar per-frame columns with TDB Julian date and UTC time stamps",
        TRUTH: "the truth mesh in the body-fixed frame [m] (binary PLY)",
        "truth_secondary_*.ply": "a multiple system: truth mesh of each secondary in its own body-fixed frame [m] "
                                 "(binary PLY; pose per frame in frames.npz)",
        STARS: "stars in view per frame (frame, source_id, u, v, g, v_mag); only when stars are enabled; "
               "synthetic faint stars have ids below -1e15 and g = NaN",
        TRAJECTORY: "CCSDS OEM 2.0 of the spacecraft (heliocentric ICRF, TDB)",
        ATTITUDE: "CCSDS AEM 1.0 of the camera as simulated (ICRF -> camera, OpenCV axes, pointing errors applied, TDB)",
        SCENE_JSON: "column documentation and encounter facts",
    }

    def params(self, model) -> dict:
        """Scene kind (fly-by: orbit and encounter; or the states), sampling, body, pointing, stars, optics."""
        inst = section_params(model.instrument)
        geometry = {"orbit": section_params(model.orbit), "encounter": section_params(model.encounter)} \
            if model.scene.kind == "flyby" else {"scene": section_params(model.scene)}
        return {
            **geometry,
            "sampling": section_params(model.sampling),
            "body": body_params(model.body, ("albedo", "albedo_convention", "reflectance", "shape_file")),
            "pointing": pointing_params(model.pointing),
            "stars": section_params(model.stars),
            "instrument": {k: inst[k] for k in ("width", "height", "pixel_pitch", "focal_length", "aperture",
                                                "wavelength", "quantum_efficiency")},
            "psf_diffraction_factor": model.sensor.psf_diffraction_factor,
            # auto exposure: stars down to the limiting magnitude of the longest exposure it can choose
            **({"auto_exposure": {"full_well": model.sensor.full_well, "albedo": model.body.albedo}}
               if model.sensor.exposure_mode == "auto" else {}),
            # a multiple system: the secondaries' shapes, rotation and orbits (absent for one body: same keys)
            **({"secondaries": [secondary_params(b) for b in model.secondaries]} if model.secondaries else {}),
        }

    def input_files(self, project) -> dict[str, Path]:
        """The shape model file (shipped or the user's), hashed by content."""
        from ..scene.shapes import shape_source

        source = shape_source(project.model.body, project.directory)
        files = {"shape": source} if source is not None and source.is_file() else {}
        for k, body in enumerate(project.model.secondaries):  # a multiple system: each secondary's file
            source = shape_source(body, project.directory)
            if source is not None and source.is_file():
                files[f"shape_secondary_{k + 1}"] = source
        scene = project.model.scene
        for name in ("sc_oem", "body_oem", "camera_aem", "body_aem"):  # CCSDS inputs, hashed by content
            if getattr(scene, name, None):
                path = project.directory / getattr(scene, name)
                if path.is_file():
                    files[name] = path
        if scene.kind == "spice":  # every kernel, a meta-kernel's list included, hashed by content
            from ..scene.spice import SpiceSceneError, kernel_files

            try:
                for k, path in enumerate(kernel_files(project.directory, scene.spice_kernels)):
                    files[f"spice_{k}"] = path
            except SpiceSceneError:
                pass  # the scene stage reports it with the kernel's name
        return files

    def _truth(self, ctx: StageContext, gsd_m: float, folder: Path, body=None, name: str = TRUTH) -> dict:
        """Build (or reuse) the truth mesh of ``body`` (default the primary) and link it into ``folder`` as
        ``name``; returns its facts."""
        import numpy as np

        from ..scene.shapes import build_truth, shape_source, subdivisions_for, write_ply

        body = ctx.model.body if body is None else body
        source = shape_source(body, ctx.project.directory)
        level = subdivisions_for(body.diameter, gsd_m, body.max_faces)[0] if source is None else None
        params = body_params(body, ("albedo", "albedo_convention", "reflectance", "shape_file",
                                    "pole_ra", "pole_dec", "prime_meridian", "rotation_period", "rotation_epoch",
                                    "role", "orbit", "synchronous"))
        inputs = dict(ctx.inputs)
        if body is not ctx.model.body:  # a secondary: its own shape file (if any), not the primary's
            inputs = {k: v for k, v in inputs.items() if k != "shape"}
            if source is not None and source.is_file():
                from ..fsutil import sha256_file

                inputs = {"shape": sha256_file(source)}
        key = stage_key("truth", TRUTH_VERSION, {"body": params, "level": level}, {}, inputs)
        entry = ctx.cache.get(key)
        if entry is None:
            ctx.progress.message(self.name, "truth shape")
            truth = build_truth(body, ctx.project.directory, gsd_m)
            with ctx.cache.writer(key, {"stage": "scene.truth"}) as writer:
                write_ply(truth, writer.folder / TRUTH)
                extent = truth.vertices.max(axis=0) - truth.vertices.min(axis=0)
                writer.result = {
                    "truth_vertices": int(len(truth.vertices)), "truth_faces": int(len(truth.faces)),
                    "truth_extent_m": [float(x) for x in extent],
                    "truth_max_radius_m": float(np.linalg.norm(truth.vertices, axis=1).max()),
                    "truth_notes": truth.notes,
                }
            entry = ctx.cache.get(key)
        ctx.refs["truth" if name == TRUTH else name] = key
        try:
            os.link(entry.file(TRUTH), folder / name)
        except OSError:
            shutil.copy2(entry.file(TRUTH), folder / name)
        return dict(entry.result)

    def _stars(self, ctx: StageContext, arrays, folder: Path) -> dict:
        """Stars in view per frame (k-d tree cone search) and the limiting magnitude."""
        import numpy as np

        from ..render.photometry import limiting_magnitude
        from ..scene.stars import CATALOGUE_LIMIT_G, faint_population, project_points, stars_in_view

        m = ctx.model
        inst = m.instrument
        focal_px = inst.focal_length / inst.pixel_pitch
        view = (inst.width, inst.height, focal_px, inst.width / 2, inst.height / 2)
        from ..render.job import planned_exposure

        # auto exposure: the longest exposure the compose stage can choose (the farthest from the Sun)
        exposure = planned_exposure(m, float(np.linalg.norm(arrays["body_r_m"], axis=1).max()))
        lim = limiting_magnitude(inst, exposure, diffraction_factor=m.sensor.psf_diffraction_factor)
        facts: dict = {"limiting_magnitude_v": lim}
        if m.sensor.exposure_mode == "auto":  # (fixed-exposure results stay as they were: same keys, same bytes)
            facts["limiting_exposure_s"] = exposure
        synthetic = None
        if lim > CATALOGUE_LIMIT_G and m.stars.faint_population:
            boresights = arrays["R_cam_from_icrf"][:, 2, :]
            centre = boresights.mean(axis=0)
            centre /= np.linalg.norm(centre)
            half_fov = math.atan(math.hypot(inst.width, inst.height) / 2 / focal_px)
            spread = float(np.arccos(np.clip(boresights @ centre, -1, 1)).max())
            synthetic, facts["faint_population"] = faint_population(centre, spread + half_fov, lim, m.stars.seed)
        elif lim > CATALOGUE_LIMIT_G:
            facts["star_warning"] = (f"limiting magnitude V = {lim:.1f} is fainter than the catalogue limit "
                                     f"G = {CATALOGUE_LIMIT_G:.0f}: stars between them are missing from the frames "
                                     "(set stars.faint_population = true for a statistical population)")
        columns: dict[str, list] = {"frame": [], "source_id": [], "u": [], "v": [], "g": [], "v_mag": []}
        counts = []
        for k, R in enumerate(arrays["R_cam_from_icrf"]):
            ctx.token.check()
            found = stars_in_view(R.T, *view)
            parts = [(found.source_id, found.u, found.v, found.g, found.v_mag)]
            if synthetic is not None:
                idx, u, v = project_points(synthetic.xyz, R.T, *view)
                parts.append((synthetic.source_id[idx], u, v, np.full(idx.size, np.nan), synthetic.v_mag[idx]))
            for sid, u, v, g, vm in parts:
                columns["frame"].append(np.full(sid.size, k, dtype=np.int32))
                for name, values in zip(("source_id", "u", "v", "g", "v_mag"), (sid, u, v, g, vm)):
                    columns[name].append(values)
            counts.append(sum(p[0].size for p in parts))
        np.savez(folder / STARS, **{k: np.concatenate(v) for k, v in columns.items()})
        facts.update({"stars_per_frame_min": int(min(counts)), "stars_per_frame_max": int(max(counts)),
                      "stars_total": int(sum(counts))})
        return facts

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        import numpy as np

        from ..scene.compute import COLUMNS, SECONDARY_COLUMNS, build_scene
        from ..scene.ccsds import aem_text
        from ..scene.oem import oem_text
        from ..timescales import astropy_time

        table = build_scene(ctx.model, ctx.project.directory)
        a, facts = table.arrays, table.facts
        np.savez(folder / FRAMES, **a)
        time_cls = astropy_time()
        t = time_cls(a["tdb_jd1"], a["tdb_jd2"], format="jd", scale="tdb", precision=6)
        utc = t.utc.isot
        buffer = io.StringIO()
        buffer.write("frame,t_s,tdb_jd,utc,distance_m,phase_deg,apparent_diameter_px,gsd_m\n")
        for i in range(a["t_s"].size):
            buffer.write(f"{i},{a['t_s'][i]!r},{a['tdb_jd1'][i] + a['tdb_jd2'][i]:.10f},{utc[i]},"
                         f"{a['distance_m'][i]!r},{math.degrees(a['phase_rad'][i])!r},"
                         f"{a['apparent_diameter_px'][i]!r},{a['gsd_m'][i]!r}\n")
        (folder / FRAMES_CSV).write_text(buffer.getvalue())
        # a product of the stage's key alone: no project name (cosmetic) and no wall-clock date in it; the
        # creation date is the first state's epoch, and the run's manifest.json says when it ran
        (folder / TRAJECTORY).write_text(oem_text(OEM_OBJECT_NAME, list(t.isot), a["sc_r_m"], a["sc_v_mps"],
                                                  creation_date=utc[0][:19]))
        (folder / ATTITUDE).write_text(aem_text(OEM_OBJECT_NAME, "CAMERA_OPENCV", list(t.isot), a["R_cam_from_icrf"],
                                                creation_date=utc[0][:19]))
        ctx.token.check()
        facts.update(self._truth(ctx, float(a["gsd_m"].min()), folder))
        if ctx.model.secondaries:
            facts["secondaries"] = self._secondaries(ctx, a, folder)
        if facts["truth_max_radius_m"] >= facts["closest_approach_m"]:
            facts["warnings"].append("closest approach is within the body's largest radius: the spacecraft "
                                     "may pass through the surface")
        if ctx.model.stars.enabled:
            ctx.progress.message(self.name, "stars")
            facts.update(self._stars(ctx, a, folder))
            if "star_warning" in facts:
                facts["warnings"].append(facts.pop("star_warning"))
        columns = {**COLUMNS, **SECONDARY_COLUMNS} if ctx.model.secondaries else COLUMNS
        (folder / SCENE_JSON).write_text(json.dumps({"columns": columns, "facts": facts}, indent=1))
        return facts

    def _secondaries(self, ctx: StageContext, a: dict, folder: Path) -> list[dict]:
        """Truth meshes (:func:`secondary_truth_name`) and orbit facts of the secondaries."""
        import numpy as np

        from ..scene.satellites import period_s

        out = []
        focal_px = ctx.model.instrument.focal_length / ctx.model.instrument.pixel_pitch
        for k, body in enumerate(ctx.model.secondaries):
            ctx.progress.message(self.name, f"truth shape of {body.name}")
            dist = np.linalg.norm(a["cam_pos_body_m"] - a["sec_pos_body_m"][:, k], axis=-1)
            gsd = float(((dist - 0.5 * body.diameter) / focal_px).min())
            truth = self._truth(ctx, gsd, folder, body, secondary_truth_name(k))
            out.append({"name": body.name, "file": secondary_truth_name(k), "period_s": period_s(body.orbit),
                        "a_m": body.orbit.a, "min_distance_m": float(dist.min()),
                        "truth_faces": truth["truth_faces"], "truth_max_radius_m": truth["truth_max_radius_m"]})
        return out

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        import numpy as np

        data = np.load(entry.file(FRAMES))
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
                ["frames filling the image / sub-pixel", f"{facts['body_fills_frame_frames']} / {facts['sub_pixel_frames']}"],
                ["truth mesh", f"{facts['truth_faces']} faces, extent "
                 + " x ".join(f"{x:.0f}" for x in facts["truth_extent_m"]) + f" m ({TRUTH})"]]
        for sec in facts.get("secondaries", []):
            rows.append([f"secondary {sec['name']}", f"a = {sec['a_m'] / 1e3:.4g} km, P = {sec['period_s'] / 3600:.4g} h, "
                         f"{sec['truth_faces']} faces ({sec['file']}), closest {sec['min_distance_m'] / 1e3:.4g} km"])
        if "limiting_magnitude_v" in facts:
            rows.append(["stars", f"{facts['stars_per_frame_min']} - {facts['stars_per_frame_max']} per frame; "
                         f"limiting magnitude V = {facts['limiting_magnitude_v']:.2f}"
                         + (f" at the longest auto exposure ({1e3 * facts['limiting_exposure_s']:.3g} ms; the compose "
                            "stage gives the limit at the exposures used)" if "limiting_exposure_s" in facts else "")])
        if "faint_population" in facts:
            rows.append(["faint stars", facts["faint_population"]])
        rows += [["truth note", n] for n in facts.get("truth_notes", [])]
        rows += [["warning", w] for w in facts.get("warnings", [])]
        return [(self.title, rep.table(["quantity", "value"], rows) + rep.img_tag(rep.figure_png(fig), "geometry"))]
