"""Camera optics (``[optics]``): each effect alone on the same rendered frames, its cost per frame against
the same frames without it, and a figure of what it does.

The project (default: the optics example) is cut to a few frames (``--times``, seconds from closest
approach) and rendered once; the compose stage then runs once per variant on those same renders:
``none`` (optics off), each effect alone with the project's own settings (``distortion``, ``vignetting``,
``field_psf``, ``glare``) and ``all``, all at one fixed exposure. Each compose run is repeated
(``--force``) and the best is kept: the compose stage's wall and CPU seconds per frame from the run's
manifest (``--jobs 1``), and the optics step alone (its own timer inside the compose stage, thread CPU). The figure (``--figure``) shows each frame's
noise-free expected electrons per variant on the same asinh stretch, and the change against ``none``.

Usage: ``python benchmarks/bench_optics.py [--times -17 0] [--repeat 3] [--out build/bench/optics.json]
[--figure docs/figures/optics_effects.png]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.project import load_project  # noqa: E402
from pipeline.render.images import read_exr_layer  # noqa: E402

OFF = {"k1": 0.0, "k2": 0.0, "k3": 0.0, "p1": 0.0, "p2": 0.0, "vignetting": "none", "psf_centre_sigma": "0 px",
       "psf_edge_sigma": "0 px", "glare": False}


def variants(optics) -> dict[str, dict]:
    """Optics changes per variant: each effect alone with the project's settings, all, none."""
    own = {"distortion": {k: getattr(optics, k) for k in ("k1", "k2", "k3", "p1", "p2")},
           "vignetting": {"vignetting": optics.vignetting},
           "field_psf": {"psf_centre_sigma": f"{optics.psf_centre_sigma} px",
                         "psf_edge_sigma": f"{optics.psf_edge_sigma} px"},
           "glare": {"glare": optics.glare}}
    out = {"none": {"optics.enabled": False}}
    for name, change in own.items():
        out[name] = {"optics.enabled": True, **{f"optics.{k}": v for k, v in {**OFF, **change}.items()}}
    out["all"] = {"optics.enabled": True}
    return out


def timed_compose(path: Path, cache: Path, out: Path, repeat: int) -> tuple[float, float]:
    """Best wall and CPU seconds of the compose stage itself (the manifest's, renders cached) over
    ``repeat`` forced runs."""
    best = (float("inf"), float("inf"))
    for _ in range(repeat):
        outcome = run_batch(path, cache_dir=cache, out_dir=out, stages=["compose"], force=True, jobs=1)
        if outcome.status != "ok":
            raise SystemExit(f"compose failed: {outcome.runs[0].error}")
        stages = json.loads((out / "manifest.json").read_text())["stages"]
        s = next(s for s in stages if s["name"] == "compose")
        best = (min(best[0], float(s["seconds"])), min(best[1], float(s["cpu_s"])))
    return best


def figure(frames: dict, names: list[str], times: list[float], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = len(names)
    fig, axes = plt.subplots(2 * len(times), cols, figsize=(2.3 * cols, 2.0 * 2 * len(times)), squeeze=False)
    for row, t in enumerate(times):
        base = frames["none"][row]
        peak = max(float(frames[n][row].max()) for n in names)
        for col, name in enumerate(names):
            img = frames[name][row]
            ax = axes[2 * row, col]
            # one asinh stretch for every variant of a frame (its brightest variant's peak)
            ax.imshow(np.arcsinh(np.maximum(img, 0) / (0.02 * peak)) / np.arcsinh(50.0), cmap="gray", vmin=0, vmax=1)
            ax.set_title(f"{name}, t = {t:+g} s", fontsize=8)
            diff = img - base
            lim = max(float(np.abs(diff).max()), 1e-12)
            ax = axes[2 * row + 1, col]
            ax.imshow(diff, cmap="RdBu_r", vmin=-lim, vmax=lim)
            ax.set_title(f"- none (+/-{lim:.3g} e-)", fontsize=8)
        for ax in axes[2 * row:2 * row + 2].ravel():
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", default=str(ROOT / "resources" / "examples" / "optics_flyby.sispo"))
    parser.add_argument("--times", type=float, nargs="+", default=[-17.0, 0.0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--exposure", default="0.3 ms", help="fixed exposure of every variant (auto exposure "
                        "would rescale each variant to its own peak and hide what the effect does to the flux)")
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "optics.json"))
    parser.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "optics_effects.png"))
    parser.add_argument("--work", default=None, help="folder for the projects and cache (default: a temporary one)")
    args = parser.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="bench_optics_"))
    work.mkdir(parents=True, exist_ok=True)
    project = load_project(args.project)
    if not project.model.optics.enabled:
        print(f"{args.project}: [optics] is off; nothing to measure", file=sys.stderr)
        return 2
    base = project.with_changes({"sampling.mode": "list", "sampling.frames": len(args.times),
                                 "sampling.times": [f"{t} s" for t in args.times], "render.noise_check": False,
                                 "sensor.exposure_mode": "fixed", "sampling.exposure": args.exposure})
    rows, frames = [], {}
    for name, change in variants(project.model.optics).items():
        folder = work / name
        folder.mkdir(exist_ok=True)
        path = folder / "p.sispo"
        base.with_changes(change).save(path)
        outcome = run_batch(path, cache_dir=work / "cache", out_dir=folder / "out", stages=["compose"], jobs=1)
        if outcome.status != "ok":
            print(f"{name}: {outcome.runs[0].error}", file=sys.stderr)
            return 3
        wall, cpu = timed_compose(path, work / "cache", folder / "out", args.repeat)
        summary = json.loads((folder / "out" / "summary.json").read_text())["stages"]["compose"]
        step = summary.get("optics") or {}
        frames[name] = [read_exr_layer(folder / "out" / "stages" / "compose" / "items" / f"f{k:04d}" / "expected_e.exr",
                                       "Y").astype(np.float64) for k in range(len(args.times))]
        n = len(args.times)
        rows.append({"variant": name, "compose_wall_s_per_frame": wall / n, "compose_cpu_s_per_frame": cpu / n,
                     "optics_step_wall_s": step.get("wall_s_mean", 0.0), "optics_step_cpu_s": step.get("cpu_s_mean", 0.0),
                     "glare_pst_max": step.get("glare_pst_max", 0.0), "unrendered_px_max": step.get("unrendered_px_max", 0),
                     "saturated_frames": summary["saturated_frames"],
                     "sum_expected_e": [float(f.sum()) for f in frames[name]]})
    none = rows[0]
    inst = project.model.instrument
    print(f"{args.project}: {inst.width}x{inst.height} px, frames at t = {args.times} s; best of {args.repeat} "
          "compose runs (renders cached), --jobs 1")
    print(f"{'variant':12} {'compose wall s/frame':>21} {'CPU s/frame':>12} {'vs none (CPU)':>14} "
          f"{'optics step ms (wall/CPU)':>26} {'sum e- vs none':>15}")
    for r in rows:
        r["cpu_vs_none_s"] = r["compose_cpu_s_per_frame"] - none["compose_cpu_s_per_frame"]
        ratio = sum(r["sum_expected_e"]) / max(sum(none["sum_expected_e"]), 1e-300)
        r["sum_vs_none"] = ratio
        print(f"{r['variant']:12} {r['compose_wall_s_per_frame']:21.3f} {r['compose_cpu_s_per_frame']:12.3f} "
              f"{r['cpu_vs_none_s']:+14.3f} {1e3 * r['optics_step_wall_s']:12.1f} / {1e3 * r['optics_step_cpu_s']:<11.1f}"
              f" {ratio:15.4f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"project": args.project, "times_s": args.times, "repeat": args.repeat,
                               "size": [inst.width, inst.height], "rows": rows}, indent=1))
    print(f"wrote {out}")
    if args.figure:
        figure(frames, [r["variant"] for r in rows], args.times, Path(args.figure))
        print(f"wrote {args.figure}")
    if not args.work:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
