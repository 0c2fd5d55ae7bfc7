"""Cost of verifying cache entries on a fully cached run (goal: <= 10 % of that run's time).

A fully cached batch run of an example project (``quick.sispo`` by default: 40 frames, 320x256 px,
every stage of the default graph) is timed side by side in one process, alternating:

* ``verified``: the shipped code, which checks every entry's ``entry.json`` against its own checksum
  and the size and SHA-256 of every file on its first use in the run (once per run);
* ``metadata only``: the same run with the file hashing switched off (``entry.json`` checksum and
  file sizes still checked), the baseline the hashing cost is measured against.

The first (cold) run that fills the cache is timed too, for scale. Wall and CPU seconds of this
process are reported, and the overhead two ways: side by side, ``(verified - metadata only) /
verified`` of the medians (noisy on a shared machine: the difference is small against the run's
own spread), and directly, the seconds spent inside the entry checks of the verified runs (timed
around each ``check_entry`` call) over the run's wall time. Also timed: ``sispo cache verify`` of the
whole cache (every file hashed, no memo).

Usage: ``python benchmarks/bench_cache_verify.py [--project quick.sispo] [--frames N] [--repeat 3]
[--cache DIR] [--out build/bench/cache_verify.json]``
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline import cache as cache_mod  # noqa: E402
from pipeline.batch import run_batch  # noqa: E402
from pipeline.cache import Cache  # noqa: E402
from pipeline.fsutil import atomic_write_text  # noqa: E402

EXAMPLES = ROOT / "resources" / "examples"


def timed(fn) -> tuple[float, float, object]:
    """(wall s, CPU s of this process, result) of ``fn()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    value = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, value


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--project", default="quick.sispo", help="example project (resources/examples)")
    parser.add_argument("--frames", type=int, default=0, help="override sampling.frames (0: as in the file)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cache", default="", help="cache folder to fill and reuse (default: a temporary one)")
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "cache_verify.json"))
    args = parser.parse_args()

    real_check = cache_mod.check_entry

    def metadata_only(path, key, hash_files=True):
        return real_check(path, key, hash_files=False)

    inside = {"s": 0.0, "calls": 0}

    def timed_check(path, key, hash_files=True):
        started = time.perf_counter()
        try:
            return real_check(path, key, hash_files)
        finally:
            inside["s"] += time.perf_counter() - started
            inside["calls"] += 1

    with tempfile.TemporaryDirectory(prefix="bench-cache-verify-") as tmp:
        folder = Path(tmp) / "proj"
        folder.mkdir()
        project = folder / args.project
        text = (EXAMPLES / args.project).read_text()
        if args.frames:
            text = re.sub(r"(?m)^frames = \d+", f"frames = {args.frames}", text, count=1)
        project.write_text(text)
        cache_dir, out = Path(args.cache or Path(tmp) / "cache"), Path(tmp) / "out"
        cold_wall, cold_cpu, outcome = timed(lambda: run_batch(project, cache_dir=cache_dir, out_dir=out))
        if outcome.status != "ok":
            print(f"cold run {outcome.status}: {outcome.runs[0].error}", file=sys.stderr)
            return 3
        cache = Cache(cache_dir)
        files = [cache._path(k) / n for k in cache.keys() for n in cache.peek(k).meta["files"]]
        total_bytes = sum(f.stat().st_size for f in files)
        n_entries = len(cache.keys())
        rows = []
        for _ in range(args.repeat):
            for mode in ("verified", "metadata only"):
                inside.update(s=0.0, calls=0)
                cache_mod.check_entry = timed_check if mode == "verified" else metadata_only
                try:
                    wall, cpu, outcome = timed(lambda: run_batch(project, cache_dir=cache_dir, out_dir=out))
                finally:
                    cache_mod.check_entry = real_check
                hits = all(r.cache_hit for r in outcome.runs[0].records)
                row = {"mode": mode, "wall_s": wall, "cpu_s": cpu, "all_cached": hits}
                if mode == "verified":
                    row.update(check_s=inside["s"], checks=inside["calls"], check_fraction=inside["s"] / wall)
                rows.append(row)
        verify_wall, verify_cpu, bad = timed(lambda: Cache(cache_dir).verify())
        shutil.rmtree(out, ignore_errors=True)

    med = {m: {q: statistics.median(r[q] for r in rows if r["mode"] == m) for q in ("wall_s", "cpu_s")}
           for m in ("verified", "metadata only")}
    overhead = {q: (med["verified"][q] - med["metadata only"][q]) / med["verified"][q] for q in ("wall_s", "cpu_s")}
    share = statistics.median(r["check_fraction"] for r in rows if r["mode"] == "verified")
    check_s = statistics.median(r["check_s"] for r in rows if r["mode"] == "verified")
    print(f"project {args.project}, {n_entries} entries, {len(files)} files, {total_bytes / 1e6:.1f} MB")
    print(f"cold run (fills the cache): {cold_wall:.2f} s wall, {cold_cpu:.2f} s CPU")
    print(f"{'mode':>14} {'wall [s]':>9} {'CPU [s]':>8} {'all cached':>10} {'checks [s]':>10} {'checks':>7} {'share':>6}")
    for r in rows:
        extra = (f" {r['check_s']:10.3f} {r['checks']:7d} {100 * r['check_fraction']:5.1f}%" if "check_s" in r else "")
        print(f"{r['mode']:>14} {r['wall_s']:9.3f} {r['cpu_s']:8.3f} {str(r['all_cached']):>10}{extra}")
    print(f"median verified {med['verified']['wall_s']:.3f} s wall / {med['verified']['cpu_s']:.3f} s CPU, "
          f"metadata only {med['metadata only']['wall_s']:.3f} s / {med['metadata only']['cpu_s']:.3f} s")
    print(f"side by side, hashing overhead of a fully cached run: {100 * overhead['wall_s']:.1f} % wall, "
          f"{100 * overhead['cpu_s']:.1f} % CPU (noisy on a shared machine)")
    print(f"inside the run, entry checks take {check_s:.3f} s = {100 * share:.1f} % of the verified run's wall time "
          f"(median; goal <= 10 %)")
    print(f"sispo cache verify (whole cache, no memo): {verify_wall:.3f} s wall, {verify_cpu:.3f} s CPU, "
          f"{len(bad)} damaged")
    atomic_write_text(args.out, json.dumps({
        "project": args.project, "frames": args.frames or None, "entries": n_entries, "files": len(files),
        "bytes": total_bytes, "cold": {"wall_s": cold_wall, "cpu_s": cold_cpu}, "runs": rows, "median": med,
        "overhead_side_by_side": overhead, "check_s_median": check_s, "check_share_median": share, "goal": 0.10,
        "cache_verify": {"wall_s": verify_wall, "cpu_s": verify_cpu, "damaged": len(bad)}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
