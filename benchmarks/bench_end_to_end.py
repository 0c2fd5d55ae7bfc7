"""End-to-end benchmark: one project run from an empty cache, per stage wall and CPU seconds, each stage's
share, and how honest the ETA was. Prints a table and writes JSON.

The run is the batch mode's own (:func:`pipeline.batch.run_batch`, local executor, ``--jobs``), in this
process, so the progress events can be watched: for every stage with items the ETA shown at 10 %, 25 %
and 50 % of its items is compared with the time the stage actually still took (error = shown / actual
- 1; negative: too optimistic). CPU seconds are this process's and its finished workers' (Blender
render workers are child processes), per stage from the run's manifest (``cpu_s``) and in total from
``getrusage``. The cache is a fresh temporary folder unless ``--cache`` is given (then say "warm").

The full Didymos example (``--project resources/examples/didymos_flyby.sispo``; ~10-25 min on 2 cores)
is meant for a quiet machine: run nothing else beside it, and state the CPU count with the numbers.

Usage: ``python benchmarks/bench_end_to_end.py [--project resources/examples/quick.sispo] [--jobs N]
[--cache DIR] [--goal-s 600] [--out build/bench/end_to_end.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.cpus import usable_cpus  # noqa: E402
from pipeline.jobs import Progress  # noqa: E402

CHECKPOINTS = (0.10, 0.25, 0.50)


def _cpu_total() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


class EtaWatch:
    """Records, per task, the first ETA shown once each checkpoint fraction is reached, and the finish time."""

    def __init__(self, progress: Progress):
        self.lock = threading.Lock()
        self.seen: dict[str, dict] = {}
        progress.subscribe(self._event)

    def _event(self, event: str, task) -> None:
        now = time.monotonic()
        with self.lock:
            rec = self.seen.setdefault(task.name, {"total": task.total, "etas": {}, "finished": None})
            if event == "advance" and task.total > 1:
                eta = task.eta_s
                for c in CHECKPOINTS:
                    if task.fraction >= c and c not in rec["etas"] and eta is not None:
                        rec["etas"][c] = (now, eta, task.fraction)
            elif event == "finish":
                rec["finished"] = now
                rec["status"] = task.status

    def errors(self) -> dict[str, dict]:
        """Task -> {checkpoint: ETA error (shown / actual remaining - 1)}."""
        out = {}
        for name, rec in self.seen.items():
            if rec["finished"] is None or not rec["etas"]:
                continue
            errs = {}
            for c, (at, eta, frac) in rec["etas"].items():
                actual = rec["finished"] - at
                errs[f"{int(100 * c)}%"] = {"shown_s": eta, "actual_s": actual, "fraction": frac,
                                            "error": (eta / actual - 1.0) if actual > 0.5 else None}
            out[name] = errs
        return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", default=str(ROOT / "resources" / "examples" / "quick.sispo"))
    parser.add_argument("--jobs", type=int, default=None, help="default: the usable CPUs (as the batch mode)")
    parser.add_argument("--cache", default=None, help="cache folder (default: a fresh, empty one)")
    parser.add_argument("--goal-s", type=float, default=600.0, help="end-to-end goal to compare with")
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "end_to_end.json"))
    args = parser.parse_args()
    jobs = args.jobs or usable_cpus()
    work = Path(tempfile.mkdtemp(prefix="sispo-e2e-"))
    cache = Path(args.cache) if args.cache else work / "cache"
    cold = args.cache is None
    progress = Progress()
    watch = EtaWatch(progress)
    try:
        wall0, cpu0 = time.perf_counter(), _cpu_total()
        outcome = run_batch(args.project, cache_dir=cache, out_dir=work / "results", jobs=jobs, progress=progress)
        wall, cpu = time.perf_counter() - wall0, _cpu_total() - cpu0
        manifest = json.loads((work / "results" / "manifest.json").read_text()) if len(outcome.runs) == 1 else None
    finally:
        keep = os.environ.get("SISPO_BENCH_KEEP")
        if not keep:
            shutil.rmtree(work, ignore_errors=True)
    if outcome.status != "ok":
        print(f"run failed: {outcome.runs[0].error if outcome.runs else outcome.status}", file=sys.stderr)
        return 3
    if manifest is None:
        print("a study: give a single-run project", file=sys.stderr)
        return 2
    stages = manifest["stages"]
    etas = watch.errors()
    print(f"{Path(args.project).name}: {'empty' if cold else 'given'} cache, jobs={jobs}, "
          f"{usable_cpus()} usable CPUs, {platform.node()}")
    print(f"{'stage':12} {'wall s':>8} {'CPU s':>8} {'CPU/wall':>8} {'share':>7} {'ETA err @10/25/50 %':>24}")
    for s in stages:
        e = etas.get(s["name"], {})
        errs = "/".join("   -" if e.get(k, {}).get("error") is None else f"{100 * e[k]['error']:+4.0f}%"
                        for k in ("10%", "25%", "50%"))
        ratio = s["cpu_s"] / s["seconds"] if s["seconds"] > 0 else 0.0
        print(f"{s['name']:12} {s['seconds']:8.1f} {s['cpu_s']:8.1f} {ratio:8.2f} {100 * s['share']:6.1f}% {errs:>24}")
    print(f"{'total':12} {wall:8.1f} {cpu:8.1f} {cpu / wall if wall else 0:8.2f} {'':7}  "
          f"goal {args.goal_s:.0f} s: {'met' if wall <= args.goal_s else f'missed by {wall - args.goal_s:.0f} s'}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "project": Path(args.project).name, "cold_cache": cold, "jobs": jobs, "usable_cpus": usable_cpus(),
        "host": manifest["host"], "wall_s": wall, "cpu_s": cpu, "goal_s": args.goal_s, "goal_met": wall <= args.goal_s,
        "stages": [{k: s[k] for k in ("name", "seconds", "cpu_s", "share", "status", "cache_hit", "items_total")}
                   for s in stages],
        "eta": etas, "started_utc": manifest["started_utc"]}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
