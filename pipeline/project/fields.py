"""Annotated pydantic field types that convert unit strings to SI floats.

Each factory returns an ``Annotated`` type whose validator calls
:func:`pipeline.units.parse_quantity` (or :func:`pipeline.timescales.parse_epoch`)
so a validated model holds plain float64 SI values and :class:`Epoch` objects.
Fields that do not change any stage output (labels, colours, output folder)
are marked with :func:`cosmetic` and left out of cache keys.
"""

from __future__ import annotations

import difflib
import math
from typing import Annotated, Any

from pydantic import BeforeValidator, Field, PlainSerializer

from ..timescales import Epoch, parse_epoch
from ..units import Bound, parse_quantity, si_unit

COSMETIC = {"affects_output": False}


def cosmetic(default: Any, description: str = "") -> Any:
    """A field with ``default`` that does not affect any stage output (excluded from cache keys)."""
    return Field(default=default, description=description, json_schema_extra=COSMETIC)


class Choices:
    """Field metadata: the allowed names come from a backend registry, read when a value is validated
    (so a backend registered later, by a test or a plug-in file, is accepted) and by the GUI's forms."""

    def __init__(self, registry, extra: tuple[str, ...] = ()):
        self.registry = registry
        self.extra = tuple(extra)

    def values(self) -> tuple[str, ...]:
        """The allowed names: the fixed ``extra`` ones (e.g. ``"none"``) first, then the registry's."""
        return self.extra + tuple(n for n in self.registry.names() if n not in self.extra)


def backend_name(registry, extra: tuple[str, ...] = ()):
    """Annotated ``str`` type: the name of a backend in ``registry`` (or one of ``extra``)."""
    choices = Choices(registry, extra)

    def _check(value: Any) -> str:
        if value in choices.extra:
            return value
        if not isinstance(value, str) or value not in registry:
            known = choices.values()
            near = difflib.get_close_matches(str(value), known, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ValueError(f"unknown {registry.kind} {value!r}{hint} (known: {', '.join(known)})")
        return value

    return Annotated[str, BeforeValidator(_check), choices]


def quantity(dimension: str, *, gt=None, ge=None, lt=None, le=None, nonzero: bool = False,
             sane: tuple[float, float, str] | None = None):
    """Annotated float type parsed from ``"<number> <unit>"`` text into SI.

    Parameters
    ----------
    dimension : str
        Unit table key, e.g. ``"length"``.
    gt, ge, lt, le : float, optional
        Bounds on the SI value.
    nonzero : bool
        Reject exactly zero (used where a sign is meaningful, e.g. semi-major axis).
    sane : (low, high, reason), optional
        The physically meaningful range of the SI value and why: a finite value outside it
        (``1e300 km``, ``1e-320 mm``) is refused with the range and the reason instead of
        reaching a stage that would overflow or divide by it.
    """
    bound = Bound(gt=gt, ge=ge, lt=lt, le=le)

    def _parse(value: Any) -> float:
        si = parse_quantity(value, dimension, bound)
        if nonzero and si == 0.0:
            raise ValueError(f"expected a non-zero {dimension}")
        if sane is not None and not sane[0] <= abs(si) <= sane[1]:
            unit = si_unit(dimension)
            raise ValueError(f"expected {sane[0]:g} {unit} to {sane[1]:g} {unit}{' in magnitude' if nonzero else ''}: "
                             f"{sane[2]}")
        return si

    return Annotated[float, BeforeValidator(_parse)]


def number(*, gt=None, ge=None, lt=None, le=None):
    """Annotated dimensionless float: accepts TOML integers and floats, never strings or booleans."""
    bound = Bound(gt=gt, ge=ge, lt=lt, le=le)

    def _parse(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError("expected a plain number (dimensionless, no quotes)" + _range(bound))
        x = float(value)
        if not math.isfinite(x) or not bound.holds(x):
            raise ValueError("expected a finite number" + _range(bound))
        return x

    return Annotated[float, BeforeValidator(_parse)]


def integer(*, ge=None, le=None):
    """Annotated strict integer with an inclusive range."""
    bound = Bound(ge=ge, le=le)

    def _parse(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError("expected an integer" + _range(bound))
        if not bound.holds(value):
            raise ValueError("expected an integer" + _range(bound))
        return value

    return Annotated[int, BeforeValidator(_parse)]


def _range(bound: Bound) -> str:
    text = bound.describe("")
    return f" {text}" if text else ""


def _serialize_epoch(value: Epoch) -> dict:
    return value.canonical()


EpochField = Annotated[Epoch, BeforeValidator(parse_epoch), PlainSerializer(_serialize_epoch)]

Length = quantity("length", gt=0.0)
Speed = quantity("speed", gt=0.0)
Duration = quantity("time", gt=0.0)
Angle = quantity("angle")
Inclination = quantity("angle", ge=0.0, le=math.pi)
Latitude = quantity("angle", ge=-math.pi / 2, le=math.pi / 2)
Electrons = quantity("electrons", ge=0.0)
