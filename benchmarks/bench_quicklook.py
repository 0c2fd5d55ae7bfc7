"""Quick-look speed (frames per second) at 512^2 and 1024^2 for 50k, 200k and 1M triangles on this
machine's GL (llvmpipe here), with supersampling 1 and 2, against Cycles (16 spp) on the same frame for
the 200k mesh, plus the agreement with Cycles per phase angle. Prints a table and writes JSON.

Usage: ``python benchmarks/bench_quicklook.py [--out build/bench/quicklook.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from pipeline.render.quicklook import QuickLookFrame, QuickLookRenderer  # noqa: E402
from pipeline.scene.shapes import procedural_shape  # noqa: E402
from render_helpers import camera_looking_along_y, run_job, sun_at_phase  # noqa: E402
from test_quicklook import agreement  # noqa: E402

LEVELS = {"50k": 6, "200k": 7, "1M": 8}  # icosphere faces: 81 920, 327 680, 1 310 720


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "quicklook.json"))
    args = parser.parse_args()
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="sispo-ql-"))
    for label, level in LEVELS.items():
        shape = procedural_shape(1000.0, (0.9, 0.8), seed=3, subdivisions=level, craters=80)
        renderer = QuickLookRenderer(shape.vertices, shape.faces)
        for size in (512, 1024):
            focal = 1e4  # the focal length of tests/render_helpers (10 um pixels, 100 mm)
            pos, R = camera_looking_along_y(1000.0 * focal / (size / 2))  # the 1 km body spans half the width
            frame = QuickLookFrame(np.array(pos), np.array(R), np.array(sun_at_phase(40)))
            for ss in (1, 2):
                renderer.render(frame, size, size, focal, size / 2, size / 2, supersample=ss)  # warm-up
                n, start = 0, time.perf_counter()
                while time.perf_counter() - start < 2.0:
                    renderer.render(frame, size, size, focal, size / 2, size / 2, supersample=ss)
                    n += 1
                fps = n / (time.perf_counter() - start)
                row = {"triangles": int(renderer.triangles), "mesh": label, "size": size, "supersample": ss, "fps": fps}
                if label == "200k" and ss == 2:
                    phases = (0, 45, 90)
                    job = [{"cam_pos_m": frame.cam_pos_m.tolist(), "R_body_from_cam": R, "sun_dir": sun_at_phase(a)}
                           for a in phases]
                    t = time.perf_counter()
                    cycles = run_job(tmp / f"c{size}", shape.vertices, shape.faces, job, size=size, samples=16)
                    row["cycles_16spp_s"] = (time.perf_counter() - t) / len(phases)  # incl. worker start, BVH
                    row["agreement_vs_cycles"] = {}
                    for a, cyc in zip(phases, cycles):
                        f_a = QuickLookFrame(frame.cam_pos_m, frame.R_body_from_cam, np.array(sun_at_phase(a)))
                        rad, al = renderer.render(f_a, size, size, focal, size / 2, size / 2, supersample=ss)
                        row["agreement_vs_cycles"][f"phase {a} deg"] = agreement(rad, al, cyc)
                rows.append(row)
        renderer.release()
    # level of detail: the 1M mesh decimated for a preview, at 1024^2
    shape = procedural_shape(1000.0, (0.9, 0.8), seed=3, subdivisions=8, craters=80)
    for target in (100_000, 50_000):
        renderer = QuickLookRenderer(shape.vertices, shape.faces, max_triangles=target)
        pos, R = camera_looking_along_y(1000.0 * 1e4 / 512)
        frame = QuickLookFrame(np.array(pos), np.array(R), np.array(sun_at_phase(40)))
        renderer.render(frame, 1024, 1024, 1e4, 512, 512, supersample=1)
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < 2.0:
            renderer.render(frame, 1024, 1024, 1e4, 512, 512, supersample=1)
            n += 1
        rows.append({"triangles": int(renderer.triangles), "mesh": f"1M->LOD", "size": 1024, "supersample": 1,
                     "fps": n / (time.perf_counter() - start), "note": renderer.lod_note})
        renderer.release()
    print(f"{'mesh':<8} {'triangles':>10} {'size':>6} {'ss':>3} {'fps':>8} {'Cycles 16 spp [s]':>18}")
    for r in rows:
        cyc = f"{r['cycles_16spp_s']:.1f}" if "cycles_16spp_s" in r else ""
        print(f"{r['mesh']:<8} {r['triangles']:>10} {r['size']:>6} {r['supersample']:>3} {r['fps']:8.1f} {cyc:>18}")
    for r in rows:
        for phase, m in r.get("agreement_vs_cycles", {}).items():
            print(f"agreement {r['size']}^2, 200k, {phase}: IoU {m['iou']:.4f}, mean {100 * m['mean']:.2f} %, "
                  f"p95 {100 * m['p95']:.2f} %, flux {100 * m['flux']:+.2f} %")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows}, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
