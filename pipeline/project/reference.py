"""Generate the project-file reference (``docs/project-file.md``) from the schema.

``python -m pipeline.project.reference > docs/project-file.md``; a test checks
the committed file is current, so the documentation cannot drift from the code.
"""

from __future__ import annotations

import sys
from typing import Any

from pydantic_core import PydanticUndefined

from .fields import Choices
from .schema import SCHEMA_VERSION, ProjectModel
from .validate import _submodel


def _choices(info) -> Choices | None:
    """The backend-registry choices of a name field (or of a list of names), if it has them."""
    found = list(info.metadata)
    for arg in getattr(info.annotation, "__args__", ()) or ():
        found += list(getattr(arg, "__metadata__", ()))
    return next((m for m in found if isinstance(m, Choices)), None)


def _default(info) -> str:
    if info.is_required():
        return "**required**"
    value: Any = info.default
    if value is PydanticUndefined and info.default_factory is not None:
        value = info.default_factory()
    if value is None:
        return "—"
    return f"`{value!r}`".replace("|", "\\|")


def render() -> str:
    """Markdown text of the reference."""
    lines = [
        "# Project file reference (`*.sispo`)",
        "",
        f"Generated from the schema (version {SCHEMA_VERSION}) by `python -m pipeline.project.reference`; do not edit.",
        "",
        "A project is TOML. `schema_version` comes first; every dimensional value is a string with a unit",
        "(`\"50 km\"`, `\"10 km/s\"`, `\"3.408 deg\"`), every date carries its time scale",
        "(`\"2017-08-15T12:00:00 TDB\"`; TDB, TT, UTC or TAI). Values are converted once to SI (m, s, rad).",
        "Fields marked *cosmetic* do not affect results and never invalidate the cache.",
        "",
    ]
    for section, sinfo in ProjectModel.model_fields.items():
        model = _submodel(sinfo.annotation)
        if model is None:
            continue
        lines += _table(section, model, "##")
    return "\n".join(lines)


def _table(path: str, model, level: str) -> list[str]:
    """A section's heading and key table, then one sub-heading per nested table (e.g. compression.downlink).

    Every heading and key row carries an ``<a id="dotted.path">`` anchor: the GUI's forms link each field
    to ``project-file.md#dotted.path`` (tests/test_gui_forms.py checks every such anchor exists).
    """
    lines = [f'{level} <a id="{path}"></a>[{path}]', "", (model.__doc__ or "").strip().splitlines()[0], "",
             "| key | default | description |", "|---|---|---|"]
    nested = []
    for name, info in model.model_fields.items():
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        desc = (info.description or "").replace("|", "\\|")
        if info.title:
            desc = f"**{info.title}.** {desc}".strip()
        if extra.get("affects_output") is False:
            desc = (desc + " *(cosmetic)*").strip()
        choices = _choices(info)
        if choices is not None:
            desc = (desc + " One of: " + ", ".join(f"`{c}`" for c in choices.values()) + ".").strip()
        sub = _submodel(info.annotation)
        if sub is not None:
            desc = (desc + f" See [{path}.{name}](#{path}.{name}).").strip()
            nested.append((f"{path}.{name}", sub))
        lines.append(f'| <a id="{path}.{name}"></a>`{name}` | {_default(info)} | {desc} |')
    lines.append("")
    for sub_path, sub in nested:
        lines += _table(sub_path, sub, level + "#")
    return lines


if __name__ == "__main__":
    sys.stdout.write(render())
