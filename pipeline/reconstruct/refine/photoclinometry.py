"""Multi-image photoclinometry of the stereo mesh (``photoclinometry``): :func:`.shading.refine` with a
held-out check.

The frames used (at most ``refine_frames``, evenly spread over the registered ones) are split: every
fourth is held out, the others are fitted. The stereo mesh gets its own albedo and gains fitted to the
same frames (shape fixed), and both meshes then predict the held-out frames (each frame's gain fitted in
closed form, nothing else). The refined mesh is kept only when

* its held-out residual is at least ``refine_margin`` lower than the stereo mesh's (a shape that explains
  frames it never saw better is a better shape), and
* the stereo points (the dense points when there are, else the sparse ones) are not farther from it than
  from the stereo mesh by more than ``refine_margin`` (median distance): in a fly-by the held-out frames
  see the body under nearly the same Sun as the fitted ones, so shading alone can be explained by a
  shape that drifts from what stereo measured (measured on the quick example at 4.5 deg phase: held-out
  residual -53 %, shape score +41 %; this test catches it).

Neither looks at the truth. Otherwise the stage keeps the stereo mesh and says so (albedo read as slope,
a wrong law, poor cameras all show up there).
"""

from __future__ import annotations

from . import REFINERS, Refiner

HOLDOUT_EVERY = 4


class Photoclinometry(Refiner):
    """Shape from shading over all frames that see and light each vertex (see :mod:`.shading`)."""

    name = "photoclinometry"
    title = "photoclinometry"
    version = 2  # 2: collapsed normals floored, non-finite steps caught (Steins 40 deg)
    libraries = ("scipy", "numpy", "opencv-contrib-python-headless")

    def refine(self, verts, faces, model, frames, sun_cam, intr, cfg, body, token, say, dark_level=0.0,
               saturation=None, stereo_points=None):
        import time

        import cv2
        import numpy as np

        from . import shading

        started, cpu = time.monotonic(), time.process_time()
        names = [str(n) for n in model["names"] if str(n) in frames and str(n) in sun_cam]
        if len(names) < 2:
            return None, {}, {"note": f"photoclinometry needs 2 registered frames with a known Sun; {len(names)} had one"}
        keep = np.unique(np.round(np.linspace(0, len(names) - 1, min(cfg.refine_frames, len(names)))).astype(int))
        names = [names[k] for k in keep]
        index = {str(n): k for k, n in enumerate(model["names"])}
        rows = [index[n] for n in names]
        R, centres = model["R"][rows], model["centres"][rows]
        # the Sun in the model frame through each reconstructed camera: R^T (sun in the camera frame)
        sun = np.stack([R[k].T @ np.asarray(sun_cam[n], float) for k, n in enumerate(names)])
        sun /= np.linalg.norm(sun, axis=1, keepdims=True)
        images = np.stack([np.maximum(cv2.imread(str(frames[n]), cv2.IMREAD_UNCHANGED).astype(np.float32)
                                      - dark_level, 0.0) for n in names])
        if images.ndim == 4:  # colour frames: their mean
            images = images.mean(axis=-1)
        views = shading.Views(images=images, R=R, centres=centres, sun=sun, f_px=intr.f_px, cx=intr.cx, cy=intr.cy,
                              saturation=None if saturation is None else saturation - dark_level)
        held = [k for k in range(len(names)) if k % HOLDOUT_EVERY == HOLDOUT_EVERY - 1] if len(names) >= 4 else []
        fit = [k for k in range(len(names)) if k not in held]
        settings = shading.Settings(max_views=cfg.refine_views)
        law, rough = body.reflectance, float(body.roughness)
        say(f"photoclinometry: the stereo mesh's albedo ({len(fit)} frames fitted, {len(held)} held out)")
        stereo = shading.refine(verts, faces, views, law, anchors=model["points"], settings=settings,
                                roughness=rough, frames=fit, fix_shape=True, token=token)
        refined = shading.refine(verts, faces, views, law, anchors=model["points"], settings=settings,
                                 roughness=rough, frames=fit, token=token,
                                 progress=lambda line: say("photoclinometry " + line))
        facts = {"frames_fitted": [names[k] for k in fit], "frames_held_out": [names[k] for k in held],
                 "law": law, "levels": refined.levels, "observations": refined.observations,
                 "fit_rms_stereo": stereo.rms, "fit_rms_refined": refined.rms,
                 "displacement_rms_m": float(np.sqrt(np.mean(refined.displacement_m**2))),
                 "displacement_max_m": float(np.abs(refined.displacement_m).max()),
                 "albedo_p5_p95": [float(np.percentile(refined.albedo, 5)), float(np.percentile(refined.albedo, 95))],
                 "margin": cfg.refine_margin}
        if held:
            h_stereo, n_stereo = shading.holdout_rms(verts, faces, stereo.albedo, views, law, held, settings, rough)
            h_refined, n_refined = shading.holdout_rms(refined.vertices, faces, refined.albedo, views, law, held,
                                                       settings, rough)
            facts.update(holdout_rms_stereo=h_stereo, holdout_rms_refined=h_refined,
                         holdout_observations=[n_stereo, n_refined])
            photometric = bool(np.isfinite(h_refined) and h_refined < (1.0 - cfg.refine_margin) * h_stereo)
            verdict = (f"held-out frames: relative rms {h_refined:.4f} refined against {h_stereo:.4f} stereo "
                       f"({100 * (h_refined / h_stereo - 1):+.1f} %; needed {-100 * cfg.refine_margin:.0f} % or lower)")
            points = model["points"] if stereo_points is None or len(stereo_points) == 0 else stereo_points
            d_stereo, d_refined = _median_distance(verts, faces, points), _median_distance(refined.vertices, faces,
                                                                                          points)
            facts.update(stereo_points_median_m=[d_stereo, d_refined], stereo_points=int(len(points)))
            geometric = bool(d_refined <= (1.0 + cfg.refine_margin) * d_stereo)
            verdict += (f"; stereo points' median distance {d_refined:.3g} m to the refined mesh against "
                        f"{d_stereo:.3g} m to the stereo mesh ({100 * (d_refined / max(d_stereo, 1e-300) - 1):+.1f} %; "
                        f"allowed {100 * cfg.refine_margin:+.0f} %)")
            accepted = photometric and geometric
        else:
            accepted = False
            verdict = f"only {len(names)} frames: none to hold out, so no check"
        facts["accepted"] = accepted
        facts["note"] = ("photoclinometry kept: " if accepted else
                         "photoclinometry rejected, the stereo mesh is kept: ") + verdict
        facts["seconds"], facts["cpu_s"] = time.monotonic() - started, time.process_time() - cpu
        scalars = {"albedo": refined.albedo, "displacement_m": refined.displacement_m}
        return refined.vertices, scalars, facts


def _median_distance(verts, faces, points) -> float:
    """Median distance [m] of points to a mesh (exact, BVH)."""
    import numpy as np

    from ...evaluate.distance import MeshDistance

    return float(np.median(MeshDistance(np.asarray(verts, float), np.asarray(faces)).query(points)[0]))


REFINERS.register(Photoclinometry)
