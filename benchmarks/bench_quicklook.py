"""Quick-look speed and error at 1024^2 on the Didymos example's truth mesh (1.31M faces), full mesh and
level of detail, each lever off and on, against converged Cycles references. Prints a table, writes JSON.

Scene: ``resources/examples/didymos_flyby.sispo`` (scene stage run into ``--cache``), its closest-approach
pose seen through the instrument's optics scaled to a 1024 x 1024 preview (the body spans ~430 px), the
Sun placed at phase 0, 60 and 100 deg in the plane of the actual Sun direction.

Speed (wall and CPU seconds per frame; CPU includes llvmpipe's threads; the machine's load average is
stated beside them, as the 2 cores are shared): "same Sun" re-renders one pose (the shadow map can be
reused), "fly-by" steps through the 20 frames around closest approach (the body turns, so the Sun moves
in the body frame and the shadow map is re-rendered every frame). Configurations: ``levers off`` is the
renderer as it was (full mesh, two-sided, shadow map of the full mesh at 2048^2 every frame);
``full mesh`` adds back-face culling and the shadow cache; ``LOD`` chooses the level of detail from the
apparent size (:mod:`pipeline.render.lod`) and renders the shadow from a coarser level.

Error, the honest way: each reference is a Cycles frame of the same mesh and material with the project's
bounces (2) and no albedo texture (the quick-look has none: stated, not hidden), at ``--spp`` samples and
a seed of its own. Per-pixel relative error |QL - Cycles| / Cycles over lit pixels (both fully covered,
Cycles above 5 % of its peak), mean and 95th percentile; partial silhouette pixels (either alpha in
(0.001, 0.999)) are reported apart; silhouette IoU (alpha > 0.5); shadow disagreement (fully covered
pixels lit in one and below 5 % of the peak in the other). The reference's own noise is measured from a
second seed at 100 deg (half the mean |difference| over the same pixels, per pixel relative) and
reported beside: the measured errors include it.

References are rendered once into ``--refs`` (expensive: run under ``flock /work/wt/heavy.lock``).

Usage: ``python benchmarks/bench_quicklook.py [--refs DIR] [--spp 256] [--out build/bench/quicklook.json]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIZE = 1024
PHASES = (0, 60, 100)
NOISE_PHASE = 100
EXAMPLE = ROOT / "resources" / "examples" / "didymos_flyby.sispo"


def scene(cache: Path) -> dict:
    """Truth mesh and frame arrays of the Didymos example (scene stage, cached in ``cache``)."""
    from pipeline.batch import run_batch
    from pipeline.project import load_project
    from pipeline.stages.scene import frame_arrays, truth_mesh

    outcome = run_batch(EXAMPLE, cache_dir=cache, out_dir=cache / "out", stages=["scene"])
    if outcome.status != "ok":
        raise SystemExit(f"scene stage failed: {outcome.runs[0].error}")
    entry = {r.name: r for r in outcome.runs[0].records}["scene"].entry
    vertices, faces = truth_mesh(entry)
    return {"vertices": vertices, "faces": faces, "arrays": frame_arrays(entry), "model": load_project(EXAMPLE).model}


def preview_optics(model) -> tuple[float, float, float]:
    """Focal length [px] and principal point of the instrument scaled to a SIZE-wide square preview."""
    inst = model.instrument
    return inst.focal_length / inst.pixel_pitch * SIZE / inst.width, SIZE / 2, SIZE / 2


def sun_at_phase(cam_pos: np.ndarray, sun: np.ndarray, phase_deg: float) -> np.ndarray:
    """Unit Sun direction (body frame) at ``phase_deg`` from the camera direction, towards the actual Sun."""
    c = cam_pos / np.linalg.norm(cam_pos)
    e = sun - (sun @ c) * c
    e /= np.linalg.norm(e)
    a = math.radians(phase_deg)
    return math.cos(a) * c + math.sin(a) * e


def reference_poses(sc: dict) -> dict:
    """Closest-approach pose and the Sun per phase."""
    a = sc["arrays"]
    k = int(np.argmax(a["apparent_diameter_px"]))
    pos, R_cb = np.asarray(a["cam_pos_body_m"][k]), np.asarray(a["R_cam_from_body"][k])
    return {"k": k, "cam_pos": pos, "R_body_from_cam": R_cb.T,
            "suns": {p: sun_at_phase(pos, np.asarray(a["sun_dir_body"][k]), p) for p in PHASES}}


def render_references(sc: dict, refs: Path, spp: int) -> dict:
    """Cycles references (RGBA float32, SIZE^2) per phase plus a second seed at NOISE_PHASE; cached in ``refs``."""
    from pipeline.boxes import projection_window
    from pipeline.render.images import read_exr_layer
    from pipeline.render.job import SUN_RADIUS_M, model_albedo, projected_box

    model, poses = sc["model"], reference_poses(sc)
    focal, cx, cy = preview_optics(model)
    body = model.body
    wanted = [(p, 1000 + p) for p in PHASES] + [(NOISE_PHASE, 5000 + NOISE_PHASE)]
    out, todo = {}, []
    for phase, seed in wanted:
        path = refs / f"ref_p{phase:03d}_s{seed}_{spp}spp.npy"
        if path.exists():
            out[(phase, seed)] = np.load(path)
        else:
            todo.append((phase, seed, path))
    if not todo:
        return out
    refs.mkdir(parents=True, exist_ok=True)
    verts, faces = sc["vertices"], sc["faces"]
    np.save(refs / "v.npy", verts)
    np.save(refs / "f.npy", faces)
    from scipy.spatial import ConvexHull

    hull = verts[ConvexHull(verts).vertices]
    extent = projected_box(hull, poses["cam_pos"], poses["R_body_from_cam"].T, focal, cx, cy)
    crop = projection_window(extent, 8, SIZE, SIZE)
    d_sun = float(np.linalg.norm(sc["arrays"]["body_r_m"][poses["k"]]))
    specs = [{"id": f"p{phase}s{seed}", "seed": seed, "crop": crop, "samples": spp, "out": str(path.with_suffix(".exr")),
              "sun_angle_rad": 2.0 * math.asin(SUN_RADIUS_M / d_sun), "cam_pos_m": poses["cam_pos"].tolist(),
              "R_body_from_cam": poses["R_body_from_cam"].tolist(), "sun_dir": poses["suns"][phase].tolist()}
             for phase, seed, path in todo]
    inst = model.instrument
    job = {"scene_unit_m": 0.5 * body.diameter, "max_radius_m": float(np.linalg.norm(verts, axis=1).max()),
           "mesh": {"vertices": str(refs / "v.npy"), "faces": str(refs / "f.npy")},
           "material": {"model": body.reflectance, "albedo": model_albedo(body), "roughness": body.roughness,
                        "variation": 0.0, "seed": body.seed},
           "render": {"samples": spp, "max_bounces": model.render.max_bounces, "denoise": False, "device": "CPU",
                      "adaptive_threshold": 0.0, "passes": [], "threads": os.cpu_count() or 1},
           "camera": {"width": SIZE, "height": SIZE, "focal_mm": focal * inst.pixel_pitch * 1e3 * inst.width / SIZE,
                      "pitch_mm": inst.pixel_pitch * 1e3 * inst.width / SIZE},
           "zoom_size_px": 48, "frames": specs}
    (refs / "job.json").write_text(json.dumps(job))
    before, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "pipeline.render.worker", str(refs / "job.json")],
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True)
    after, wall = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter() - t0
    if sum(line.startswith("FRAME") for line in res.stdout.splitlines()) != len(specs):
        raise SystemExit("reference render failed: " + (res.stdout + res.stderr)[-800:].replace("\n", " | "))
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    for phase, seed, path in todo:
        px = read_exr_layer(path.with_suffix(".exr"))
        full = np.zeros((SIZE, SIZE, 4), dtype=np.float32)
        x0, y0 = (crop[0], crop[1]) if crop else (0, 0)
        full[y0:y0 + px.shape[0], x0:x0 + px.shape[1]] = px
        np.save(path, full)
        path.with_suffix(".json").write_text(json.dumps({
            "phase_deg": phase, "seed": seed, "spp": spp, "max_bounces": model.render.max_bounces,
            "albedo_variation": 0.0, "size": SIZE, "wall_s_per_frame": wall / len(todo),
            "cpu_s_per_frame": cpu / len(todo), "frames_in_job": len(todo)}))
        out[(phase, seed)] = full
    return out


def agreement(rad: np.ndarray, alpha: np.ndarray, ref: np.ndarray) -> dict:
    """Quick-look (radiance, alpha) against a Cycles RGBA reference: the metrics of the module notes."""
    cyc, cyc_alpha = ref[..., 0], ref[..., 3]
    a, b = alpha > 0.5, cyc_alpha > 0.5
    full = (alpha > 0.999) & (cyc_alpha > 0.999)
    bright = 0.05 * float(cyc[full].max())
    lit = full & (cyc > bright)
    rel = np.abs(rad[lit] - cyc[lit]) / cyc[lit]
    partial = (((alpha > 0.001) & (alpha < 0.999)) | ((cyc_alpha > 0.001) & (cyc_alpha < 0.999))) & (cyc > bright * cyc_alpha)
    rel_partial = np.abs(rad[partial] - cyc[partial]) / cyc[partial]
    shadow = full & ((rad > bright) != (cyc > bright))
    return {"iou": float((a & b).sum() / max((a | b).sum(), 1)), "lit_pixels": int(lit.sum()),
            "mean": float(rel.mean()), "p95": float(np.percentile(rel, 95)),
            "partial_pixels": int(partial.sum()), "partial_mean": float(rel_partial.mean()) if partial.any() else 0.0,
            "shadow_disagree": float(shadow.sum() / max(full.sum(), 1)),
            "flux": float(rad.sum() / cyc.sum() - 1.0)}


def reference_noise(a: np.ndarray, b: np.ndarray) -> float:
    """Mean per-pixel relative noise of one reference from two seeds (E|a - b| = sqrt(2) E|a - truth|)."""
    full = (a[..., 3] > 0.999) & (b[..., 3] > 0.999)
    mean = 0.5 * (a[..., 0] + b[..., 0])
    lit = full & (mean > 0.05 * float(mean[full].max()))
    return float((np.abs(a[..., 0] - b[..., 0])[lit] / mean[lit]).mean() / math.sqrt(2.0))


CONFIGS = [  # label, renderer options, supersample (1: the preview's setting; the batch engine uses 2)
    ("levers off", {"lod": False, "cull": False, "smooth": False, "cache_shadow": False}, 1),
    ("full mesh", {"lod": False}, 1),
    ("full mesh, supersample 2", {"lod": False}, 2),
    ("LOD facet 1.5 px", {"lod": True, "facet_px": 1.5}, 1),
    ("LOD facet 2 px", {"lod": True, "facet_px": 2.0}, 1),
    ("LOD facet 3 px", {"lod": True, "facet_px": 3.0}, 1),
]


def load_baseline(path: str):
    """The QuickLookRenderer class of another copy of pipeline/render/quicklook.py (e.g. the code before)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("quicklook_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.QuickLookRenderer


def speed(renderer, frames: list, optics: tuple, model, seconds: float, ss: int) -> dict:
    """Frames per second (wall) and CPU milliseconds per frame cycling through ``frames``, after a warm-up."""
    from pipeline.render.job import model_albedo

    focal, cx, cy = optics
    args = (SIZE, SIZE, focal, cx, cy, model.body.reflectance, model_albedo(model.body), model.body.roughness)
    renderer.render(frames[0], *args, supersample=ss)
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while n < 10 or time.perf_counter() - t0 < seconds:
        renderer.render(frames[(n + 1) % len(frames)], *args, supersample=ss)
        n += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"fps": n / wall, "cpu_ms_per_frame": 1e3 * cpu / n, "frames": n,
            "triangles": int(getattr(renderer, "triangles", 0)), "shadow_triangles": int(getattr(renderer, "shadow_triangles", 0))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "quicklook.json"))
    parser.add_argument("--refs", default="/tmp/quicklook/refs", help="where the Cycles references are kept")
    parser.add_argument("--cache", default="/tmp/quicklook/cache", help="pipeline cache for the scene stage")
    parser.add_argument("--spp", type=int, default=256, help="samples per pixel of the references")
    parser.add_argument("--seconds", type=float, default=3.0, help="timing window per configuration and mode")
    parser.add_argument("--baseline", help="another quicklook.py to measure beside (e.g. the code before a change)")
    parser.add_argument("--refs-only", action="store_true", help="render the references and stop")
    args = parser.parse_args()
    sc = scene(Path(args.cache))
    refs = render_references(sc, Path(args.refs), args.spp)
    if args.refs_only:
        print(f"references in {args.refs}: {sorted(refs)}")
        return 0
    from pipeline.render.job import model_albedo
    from pipeline.render.lod import lod_chain
    from pipeline.render.quicklook import QuickLookFrame, QuickLookRenderer

    model, poses, a = sc["model"], reference_poses(sc), sc["arrays"]
    optics = preview_optics(model)
    verts, faces = sc["vertices"], sc["faces"]
    t0, c0 = time.perf_counter(), time.process_time()
    chain = lod_chain(verts, faces)
    chain.clamp(8), chain.normals(8), chain.orientation()
    lod_build = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                 "levels": [len(chain.level(k)[1]) for k in range(chain.built_levels())]}
    same = [QuickLookFrame(poses["cam_pos"], poses["R_body_from_cam"], poses["suns"][60])]
    k0 = poses["k"]
    flyby = [QuickLookFrame(np.asarray(a["cam_pos_body_m"][k]), np.asarray(a["R_cam_from_body"][k]).T,
                            np.asarray(a["sun_dir_body"][k])) for k in range(max(0, k0 - 10), min(len(a["t_s"]), k0 + 10))]
    configs = [(label, QuickLookRenderer, opts, ss) for label, opts, ss in CONFIGS]
    if args.baseline:
        configs.insert(0, ("baseline (--baseline)", load_baseline(args.baseline), {}, 1))
    noise = reference_noise(refs[(NOISE_PHASE, 1000 + NOISE_PHASE)], refs[(NOISE_PHASE, 5000 + NOISE_PHASE)])
    ref_facts = json.loads((Path(args.refs) / f"ref_p{PHASES[0]:03d}_s{1000 + PHASES[0]}_{args.spp}spp.json").read_text())
    rows, load = [], [os.getloadavg()[0]]
    body = model.body
    for label, cls, opts, ss in configs:
        renderer = cls(verts, faces, **opts)
        row = {"config": label, "options": opts, "supersample": ss, "error": {},
               "same_sun": speed(renderer, same, optics, model, args.seconds, ss),
               "flyby": speed(renderer, flyby, optics, model, args.seconds, ss)}
        load.append(os.getloadavg()[0])
        for phase in PHASES:
            frame = QuickLookFrame(poses["cam_pos"], poses["R_body_from_cam"], poses["suns"][phase])
            rad, alpha = renderer.render(frame, SIZE, SIZE, *optics, body.reflectance, model_albedo(body), body.roughness,
                                         supersample=ss)
            row["error"][str(phase)] = agreement(rad, alpha, refs[(phase, 1000 + phase)])
        row["gl_renderer"] = getattr(renderer, "gl_renderer", renderer.ctx.info.get("GL_RENDERER", ""))
        renderer.release()
        rows.append(row)
    print(f"Quick-look at {SIZE}^2, Didymos truth mesh {len(faces)} faces, closest approach (body "
          f"{2 * optics[0] * math.tan(math.asin(float(np.linalg.norm(verts, axis=1).max()) / np.linalg.norm(poses['cam_pos']))):.0f} px "
          f"across its bounding sphere), {rows[0]['gl_renderer']}, {os.cpu_count()} CPUs, load average "
          f"{min(load):.1f}-{max(load):.1f} during the run")
    print(f"references: Cycles {args.spp} spp, {model.render.max_bounces} bounces, no albedo texture, own seeds; "
          f"their own per-pixel noise {100 * noise:.2f} % (two seeds at {NOISE_PHASE} deg); "
          f"{ref_facts['cpu_s_per_frame']:.0f} CPU-s per reference frame")
    print(f"LOD chain built once per mesh: {lod_build['wall_s']:.1f} s wall, {lod_build['cpu_s']:.1f} CPU-s, "
          f"levels {lod_build['levels']}")
    head = (f"{'configuration':<24} {'triangles':>9} {'shadow':>8} | {'same Sun':>8} {'CPU ms':>7} | {'fly-by':>7} "
            f"{'CPU ms':>7} | {'IoU':>6} | " + " ".join(f"{'mean ' + str(p):>8}" for p in PHASES) + f" {'p95 100':>8} "
            f"{'partial':>8} {'flux 100':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        e = r["error"]
        print(f"{r['config'][:24]:<24} {r['same_sun']['triangles']:>9} {r['same_sun']['shadow_triangles']:>8} | "
              f"{r['same_sun']['fps']:8.1f} {r['same_sun']['cpu_ms_per_frame']:7.1f} | {r['flyby']['fps']:7.1f} "
              f"{r['flyby']['cpu_ms_per_frame']:7.1f} | {min(m['iou'] for m in e.values()):6.4f} | "
              + " ".join(f"{100 * e[str(p)]['mean']:7.2f}%" for p in PHASES)
              + f" {100 * e[str(PHASES[-1])]['p95']:7.2f}% {100 * e[str(PHASES[-1])]['partial_mean']:7.1f}% "
                f"{100 * e[str(PHASES[-1])]['flux']:+8.2f}%")
    print("fps: wall clock on this shared machine; CPU ms: all threads of the process per frame. 'same Sun': the "
          "CA pose at 60 deg phase repeated; 'fly-by': the 20 frames around CA (the shadow map follows the turning body). "
          "Errors: per-pixel relative over lit fully covered pixels; 'partial': silhouette pixels, apart.")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "size": SIZE, "faces": int(len(faces)), "phases_deg": list(PHASES), "load_average": [min(load), max(load)],
        "cpu_count": os.cpu_count(), "references": {**ref_facts, "noise_rel_mean": noise}, "lod_build": lod_build,
        "rows": rows}, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
