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
    title : str
        Short label: the schema's ``Field(title=...)`` when set, else the humanised name
        (``"rotation_period"`` -> ``"Rotation period"``).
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
    title: str = ""

    @property
    def name(self) -> str:
        """Last part of the path."""
        return self.path.rsplit(".", 1)[-1]

    @property
    def label(self) -> str:
        """What the form's label shows: the title, else the humanised field name."""
        return self.title or humanise(self.name)

    @property
    def units(self) -> list[str]:
        """Unit spellings of a quantity's dimension: the display unit first, then ASCII spellings, duplicates
        removed."""
        if not self.dimension:
            return []
        table = units._UNITS[self.dimension]
        listed = [u for u in table if u.isascii()] + [u for u in table if not u.isascii() and u not in ("µm", "μm", "µs", "µrad")]
        first = DISPLAY_UNITS.get(self.dimension)
        return [first] + [u for u in listed if u != first] if first in listed else listed

    @property
    def display_unit(self) -> str:
        """Unit a number typed without a written unit is taken in (degrees for angles, else SI)."""
        return self.units[0] if self.units else ""

    @property
    def si_unit(self) -> str:
        """SI unit of a quantity ('' for anything else): what the validated model holds."""
        return units.si_unit(self.dimension) if self.dimension else ""

    @property
    def help(self) -> str:
        """One line of help: the first sentence-line of the description."""
        return one_line(self.description)

    @property
    def anchor(self) -> str:
        """Anchor of the field in docs/project-file.md (``project-file.md#<anchor>``)."""
        return doc_anchor(self.path)

    def tooltip(self) -> str:
        """Rich-text tooltip: title and path, unit, the one-line help, the default, the docs anchor."""
        lines = [f"<b>{_html(self.label)}</b> <code>{_html(self.path)}</code>"]
        if self.dimension:
            lines.append(f"unit: {_html(self.display_unit)} (any {self.dimension} unit; held in SI as "
                         f"{_html(self.si_unit)})")
        elif self.kind == "choice":
            lines.append("one of: " + ", ".join(_html(str(c)) for c in self.choices))
        if self.help:
            lines.append(_html(self.help))
        if self.required:
            lines.append("required")
        elif self.default is not None and self.kind != "section":
            lines.append(f"default: {_html(format_value(self.default))}")
        lines.append(f"docs: project-file.md#{self.anchor}")
        return "<br>".join(lines)


#: Display unit of a dimension when it is not SI: angles are read and typed in degrees (the model still
#: holds radians, the unit conversion being done once by the validator).
DISPLAY_UNITS = {"angle": "deg", "angular_rate": "deg/s"}

#: Written units converted to the display unit when shown (the others, e.g. arcsec, are kept as written).
_CONVERT_SHOWN = {"angle": ("rad", "mrad", "urad", "µrad", "μrad"), "angular_rate": ("rad/s",)}


def humanise(name: str) -> str:
    """``"rotation_period"`` -> ``"Rotation period"``; single letters and mixed-case names (``"Omega"``,
    ``"M"``) are kept as written, since their case is their meaning."""
    if name in _GREEK:
        return _GREEK[name]
    if len(name) <= 2 or (name != name.lower()):
        return name
    words = [_ACRONYMS.get(w, w) for w in name.replace("_", " ").split()]
    return " ".join([words[0][:1].upper() + words[0][1:]] + words[1:]) if words else name


#: Field names that are Greek letters (``omega`` and ``Omega`` are different orbital elements).
_GREEK = {"omega": "ω", "Omega": "Ω", "mu": "μ", "alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ",
          "theta": "θ", "phi": "φ", "rho": "ρ", "sigma": "σ", "tau": "τ", "lambda_": "λ"}

#: Words of field names written as they are spoken (``pole_ra`` -> "Pole RA").
_ACRONYMS = {"ra": "RA", "dec": "Dec", "psf": "PSF", "qe": "QE", "rgb": "RGB", "rd": "RD", "mvs": "MVS",
             "sgbm": "SGBM", "oem": "OEM", "aem": "AEM", "spice": "SPICE", "gsd": "GSD", "sc": "S/C", "id": "ID",
             "utc": "UTC", "tdb": "TDB", "rms": "RMS", "ccsds": "CCSDS"}


def one_line(text: str) -> str:
    """First line of a description, cut after its first sentence when the line is long."""
    line = (text or "").strip().splitlines()[0].strip() if (text or "").strip() else ""
    if len(line) > 160:
        cut = re.search(r"(?<=[a-z0-9)\]])[.;:] ", line)
        if cut and cut.start() > 20:
            line = line[:cut.start() + 1]
    return line


def doc_anchor(path: str) -> str:
    """Anchor id of a field in docs/project-file.md (the dotted path, also used by the reference)."""
    return path


def shown_quantity(value: Any, spec: "FieldSpec") -> tuple[str, str]:
    """Number and unit a quantity editor shows for a written value: angles written in radians are shown in
    degrees (display only: the file keeps what was written until the field is edited)."""
    number, unit = split_quantity(value)
    if unit and unit in _CONVERT_SHOWN.get(spec.dimension, ()) and number:
        try:
            return convert_quantity(number, unit, spec.display_unit, spec.dimension), spec.display_unit
        except (ValueError, KeyError):
            pass
    return number, unit


def _html(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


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


def list_item_model(annotation) -> type[BaseModel] | None:
    """The table model of an array-of-tables annotation (``list[BodyModel]``: ``[[bodies]]``), else None."""
    annotation = _unwrap_optional(annotation)[0]
    if get_origin(annotation) in (list, tuple):
        args = [a for a in get_args(annotation) if a is not Ellipsis]
        if len(args) == 1 and isinstance(args[0], type) and issubclass(args[0], BaseModel):
            return args[0]
    return None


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
                      required=info.is_required(), optional=optional, title=info.title or "")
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
