"""Reconstruction benchmark: time per step and accuracy per configuration and dense method (speed against error).

The scene is the quick example's body (780 m, procedural) flown past at 20 km and 1 km/s with the
terminator in view; the instrument's pixel pitch is scaled with the width so the field of view stays the
same and the ground sample distance improves with resolution, and the exposure is automatic per frame
(peak at 80 % of the full well) so that every resolution gets a well-exposed frame. Each configuration renders (Cycles, 4 spp),
composes, compresses losslessly, reconstructs (incremental SfM + the known-poses upper bound, SGBM dense,
Poisson) and evaluates. The table shows the goals for 120 frames at 1280x1024 beside the measured values.

``--configs`` also takes ``quick`` (resources/examples/quick.sispo as shipped). ``--methods`` lists the
dense settings compared on each configuration: ``sgbm`` or ``patchmatch`` with optional ``:k<sources>``,
``:i<iterations>``, ``:l<level>`` (e.g. ``patchmatch:k2:i2:l1``); ``--mapper navigation`` adds the quick
example's navigation knowledge (10 arcsec, 1 km) and maps with it. Upstream stages are cached, so a
method's row times its reconstruct and evaluate stages; CPU seconds (all threads) are reported beside the
wall seconds.

Usage: ``python benchmarks/bench_reconstruct.py [--configs 40x640,120x640,40x1280,120x1280]
[--methods sgbm,patchmatch] [--mapper incremental|navigation]
[--out build/bench/reconstruct.json] [--cache build/bench/cache-reconstruct]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.fsutil import atomic_write_text  # noqa: E402
from pipeline.project import load_project  # noqa: E402

EXAMPLE = ROOT / "resources" / "examples" / "quick.sispo"
GOALS = {"reconstruct_s": 600.0, "sparse_median_pct_R": 0.4, "mesh_completeness_observed": 0.85, "fscore": 0.75}


NAVIGATION = {"navigation.enabled": True, "navigation.attitude_sigma": "10 arcsec",
              "navigation.position_sigma": "1 km", "reconstruction.mappers": ["navigation", "known_poses"]}


def _method(spec: str) -> dict:
    """Project changes of a dense setting such as ``patchmatch:k4:i3:l0``."""
    name, *opts = spec.split(":")
    changes = {"reconstruction.dense": name}
    keys = {"k": "reconstruction.mvs_sources", "i": "reconstruction.mvs_iterations", "l": "reconstruction.mvs_level"}
    for opt in opts:
        changes[keys[opt[0]]] = int(opt[1:])
    return changes


def _project(folder: Path, frames: int, width: int, extra: dict) -> Path:
    base = load_project(EXAMPLE)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "bench.sispo"
    if frames == 0:  # the quick example as shipped
        base.with_changes({"output.dir": "out", **extra}).save(path)
        return path
    height = width * 4 // 5
    pitch = base.model.instrument.pixel_pitch * base.model.instrument.width / width
    changes = {"sampling.frames": frames, "sampling.duration": "40 s",
               "instrument.width": width, "instrument.height": height, "instrument.pixel_pitch": f"{pitch * 1e6!r} um",
               "instrument.focal_length": "80 mm", "encounter.side": "with_terminator", "compression.rd": [],
               "compression.crop": False, "reconstruction.mappers": ["incremental", "known_poses"],
               "reconstruction.dense_max_pairs": 200, "reconstruction.mesh_max_faces": 200000,
               "evaluation.sample_points": 200000, "body.max_faces": 1_400_000, "output.dir": "out",
               # per-frame exposure to 80 % of the full well: with a fixed 1 ms the quarter-size pixels of
               # 1280x1024 collected a quarter of the light and the body spanned 0-4 ADU (measured), so
               # the resolution step measured quantisation instead of resolution
               "sensor.exposure_mode": "auto", **extra}
    base.with_changes(changes).save(path)
    return path


def run_config(frames: int, width: int, root: Path, cache: Path, method: str = "sgbm",
               mapper: str = "incremental") -> dict:
    """Run one configuration end to end with one dense setting; returns the row of the table."""
    extra = {**_method(method), **(NAVIGATION if mapper == "navigation" else {})}
    label = "quick" if frames == 0 else f"{frames}x{width}"
    path = _project(root / label / method.replace(":", "_"), frames, width, extra)
    started, cpu = time.monotonic(), time.process_time()
    outcome = run_batch(path, cache_dir=cache, out_dir=path.parent / "out")
    wall, cpu = time.monotonic() - started, time.process_time() - cpu
    model = load_project(path).model
    frames, width = model.sampling.frames, model.instrument.width
    records = {r.name: r for r in outcome.runs[0].records}
    row = {"config": label, "method": method, "mapper": mapper, "frames": frames, "width": width,
           "height": model.instrument.height, "status": outcome.status, "wall_s": wall, "cpu_s": cpu,
           "stage_s": {n: r.seconds for n, r in records.items()}}
    if outcome.status != "ok":
        row["error"] = outcome.runs[0].error
        return row
    rec, ev = records["reconstruct"].entry.result, records["evaluate"].entry.result
    gsd = model.encounter.distance * model.instrument.pixel_pitch / model.instrument.focal_length
    row.update({"reconstruct_s": records["reconstruct"].seconds, "evaluate_s": records["evaluate"].seconds,
                "steps_s": rec["timings_s"], "chosen": rec["chosen"], "registered": rec["registered"],
                "points": rec["points"], "dense_points": rec["dense_points"], "mesh_faces": rec["mesh_faces"],
                "keypoints_mean": rec["keypoints_mean"], "diagnoses": rec["diagnoses"], "dense": rec.get("dense"),
                "sparse_median_pct_R": ev["sparse"]["accuracy_median_pct_R"],
                "known_poses_median_pct_R": ev["candidates"].get("known_poses", {}).get("metrics", {}).get(
                    "accuracy_median_pct_R"),
                "mesh_median_pct_R": ev.get("mesh", {}).get("accuracy_median_pct_R"),
                "mesh_completeness_observed": ev.get("mesh", {}).get("completeness_observed"),
                "precision": ev["metrics"].get("precision"),
                "fscore": ev["metrics"]["fscore"], "camera_position_error_m": ev["cameras"]["position_error_m_mean"],
                # the evaluate stage's named scores: mission (placed by the knowledge) and shape (rigid fit)
                "mission_fscore": ((ev.get("scores") or {}).get("mission") or {}).get("mesh", {}).get("fscore"),
                "shape_fscore": ((ev.get("scores") or {}).get("shape") or {}).get("mesh", {}).get("fscore"),
                "shape_completeness_observed": ((ev.get("scores") or {}).get("shape") or {}).get("mesh", {}).get(
                    "completeness_observed"),
                "gsd_pct_R": 100 * gsd / ev["radius_m"]})
    return row


def table(rows: list[dict]) -> str:
    """The speed-against-error table as text."""
    head = (f"{'config':>9} {'method':>20} {'status':>7} {'recon s':>8} {'cpu s':>7} {'dense s':>7} {'mesh s':>7} "
            f"{'reg':>4} {'sparse %R':>9} {'known %R':>8} {'mesh %R':>7} {'compl.':>6} {'prec.':>6} {'F':>6} "
            f"{'F miss.':>7} {'F shape':>7} {'GSD %R':>7}")
    lines = [head, "-" * len(head)]
    fmt = lambda v, f: "-".rjust(len(f.format(0))) if v is None else f.format(v)  # noqa: E731
    for r in rows:
        st = r.get("steps_s", {})
        lines.append(f"{r['config']:>9} {r['method']:>20} {r['status']:>7} {fmt(r.get('reconstruct_s'), '{:8.1f}')} "
                     f"{fmt(r.get('cpu_s'), '{:7.1f}')} {fmt(st.get('dense_s'), '{:7.1f}')} "
                     f"{fmt(st.get('mesh_s'), '{:7.1f}')} {fmt(r.get('registered'), '{:4d}')} "
                     f"{fmt(r.get('sparse_median_pct_R'), '{:9.3f}')} {fmt(r.get('known_poses_median_pct_R'), '{:8.3f}')} "
                     f"{fmt(r.get('mesh_median_pct_R'), '{:7.3f}')} {fmt(r.get('mesh_completeness_observed'), '{:6.3f}')} "
                     f"{fmt(r.get('precision'), '{:6.3f}')} {fmt(r.get('fscore'), '{:6.3f}')} "
                     f"{fmt(r.get('mission_fscore'), '{:7.3f}')} {fmt(r.get('shape_fscore'), '{:7.3f}')} "
                     f"{fmt(r.get('gsd_pct_R'), '{:7.3f}')}")
    lines.append(f"goals for 120x1280: reconstruct <= {GOALS['reconstruct_s']:.0f} s (predecessor 21048 s), sparse "
                 f"median <= {GOALS['sparse_median_pct_R']} % R, mesh completeness (observed, tau = 1 % R) >= "
                 f"{GOALS['mesh_completeness_observed']:.0%}, F >= {GOALS['fscore']}; cpu s: all threads of the "
                 "reconstruct + evaluate stages (upstream cached after the first row of a configuration)")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", default="40x640,120x640,40x1280,120x1280")
    parser.add_argument("--methods", default="sgbm,patchmatch")
    parser.add_argument("--mapper", default="incremental", choices=("incremental", "navigation"))
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "reconstruct.json"))
    parser.add_argument("--cache", default=str(ROOT / "build" / "bench" / "cache-reconstruct"))
    args = parser.parse_args(argv)
    root = Path(args.out).parent / "reconstruct-projects"
    rows = []
    for spec in args.configs.split(","):
        frames, width = (0, 0) if spec == "quick" else (int(x) for x in spec.split("x"))
        for method in args.methods.split(","):
            rows.append(run_config(frames, width, root, Path(args.cache), method, args.mapper))
            atomic_write_text(args.out, json.dumps({"goals": GOALS, "rows": rows}, indent=1))
            print(table(rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
