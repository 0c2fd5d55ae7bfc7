"""The import graph of ``pipeline``: no circles, and nothing imports up a floor.

Every import counts, at module level or inside a function (a lazy import is still a dependency).
The floors, lowest first; a module may import its own floor or lower ones, and the two rooms of the
orchestration floor (executors, scheduler) never import each other:

0. base: units, canonical JSON, files, time scales, jobs, the report page, manifests, registries;
1. domain: scene, render, compress, reconstruct, evaluate (arrays and paths in, arrays and files out);
2. data: the cache and the project files (the schema takes its backend names from domain registries);
3. contract: :mod:`pipeline.stage`;
4. orchestration: the executors and the scheduler (:mod:`pipeline.graph`), each on the contract alone;
5. stages: the concrete stages (a stage reads its upstream products through the producing stage's module);
6. drivers: run driver, batch mode, results folders, staleness, command line.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import ROOT

FLOORS = [  # (floor, room, module prefixes)
    (0, "base", ("pipeline", "pipeline.units", "pipeline.canonical", "pipeline.fsutil", "pipeline.timescales",
                 "pipeline.jobs", "pipeline.resources", "pipeline.report", "pipeline.manifest",
                 "pipeline.progress_bars", "pipeline.registry", "pipeline.boxes", "pipeline.cpus",
                 "pipeline.colmap_log", "pipeline.figure_ticks")),
    (1, "domain", ("pipeline.scene.", "pipeline.render.", "pipeline.compress.", "pipeline.reconstruct.",
                   "pipeline.evaluate.", "pipeline.scene", "pipeline.render", "pipeline.compress",
                   "pipeline.reconstruct", "pipeline.evaluate")),
    (2, "data", ("pipeline.cache", "pipeline.project", "pipeline.project.")),
    (3, "contract", ("pipeline.stage",)),
    (4, "executors", ("pipeline.executors", "pipeline.executors.")),
    (4, "scheduler", ("pipeline.graph",)),
    (5, "stages", ("pipeline.stages", "pipeline.stages.")),
    (6, "drivers", ("pipeline.runs", "pipeline.batch", "pipeline.results_folder", "pipeline.staleness",
                    "pipeline.cli", "pipeline.__main__")),
]


def module_name(path: Path, root: Path) -> str:
    """Dotted module name of a source file under ``root``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path, package: str = "pipeline") -> dict[str, set[str]]:
    """Module -> the package modules it imports (module level and inside functions)."""
    files = {module_name(p, root): p for p in (root / package).rglob("*.py")}
    edges: dict[str, set[str]] = {}
    for name, path in files.items():
        base = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = base.split(".")
                    parent = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    parent = node.module or ""
                # "from . import x" imports the submodule x when there is one, else a name of the package
                subs = [f"{parent}.{alias.name}" for alias in node.names if f"{parent}.{alias.name}" in files]
                targets = subs if subs and len(subs) == len(node.names) else [parent] + subs
            else:
                continue
            for target in targets:
                while target and target not in files:
                    target = target.rsplit(".", 1)[0] if "." in target else ""
                if target and target != name:
                    found.add(target)
        edges[name] = found
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected sets of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.append(member)
                    if member == node:
                        break
                if len(group) > 1:
                    found.append(sorted(group))
    return found


def floor_of(module: str) -> tuple[int, str]:
    """(floor, room) of a module: the longest matching prefix wins."""
    best = None
    for level, room, prefixes in FLOORS:
        for prefix in prefixes:
            hit = module == prefix or (prefix.endswith(".") and module.startswith(prefix))
            if hit and (best is None or len(prefix) > best[0]):
                best = (len(prefix), level, room)
    if best is None:
        raise KeyError(module)
    return best[1], best[2]


def violations(edges: dict[str, set[str]]) -> list[str]:
    """Imports that go up a floor, or across the two rooms of one floor."""
    bad = []
    for module, targets in sorted(edges.items()):
        level, room = floor_of(module)
        for target in sorted(targets):
            t_level, t_room = floor_of(target)
            if t_level > level or (t_level == level and t_room != room):
                bad.append(f"{module} ({room}, floor {level}) imports {target} ({t_room}, floor {t_level})")
    return bad


def test_pipeline_has_no_import_circles():
    assert cycles(import_graph(ROOT)) == []


def test_every_pipeline_module_has_a_floor():
    unplaced = []
    for module in import_graph(ROOT):
        try:
            floor_of(module)
        except KeyError:
            unplaced.append(module)
    assert unplaced == [], "give these modules a floor in FLOORS: " + ", ".join(unplaced)


def test_nothing_imports_up_a_floor():
    assert violations(import_graph(ROOT)) == []


def test_executors_and_scheduler_build_on_the_contract_only():
    edges = import_graph(ROOT)
    for module, targets in edges.items():
        if floor_of(module)[1] in ("executors", "scheduler"):
            assert not any(floor_of(t)[1] in ("stages", "drivers", "scheduler" if "executors" in module else "executors")
                           for t in targets), (module, targets)
    assert "pipeline.stage" in edges["pipeline.graph"]
    assert "pipeline.stage" in edges["pipeline.executors.local"]


@pytest.mark.parametrize("source, expected", [
    # self-test: the checks must see a lazy circle and an upward import
    ({"a.py": "def f():\n    from . import b\n", "b.py": "from .a import f\n"}, "cycle"),
    ({"cache.py": "def f():\n    from .stage import x\n", "stage.py": "from .cache import y\n"}, "cycle"),
    ({"cache.py": "def f():\n    from .graph import x\n", "graph.py": "x = 1\n"}, "upward"),
])
def test_the_checks_find_what_they_look_for(tmp_path, source, expected):
    package = tmp_path / "pipeline"
    package.mkdir()
    (package / "__init__.py").write_text("")
    for name, text in source.items():
        (package / name).write_text(text)
    edges = import_graph(tmp_path)
    if expected == "cycle":
        assert cycles(edges) != []
    else:
        assert cycles(edges) == [] and violations(edges) != []
