"""Dask benchmark: a render-and-compress sweep on the local executor and on a LocalCluster of 1 and 2 workers.

The sweep is quick.sispo (320x256, 40 frames, render chunks of 10) x 2 fly-by distances x 2 codecs: 4 runs,
2 distinct renders, stages scene -> render -> compose -> compress (``--frames`` and ``--samples`` scale it).
Each configuration starts from an empty cache; a LocalCluster is started before its clock starts (its
start-up time is reported apart). Reported per configuration: wall time, tasks (chunks + final steps),
speed-up against the local executor and against one Dask worker, and the per-task overhead
``(T_dask_1 - T_local_1) / tasks`` (Dask with one worker against the local executor with one job: the
same work, serial, so the difference is what going through Dask costs), measured on tiny tasks: the
compress stage forced again on the warm cache (one task per frame, milliseconds of work each); also the raw
Dask round trip of an empty task. Every configuration must produce the same cache keys (checked).

Usage: ``python benchmarks/bench_dask.py [--frames 40] [--samples 4] [--out build/bench/dask.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.executors import LocalExecutor  # noqa: E402
from pipeline.executors.cluster import DaskExecutor  # noqa: E402
from pipeline.project import load_project  # noqa: E402

SWEEP = """
[study]
mode = "product"

[study.axes]
"encounter.distance" = ["20 km", "30 km"]
compression = [
  { codec = "png", level = 6 },
  { codec = "jpeg2000", level = 100 },
]
"""


def make_project(folder: Path, frames: int, samples: int) -> Path:
    """The benchmark sweep (quick.sispo with the study above)."""
    base = load_project(ROOT / "resources" / "examples" / "quick.sispo")
    changes = {"sampling.frames": frames, "render.samples": samples, "render.chunk_size": 10, "compression.rd": []}
    path = folder / "sweep.sispo"
    base.with_changes(changes).save(path)
    path.write_text(path.read_text() + SWEEP)
    return path


def tasks_of(outcome) -> int:
    """Task units actually computed: chunks of every stage with items plus one final step per stage."""
    count = 0
    for run in outcome.runs:
        for r in run.records:
            if r.cache_hit:
                continue
            todo = r.items_total - r.items_cached
            chunk = 10 if r.name == "render" else 1
            count += -(-todo // chunk) + 1
    return count


def run_config(label: str, project: Path, tmp: Path, executor, jobs: int = 1) -> dict:
    cache, out = tmp / f"cache-{label}", tmp / f"out-{label}"
    load = os.getloadavg()[0]
    started = time.perf_counter()
    outcome = run_batch(project, stages=["compress"], cache_dir=cache, out_dir=out, executor=executor, jobs=jobs)
    wall = time.perf_counter() - started
    if outcome.status != "ok":
        raise RuntimeError(f"{label}: {[r.error for r in outcome.runs]}")
    keys = sorted(p.name for p in (cache / "objects").glob("*/*"))
    # tiny tasks on a warm cache: compress again (one task per frame, milliseconds of work each)
    started = time.perf_counter()
    again = run_batch(project, stages=["compress"], force=True, cache_dir=cache, out_dir=out, executor=executor,
                      jobs=jobs)
    small_wall = time.perf_counter() - started
    small_tasks = tasks_of(again)
    stage_s = {}
    for run in outcome.runs:
        for r in run.records:
            if not r.cache_hit:
                stage_s[r.name] = stage_s.get(r.name, 0.0) + r.seconds
    shutil.rmtree(cache, ignore_errors=True)
    return {"label": label, "wall_s": round(wall, 3), "tasks": tasks_of(outcome), "keys": keys,
            "compress_again_s": round(small_wall, 3), "compress_again_tasks": small_tasks,
            "stage_s": {k: round(v, 3) for k, v in stage_s.items()}, "load_before": round(load, 2),
            "load_after": round(os.getloadavg()[0], 2)}


def empty_task_round_trip(executor: DaskExecutor, n: int = 200) -> float:
    """Mean seconds of a submit -> result round trip of a task doing nothing (Dask's own floor)."""
    client = executor.client
    client.gather([client.submit(abs, -i, pure=False) for i in range(20)])  # warm up
    started = time.perf_counter()
    for i in range(n):
        client.submit(abs, -i, pure=False).result()
    return (time.perf_counter() - started) / n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--samples", type=int, default=4)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "dask.json"))
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench-dask-"))
    try:
        project = make_project(tmp, args.frames, args.samples)
        rows = [run_config("local jobs=1", project, tmp, LocalExecutor(), jobs=1),
                run_config("local jobs=2", project, tmp, LocalExecutor(), jobs=2)]
        round_trip = None
        for workers in (1, 2):
            t0 = time.perf_counter()
            with DaskExecutor(f"local-cluster:{workers}") as executor:
                startup = time.perf_counter() - t0
                row = run_config(f"dask {workers} worker{'s' if workers > 1 else ''}", project, tmp, executor)
                row["cluster_start_s"] = round(startup, 3)
                if workers == 1:
                    round_trip = empty_task_round_trip(executor)
            rows.append(row)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    base, one = rows[0], rows[2]
    same_keys = all(r["keys"] == base["keys"] for r in rows)
    for r in rows:
        r["speedup_vs_local"] = round(base["wall_s"] / r["wall_s"], 3)
        r["speedup_vs_dask_1"] = round(one["wall_s"] / r["wall_s"], 3)
        r["entries"] = len(r.pop("keys"))
    overhead = (one["compress_again_s"] - base["compress_again_s"]) / max(one["compress_again_tasks"], 1)
    result = {"benchmark": "dask", "frames": args.frames, "samples": args.samples, "runs": 4, "cpus": os.cpu_count(),
              "same_cache_keys": same_keys, "per_task_overhead_s": round(overhead, 4),
              "empty_task_round_trip_s": round(round_trip, 5), "configs": rows,
              "note": "shared machine: other processes were running; load averages are recorded per configuration"}
    print(f"render-and-compress sweep: 4 runs, {args.frames} frames, {args.samples} spp, {os.cpu_count()} CPUs")
    print(f"{'configuration':<16}{'wall [s]':>10}{'tasks':>7}{'vs local':>10}{'vs dask-1':>11}"
          f"{'render [s]':>12}{'compress [s]':>14}{'again [s]':>11}{'load':>11}")
    for r in rows:
        print(f"{r['label']:<16}{r['wall_s']:>10.2f}{r['tasks']:>7}{r['speedup_vs_local']:>9.2f}x"
              f"{r['speedup_vs_dask_1']:>10.2f}x{r['stage_s'].get('render', 0):>12.2f}"
              f"{r['stage_s'].get('compress', 0):>14.2f}{r['compress_again_s']:>11.2f}"
              f"{r['load_before']:>6.1f}/{r['load_after']:<4.1f}")
    print(f"per-task overhead (compress again on a warm cache, dask 1 worker vs local jobs=1): {1e3 * overhead:.1f} ms "
          f"over {one['compress_again_tasks']} tasks; "
          f"empty Dask task round trip {1e3 * round_trip:.2f} ms; same cache keys: {same_keys}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0 if same_keys else 1


if __name__ == "__main__":
    sys.exit(main())
