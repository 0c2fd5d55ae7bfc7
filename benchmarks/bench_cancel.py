"""Cancel latency: from a cancel during a Cycles render to the end of the run (goal <= 2 s).

Three paths, each into a fresh cache: ``CancelToken.cancel()`` in the process (what the GUI's Cancel
button does), Ctrl-C (SIGINT) to ``sispo --batch`` (exit 130 expected), and a hung external process
killed by ``run_process``'s timeout. Prints the latencies (table + JSON). The tests check that each
path ends in the right state; the time it takes is measured here, not asserted there.

Usage: ``python benchmarks/bench_cancel.py [--repeat 3] [--out build/bench/cancel.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import run_batch  # noqa: E402
from pipeline.fsutil import atomic_write_text  # noqa: E402
from pipeline.jobs import CancelToken, Progress, run_process  # noqa: E402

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
    return {"path": "token", "latency_s": latency,
            "status": outcome["result"].status if "result" in outcome else "raised"}


def one_sigint(busy_s: float = 1.0) -> dict:
    """Latency [s] from SIGINT to the exit of ``sispo --batch`` once the first frame is in the cache."""
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "--batch", str(EXAMPLE), "--out", str(Path(tmp) / "out"),
                                 "--cache", str(cache), "-q"], cwd=ROOT, env=dict(os.environ),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not list(cache.glob("objects/*/*/frame.exr")):
            time.sleep(0.05)
        time.sleep(busy_s)
        started = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        return {"path": "sigint", "latency_s": time.monotonic() - started, "status": f"exit {code}"}


def one_timeout(timeout_s: float = 0.5) -> dict:
    """Seconds past ``timeout_s`` until ``run_process`` has killed a hung process group."""
    res = run_process([sys.executable, "-c", "import time; time.sleep(60)"], timeout_s=timeout_s)
    return {"path": "timeout", "latency_s": res.seconds - timeout_s, "status": "timed out" if res.timed_out else "?"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "cancel.json"))
    args = parser.parse_args(argv)
    rows = [run() for _ in range(args.repeat) for run in (one_cancel, one_sigint, one_timeout)]
    print(f"{'path':>8} {'status':>10} {'latency [s]':>12}")
    for r in rows:
        print(f"{r['path']:>8} {r['status']:>10} {r['latency_s']:12.3f}")
    for path in ("token", "sigint", "timeout"):
        lat = [r["latency_s"] for r in rows if r["path"] == path]
        print(f"{path}: median {statistics.median(lat):.3f} s, max {max(lat):.3f} s (goal <= 2 s)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps({"goal_s": 2.0, "runs": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
