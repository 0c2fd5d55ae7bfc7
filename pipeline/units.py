"""Parsing of quantities with explicit units into canonical SI float64.

Project files carry every dimensional value as a string such as ``"50 km"``,
``"10 km/s"`` or ``"3.408 deg"``. This module converts such a string once, at
the boundary, into a plain float in SI units (m, s, rad, m/s, ...). The unit
table is small and explicit on purpose: a value with a unit of the wrong kind
(``"50 kg"`` for a distance) or without a unit (``"50"``) is rejected with a
message that names what was expected.

Exact definitions used: 1 au = 149 597 870 700 m (IAU 2012 B2),
1 deg = pi/180 rad, 1 d = 86 400 s.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

AU_M = 149_597_870_700.0
DEG = math.pi / 180.0

# dimension -> {unit spelling: factor to SI}
_UNITS: dict[str, dict[str, float]] = {
    "length": {
        "m": 1.0, "km": 1e3, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6,
        "μm": 1e-6, "nm": 1e-9, "au": AU_M, "AU": AU_M,
    },
    "speed": {"m/s": 1.0, "km/s": 1e3, "km/h": 1e3 / 3600.0, "au/d": AU_M / 86400.0},
    "time": {
        "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9, "min": 60.0,
        "h": 3600.0, "d": 86400.0,
    },
    "angle": {
        "rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "µrad": 1e-6, "deg": DEG,
        "arcmin": DEG / 60.0, "arcsec": DEG / 3600.0,
    },
    "angular_rate": {"rad/s": 1.0, "deg/s": DEG, "deg/d": DEG / 86400.0, "arcsec/s": DEG / 3600.0},
    "gm": {"m3/s2": 1.0, "km3/s2": 1e9, "m^3/s^2": 1.0, "km^3/s^2": 1e9},
    "electrons": {"e-": 1.0, "ke-": 1e3},
    "electron_rate": {"e-/s": 1.0},
    "gain": {"e-/ADU": 1.0, "e-/DN": 1.0},
    "adu": {"ADU": 1.0, "DN": 1.0},
    "pixels": {"px": 1.0},
    "data": {"bit": 1.0, "kbit": 1e3, "Mbit": 1e6, "Gbit": 1e9, "B": 8.0, "kB": 8e3, "MB": 8e6, "GB": 8e9},
}

_EXAMPLES = {
    "length": "50 km", "speed": "10 km/s", "time": "120 s", "angle": "3.408 deg",
    "angular_rate": "0.1 deg/s", "gm": "1.32712440018e20 m3/s2", "electrons": "10 e-",
    "electron_rate": "0.5 e-/s", "gain": "2 e-/ADU", "adu": "100 ADU", "pixels": "16 px", "data": "200 Mbit",
}

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_QUANTITY_RE = re.compile(rf"^\s*({_NUMBER})\s*([^\s\d+-].*?)?\s*$")


class UnitError(ValueError):
    """A quantity string could not be converted; the message says what was expected."""


@dataclass(frozen=True)
class Bound:
    """An optional numeric bound on a converted SI value."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def describe(self, unit: str) -> str:
        """Return e.g. ``'> 0 m'`` for use in error messages."""
        parts = []
        for sym, val in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le)):
            if val is not None:
                parts.append(f"{sym} {val:g} {unit}".strip())
        return " and ".join(parts)

    def holds(self, x: float) -> bool:
        """True when ``x`` satisfies every bound that is set."""
        return not (
            (self.gt is not None and not x > self.gt)
            or (self.ge is not None and not x >= self.ge)
            or (self.lt is not None and not x < self.lt)
            or (self.le is not None and not x <= self.le)
        )


def si_unit(dimension: str) -> str:
    """Return the canonical SI unit spelling for ``dimension``."""
    for unit, factor in _UNITS[dimension].items():
        if factor == 1.0:
            return unit
    raise KeyError(dimension)


def example(dimension: str) -> str:
    """Return an example quantity string for ``dimension``."""
    return _EXAMPLES[dimension]


def _expected(dimension: str, bound: Bound | None) -> str:
    name = dimension.replace("_", " ")
    article = "an" if name[0] in "aeiou" else "a"
    text = f"expected {article} {name} with unit (e.g. '{example(dimension)}'; units: " + ", ".join(
        dict.fromkeys(_UNITS[dimension])
    ) + ")"
    if bound is not None and bound.describe(si_unit(dimension)):
        text += f", value {bound.describe(si_unit(dimension))}"
    return text


def parse_quantity(value: object, dimension: str, bound: Bound | None = None) -> float:
    """Convert a quantity string to an SI float64.

    Parameters
    ----------
    value : str
        Text such as ``"50 km"``; bare numbers are rejected because the unit
        would be a guess.
    dimension : str
        One of the keys of the unit table (``"length"``, ``"speed"``, ...).
    bound : Bound, optional
        Range the SI value must lie in.

    Returns
    -------
    float
        The value in SI units.

    Raises
    ------
    UnitError
        With a one-line message naming what was expected.
    """
    if dimension not in _UNITS:
        raise KeyError(f"unknown dimension {dimension!r}")
    if isinstance(value, bool) or not isinstance(value, str):
        raise UnitError(_expected(dimension, bound) + "; a bare number has no unit")
    match = _QUANTITY_RE.match(value)
    if match is None or match.group(2) is None:
        raise UnitError(_expected(dimension, bound))
    number, unit = match.group(1), match.group(2)
    factor = _UNITS[dimension].get(unit)
    if factor is None:
        raise UnitError(_expected(dimension, bound) + f"; got unit '{unit}'")
    si = float(number) * factor
    if not math.isfinite(si):
        raise UnitError(_expected(dimension, bound) + "; value is not finite")
    if bound is not None and not bound.holds(si):
        raise UnitError(_expected(dimension, bound))
    return si
