"""Start-up time of the GUI: process start -> first window on screen, 3D view ready, first quick-look image.

Each measurement is a fresh process (``python -c``, as ``sispo PROJECT`` would start), so imports are
included; the median of ``--repeat`` runs is reported for no project, quick.sispo and didymos_flyby.sispo.
Needs a display (``xvfb-run -a python benchmarks/bench_gui_startup.py``). Prints a table and writes JSON.

Usage: ``python benchmarks/bench_gui_startup.py [--repeat 3] [--out build/bench/gui_startup.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
t0 = float(sys.argv[1])
from PySide6.QtWidgets import QApplication
app = QApplication(sys.argv[:1])
from app.main_window import MainWindow
win = MainWindow(sys.argv[2] or None)
win.show()
marks = {}
deadline = time.monotonic() + 120
while time.monotonic() < deadline:
    app.processEvents()
    now = time.monotonic() - t0
    if "window_s" not in marks and win.windowHandle() is not None and win.windowHandle().isExposed():
        marks["window_s"] = now
    if "view3d_s" not in marks and win.scene_view is not None:
        marks["view3d_s"] = now
    if "preview_s" not in marks and win.preview.last_image is not None:
        marks["preview_s"] = now
    if "window_s" in marks and "view3d_s" in marks and ("preview_s" in marks or not sys.argv[2]):
        break
    time.sleep(0.002)
win.close()
print(json.dumps(marks))
"""


def measure(project: str, settings: str) -> dict:
    """One fresh process; seconds from before the interpreter starts to each mark."""
    env = dict(os.environ, SISPO_SETTINGS_DIR=settings, SISPO_RECOVERY_DIR=settings)
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-c", CHILD, repr(t0), project], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=300)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "gui_startup.json"))
    args = parser.parse_args()
    if not os.environ.get("DISPLAY"):
        print("needs a display: run under xvfb-run -a", file=sys.stderr)
        return 2
    cases = {"no project": "", "quick.sispo": str(ROOT / "resources/examples/quick.sispo"),
             "didymos_flyby.sispo": str(ROOT / "resources/examples/didymos_flyby.sispo")}
    rows = []
    with tempfile.TemporaryDirectory(prefix="sispo-bench-gui-") as settings:
        measure("", settings)  # warm the file cache once
        for label, project in cases.items():
            runs = [measure(project, settings) for _ in range(args.repeat)]
            row = {"case": label, "runs": runs}
            for key in ("window_s", "view3d_s", "preview_s"):
                values = [r[key] for r in runs if key in r]
                row[key] = statistics.median(values) if values else None
            rows.append(row)
    print(f"{'case':<22}{'window on screen [s]':>22}{'3D view ready [s]':>20}{'first preview [s]':>20}")
    for r in rows:
        cells = [f"{r[k]:.2f}" if r[k] is not None else "-" for k in ("window_s", "view3d_s", "preview_s")]
        print(f"{r['case']:<22}{cells[0]:>22}{cells[1]:>20}{cells[2]:>20}")
    target = Path(args.out)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps({"host": platform.node(), "cpus": os.cpu_count(), "python": sys.version.split()[0],
                                  "repeat": args.repeat, "rows": rows}, indent=1))
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
