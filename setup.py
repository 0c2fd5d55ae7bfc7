"""Package layout for setuptools (the metadata is in pyproject.toml).

A checkout keeps ``pipeline/``, ``app/`` and ``viewer/`` at its root and imports them by those names (tests,
benchmarks, ``python -m pipeline``). The wheel installs them under one package, ``sispo_studio``
(``sispo_studio.pipeline``, ``sispo_studio.app``, ``sispo_studio.viewer``), so three generic top-level
names never clash with other installed packages (docs/packaging.md has the measurement behind this):

- ``pipeline/`` imports itself only relatively and names its registries and workers by ``__name__`` /
  ``__package__``, so it is copied as it is;
- ``app/`` and ``viewer/`` import ``pipeline`` and ``viewer`` absolutely (42 statements): the wheel's copies
  have those statements rewritten to ``from sispo_studio.<name>`` (same lines, so tracebacks match the
  checkout), by :class:`BuildPy` below.

An editable install (``pip install -e .``, what ``make venv`` does) keeps the checkout's top-level layout
and the ``sispo = app.cli:main`` command, so a checkout runs its own files.

``resources/`` (example projects, shape models) lives at the repository root in a checkout and is installed
as package data ``sispo_studio/pipeline/_resources/`` (found by :func:`pipeline.resources.resource_dir`).
"""

import re
import sys
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

NAMESPACE = "sispo_studio"
TOP_LEVEL = ("pipeline", "app", "viewer")
EDITABLE = any(arg in ("editable_wheel", "develop") for arg in sys.argv)
PREFIX = "" if EDITABLE else f"{NAMESPACE}."
# an absolute import of one of the three at the start of a line: `from pipeline.x import y` (rewritten) and
# `import pipeline.x` (refused: it binds the name `pipeline`, which a rewrite cannot keep)
FROM_IMPORT = re.compile(rf"^(\s*)from(\s+)({'|'.join(TOP_LEVEL)})(?=[.\s])", re.MULTILINE)
PLAIN_IMPORT = re.compile(rf"^\s*import\s+({'|'.join(TOP_LEVEL)})(?=[.\s,]|$)", re.MULTILINE)

RESOURCE_DATA = {
    f"{PREFIX}pipeline._resources": [],
    f"{PREFIX}pipeline._resources.examples": ["*.sispo", "*.oem", "*.aem", "*.tm", "*.bsp", "*.bc", "*.tsc", "*.tf"],
    f"{PREFIX}pipeline._resources.shapes": ["*.obj", "*.md"],
}


def namespaced(source: str) -> str:
    """``source`` with its absolute imports of ``pipeline``, ``app`` and ``viewer`` under :data:`NAMESPACE`.

    Raises
    ------
    ValueError
        An ``import pipeline...`` statement (write ``from pipeline... import ...``).
    """
    plain = PLAIN_IMPORT.search(source)
    if plain:
        raise ValueError(f"'{plain.group(0).strip()}': use 'from {plain.group(1)}... import ...' (the wheel "
                         f"namespaces from-imports only)")
    return FROM_IMPORT.sub(rf"\1from\2{NAMESPACE}.\3", source)


class BuildPy(build_py):
    """Copy the modules, then namespace the absolute imports in the built copies (never in the checkout)."""

    def run(self):
        super().run()
        if EDITABLE:
            return
        for path in Path(self.build_lib, NAMESPACE).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            try:
                new = namespaced(text)
            except ValueError as exc:
                raise SystemExit(f"setup.py: {path}: {exc}") from None
            if new != text:
                path.write_text(new, encoding="utf-8")


packages = find_packages(include=["pipeline*", "app*", "viewer*"])
package_dir = {f"{PREFIX}pipeline._resources": "resources"}  # its sub-folders follow
if not EDITABLE:
    package_dir.update({NAMESPACE: "packaging/namespace", **{f"{NAMESPACE}.{name}": name for name in TOP_LEVEL}})
    packages = [NAMESPACE] + [f"{NAMESPACE}.{name}" for name in packages]

setup(
    packages=packages + list(RESOURCE_DATA),
    package_dir=package_dir,
    package_data=RESOURCE_DATA,
    cmdclass={"build_py": BuildPy},
    entry_points={"console_scripts": [f"sispo = {PREFIX}app.cli:main"]},
)
