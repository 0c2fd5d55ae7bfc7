"""Reconstruction benchmark: time per step and accuracy for 40 and 120 frames at 640x512 and 1280x1024.

The scene is the quick example's body (780 m, procedural) flown past at 20 km and 1 km/s with the
terminator in view; the instrument's pixel pitch is scaled with the width so the field of view stays the
same and the ground sample distance improves with resolution, and the exposure is automatic per frame
(peak at 80 % of the full well) so that every resolution gets a well-exposed frame. Each configuration renders (Cycles, 4 spp),
composes, compresses losslessly, reconstructs (incremental SfM + the known-poses upper bound, SGBM dense,
Poisson) and evaluates. The table shows the goals for 120 frames at 1280x1024 beside the measured values.

Usage: ``python benchmarks/bench_reconstruct.py [--configs 40x640,120x640,40x1280,120x1280]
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
GOALS = {"reconstruct_s": 600.0, "sparse_median_pct_R": 0.4, "mesh_completeness_observed": 0.80}


def _project(folder: Path, frames: int, width: int) -> Path:
    base = load_project(EXAMPLE)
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
               "sensor.exposure_mode": "auto"}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "bench.sispo"
    base.with_changes(changes).save(path)
    return path


def run_config(frames: int, width: int, root: Path, cache: Path) -> dict:
    """Run one configuration end to end; returns the row of the table."""
    path = _project(root / f"{frames}x{width}", frames, width)
    started = time.monotonic()
    outcome = run_batch(path, cache_dir=cache, out_dir=path.parent / "out")
    wall = time.monotonic() - started
    records = {r.name: r for r in outcome.runs[0].records}
    row = {"frames": frames, "width": width, "height": width * 4 // 5, "status": outcome.status, "wall_s": wall,
           "stage_s": {n: r.seconds for n, r in records.items()}}
    if outcome.status != "ok":
        row["error"] = outcome.runs[0].error
        return row
    rec, ev = records["reconstruct"].entry.result, records["evaluate"].entry.result
    row.update({"reconstruct_s": records["reconstruct"].seconds, "evaluate_s": records["evaluate"].seconds,
                "steps_s": rec["timings_s"], "chosen": rec["chosen"], "registered": rec["registered"],
                "points": rec["points"], "dense_points": rec["dense_points"], "mesh_faces": rec["mesh_faces"],
                "keypoints_mean": rec["keypoints_mean"], "diagnoses": rec["diagnoses"],
                "sparse_median_pct_R": ev["sparse"]["accuracy_median_pct_R"],
                "known_poses_median_pct_R": ev["candidates"].get("known_poses", {}).get("metrics", {}).get(
                    "accuracy_median_pct_R"),
                "mesh_median_pct_R": ev.get("mesh", {}).get("accuracy_median_pct_R"),
                "mesh_completeness_observed": ev.get("mesh", {}).get("completeness_observed"),
                "fscore": ev["metrics"]["fscore"], "camera_position_error_m": ev["cameras"]["position_error_m_mean"],
                "gsd_pct_R": 100 * 20000.0 * (13.8e-6 * 320 / width) / 80e-3 / ev["radius_m"]})
    return row


def table(rows: list[dict]) -> str:
    """The goal table as text."""
    head = (f"{'config':>10} {'status':>7} {'recon s':>8} {'feat s':>7} {'match s':>7} {'map s':>6} {'dense s':>7} "
            f"{'mesh s':>7} {'eval s':>7} {'reg':>5} {'sparse med %R':>13} {'known-pose %R':>13} {'mesh compl.':>11} "
            f"{'GSD %R':>7}")
    lines = [head, "-" * len(head)]
    fmt = lambda v, f: "-" if v is None else f.format(v)  # noqa: E731
    for r in rows:
        st = r.get("steps_s", {})
        maps = sum(v for k, v in st.items() if k.startswith("mapper_"))
        lines.append(f"{r['frames']:>4}x{r['width']:<5} {r['status']:>7} {fmt(r.get('reconstruct_s'), '{:8.1f}')} "
                     f"{fmt(st.get('features_s'), '{:7.1f}')} {fmt(st.get('matching_s'), '{:7.1f}')} {maps:6.1f} "
                     f"{fmt(st.get('dense_s'), '{:7.1f}')} {fmt(st.get('mesh_s'), '{:7.1f}')} "
                     f"{fmt(r.get('evaluate_s'), '{:7.1f}')} {fmt(r.get('registered'), '{:5d}')} "
                     f"{fmt(r.get('sparse_median_pct_R'), '{:13.3f}')} {fmt(r.get('known_poses_median_pct_R'), '{:13.3f}')} "
                     f"{fmt(r.get('mesh_completeness_observed'), '{:11.3f}')} {fmt(r.get('gsd_pct_R'), '{:7.3f}')}")
    lines.append(f"goals for 120x1280: reconstruct <= {GOALS['reconstruct_s']:.0f} s (predecessor 21048 s), sparse "
                 f"median <= {GOALS['sparse_median_pct_R']} % R, mesh completeness (observed, tau = 1 % R) >= "
                 f"{GOALS['mesh_completeness_observed']:.0%}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", default="40x640,120x640,40x1280,120x1280")
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "reconstruct.json"))
    parser.add_argument("--cache", default=str(ROOT / "build" / "bench" / "cache-reconstruct"))
    args = parser.parse_args(argv)
    root = Path(args.out).parent / "reconstruct-projects"
    rows = []
    for spec in args.configs.split(","):
        frames, width = (int(x) for x in spec.split("x"))
        rows.append(run_config(frames, width, root, Path(args.cache)))
        atomic_write_text(args.out, json.dumps({"goals": GOALS, "rows": rows}, indent=1))
        print(table(rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
