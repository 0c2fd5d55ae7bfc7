"""Render benchmark: time per frame against error, written as a table, JSON and a PNG plot.

For the Didymos example at 50 km (closest-approach frame), at 640x512 (instrument scaled to keep the
field of view) and, with ``--full``, at the full 2464x2054: render with Cycles for several sample
counts (including the physics-chosen ``auto``), bounces, crop on/off, and compare with a reference of
``--ref-spp`` (default 256) samples. The method cannot flatter:

* the reference has an **independent seed** (``render.seed`` differs): with the same seed an N-spp image
  is the first N samples of the reference and the error is understated;
* the error is **per pixel**, relative to that pixel's reference radiance, over fully covered lit body
  pixels (reference alpha >= 0.999); **partial silhouette pixels** (0.001 < alpha < 0.999, where the
  coverage itself is sampled) are reported apart;
* the reference's own noise is in the measured error; ``noise`` removes it assuming 1/sqrt(N) noise
  (err^2 = s^2 (1/N + 1/N_ref)); the raw figure is given too (biases, e.g. from fewer bounces, are not
  noise and stay in both);
* **CPU seconds** (the render stage's process and its Blender workers) beside wall seconds;
* the **render-noise/shot-noise ratio**: each pixel's noise against the shot noise of its expected
  electrons at the project's exposure (RMS over the body) — what ``render.noise_fraction`` targets.

Chunking is measured as the wall and CPU time of 8 frames rendered by one worker vs 8 one-frame workers.

Usage: ``python benchmarks/bench_render.py [--full] [--ref-spp 256] [--out build/bench/render.json]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.project import load_project  # noqa: E402
from pipeline.stages.render import rendered_frame  # noqa: E402

EXAMPLE = ROOT / "resources" / "examples" / "didymos_flyby.sispo"


def _project(tmp: Path, width: int, height: int, **changes) -> Path:
    base = load_project(EXAMPLE)
    scale = base.model.instrument.width / width
    pitch = base.model.instrument.pixel_pitch * scale
    changes = {"sampling.frames": 1, "instrument.width": width, "instrument.height": height,
               "instrument.pixel_pitch": f"{pitch * 1e6!r} um", "stars.enabled": False, **changes}
    folder = tmp / f"p{len(list(tmp.glob('p*')))}"
    folder.mkdir()
    path = folder / "p.sispo"
    base.with_changes(changes).save(path)
    return path


REF_SEED = 7_000_003  # the reference's render.seed: independent of the compared images' (seed 0)


def _render(path: Path, cache: Path) -> dict:
    """Render a project; returns the middle frame (radiance, alpha in the full frame), s/frame (worker),
    stage wall and CPU s, spp, and the expected electrons per unit radiance of that frame."""
    import math

    from pipeline.render.photometry import pixel_reference_flux
    from pipeline.stages.scene import frame_arrays

    out = path.parent / "out"
    outcome = run_batch(path, cache_dir=cache, out_dir=out, stages=["render"])
    if outcome.status != "ok":
        raise RuntimeError(outcome.runs[0].error)
    records = {r.name: r for r in outcome.runs[0].records}
    record = records["render"]
    m = load_project(path).model
    names = record.entry.item_names()
    k = len(names) // 2
    radiance, alpha = rendered_frame(record.entry.item(names[k]), m.instrument)
    summary = json.loads((out / "summary.json").read_text())["stages"]["render"]
    d_sun = float(np.linalg.norm(frame_arrays(records["scene"].entry)["body_r_m"][k]))
    e_per_radiance = (math.pi * pixel_reference_flux(d_sun, m.instrument) * m.instrument.quantum_efficiency
                      * m.sampling.exposure)  # compose's chain at the project's (fixed) exposure
    return {"image": np.dstack([radiance, alpha]), "s_frame": summary["seconds_per_frame_mean"],
            "stage_s": record.seconds, "cpu_s": record.cpu_s, "spp": summary["samples"],
            "e_per_radiance": e_per_radiance}


def errors(image: np.ndarray, ref: np.ndarray, spp: int, ref_spp: int, e_per_radiance: float) -> dict:
    """Per-pixel relative errors of ``image`` against an independent reference (see the module notes)."""
    h, w = min(image.shape[0], ref.shape[0]), min(image.shape[1], ref.shape[1])
    a, r = image[:h, :w], ref[:h, :w]
    lit = r[..., 0] > 1e-3 * max(float(r[..., 0].max()), 1e-30)
    full = lit & (r[..., 1] >= 0.999)
    partial = lit & (r[..., 1] > 0.001) & (r[..., 1] < 0.999)
    rel = (a[..., 0] - r[..., 0]) / np.where(lit, r[..., 0], 1.0)
    raw = float(np.sqrt(np.mean(rel[full] ** 2))) if full.any() else float("nan")
    noise = raw * np.sqrt((1.0 / spp) / (1.0 / spp + 1.0 / ref_spp))  # the reference's own noise removed
    shot = 1.0 / np.sqrt(np.maximum(r[..., 0] * e_per_radiance, 1e-30))  # relative shot noise per pixel
    ratio = float(np.sqrt(np.mean((rel[full] / shot[full]) ** 2))) * noise / raw if full.any() and raw > 0 else float("nan")
    return {"rms_rel_raw": raw, "rms_rel_noise": noise, "reference_limited": 4 * spp > ref_spp,
            "p95_rel_raw": float(np.quantile(np.abs(rel[full]), 0.95)) if full.any() else float("nan"),
            "rms_rel_partial": float(np.sqrt(np.mean(rel[partial] ** 2))) if partial.any() else float("nan"),
            "pixels_full": int(full.sum()), "pixels_partial": int(partial.sum()),
            "render_to_shot": ratio, "shot_rel_median": float(np.median(shot[full])) if full.any() else float("nan")}


def bench_size(tmp: Path, width: int, height: int, ref_spp: int, quick: bool = False) -> list[dict]:
    """All configurations at one image size (``quick``: 1, 4 and auto spp only, no chunking rows)."""
    cache = tmp / f"cache-{width}"
    ref = _render(_project(tmp, width, height, **{"render.samples": ref_spp, "render.seed": REF_SEED}), cache)
    size = f"{width}x{height}"
    rows = [{"size": size, "config": f"reference {ref_spp} spp (seed {REF_SEED})", "spp": ref_spp,
             "seconds_per_frame": ref["s_frame"], "stage_wall_s": ref["stage_s"], "stage_cpu_s": ref["cpu_s"]}]
    configs = [({"render.samples": n}, f"{n} spp") for n in ((1, 4) if quick else (1, 4, 16, 64))]
    configs.append(({"render.samples": "auto"}, "auto (physics)"))
    if not quick:
        configs += [({"render.samples": 16, "render.max_bounces": b}, f"16 spp, {b} bounces") for b in (0, 4)]
        configs.append(({"render.samples": 16, "render.crop_margin": 4096}, "16 spp, no crop"))
    for changes, label in configs:
        run = _render(_project(tmp, width, height, **changes), cache)
        rows.append({"size": size, "config": label, "spp": run["spp"], "seconds_per_frame": run["s_frame"],
                     "stage_wall_s": run["stage_s"], "stage_cpu_s": run["cpu_s"],
                     **errors(run["image"], ref["image"], run["spp"], ref_spp, run["e_per_radiance"])})
    for chunk in (() if quick else (1, 8)):  # own caches: chunking does not change results (cache hits)
        path = _project(tmp, width, height, **{"render.samples": 4, "sampling.frames": 8, "render.chunk_size": chunk})
        run = _render(path, tmp / f"cache-{width}-chunk{chunk}")
        rows.append({"size": size, "config": f"8 frames, chunk {chunk}", "spp": 4,
                     "seconds_per_frame": run["stage_s"] / 8, "stage_wall_s": run["stage_s"], "stage_cpu_s": run["cpu_s"]})
    return rows


def bench_chunks(tmp: Path, width: int, height: int, frames: int = 8) -> dict:
    """The fixed cost per worker (start-up, mesh, BVH): ``frames`` frames at 1 spp by one-frame workers
    and by one worker, CPU seconds of the render stage; (CPU_1 - CPU_all) / (frames - 1) per worker."""
    out = {}
    for chunk in (1, frames):
        path = _project(tmp, width, height, **{"render.samples": 1, "sampling.frames": frames,
                                               "render.chunk_size": chunk, "render.noise_check": False})
        run = _render(path, tmp / f"cache-chunks-{chunk}")
        out[chunk] = {"stage_wall_s": run["stage_s"], "stage_cpu_s": run["cpu_s"], "s_frame": run["s_frame"]}
    fixed = (out[1]["stage_cpu_s"] - out[frames]["stage_cpu_s"]) / (frames - 1)
    return {"size": f"{width}x{height}", "frames": frames, "one_frame_workers": out[1], "one_worker": out[frames],
            "fixed_cpu_s_per_worker": fixed}


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for size in sorted({r["size"] for r in rows}):
        pts = [r for r in rows if r["size"] == size and r.get("rms_rel_noise")]
        ax.loglog([r["seconds_per_frame"] for r in pts], [100 * r["rms_rel_noise"] for r in pts], "o", label=size)
        for r in pts:
            ax.annotate(r["config"], (r["seconds_per_frame"], 100 * r["rms_rel_noise"]), fontsize=6)
    ax.axhline(1.0, color="gray", lw=0.8, ls="--")
    ax.set_xlabel("render time per frame [s]")
    ax.set_ylabel("per-pixel render noise, RMS over the body [%]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", action="store_true", help="also benchmark 2464x2054 (slow on a 2-core CPU)")
    parser.add_argument("--only-full", action="store_true", help="benchmark 2464x2054 only")
    parser.add_argument("--ref-spp", type=int, default=256)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "render.json"))
    parser.add_argument("--quick", action="store_true", help="1, 4 and auto spp only (a check of the script)")
    parser.add_argument("--size", default="640x512", help="the small size (WxH, same field of view)")
    parser.add_argument("--chunks", action="store_true",
                        help="only the fixed cost per worker: 8 frames at 1 spp, one-frame workers vs one worker "
                             "(at --size; the truth mesh is the one of that pixel scale)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    tmp = Path(tempfile.mkdtemp(prefix="sispo-bench-"))
    if args.chunks:
        try:
            res = bench_chunks(tmp, width, height)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        for chunk, key in ((1, "one_frame_workers"), (res["frames"], "one_worker")):
            r = res[key]
            print(f"{res['size']} {res['frames']} frames, chunk {chunk}: stage {r['stage_wall_s']:.1f} s wall, "
                  f"{r['stage_cpu_s']:.1f} s CPU ({r['s_frame']:.2f} s/frame rendering)")
        print(f"fixed cost per worker: {res['fixed_cpu_s_per_worker']:.1f} CPU-s")
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=1))
        return 0
    try:
        rows = [] if args.only_full else bench_size(tmp, width, height, args.ref_spp, args.quick)
        if args.full or args.only_full:
            rows += bench_size(tmp, 2464, 2054, args.ref_spp, args.quick)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def pct(r, key):
        v = r.get(key)
        return "" if v is None or v != v else f"{100 * v:.2f} %"

    def num(r, key, fmt):
        v = r.get(key)
        return "" if v is None or v != v else format(v, fmt)

    head = ["size", "config", "spp", "s/frame", "stage wall s", "stage CPU s", "noise (RMS)", "raw vs ref",
            "p95 raw", "partial px", "render/shot"]
    table_rows = [[r["size"], r["config"], r["spp"], f"{r['seconds_per_frame']:.2f}", f"{r['stage_wall_s']:.1f}",
                   f"{r['stage_cpu_s']:.1f}", pct(r, "rms_rel_noise") + (" *" if r.get("reference_limited") else ""),
                   pct(r, "rms_rel_raw"), pct(r, "p95_rel_raw"),
                   pct(r, "rms_rel_partial"), num(r, "render_to_shot", ".2f")] for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *table_rows)]
    for line in [head] + table_rows:
        print("  ".join(str(x).rjust(w) if i > 1 else str(x).ljust(w) for i, (x, w) in enumerate(zip(line, widths))))
    print("noise: per-pixel relative error over fully covered lit pixels against an independent-seed reference, "
          "its noise removed; partial px: silhouette pixels apart; render/shot: against the shot noise at the "
          "project's exposure; CPU: the render stage's process and its workers; *: fewer than 4x the samples in the "
          "reference, the figure is mostly the reference's noise (raise --ref-spp)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "ref_seed": REF_SEED, "method": "independent seed, per pixel"}, indent=1))
    plot(rows, out.with_suffix(".png"))
    from pipeline import report as rep

    table = rep.table(head, table_rows, tuple(range(2, len(head))))
    html = rep.page("Render benchmark: speed against error", [
        ("Didymos example at 50 km, closest-approach frame", table + rep.img_tag(out.with_suffix(".png").read_bytes()))])
    out.with_suffix(".html").write_text(html)
    print(f"wrote {out}, {out.with_suffix('.png')} and {out.with_suffix('.html')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
