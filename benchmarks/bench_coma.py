"""Cost per frame of the dust coma (pipeline/render/coma.py), split by step, at two frame sizes.

Steps, each timed alone (best of ``--repeat``, wall and CPU seconds of this process; numba compiled
before timing):

* ``depth``: the truth mesh ray-cast at the pixel centres (numba z-buffer) inside the render window;
* ``analytic coma``: the exact line-of-sight coma with the nucleus cut, shadow and optical depth (no jets);
* ``jets exact``: the same with one jet integrated in closed form (``jet_method = "exact"``, the default);
* ``jets march N``: the same with the jet ray-marched at N samples per pixel (``jet_method = "march"``).

The scene: a 1 km-radius icosphere (level 6, 81 920 faces) 60 km from a camera whose pixel subtends
8.3 m at the nucleus (the example's 50 mm / 13.8 um), Sun at 60 deg phase.

Usage: ``python benchmarks/bench_coma.py [--sizes 320x256,1024x1024] [--repeat 3]
[--out build/bench/coma.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.project.schema import Coma  # noqa: E402
from pipeline.render.coma import coma_frame, nucleus_depth  # noqa: E402


def best(fn, repeat: int) -> tuple[float, float]:
    """Best wall and CPU seconds of ``fn()`` over ``repeat`` calls."""
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return min(walls), min(cpus)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="320x256,1024x1024")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "build" / "bench" / "coma.json"))
    args = ap.parse_args(argv)
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=6, radius=1000.0)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    cam = np.array([0.0, 0.0, -60_000.0])
    f_px = 0.05 / 13.8e-6
    sun = np.array([np.sin(np.radians(60)), 0.0, -np.cos(np.radians(60))])
    plain = Coma(enabled=True, afrho="10 m")
    rows = []
    for size in args.sizes.split(","):
        w, h = (int(x) for x in size.split("x"))
        half = 1000.0 / 60_000.0 * f_px + 4
        window = (w / 2 - half, h / 2 - half, w / 2 + half, h / 2 + half)
        depth = nucleus_depth(V, F, cam, np.eye(3), f_px, w, h, window)  # compiles
        alpha = np.isfinite(depth).astype(float)
        steps = {"depth": lambda: nucleus_depth(V, F, cam, np.eye(3), f_px, w, h, window),
                 "analytic coma": lambda: coma_frame(plain, cam, np.eye(3), sun, 1000.0, f_px, w, h, depth, alpha)}
        one = [{"latitude": "30 deg", "longitude": "0 deg", "opening_angle": "30 deg", "strength": 0.3}]
        exact = Coma(enabled=True, afrho="10 m", jets=one)
        steps["jets exact"] = lambda: coma_frame(exact, cam, np.eye(3), sun, 1000.0, f_px, w, h, depth, alpha)
        for n in (32, 96, 256):
            jet = Coma(enabled=True, afrho="10 m", jet_samples=n, jet_method="march",
                       jets=[{"latitude": "30 deg", "longitude": "0 deg", "opening_angle": "30 deg", "strength": 0.3}])
            coma_frame(jet, cam, np.eye(3), sun, 1000.0, f_px, 16, 16)  # compiles the march
            steps[f"jets march {n}"] = (lambda j=jet: coma_frame(j, cam, np.eye(3), sun, 1000.0, f_px, w, h, depth, alpha))
        for name, fn in steps.items():
            wall, cpu = best(fn, args.repeat)
            rows.append({"size": size, "step": name, "wall_s": wall, "cpu_s": cpu})
    print(f"{'size':>10} {'step':>16} {'wall s':>8} {'CPU s':>8}")
    for r in rows:
        print(f"{r['size']:>10} {r['step']:>16} {r['wall_s']:8.3f} {r['cpu_s']:8.3f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "repeat": args.repeat}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
