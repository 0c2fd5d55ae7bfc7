"""Evaluate stage: every reconstruction candidate scored against the truth mesh.

Per candidate (sparse points) and for the chosen candidate's mesh: the alignment to the body-fixed frame
(:mod:`pipeline.evaluate.align`), accuracy, completeness over the observed and the whole surface,
F-score, chamfer and Hausdorff distances in metres and % of the volume-equivalent radius R
(:mod:`pipeline.evaluate.metrics`), and camera position/rotation errors.

Files written (:attr:`EvaluateStage.outputs`): :data:`RECON_ERROR` (the chosen mesh, or its points, in the
body frame with per-vertex ``error_m``, the signed exact distance to the truth), :data:`TRUTH_COMPLETENESS`
(the truth mesh with per-vertex ``distance_m`` to the reconstruction, ``covered`` (within tau) and
``observed``), :data:`OVERLAY` (truth / error / completeness side by side) and :data:`ERRORS` (distance
histograms).
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import report as rep
from ..stage import Stage, StageContext, section_params
from .reconstruct import MESH, MESH_REFINED, MODEL
from .scene import frame_arrays, truth_mesh

RECON_ERROR = "recon_error.ply"
TRUTH_COMPLETENESS = "truth_completeness.ply"
OVERLAY = "overlay.png"
ERRORS = "errors.png"
REFINED_ERROR = "refined_error.ply"
REFINED_OVERLAY = "overlay_refined.png"


class EvaluateStage(Stage):
    """Scores against the truth."""

    name = "evaluate"
    title = "Evaluation against the truth"
    STAGE_VERSION = 5  # 4: mission / shape / bound scores, scored_model, fscore_all; 5: the refined mesh
    depends_on = ("scene", "reconstruct")
    outputs = {
        RECON_ERROR: "the chosen mesh (or its points) in the body frame [m], per-vertex error_m: signed distance "
                     "to the truth",
        TRUTH_COMPLETENESS: "the truth mesh with per-vertex distance_m to the reconstruction, covered (within tau) "
                            "and observed",
        OVERLAY: "truth / error / completeness side by side",
        ERRORS: "distance histograms",
        REFINED_ERROR: "with reconstruction.refine: the refined mesh in the body frame [m], per-vertex error_m",
        REFINED_OVERLAY: "with reconstruction.refine: truth / refined mesh's error / completeness side by side",
    }

    def params(self, model) -> dict:
        inst = section_params(model.instrument)
        nav = model.navigation
        return {"evaluation": section_params(model.evaluation),
                "camera": {k: inst[k] for k in ("width", "height", "pixel_pitch", "focal_length")},
                # the knowledge that places the mission score (none: the simulated poses)
                "navigation": section_params(nav) if nav.enabled else None}

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        recon = ctx.upstream["reconstruct"].result
        if not ctx.model.evaluation.enabled:
            return {"enabled": False, "reason": "evaluation disabled"}
        if not recon.get("enabled", True) or recon.get("chosen") is None:
            return {"enabled": False, "reason": "no reconstruction to evaluate"}
        return self._evaluate(ctx, folder, recon)

    def _known_poses(self, ctx: StageContext, scene: dict):
        """Camera poses (all frames) as the mission knows them, and a phrase saying where they come from."""
        nav = ctx.model.navigation
        if nav.enabled:
            from ..scene.navigation import knowledge

            k = knowledge(scene, nav)
            return k.R_cam_from_body, k.cam_pos_body_m, "navigation knowledge ([navigation])"
        return (scene["R_cam_from_body"], scene["cam_pos_body_m"],
                "the simulated camera poses (the project has no [navigation]: perfect pose knowledge assumed)")

    def _evaluate(self, ctx: StageContext, folder: Path, recon: dict) -> dict:
        import numpy as np

        from ..evaluate import align, metrics, scores, visibility
        from ..evaluate.distance import MeshDistance
        from ..evaluate.figures import error_histogram
        from ..evaluate.tracks import from_tracks
        from ..reconstruct.frames import Intrinsics

        cfg = ctx.model.evaluation
        started = time.monotonic()
        scene = frame_arrays(ctx.upstream["scene"])
        truth_v, truth_f = truth_mesh(ctx.upstream["scene"])
        radius = metrics.volume_radius(truth_v, truth_f)
        tau = cfg.tolerance * radius
        truth = MeshDistance(truth_v, truth_f)
        samples, normals = metrics.sample_surface(truth_v, truth_f, cfg.sample_points, cfg.seed)
        frames = sorted(int(n[1:]) for n in recon["keypoints"])
        ctx.progress.message(self.name, "observed surface (occlusion and shadow)")
        observed, seen = visibility.observed(samples, normals, scene, frames, Intrinsics.from_instrument(ctx.model.instrument),
                                             cfg.visibility_raster)
        R_known, c_known, placement = self._known_poses(ctx, scene)
        timings = {"truth_s": time.monotonic() - started}
        recon_entry = ctx.upstream["reconstruct"]
        ref_dir = recon_entry.file(recon["reference"]) if recon.get("reference") else None
        measure = lambda verts, faces, seed=cfg.seed + 1: scores.measure(  # noqa: E731
            verts, faces, truth, samples, observed, radius, tau, cfg.sample_points, seed)
        candidates, placed, series = {}, {}, []
        for cand in recon["candidates"]:
            if cand["status"] != "ok":
                continue
            ctx.token.check()
            ctx.progress.message(self.name, f"scoring {cand['name']}")
            t0 = time.monotonic()
            cand_dir = recon_entry.file(cand["folder"])
            arrays = dict(np.load(cand_dir / MODEL))
            f = arrays["frames"]
            if cand.get("kind") == "navigation" and ctx.model.navigation.enabled:
                # built from the knowledge in the body frame: the mission takes it as it is
                mission, where = (1.0, np.eye(3), np.zeros(3)), "as built by the navigation mapper from " + placement
            else:
                mission = scores.mission_placement(arrays["R"], arrays["centres"], R_known[f], c_known[f])
                where = "by its cameras against " + placement
            pts = align.apply(*mission, arrays["points"])
            m_metrics, m_signed = measure(pts, None)
            info, starts = {"placement": where}, {}
            if ctx.model.navigation.enabled:  # the shape fit may start from the true poses (a km-sized OD
                # offset on a body of a few hundred metres is beyond what ICP pulls in)
                truth_sim = align.from_cameras(arrays["R"], arrays["centres"], scene["R_cam_from_body"][f],
                                               scene["cam_pos_body_m"][f])
                starts["simulated poses"] = scores.start_from_similarity(mission, truth_sim, arrays["points"])
            if ref_dir is not None and ref_dir != cand_dir:
                tracks = from_tracks(cand_dir, ref_dir)
                if tracks is not None:  # a start of the shape fit, and the mirror test
                    sim = (tracks.pop("s"), tracks.pop("A"), tracks.pop("T"))
                    starts["tracks"] = scores.start_from_similarity(mission, sim, arrays["points"])
                    info["tracks"] = tracks
            entry = {"metrics": m_metrics, "alignment": _alignment_json(*mission, info),
                     "mirrored": bool(info.get("tracks", {}).get("mirrored", False)),
                     "cameras": align.camera_errors(*mission, arrays["R"], arrays["centres"],
                                                    scene["R_cam_from_body"][f], scene["cam_pos_body_m"][f])}
            series.append((f"{cand['name']} sparse, mission", np.abs(m_signed), cand["name"]))
            motion = (np.eye(3), np.zeros(3))
            if cfg.icp:
                dR, dt, fit = scores.shape_fit(pts, truth, radius, starts, seed=cfg.seed)
                entry["shape"], s_signed = measure(pts @ dR.T + dt, None)
                entry["shape_fit"], motion = fit, (dR, dt)
                series.append((f"{cand['name']} sparse, shape", np.abs(s_signed), cand["name"]))
            entry["seconds"] = time.monotonic() - t0
            candidates[cand["name"]], placed[cand["name"]] = entry, (mission, motion, pts, arrays["points"])
        chosen = recon["chosen"]
        how = scores.choice(recon["candidates"], chosen, recon.get("reference"),
                            {name: c["mirrored"] for name, c in candidates.items()})
        rejected = set(how["rejected"])
        series = [(label, d, name in rejected) for label, d, name in series]
        notes = [f"Model '{name}' is depth-reversed (a mirror image of the body; track residual "
                 f"{c['alignment']['tracks']['residual_median_m']:.1f} m, mirrored "
                 f"{c['alignment']['tracks']['mirror_residual_median_m']:.1f} m): the weak-perspective ambiguity "
                 "of a narrow field of view. Its scores are those of a wrong shape."
                 for name, c in candidates.items() if c["mirrored"]]
        t0 = time.monotonic()
        bound = self._bound(recon_entry, recon, candidates, measure)
        timings["bound_s"] = time.monotonic() - t0
        scored = how["scored_model"]
        ch = candidates[chosen]
        sc = {scores.MISSION: {"model": chosen, "placement": ch["alignment"]["placement"],
                               "sparse": ch["metrics"] if scored != scores.BOUND else None},
              scores.SHAPE: {"model": chosen, "sparse": ch.get("shape"), "sparse_fit": ch.get("shape_fit")},
              scores.BOUND: {"model": bound[0], "label": scores.BOUND_LABEL, "sparse": bound[1]}}
        if scored == scores.BOUND:
            sc[scores.MISSION]["note"] = "no mission model: every SfM model was rejected"
        result = {"diagnoses": notes, "enabled": True, "radius_m": radius, "tau_m": tau, "tolerance": cfg.tolerance,
                  "chosen": chosen, "scored_model": scored, "choice": how, "placement": placement,
                  "observed_fraction": float(observed.mean()), "seen_fraction": float(seen.mean()),
                  "candidates": candidates, "cameras": ch["cameras"], "alignment": ch["alignment"]}
        result["sparse"] = bound[1] if scored == scores.BOUND else ch["metrics"]
        mesh_file = recon_entry.file(MESH)
        t0 = time.monotonic()
        if mesh_file.exists():
            ctx.progress.message(self.name, "scoring the mesh")
            mesh = self._mesh(ctx, folder, mesh_file, placed[chosen], scored == scores.BOUND, truth, truth_v, truth_f,
                              samples, observed, tau, radius, measure, scene, frames, series)
            sc[scores.BOUND if scored == scores.BOUND else scores.MISSION]["mesh"] = mesh["headline"]
            sc[scores.SHAPE].update(mesh=mesh["shape"], mesh_fit=mesh["shape_fit"])
            result.update(mesh=mesh["headline"], mesh_icp=mesh["shape_fit"], mesh_vertices=mesh["vertices"],
                          mesh_faces=mesh["faces"])
            result["metrics"] = result["mesh"]
        else:
            _, _, pts, raw = placed[chosen]
            if scored == scores.BOUND:  # the exact-pose model as it is (its cameras are the simulated ones)
                pts = raw
            signed = truth.signed(pts, exact_below=0.1 * radius)
            self._write_overlays(ctx, folder, pts, None, signed, truth_v, truth_f, samples, observed,
                                 metrics.nearest_point_distance(truth_v, pts), tau, scene, frames)
            result["metrics"] = result["sparse"]
        timings["mesh_s"] = time.monotonic() - t0
        refine = recon.get("refine") or {}
        if refine.get("file") and mesh_file.exists() and recon_entry.file(refine["file"]).exists():
            t0 = time.monotonic()
            ctx.progress.message(self.name, "scoring the refined mesh")
            refined = self._refined(ctx, folder, recon_entry.file(refine["file"]), placed[chosen],
                                    scored == scores.BOUND, truth, truth_v, truth_f, samples, observed, tau, radius,
                                    measure, scene, frames, series)
            sc[scores.BOUND if scored == scores.BOUND else scores.MISSION]["refined"] = refined["headline"]
            sc[scores.SHAPE].update(refined=refined["shape"], refined_fit=refined["shape_fit"])
            result["refined"] = {**refined, "accepted": bool(refine.get("accepted")), "note": refine.get("note", "")}
            timings["refined_s"] = time.monotonic() - t0
        result["scores"] = sc
        (folder / ERRORS).write_bytes(error_histogram(series, radius, tau))
        result["timings_s"] = {**timings, "total_s": time.monotonic() - started}
        return result

    def _bound(self, recon_entry, recon: dict, candidates: dict, measure) -> tuple[str | None, dict | None]:
        """(name, sparse metrics) of the exact-pose triangulation, in the body frame as it is."""
        import numpy as np

        ref = recon.get("reference")
        if not ref:
            return None, None
        cand = next((c for c in recon["candidates"] if c.get("folder") == ref and c["status"] == "ok"), None)
        if cand is not None:
            points, name = np.load(recon_entry.file(ref) / MODEL)["points"], cand["name"]
        else:
            import pycolmap

            rec = pycolmap.Reconstruction(str(recon_entry.file(ref)))
            points = np.array([p.xyz for p in rec.points3D.values()], dtype=np.float64).reshape(-1, 3)
            name = "exact-pose triangulation"
        if len(points) == 0:
            return name, None
        return name, measure(points, None)[0]

    def _placed_scores(self, ctx, mesh_file, placed, is_bound: bool, truth, radius, measure, series, label: str):
        """A mesh file placed as the headline says (mission placement, or as it is for the bound), scored there
        and after the rigid shape fit (started from the sparse model's fit); the error series appended under
        ``label``. Returns (vertices, faces, headline, shape, shape_fit)."""
        import numpy as np
        import trimesh

        from ..evaluate import align, metrics, scores

        cfg = ctx.model.evaluation
        mesh = trimesh.load(mesh_file, process=False, force="mesh")
        mission, motion, _, _ = placed
        raw = np.asarray(mesh.vertices, float)
        verts = raw if is_bound else align.apply(*mission, raw)
        faces = np.asarray(mesh.faces)
        headline, signed = measure(verts, faces)
        series.append((f"{label}, bound" if is_bound else f"{label}, mission", np.abs(signed), False))
        shape, fit = None, None
        if cfg.icp:
            rs, _ = metrics.sample_surface(verts, faces, cfg.sample_points, cfg.seed + 1)
            starts = {} if is_bound else {"sparse shape fit": motion}
            dR, dt, fit = scores.shape_fit(rs, truth, radius, starts, seed=cfg.seed)
            shape, s_signed = measure(verts @ dR.T + dt, faces)
            series.append((f"{label}, shape", np.abs(s_signed), False))
        return verts, faces, headline, shape, fit

    def _mesh(self, ctx, folder, mesh_file, placed, is_bound: bool, truth, truth_v, truth_f, samples, observed, tau,
              radius, measure, scene, frames, series) -> dict:
        """The chosen mesh placed as its headline score says (mission placement, or as it is for the bound)
        and after the rigid shape fit (started from the sparse model's fit)."""
        from ..evaluate.distance import MeshDistance

        verts, faces, headline, shape, fit = self._placed_scores(ctx, mesh_file, placed, is_bound, truth, radius,
                                                                 measure, series, "mesh")
        recon = MeshDistance(verts, faces)
        vertex_err = truth.signed(verts, exact_below=0.1 * radius)
        self._write_overlays(ctx, folder, verts, faces, vertex_err, truth_v, truth_f, samples, observed,
                             recon.query(truth_v, exact_below=2.0 * tau)[0], tau, scene, frames)
        return {"headline": headline, "shape": shape, "shape_fit": fit, "vertices": int(len(verts)),
                "faces": int(len(faces))}

    def _refined(self, ctx, folder, path, placed, is_bound: bool, truth, truth_v, truth_f, samples, observed, tau,
                 radius, measure, scene, frames, series) -> dict:
        """The refined mesh scored like the stereo mesh: the same mission placement (its vertices are in the
        same model frame) and its own rigid shape fit (started from the sparse model's fit)."""
        import numpy as np

        from ..evaluate.distance import MeshDistance
        from ..evaluate.figures import overlay_figure
        from ..reconstruct.surface import write_scalar_ply
        from scipy.spatial import cKDTree

        cfg = ctx.model.evaluation
        verts, faces, headline, shape, fit = self._placed_scores(ctx, path, placed, is_bound, truth, radius,
                                                                 measure, series, "refined mesh")
        vertex_err = truth.signed(verts, exact_below=0.1 * radius)
        write_scalar_ply(folder / REFINED_ERROR, verts, scalars={"error_m": vertex_err}, faces=faces)
        truth_dist = MeshDistance(verts, faces).query(truth_v, exact_below=2.0 * tau)[0]
        obs_v = observed[cKDTree(samples).query(truth_v, k=1)[1]]
        ca = frames[int(np.argmin(scene["distance_m"][frames]))]
        (folder / REFINED_OVERLAY).write_bytes(overlay_figure(truth_v, truth_f, verts, faces, vertex_err, truth_dist,
                                                              obs_v, tau, scene["cam_pos_body_m"][ca], seed=cfg.seed))
        return {"headline": headline, "shape": shape, "shape_fit": fit, "vertices": int(len(verts)),
                "faces": int(len(faces))}

    def _write_overlays(self, ctx, folder, verts, faces, vertex_err, truth_v, truth_f, samples, observed,
                        truth_dist, tau, scene, frames) -> None:
        import numpy as np
        from scipy.spatial import cKDTree

        from ..evaluate.figures import overlay_figure
        from ..reconstruct.surface import write_scalar_ply

        write_scalar_ply(folder / RECON_ERROR, verts, scalars={"error_m": vertex_err}, faces=faces)
        obs_v = observed[cKDTree(samples).query(truth_v, k=1)[1]]
        write_scalar_ply(folder / TRUTH_COMPLETENESS, truth_v, faces=truth_f,
                         scalars={"distance_m": truth_dist, "covered": (truth_dist <= tau).astype(float),
                                  "observed": obs_v.astype(float)})
        ca = frames[int(np.argmin(scene["distance_m"][frames]))]
        png = overlay_figure(truth_v, truth_f, verts, faces, vertex_err, truth_dist, obs_v, tau,
                             scene["cam_pos_body_m"][ca], seed=ctx.model.evaluation.seed)
        (folder / OVERLAY).write_bytes(png)

    def headline(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        """The report's first table: mission / shape / bound side by side, and how the model was chosen."""
        r = entry.result
        if not r.get("enabled"):
            return []
        return [("Scores: mission / shape / bound", headline_html(r))]

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        r = entry.result
        if not r.get("enabled"):
            return [(self.title, f"<p>Not evaluated: {rep.escape(r.get('reason', ''))}.</p>")]
        body = f"<p>R (volume-equivalent radius) = {r['radius_m']:.2f} m, tau = {r['tolerance'] * 100:g} % R = " \
               f"{r['tau_m']:.3f} m; observed (lit and seen) share of the surface: {100 * r['observed_fraction']:.1f} %. " \
               f"Mission placement: each model's cameras against {rep.escape(r.get('placement', ''))} (a navigation-" \
               "mapper model as built from that knowledge).</p>"
        body += headline_html(r)
        if ctx.model.secondaries:  # a multiple system: which body is scored
            body += (f"<p>Multiple system: the scores are the primary's ({rep.escape(ctx.model.body.name)}), against "
                     "its own truth; " + ", ".join(rep.escape(b.name) for b in ctx.model.secondaries)
                     + " masked out of its frames by the truth silhouettes, not reconstructed (nor shadowing or "
                       "hiding the primary in the observed-surface test).</p>")
        rejected = r.get("choice", {}).get("rejected", {})
        rows = []
        for name in rep.chosen_first(r["candidates"], r["chosen"]):
            c = r["candidates"][name]
            m, sh, fit = c["metrics"], c.get("shape"), c.get("shape_fit") or {}
            state = rep.state_cell("chosen: scored" if name == r["chosen"] else
                                   f"rejected: {rejected[name]}" if name in rejected else "not chosen")
            rows.append([rep.candidate_cell(f"{name} (sparse)", name == r["chosen"], name not in rejected), state, _m_pct(m, "accuracy_median"), _m_pct(m, "accuracy_p95"),
                         f"{100 * m['completeness_observed']:.1f}", f"{m['fscore']:.3f}", f"{m['fscore_all']:.3f}",
                         _m_pct(sh, "accuracy_median") if sh else "–", f"{sh['fscore']:.3f}" if sh else "–",
                         f"{fit['shift_m']:.2f} / {fit['rotation_deg']:.3f}" if fit else "–",
                         f"{m['chamfer_m']:.3f}", f"{m['hausdorff_m']:.2f}"])
        body += rep.table(["reconstruction", "state", "mission: accuracy median [m] (% R)", "mission: p95 [m] (% R)",
                           "completeness observed [%]", "F observed", "F whole surface",
                           "shape: accuracy median [m] (% R)", "shape: F observed", "shape fit: shift [m] / rotation [deg]",
                           "chamfer [m]", "Hausdorff [m]"], rows, (4, 5, 6, 8, 10, 11))
        cam_rows = []
        for name, c in r["candidates"].items():
            tr = c["alignment"].get("tracks") or {}
            cam_rows.append([name, f"{c['cameras']['position_error_m_mean']:.2f}",
                             f"{c['cameras']['rotation_error_deg_mean']:.4f}", f"{c['alignment']['scale']:.5g}",
                             f"{tr['residual_median_m']:.2f} / {tr['mirror_residual_median_m']:.2f}" if tr else "–",
                             "yes" if c.get("mirrored") else "no"])
        body += rep.table(["candidate", "camera position error mean [m] (mission placement)", "rotation error mean [deg]",
                           "placement scale", "tracks residual proper / mirrored [m]", "mirror image"], cam_rows, (1, 2, 3))
        for line in r.get("diagnoses", []):
            body += f"<p class='warn'>{rep.escape(line)}</p>"
        for name in (OVERLAY, ERRORS):
            path = entry.file(name)
            if path.exists():
                body += rep.img_tag(path.read_bytes(), name)
        sections = [(self.title, body)]
        if r.get("refined"):
            sections.append(("Photoclinometry: stereo against refined", refined_html(r, entry)))
        return sections

    def study_report(self, points) -> list[tuple[str, str]]:
        """Reconstruction accuracy and completeness against the data volume sent, across the runs."""
        from ..evaluate.study import accuracy_volume_figure, study_rows

        rows = study_rows(points)
        if not rows:
            return []
        note = ("<p>Runs are compared on the <b>mission</b> score (the chosen model placed by its own cameras, "
                "no fit to the truth); 'scored model' says when a run fell back to the exact-pose bound.</p>")
        return [("Reconstruction against data volume", note + rep.table(
            ["run", "parameters", "scored model", "bytes sent", "accuracy median [% R]",
             "completeness observed [%]", "F observed", "F whole surface"],
            rows, (3, 4, 5, 6, 7)) + rep.img_tag(accuracy_volume_figure(points), "accuracy against data volume"))]

    def summary(self, entry) -> dict:
        r = entry.result
        if not r.get("enabled"):
            return dict(r)
        return {"chosen": r["chosen"], "scored_model": r["scored_model"], "how_chosen": r["choice"]["how"],
                "mirrored": r["choice"]["mirrored"], "placement": r["placement"],
                "radius_m": r["radius_m"], "tau_m": r["tau_m"], "observed_fraction": r["observed_fraction"],
                "metrics": r["metrics"], "sparse": r["sparse"], "mesh": r.get("mesh"), "scores": r["scores"],
                "camera_position_error_m_mean": r["cameras"]["position_error_m_mean"]}


def _m_pct(m: dict | None, key: str) -> str:
    return "–" if not m else f"{m[key + '_m']:.3f} ({m[key + '_pct_R']:.2f} %)"


def headline_html(r: dict) -> str:
    """How the scored model was chosen (first), then mission / shape / bound side by side, mesh and sparse."""
    from ..evaluate.scores import BOUND, BOUND_LABEL, DESCRIPTIONS, MISSION, SCORES, SHAPE

    choice = r["choice"]
    cls = "" if choice["scored_model"] == MISSION and not choice["mirrored"] else " class='warn'"
    body = (f"<p{cls}><b>Scored model: {rep.escape(r['chosen'])} ({rep.escape(choice['scored_model'])})</b>: "
            f"{rep.escape(choice['how'])}.</p>")
    rows = []
    for product in ("mesh", "refined", "sparse"):
        cells = {score: r["scores"][score].get(product) for score in SCORES}
        if all(m is None for m in cells.values()):
            continue
        col = lambda fn: [fn(cells[score], score) if cells[score] is not None else "–" for score in SCORES]  # noqa: E731
        rows.append([rep.Raw(f"<b>{product}</b>: model")] + col(lambda m, score: r["scores"][score]["model"]))
        rows.append([f"{product}: accuracy median [m] (% R)"] + col(lambda m, score: _m_pct(m, "accuracy_median")))
        rows.append([f"{product}: accuracy p95 [m] (% R)"] + col(lambda m, score: _m_pct(m, "accuracy_p95")))
        rows.append([f"{product}: completeness observed [%]"] + col(lambda m, score: f"{100 * m['completeness_observed']:.1f}"))
        rows.append([f"{product}: F observed"] + col(lambda m, score: f"{m['fscore']:.3f}"))
        rows.append([f"{product}: F whole surface"] + col(lambda m, score: f"{m['fscore_all']:.3f}"))
        fit = r["scores"][SHAPE].get(f"{product}_fit") or {}
        rows.append([f"{product}: placement"] + [
            r["scores"][MISSION]["placement"] if cells[MISSION] is not None
            else r["scores"][MISSION].get("note", "–"),
            f"the fit moved it {fit['shift_m']:.2f} m and {fit['rotation_deg']:.3f} deg" if fit else "–",
            BOUND_LABEL if cells[BOUND] is not None else
            "no mesh of the exact-pose triangulation in this run (only the chosen model is meshed)"])
    body += rep.table(["", "mission (the headline)", "shape", "bound"], rows)
    body += (f"<p>Observed surface (lit and seen in at least one frame): {100 * r['observed_fraction']:.1f} % of the "
             f"body; F observed uses the completeness of that part, F whole surface that of the whole body. "
             f"mission: {DESCRIPTIONS[MISSION]}; shape: {DESCRIPTIONS[SHAPE]}; bound: {DESCRIPTIONS[BOUND]}.</p>")
    return body


def refined_html(r: dict, entry) -> str:
    """Stereo-only and refined mesh side by side: the decision of the observable check, the scores, the maps."""
    from ..evaluate.scores import BOUND, MISSION, SHAPE

    ref = r["refined"]
    head = BOUND if r["scores"][BOUND].get("refined") is not None else MISSION
    stereo_m, refined_m = r["scores"][head].get("mesh"), r["scores"][head].get("refined")
    stereo_s, refined_s = r["scores"][SHAPE].get("mesh"), r["scores"][SHAPE].get("refined")
    verdict = "kept (it is the result)" if ref["accepted"] else "rejected by the held-out check (the stereo mesh is the result)"
    body = f"<p>Refined mesh {verdict}: {rep.escape(ref['note'])}. The check uses only the frames; the scores below " \
           "use the truth and are shown for both meshes whatever the check decided.</p>"
    rows = []
    for label, key, fmt in (("accuracy median [m] (% R)", "accuracy_median", None),
                            ("accuracy p95 [m] (% R)", "accuracy_p95", None),
                            ("completeness observed [%]", "completeness_observed", "pct"),
                            ("F observed", "fscore", "f")):
        cell = lambda m: "–" if m is None else (_m_pct(m, key) if fmt is None else  # noqa: E731
                                               f"{100 * m[key]:.1f}" if fmt == "pct" else f"{m[key]:.3f}")
        rows.append([label, cell(stereo_m), cell(refined_m), cell(stereo_s), cell(refined_s)])
    body += rep.table(["", f"stereo, {head}", f"refined, {head}", "stereo, shape", "refined, shape"], rows, (1, 2, 3, 4))
    for name, title in ((OVERLAY, "stereo mesh"), (REFINED_OVERLAY, "refined mesh")):
        path = entry.file(name)
        if path.exists():
            body += f"<p class='muted'>{title}: truth / error / completeness</p>" + rep.img_tag(path.read_bytes(), title)
    return body


def _alignment_json(s, A, T, info) -> dict:
    import numpy as np

    from ..evaluate.align import rotation_angle

    return {"scale": float(s), "rotation": np.asarray(A).tolist(), "rotation_deg": float(np.degrees(rotation_angle(A))),
            "translation_m": np.asarray(T).tolist(), **info}
