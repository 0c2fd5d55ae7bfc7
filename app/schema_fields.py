"""What the forms need to know about schema fields, read from the pydantic models (no Qt).

:func:`describe_section` turns a section model into :class:`FieldSpec` rows: the
editor kind (check box, choice, quantity with a unit list, section, or a TOML value),
the description, the default and, for quantities, the dimension and its units, so
the forms are generated from the schema rather than written by hand.
"""

from __future__ import annotations

import inspect
import math
import re
import tomllib
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from pipeline import units

_NUMBER_UNIT = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(\S.*?)?\s*$")


@dataclass(frozen=True)
class FieldSpec:
    """One editable field of a schema section.

    Attributes
    ----------
    path : str
        Dotted path, e.g. ``"encounter.distance"``.
    kind : str
        ``"bool"``, ``"choice"``, ``"quantity"``, ``"section"`` or ``"value"`` (any TOML value).
    description : str
        Help text from the schema.
    default : Any
        Default as written in a file (``None`` when required or unset).
    required : bool
        True when the file must give the field.
    choices : tuple
        Allowed values of a ``"choice"`` field.
    dimension : str
        Unit dimension of a ``"quantity"`` (e.g. ``"length"``).
    optional : bool
        True when the field may be left out even though it has no default (``Optional``).
    children : tuple of FieldSpec
        Fields of a nested ``"section"``.
    """

    path: str
    kind: str
    description: str = ""
    default: Any = None
    required: bool = False
    choices: tuple = ()
    dimension: str = ""
    optional: bool = False
    children: tuple = field(default_factory=tuple)

    @property
    def name(self) -> str:
        """Last part of the path."""
        return self.path.rsplit(".", 1)[-1]

    @property
    def units(self) -> list[str]:
        """Unit spellings of a quantity's dimension (ASCII spellings first, duplicates removed)."""
        if not self.dimension:
            return []
        table = units._UNITS[self.dimension]
        return [u for u in table if u.isascii()] + [u for u in table if not u.isascii() and u not in ("µm", "μm", "µs", "µrad")]


def _dimension(metadata) -> str:
    """Dimension of a :func:`pipeline.project.fields.quantity` validator, '' for anything else."""
    for item in metadata:
        func = getattr(item, "func", None)
        if func is not None and func.__qualname__.startswith("quantity."):
            return inspect.getclosurevars(func).nonlocals.get("dimension", "")
    return ""


def _registry_choices(info):
    from pipeline.project.fields import Choices

    return next((m for m in info.metadata if isinstance(m, Choices)), None)


def _unwrap_optional(annotation) -> tuple[Any, bool]:
    if get_origin(annotation) is typing.Union:
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return annotation, False


def _default(info) -> Any:
    if info.default is not PydanticUndefined:
        value = info.default
    elif info.default_factory is not None:
        value = info.default_factory()
    else:
        return None
    if isinstance(value, BaseModel):
        return None
    return list(value) if isinstance(value, tuple) else value


def describe_section(model: type[BaseModel], prefix: str) -> list[FieldSpec]:
    """Field specifications of a section model, in schema order.

    Parameters
    ----------
    model : type
        A :class:`pipeline.project.schema.Section` subclass (or ``Optional[...]`` of one).
    prefix : str
        Dotted path of the section (e.g. ``"compression"``).
    """
    if not isinstance(model, type):  # an Optional section ([orbit], [encounter]: fly-by scenes only)
        model = _unwrap_optional(model)[0]
    specs = []
    for name, info in model.model_fields.items():
        path = f"{prefix}.{name}"
        annotation, optional = _unwrap_optional(info.annotation)
        common = dict(description=info.description or "", default=_default(info),
                      required=info.is_required(), optional=optional)
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            specs.append(FieldSpec(path, "section", children=tuple(describe_section(annotation, path)), **common))
        elif annotation is bool:
            specs.append(FieldSpec(path, "bool", **common))
        elif get_origin(annotation) is Literal:
            specs.append(FieldSpec(path, "choice", choices=get_args(annotation), **common))
        elif _registry_choices(info) is not None:  # backend names: whatever the registry holds now
            specs.append(FieldSpec(path, "choice", choices=_registry_choices(info).values(), **common))
        else:
            metadata = list(info.metadata) + list(getattr(annotation, "__metadata__", ()))
            dimension = _dimension(metadata)
            specs.append(FieldSpec(path, "quantity" if dimension else "value", dimension=dimension, **common))
    return specs


def split_quantity(text: Any) -> tuple[str, str]:
    """``"20 km"`` -> ``("20", "km")``; anything else -> ``(str(text), "")``."""
    if isinstance(text, str):
        match = _NUMBER_UNIT.match(text)
        if match:
            return match.group(1), match.group(2) or ""
    return ("" if text is None else str(text)), ""


def convert_quantity(number: str, unit: str, new_unit: str, dimension: str) -> str:
    """The number that expresses ``number unit`` in ``new_unit`` (shortest exact-looking form)."""
    table = units._UNITS[dimension]
    value = float(number) * table[unit] / table[new_unit]
    text = f"{value:.12g}"
    return text if math.isfinite(value) else number


def format_value(value: Any) -> str:
    """TOML inline text of a value (what a ``"value"`` editor shows)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    if isinstance(value, dict):
        return _inline(value)
    return "" if value is None else repr(value) if isinstance(value, float) else str(value)


def _inline(value: Any) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_inline(v)}" for k, v in value.items()) + " }"
    return format_value(value)


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _inline(key)


def parse_value(text: str) -> Any:
    """A TOML value from editor text; text that is not a TOML value is taken as a string.

    ``"4"`` -> 4, ``"0.15"`` -> 0.15, ``"[0.9, 0.8]"`` -> list, ``"auto"`` -> ``"auto"``.
    """
    stripped = text.strip()
    try:
        return tomllib.loads(f"v = {stripped}")["v"]
    except tomllib.TOMLDecodeError:
        return stripped
