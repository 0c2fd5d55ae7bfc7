"""Cancel latency: from ``CancelToken.cancel()`` during a Cycles render to the end of the run.

The GUI's Cancel button and the batch mode's Ctrl-C both cancel this token; the goal is <= 2 s.
Runs ``quick.sispo`` into a fresh cache several times, cancels once the render stage has started and
its Blender workers are busy, and prints the latencies (table + JSON).

Usage: ``python benchmarks/bench_cancel.py [--repeat 3] [--out build/bench/cancel.json]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.fsutil import atomic_write_text  # noqa: E402
from pipeline.jobs import CancelToken, Progress  # noqa: E402

EXAMPLE = ROOT / "resources" / "examples" / "quick.sispo"


def one_cancel(busy_s: float = 1.0) -> dict:
    """Latency [s] of one cancel during the render stage."""
    token, progress = CancelToken(), Progress()
    rendering = threading.Event()
    progress.subscribe(lambda event, task: rendering.set() if task.name == "render" else None)
    outcome = {}
    with tempfile.TemporaryDirectory() as tmp:
        worker = threading.Thread(target=lambda: outcome.update(result=run_batch(
            EXAMPLE, cache_dir=Path(tmp) / "cache", out_dir=Path(tmp) / "out", progress=progress, token=token)))
        worker.start()
        rendering.wait(300)
        time.sleep(busy_s)  # the Blender workers are busy
        started = time.monotonic()
        token.cancel("benchmark")
        worker.join()
        latency = time.monotonic() - started
    return {"latency_s": latency, "status": outcome["result"].status if "result" in outcome else "raised"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "cancel.json"))
    args = parser.parse_args(argv)
    rows = [one_cancel() for _ in range(args.repeat)]
    lat = [r["latency_s"] for r in rows]
    print(f"{'run':>4} {'status':>10} {'latency [s]':>12}")
    for i, r in enumerate(rows):
        print(f"{i:>4} {r['status']:>10} {r['latency_s']:12.3f}")
    print(f"median {statistics.median(lat):.3f} s, max {max(lat):.3f} s (goal <= 2 s)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps({"goal_s": 2.0, "runs": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
