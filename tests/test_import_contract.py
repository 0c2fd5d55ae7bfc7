"""Import contracts (napari-style): the core stays headless and fast to import.

* ``pipeline`` (every submodule) never imports PySide6, pyvista, vtk, moderngl or bpy at import time;
* ``viewer`` never imports ``app``;
* Qt is imported only in ``app/`` and ``viewer/*_widget.py``;
* ``python -c "import pipeline"`` takes < 0.5 s.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

FORBIDDEN = ("PySide6", "pyvista", "pyvistaqt", "vtk", "vtkmodules", "moderngl", "bpy")
QT = ("PySide6", "PyQt5", "PyQt6", "qtpy", "pyvistaqt", "pytestqt")


def _modules(package: str) -> list[str]:
    root = ROOT / package
    names = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1] == "__main__":
            continue
        names.append(".".join(parts))
    return names


def test_pipeline_imports_no_gui_or_blender_modules():
    code = ("import importlib, json, sys\n"
            f"for name in {_modules('pipeline')!r}:\n"
            "    importlib.import_module(name)\n"
            f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})))\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == []


def _imports(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module, node.lineno))
    return found


def test_viewer_never_imports_app():
    bad = [(p.name, n, line) for p in (ROOT / "viewer").rglob("*.py") for n, line in _imports(p)
           if n.split(".")[0] == "app"]
    assert bad == []


def test_qt_only_in_app_and_viewer_widgets():
    bad = []
    for package in ("pipeline", "viewer", "app"):
        for path in (ROOT / package).rglob("*.py"):
            allowed = package == "app" or (package == "viewer" and path.name.endswith("_widget.py"))
            for name, line in _imports(path):
                if name.split(".")[0] in QT and not allowed:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert bad == []


def test_pipeline_has_no_module_level_heavy_imports():
    heavy = FORBIDDEN + ("pycolmap", "cv2", "trimesh", "dask", "distributed", "matplotlib", "astropy", "OpenEXR")
    bad = []
    for path in (ROOT / "pipeline").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:  # module level only; function bodies may import lazily
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
            bad += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names if n.split(".")[0] in heavy]
    assert bad == []


def test_import_pipeline_is_fast():
    code = "import time; t = time.perf_counter(); import pipeline; print(time.perf_counter() - t)"
    times = []
    for _ in range(3):
        res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
        times.append(float(res.stdout.strip()))
    assert min(times) < 0.5, times
