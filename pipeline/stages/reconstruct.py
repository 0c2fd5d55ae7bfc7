"""Reconstruct stage: pycolmap SfM on the received frames, CPU dense stereo, Poisson mesh.

Its products (:attr:`ReconstructStage.outputs`): the chosen COLMAP model :data:`SPARSE` (open it in
COLMAP's GUI with :data:`IMAGES` as the image folder), every mapper's model under :data:`CANDIDATES`,
the exact-pose triangulation :data:`REFERENCE` used by the evaluation to align models through shared
tracks, the chosen model's arrays and points, the fused dense points and the trimmed Poisson mesh
(:data:`MESH` and its OBJ / glTF copies, model frame).

Each step that fails falls back to the previous product with a note: no dense points -> Poisson on
the sparse points; no mesh -> points only. The result lists candidates, counts (points, vertices,
faces, as the thesis reported), timings and diagnoses.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from .. import report as rep
from ..reconstruct.dense_methods import DENSE_METHODS
from ..reconstruct.mappers import MAPPERS
from ..reconstruct.meshers import MESHERS
from ..reconstruct.refine import REFINERS
from ..registry import backend_key
from ..stage import Stage, StageContext, section_params
from .compose import SCIENCE
from .compress import received_frames
from .scene import frame_arrays

SPARSE = "sparse/"
IMAGES = "images/"
REFERENCE = "reference/"
CANDIDATES = "candidates/"
MODEL = "model.npz"
SPARSE_POINTS = "sparse_points.ply"
CANDIDATE_POINTS = "points.ply"
DENSE_POINTS = "dense_points.ply"
MESH = "mesh.ply"
MESH_STEM = "mesh"
WATERTIGHT = "mesh_watertight.ply"
MESH_REFINED = "mesh_refined.ply"

MIN_DENSE_POINTS = 500


class ReconstructStage(Stage):
    """Structure-from-Motion, dense stereo and meshing."""

    name = "reconstruct"
    title = "Reconstruction"
    STAGE_VERSION = 12  # 12: reconstruction.refine (photoclinometry), mesh_refined.ply
    depends_on = ("scene", "compose", "compress")
    outputs = {
        SPARSE: "the chosen COLMAP model (cameras.bin, images.bin, points3D.bin), model frame",
        IMAGES: "the frames as given to SIFT (received frames after the body mask and contrast stretch)",
        REFERENCE: "the triangulation from the exact simulated poses, when no exact known-poses candidate is one",
        CANDIDATES: f"<mapper>/: every mapper's COLMAP model, its points ({CANDIDATE_POINTS}) and arrays ({MODEL})",
        MODEL: "the chosen model's arrays (pipeline.reconstruct.sfm.model_arrays)",
        SPARSE_POINTS: "the chosen model's 3D points",
        DENSE_POINTS: "fused dense stereo points with normals (when dense stereo produced enough points)",
        MESH: "the trimmed Poisson mesh, model frame (binary PLY)",
        f"{MESH_STEM}.obj": "the same mesh as OBJ",
        f"{MESH_STEM}.glb": "the same mesh as glTF binary",
        WATERTIGHT: "the closed surface before trimming (Poisson), model frame: it invents the unseen side, "
                    "so it is never the scored mesh",
        MESH_REFINED: "with reconstruction.refine: the refined mesh, model frame, per-vertex albedo (relative) and "
                      "displacement_m along the stereo normals; result refine.accepted says whether it passed the "
                      "held-out check (else mesh.ply stays the result)",
    }

    def params(self, model) -> dict:
        """The reconstruction section, the camera, and the versions of the backends it names."""
        inst, cfg = section_params(model.instrument), model.reconstruction
        backends = {"mappers": [backend_key(MAPPERS.get(n)) for n in cfg.mappers],
                    "dense": None if cfg.dense == "none" else backend_key(DENSE_METHODS.get(cfg.dense)),
                    "mesh": None if cfg.mesh == "none" else backend_key(MESHERS.get(cfg.mesh)),
                    "refine": None if cfg.refine == "none" else backend_key(REFINERS.get(cfg.refine))}
        navigation = section_params(model.navigation) if any(MAPPERS.get(n).needs_navigation
                                                               for n in cfg.mappers) else None
        from ..reconstruct.frames import Intrinsics

        intr = Intrinsics.from_project(model)
        # the camera model and distortion only when not a pinhole: a project without optics keeps its key
        lens = {"lens": {"intrinsics": cfg.intrinsics, "model": intr.model, "distortion": list(intr.distortion)}} \
            if intr.model != "PINHOLE" else {}
        refine = None if cfg.refine == "none" else {  # what the forward model of the refinement reads
            "body": {k: section_params(model.body)[k] for k in ("reflectance", "roughness")},
            "sensor_bias": section_params(model.sensor)["bias"], "bit_depth": model.instrument.bit_depth,
            "navigation": section_params(model.navigation) if model.navigation.enabled else None}
        return {"reconstruction": section_params(model.reconstruction, exclude=("intrinsics",)), "backends": backends,
                "navigation": navigation, **({"refine": refine} if refine else {}),
                "camera": {k: inst[k] for k in ("width", "height", "pixel_pitch", "focal_length")}, **lens}

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        cfg = ctx.model.reconstruction
        if not cfg.enabled:
            return {"enabled": False}
        work = ctx.cache.new_folder("reconstruct-work")
        try:
            return self._reconstruct(ctx, folder, work)
        finally:
            shutil.rmtree(work, ignore_errors=True)

    def _reconstruct(self, ctx: StageContext, folder: Path, work: Path) -> dict:
        import numpy as np

        from ..reconstruct import diagnose, sfm
        from ..reconstruct.frames import Intrinsics, prepare_images

        cfg, inst = ctx.model.reconstruction, ctx.model.instrument
        intr = Intrinsics.from_project(ctx.model)  # with the [optics] distortion when the frames have one
        scene = frame_arrays(ctx.upstream["scene"])
        if ctx.model.navigation.enabled:
            scene = {**scene, "navigation": ctx.model.navigation}  # the knowledge's error model, for its mapper
        say = lambda text: ctx.progress.message(self.name, text)  # noqa: E731
        timings: dict[str, float] = {}
        started = time.monotonic()
        if cfg.dense != "none" and DENSE_METHODS.get(cfg.dense).unavailable():
            raise RuntimeError(DENSE_METHODS.get(cfg.dense).unavailable())
        frames = received_frames(ctx.upstream["compress"])
        if len(frames) < 2:
            raise ValueError(f"{len(frames)} of {ctx.model.sampling.frames} frames received (the others lost on the "
                             "link or not sent): a reconstruction needs at least 2")
        images = folder / IMAGES
        crops = work / "crops" if cfg.feature_crop else None
        exclude = None
        if ctx.model.secondaries:  # a multiple system: the primary reconstructed alone, the secondaries masked
            from ..reconstruct.bodies import secondary_masks
            from .scene import secondary_meshes, truth_mesh

            say("secondaries masked (truth silhouettes)")
            exclude = secondary_masks(scene, truth_mesh(ctx.upstream["scene"]), secondary_meshes(ctx.upstream["scene"]),
                                      intr, list(frames))
        facts = prepare_images(frames, images, cfg.contrast, cfg.body_mask, crops, exclude)
        if exclude is not None:
            masked = [int(exclude[n].sum()) for n in frames]
        timings["prepare_s"] = time.monotonic() - started
        say(f"features and matching ({len(frames)} frames)")
        mappers = [MAPPERS.get(name) for name in cfg.mappers]
        priors = {name: scene["cam_pos_body_m"][int(name[1:])] for name in frames} \
            if (any(m.needs_priors for m in mappers) or cfg.matcher == "spatial") else None
        offsets = {name: tuple(f["crop"][:2]) for name, f in facts.items()} if crops else None
        counts = sfm.build_database(images, work / "database.db", intr, cfg, ctx.token, priors=priors,
                                    threads=ctx.threads,
                                    crops=(crops, offsets) if crops else None)
        timings["features_s"], timings["matching_s"] = counts.pop("features_s"), counts.pop("matching_s")
        candidates, models = [], {}
        for mapper in mappers:
            name = mapper.name
            say(f"mapper: {name}")
            cand, model = sfm.run_mapper(mapper, work / "database.db", images, work, cfg, scene, ctx.token)
            if model is not None:
                out = folder / CANDIDATES / name
                out.mkdir(parents=True, exist_ok=True)
                model.write(out)
                model.export_PLY(str(out / CANDIDATE_POINTS))
                arrays = sfm.model_arrays(model)
                np.savez(out / MODEL, **arrays)
                cand.folder = f"{CANDIDATES}{name}"
                models[name] = (model, arrays)
            timings[f"mapper_{name}_s"] = cand.seconds
            candidates.append(cand)
        result_reference = self._reference(ctx, folder, work, images, scene, cfg, candidates)
        chosen = sfm.choose(candidates)
        result = {"enabled": True, "frames": int(ctx.model.sampling.frames), "received": len(frames),
                  "chosen": chosen.name if chosen else None, "candidates": [c.to_json() for c in candidates],
                  **counts, "keypoints_mean": float(np.mean(list(counts["keypoints"].values()))) if frames else 0.0,
                  "notes": [], "reference": result_reference}
        if exclude is not None:
            result["secondaries_masked"] = {"bodies": [b.name for b in ctx.model.secondaries],
                                            "px_mean": float(np.mean(masked)), "px_max": int(max(masked)),
                                            "frames_with_secondary": int(sum(1 for m in masked if m))}
            result["notes"].append("multiple system: " + ", ".join(b.name for b in ctx.model.secondaries)
                                   + f" masked out of the primary's frames (truth silhouettes grown by a few px; "
                                   f"{result['secondaries_masked']['px_mean']:.0f} px per frame on average)")
        products = {"registered": 0, "points": 0, "dense_points": 0, "mesh_vertices": 0, "mesh_faces": 0}
        if chosen is not None:
            model, arrays = models[chosen.name]
            (folder / SPARSE).mkdir()
            model.write(folder / SPARSE)
            model.export_PLY(str(folder / SPARSE_POINTS))
            np.savez(folder / MODEL, **arrays)
            products.update(registered=chosen.registered, points=chosen.points)
            dense_images, dense_intr = images, intr
            if intr.model != "PINHOLE":  # dense stereo models a pinhole: undistort with the chosen model's camera
                from ..reconstruct.frames import undistort_folder

                camera = next(iter(model.cameras.values()))
                result["camera"] = {"model": intr.model, "intrinsics": cfg.intrinsics,
                                    "params": [float(v) for v in camera.params],
                                    "given": [float(v) for v in intr.colmap_params().split(",")],
                                    # the simulation's coefficients (k1, k2, p1, p2, k3): a diagnostic under 'estimate'
                                    "true": [ctx.model.optics.k1, ctx.model.optics.k2, ctx.model.optics.p1,
                                             ctx.model.optics.p2, ctx.model.optics.k3] if ctx.model.optics.enabled
                                    else [0.0] * 5}
                dense_images, dense_intr = undistort_folder(images, work / "undistorted", intr.model,
                                                            camera.params), intr.pinhole
            products.update(self._surface(ctx, folder, work, arrays, dense_images, dense_intr, result["notes"],
                                          timings))
            if cfg.refine != "none" and intr.model != "PINHOLE":
                # the refiner's forward model is a pinhole on the received (linear) frames, which are distorted
                result["refine"] = {"accepted": False, "note": f"{cfg.refine} not run: it models a pinhole camera "
                                                               f"and the frames carry {intr.model} distortion"}
                result["notes"].append(result["refine"]["note"] + ".")
            elif cfg.refine != "none":
                result["refine"] = self._refine(ctx, folder, arrays, frames, scene, intr, result["notes"], timings)
        result.update(products)
        result["timings_s"] = timings
        features = None
        # the yardstick only means something where the received frames differ from the lossless ones
        altered = ctx.upstream["compress"].result.get("max_abs_error", 1) != 0
        if altered and frames:
            say("feature yardstick: lossless vs received")
            reference = {name: item.file(SCIENCE) for name, item in ctx.upstream["compose"].items().items()}
            features = diagnose.feature_loss(reference, frames, cfg.contrast, cfg.max_features,
                                             mask_body=cfg.body_mask)
            result["feature_yardstick"] = features
        received_idx = [int(n[1:]) for n in frames]
        result["diagnoses"] = diagnose.diagnoses(
            frames_total=result["frames"], received=list(frames), black=[n for n, f in facts.items() if f["black"]],
            registered=products["registered"], chosen=result["chosen"],
            apparent_px=scene["apparent_diameter_px"][received_idx] if received_idx else np.zeros(0),
            short_side_px=min(inst.width, inst.height), features=features, keypoints=counts["keypoints"],
            candidates=result["candidates"], collinear=diagnose.collinearity(scene["cam_pos_body_m"]) < 0.02)
        timings["total_s"] = time.monotonic() - started
        return result

    def _reference(self, ctx, folder, work, images, scene, cfg, candidates) -> str | None:
        """The triangulation from the exact simulated poses, for the evaluation's track alignment.

        Reuses a candidate whose cameras are the exact simulated ones (``known_poses`` without pose
        errors); otherwise triangulates into
        ``reference/`` (a fraction of a second: the matches are already in the database).
        """
        from ..reconstruct import sfm

        exact = next((c for c in candidates if c.status == "ok" and MAPPERS.get(c.name).exact_poses(cfg)), None)
        if exact is not None:
            return exact.folder
        try:
            model = sfm.known_pose_model(work / "database.db", images, work / "reference", scene["R_cam_from_body"],
                                         scene["cam_pos_body_m"], cfg.seed, ctx.token)
        except RuntimeError:
            return None
        if model.num_points3D() == 0:
            return None
        (folder / REFERENCE).mkdir()
        model.write(folder / REFERENCE)
        return REFERENCE.rstrip("/")

    def _surface(self, ctx: StageContext, folder: Path, work: Path, arrays: dict, images: Path, intr,
                 notes: list[str], timings: dict) -> dict:
        """Dense points and the mesh of the chosen model, falling back step by step."""
        import numpy as np

        from ..reconstruct import surface

        cfg = ctx.model.reconstruction
        out = {}
        points, view = arrays["points"], arrays["view_dir"]
        source = "sparse"
        normals = None
        started = time.monotonic()
        if cfg.dense != "none":
            method = DENSE_METHODS.get(cfg.dense)
            ctx.progress.message(self.name, method.title)
            dense, dense_view, facts, *estimated = method.points(arrays, images, intr, cfg, ctx.token, notes)
            out["dense"] = facts
            if len(dense) >= MIN_DENSE_POINTS:
                points, view, source = dense, dense_view, "dense"
                if estimated:  # the method's own normals, turned towards the cameras
                    flip = np.einsum("ij,ij->i", estimated[0], dense_view) < 0
                    normals = np.where(flip[:, None], -estimated[0], estimated[0])
                surface.write_scalar_ply(folder / DENSE_POINTS, dense,
                                         normals if estimated else surface.oriented_normals(dense, dense_view))
                out["dense_points"] = int(len(dense))
            else:
                notes.append(f"dense stereo gave {len(dense)} points (< {MIN_DENSE_POINTS}): meshing the sparse points.")
        timings["dense_s"] = time.monotonic() - started
        started = time.monotonic()
        mesher = None if cfg.mesh == "none" else MESHERS.get(cfg.mesh)
        if mesher is not None and len(points) >= mesher.min_points:
            ctx.progress.message(self.name, f"{mesher.title} of the {source} points")
            mesh = mesher.mesh(points, normals if normals is not None and source == "dense"
                               else surface.oriented_normals(points, view), work, cfg)
            if mesh is None:
                notes.append(f"{mesher.title} produced no surface: points only.")
            else:
                out["mesh_files"] = surface.export_mesh(mesh, folder, MESH_STEM)
                out.update(mesh_vertices=int(len(mesh.vertices)), mesh_faces=int(len(mesh.faces)), mesh_from=source)
            closed = mesher.watertight(work, cfg)
            if closed is not None:
                closed.export(folder / WATERTIGHT)
                out["watertight_faces"] = int(len(closed.faces))
        elif mesher is not None:
            notes.append(f"only {len(points)} points: no mesh.")
        timings["mesh_s"] = time.monotonic() - started
        return out

    def _refine(self, ctx: StageContext, folder: Path, arrays: dict, frames: dict, scene: dict, intr, notes: list[str],
                timings: dict) -> dict:
        """The refiner on the stereo mesh: :data:`MESH_REFINED` and its facts (accepted or not, and why)."""
        import numpy as np
        import trimesh

        from ..reconstruct import surface

        started = time.monotonic()
        refiner = REFINERS.get(ctx.model.reconstruction.refine)
        if not (folder / MESH).exists():
            notes.append(f"{refiner.title}: no stereo mesh to refine.")
            return {"accepted": False, "note": "no stereo mesh to refine"}
        mesh = trimesh.load(folder / MESH, process=False, force="mesh")
        # the Sun in each camera's frame, from what the mission knows of the attitude (star trackers)
        if ctx.model.navigation.enabled:
            from ..scene.navigation import knowledge

            R_known = knowledge(scene, ctx.model.navigation).R_cam_from_body
        else:
            R_known = scene["R_cam_from_body"]
        sun_cam = {name: R_known[int(name[1:])] @ scene["sun_dir_body"][int(name[1:])] for name in frames}
        ctx.progress.message(self.name, refiner.title)
        try:
            verts, scalars, facts = refiner.refine(
                np.asarray(mesh.vertices, float), np.asarray(mesh.faces), arrays, frames, sun_cam, intr,
                ctx.model.reconstruction, ctx.model.body, ctx.token, lambda text: ctx.progress.message(self.name, text),
                dark_level=float(ctx.model.sensor.bias), saturation=float(2 ** ctx.model.instrument.bit_depth - 1),
                stereo_points=self._stereo_points(folder, arrays))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            # the stereo mesh is a complete product: keep it, and say in the result and the report why the
            # refinement is missing (measured once in the benchmark: non-finite residuals on the Steins model)
            verts, scalars = None, {}
            facts = {"accepted": False, "note": f"{refiner.title} failed ({type(exc).__name__}: {exc}); the stereo "
                                                "mesh is kept"}
        if verts is not None:
            surface.write_scalar_ply(folder / MESH_REFINED, verts, scalars=scalars, faces=np.asarray(mesh.faces))
            facts["file"] = MESH_REFINED
        notes.append(facts["note"])
        timings["refine_s"] = time.monotonic() - started
        return facts

    @staticmethod
    def _stereo_points(folder: Path, arrays: dict, at_most: int = 20000):
        """The dense points (evenly subsampled to ``at_most``), else the chosen model's sparse points."""
        import numpy as np
        import trimesh

        path = folder / DENSE_POINTS
        if not path.exists():
            return arrays["points"]
        points = np.asarray(trimesh.load(path, process=False).vertices, float)
        return points[:: max(1, len(points) // at_most)]

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        r = entry.result
        if not r.get("enabled", True):
            return [(self.title, "<p>Reconstruction is disabled in this project.</p>")]
        fmt = lambda v, f="{:.3f}": "–" if v is None else f.format(v)  # noqa: E731
        rows = []
        for c in rep.chosen_first(r["candidates"], r["chosen"], key=lambda c: c["name"]):
            ok = c["status"] == "ok"
            rows.append([rep.candidate_cell(c["name"], c["name"] == r["chosen"], ok), rep.state_cell(c["status"]),
                         c["registered"] if ok else "–", c["points"] if ok else "–", fmt(c["reprojection_px"]),
                         fmt(c["track_length"], "{:.2f}"), f"{c['seconds']:.1f}", c["note"]])
        body = rep.table(["mapper", "status", "registered", "points", "reproj. [px]", "track length", "time [s]",
                          "note"], rows, (2, 3, 4, 5, 6))
        body += rep.table(["product", "value"], [
            ["chosen (by observable quality)", r["chosen"] or "none"],
            ["frames received / total", f"{r['received']} / {r['frames']}"],
            ["keypoints per frame (mean)", f"{r['keypoints_mean']:.0f}"],
            ["verified pairs", r["verified_pairs"]], ["sparse points", r["points"]],
            ["dense points", r["dense_points"]], ["mesh vertices / faces", f"{r['mesh_vertices']} / {r['mesh_faces']}"],
            ["watertight surface faces (before trimming; not scored)", r.get("watertight_faces", "–")],
            *([["camera (COLMAP)", _camera_text(r["camera"])]] if r.get("camera") else []),
        ])
        body += rep.table(["step", "time [s]"], [[k[:-2], f"{v:.2f}"] for k, v in r["timings_s"].items()], (1,))
        for line in r["diagnoses"] + r["notes"]:
            body += f"<p class='warn'>{rep.escape(line)}</p>"
        return [(self.title, body)]

    def summary(self, entry) -> dict:
        r = entry.result
        # a multiple system's masked secondaries (only then: one-body summaries keep their keys)
        extra = {"secondaries_masked": r["secondaries_masked"]} if r.get("secondaries_masked") else {}
        if r.get("camera"):  # only with an [optics] distortion (or intrinsics = 'estimate')
            return {**{k: r.get(k) for k in SUMMARY_KEYS}, "camera": r["camera"], **extra}
        return {**{k: r.get(k) for k in SUMMARY_KEYS}, **extra}


SUMMARY_KEYS = ("chosen", "frames", "received", "registered", "points", "dense_points", "mesh_vertices", "mesh_faces",
                "keypoints_mean", "diagnoses")


def _camera_text(camera: dict) -> str:
    """The chosen model's distortion against the one given (known: equal; estimate: refined from zero)."""
    names = ("k1", "k2", "p1", "p2", "k3")
    got, true = camera["params"][4:9], camera["true"]
    pairs = ", ".join(f"{n} = {g:.4g}" + ("" if camera["intrinsics"] == "known" else f" (simulated {t:.4g})")
                      for n, g, t in zip(names, got, true))
    how = "given and fixed" if camera["intrinsics"] == "known" else "estimated by bundle adjustment"
    return f"{camera['model']}, distortion {how}: {pairs}"
