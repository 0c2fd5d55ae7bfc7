"""Cost per frame of a binary system against the same frame with the primary alone (Cycles and quick-look).

Scene: ``resources/examples/hera_didymos_dimorphos.sispo`` (Didymos and Dimorphos, 320 x 320 px, 1 bounce),
its closest-approach frame. The same project without the
``[[bodies]]`` secondary gives the primary-alone frame. Each configuration runs the scene and render stages
in an empty cache; per-frame render seconds are the worker's own (``seconds`` of the render item: the
frame, not Blender's start-up), and the whole run's wall and CPU seconds (this process and its children)
are listed beside them. The render window grows from the primary's box to the system's box, which is most
of the cost difference in Cycles; the quick-look draws both meshes and a system-wide shadow map.

Writes the binary frame as ``docs/figures/binary_frame.png`` (asinh stretch) and a JSON table.

Each configuration renders three frames 0.1 s apart (the same view) and keeps the median frame time; Cycles
at the example's 8 spp (per-frame overhead dominates at this size) and at 128 spp (pixel work dominates).

Usage: ``python benchmarks/bench_binary.py [--out build/bench/binary.json] [--samples 8 128]``
(run under ``flock /work/wt/heavy.lock`` on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

EXAMPLE = ROOT / "resources" / "examples" / "hera_didymos_dimorphos.sispo"
FRAMES = 3


def variant(text: str, engine: str, binary: bool, samples: int) -> str:
    # three frames 0.1 s apart around closest approach: the same view thrice (the median frame time is kept)
    text = re.sub(r"frames = \d+", f"frames = {FRAMES}", text, count=1)
    text = text.replace('duration = "240 s"', 'duration = "0.2 s"')
    text = text.replace("samples = 8", f"samples = {samples}")
    text = text.replace('engine = "cycles"', f'engine = "{engine}"')
    if not binary:  # the primary alone: drop the secondary's [[bodies]] table and its orbit
        start = text.index('[[bodies]]\nrole = "secondary"')
        end = text.index("[orbit]")
        text = text[:start] + text[end:]
        text = text.replace('target = "barycentre"', 'target = "primary"')
    return text


def cpu_s() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run(engine: str, binary: bool, folder: Path, samples: int) -> dict:
    from pipeline.batch import run_batch
    from pipeline.cache import Cache
    from pipeline.render.images import body_index_frame, full_frame
    from pipeline.project import load_project

    folder.mkdir(parents=True)
    path = folder / "p.sispo"
    path.write_text(variant(EXAMPLE.read_text(), engine, binary, samples))
    wall, cpu = time.perf_counter(), cpu_s()
    outcome = run_batch(path, stages=["scene", "render"], cache_dir=folder / "cache", out_dir=folder / "out")
    wall, cpu = time.perf_counter() - wall, cpu_s() - cpu
    assert outcome.status == "ok", outcome.runs[0].error
    stages = {s["name"]: s for s in json.loads((folder / "out" / "manifest.json").read_text())["stages"]}
    entry = Cache(folder / "cache").get(stages["render"]["key"])
    import numpy as np

    item = entry.item("f0001")
    inst = load_project(path).model.instrument
    radiance, alpha = full_frame(item.file("frame.exr"), item.result, inst.width, inst.height)
    seconds = [float(entry.item(f"f{k:04d}").result["seconds"]) for k in range(FRAMES)]
    row = {"engine": engine, "samples": samples if engine == "cycles" else None,
           "bodies": "Didymos + Dimorphos" if binary else "Didymos alone",
           "frame_s": float(np.median(seconds)), "frame_s_all": seconds, "crop": item.result.get("crop"),
           "body_px": int((alpha > 0.5).sum()), "flux": float(radiance.sum()),
           "run_wall_s": wall, "run_cpu_s": cpu}
    if binary:
        index = body_index_frame(item.file("frame.exr"), item.result, inst.width, inst.height)
        row["secondary_px"] = int((index >= 2).sum())
        row["secondary_flux_share"] = float(radiance[index >= 2].sum() / max(radiance.sum(), 1e-30))
        row["image"] = radiance
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "binary.json"))
    parser.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "binary_frame.png"))
    parser.add_argument("--samples", type=int, nargs="+", default=[8, 128], help="Cycles samples per pixel")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for engine, spp in [("cycles", n) for n in args.samples] + [("quicklook", 1)]:
            for binary in (False, True):
                rows.append(run(engine, binary, Path(tmp) / f"{engine}-{spp}-{binary}", spp))
    image = next(r.pop("image") for r in rows if r["engine"] == "cycles" and "image" in r)
    for r in rows:
        r.pop("image", None)
    import numpy as np
    from PIL import Image

    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    scale = float(np.percentile(image[image > 0], 99.5)) if np.any(image > 0) else 1.0
    grey = (255 * np.clip(image / scale, 0, 1) ** (1 / 2.2)).astype(np.uint8)  # gamma 2.2, as the report strips
    Image.fromarray(grey).resize((2 * grey.shape[1], 2 * grey.shape[0]), Image.NEAREST).save(args.figure)
    print(f"{'engine':<10} {'spp':>4} {'bodies':<22} {'frame [s]':>9} {'window':>10} {'body px':>8} "
          f"{'run wall/CPU [s]':>17}")
    for r in rows:
        window = "x".join(str(v) for v in ((r["crop"][2] - r["crop"][0], r["crop"][3] - r["crop"][1])
                                            if r["crop"] else ("full",)))
        print(f"{r['engine']:<10} {r['samples'] or '-':>4} {r['bodies']:<22} {r['frame_s']:>9.3f} {window:>10} "
              f"{r['body_px']:>8} {r['run_wall_s']:>8.1f}/{r['run_cpu_s']:<8.1f}")
    for engine, spp in sorted({(r["engine"], r["samples"]) for r in rows}, key=str):
        alone, both = (next(r for r in rows if r["engine"] == engine and r["samples"] == spp
                            and ("secondary_px" in r) == b) for b in (False, True))
        print(f"{engine} {spp or ''}: binary / primary alone per frame = {both['frame_s'] / alone['frame_s']:.2f}; "
              f"Dimorphos {both['secondary_px']} px, {100 * both['secondary_flux_share']:.1f} % of the flux")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"rows": rows, "load_average": os.getloadavg()}, indent=1))
    print(f"figure: {args.figure}\njson: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
