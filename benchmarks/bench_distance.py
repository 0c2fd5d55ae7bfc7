"""Exact point-to-mesh distances: the Numba BVH against the NumPy k-d tree path, side by side in one run.

Mesh: an icosphere of radius 390 m (Didymos-sized) with ``--subdivisions`` levels (8: 1 310 720 faces,
the size of the Didymos truth mesh), its vertices moved radially by smooth bumps and 0.5 % noise so faces
are uneven as on a real shape model. Queries, as the evaluate stage makes them:

* ``surface``: ``--points`` area-uniform samples on a second, coarser noisy sphere (a reconstruction
  within a few metres of the truth: accuracy and completeness queries);
* ``icp``: 5 000 of them moved 20 m off (one ICP step against the truth);
* ``far``: 2 000 points 0.2-2 R off the surface (a grossly wrong model).

Both methods are exact; the script checks that their distances agree to 1e-9 m and, on a random subset,
that they equal testing every face. Wall and CPU seconds (all threads of the process) are given for the
build and for each query set. The first BVH call includes Numba's compile (or its on-disk cache load):
reported apart as ``compile_s``.

Usage: ``python benchmarks/bench_distance.py [--subdivisions 8] [--points 200000] [--skip-kdtree]
[--out build/bench/distance.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.evaluate.distance import MeshDistance, brute_force_distance  # noqa: E402

RADIUS = 390.0


def bumpy_sphere(subdivisions: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere with smooth radial bumps (+-5 %) and 0.5 % vertex noise."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions, radius=1.0)
    v = np.asarray(s.vertices, float)
    rng = np.random.default_rng(seed)
    bumps = 0.05 * np.sin(3 * v[:, 0] + 1) * np.cos(4 * v[:, 1]) * np.sin(2 * v[:, 2] + 0.5)
    r = RADIUS * (1 + bumps + 0.005 * rng.standard_normal(len(v)))
    return v * r[:, None], np.asarray(s.faces, np.int64)


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subdivisions", type=int, default=8)
    parser.add_argument("--points", type=int, default=200_000)
    parser.add_argument("--skip-kdtree", action="store_true", help="time the BVH only (no side-by-side ratio)")
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "distance.json"))
    args = parser.parse_args()

    from pipeline.evaluate.metrics import sample_surface

    V, F = bumpy_sphere(args.subdivisions, 1)
    rv, rf = bumpy_sphere(max(1, args.subdivisions - 2), 2)
    surface, _ = sample_surface(rv, rf, args.points, 3)
    rng = np.random.default_rng(4)
    icp = surface[:5000] + 20.0 * rng.standard_normal((5000, 3)) / np.sqrt(3)
    u = rng.standard_normal((2000, 3))
    far = u / np.linalg.norm(u, axis=1, keepdims=True) * RADIUS * rng.uniform(1.2, 3.0, (2000, 1))
    sets = {"surface": surface, "icp": icp, "far": far}

    # compile (or load the cached machine code) on a tiny mesh so it is not charged to the build or a query
    _, compile_s, compile_cpu = timed(lambda: MeshDistance(V[:3], np.array([[0, 1, 2]])).query(surface[:10]))
    methods = ["bvh"] + ([] if args.skip_kdtree else ["kdtree"])
    rows, results = [], {}
    for method in methods:
        md, bw, bc = timed(lambda: MeshDistance(V, F, method=method))
        rows.append((method, "build", len(F), bw, bc))
        results[method] = {"build": {"wall_s": bw, "cpu_s": bc}}
        for name, pts in sets.items():
            (d, q, f), w, c = timed(lambda: md.query(pts))
            rows.append((method, name, len(pts), w, c))
            results[method][name] = {"wall_s": w, "cpu_s": c, "points": len(pts), "d": d}

    check = {}
    sub = np.random.default_rng(5).choice(len(surface), 40, replace=False)
    exact = brute_force_distance(surface[sub], V, F)
    check["bvh_vs_brute_force_max_abs_m"] = float(np.abs(results["bvh"]["surface"]["d"][sub] - exact).max())
    if "kdtree" in results:
        check["bvh_vs_kdtree_max_abs_m"] = max(float(np.abs(results["bvh"][s]["d"] - results["kdtree"][s]["d"]).max())
                                               for s in sets)
    for m in results.values():
        for s in sets:
            m[s].pop("d")

    print(f"{len(F)} faces, compile/cache load {compile_s:.2f} s wall ({compile_cpu:.2f} s CPU), "
          f"{os.cpu_count()} CPUs")
    print(f"{'method':8} {'step':8} {'n':>9} {'wall s':>8} {'CPU s':>8} {'us/pt':>8}")
    for method, step, n, w, c in rows:
        print(f"{method:8} {step:8} {n:9d} {w:8.2f} {c:8.2f} {1e6 * w / n:8.2f}")
    if "kdtree" in results:
        for s in ["build", *sets]:
            print(f"speed-up {s}: {results['kdtree'][s]['wall_s'] / results['bvh'][s]['wall_s']:.1f}x wall, "
                  f"{results['kdtree'][s]['cpu_s'] / max(results['bvh'][s]['cpu_s'], 1e-9):.1f}x CPU")
    for k, v in check.items():
        print(f"{k}: {v:.2e}")
    if max(check.values()) > 1e-9:
        print("distances disagree: the BVH is not exact", file=sys.stderr)
        return 3
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"faces": int(len(F)), "compile_s": compile_s, "compile_cpu_s": compile_cpu,
                               "cpus": os.cpu_count(), "machine": platform.machine(), "methods": results,
                               "check": check}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
