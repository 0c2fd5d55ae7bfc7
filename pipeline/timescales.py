"""Dates with an explicit time scale, converted once to TDB.

A project writes dates as ``"2017-08-15T12:00:00 TDB"``; the scale suffix is
mandatory because 69 s of UTC/TDB confusion moves a near-Earth asteroid by
about a thousand kilometres. Conversion goes through astropy (imported lazily
so that ``import pipeline`` stays fast) with automatic downloads disabled:
leap seconds come from the bundled ``astropy-iers-data``.

The canonical internal value is a two-part Julian date in TDB
(``jd1`` integer-ish day, ``jd2`` fraction), as in SOFA/ERFA, which keeps
sub-microsecond precision; :meth:`Epoch.seconds_since` differences two of them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

SCALES = ("TDB", "TT", "UTC", "TAI")
DAY_S = 86400.0

_DATE_RE = re.compile(
    r"^\s*(\d{4}-\d{2}-\d{2})[T ](\d{2}:\d{2}(?::\d{2}(?:\.\d+)?)?)\s+([A-Za-z]+)\s*$"
)


class DateError(ValueError):
    """A date string could not be parsed; the message says what was expected."""


@dataclass(frozen=True)
class Epoch:
    """An instant as a two-part TDB Julian date.

    Attributes
    ----------
    jd1, jd2 : float
        TDB Julian date split for precision (``jd1 + jd2``).
    text : str
        The text the user wrote, kept for saving and display.
    """

    jd1: float
    jd2: float
    text: str

    def seconds_since(self, other: "Epoch") -> float:
        """TDB seconds from ``other`` to ``self``, differenced in two parts for precision."""
        return ((self.jd1 - other.jd1) + (self.jd2 - other.jd2)) * DAY_S

    def canonical(self) -> dict:
        """JSON-able canonical form (TDB two-part JD) for cache keys."""
        return {"tdb_jd1": self.jd1, "tdb_jd2": self.jd2}


def astropy_time():
    from astropy.time import Time
    from astropy.utils import iers

    iers.conf.auto_download = False  # no network at run time
    return Time


def parse_epoch(value: object) -> Epoch:
    """Parse ``"YYYY-MM-DDTHH:MM:SS[.f] SCALE"`` with SCALE in TDB, TT, UTC, TAI.

    Raises
    ------
    DateError
        When the text has no time scale, an unknown scale or an invalid date.
    """
    expected = "expected a date with time scale, e.g. '2017-08-15T12:00:00 TDB' (scales: " + ", ".join(
        SCALES
    ) + ")"
    if not isinstance(value, str):
        kind = "a TOML datetime has no time scale" if hasattr(value, "isoformat") else "not a string"
        raise DateError(f"{expected}; {kind}")
    match = _DATE_RE.match(value)
    if match is None:
        raise DateError(expected)
    day, clock, scale = match.groups()
    if scale.upper() not in SCALES:
        raise DateError(f"{expected}; unknown scale '{scale}'")
    if clock.count(":") == 1:
        clock += ":00"
    time_cls = astropy_time()
    try:
        t = time_cls(f"{day}T{clock}", format="isot", scale=scale.lower(), precision=9)
        tdb = t.tdb
    except Exception as exc:  # astropy raises several types for invalid dates
        raise DateError(f"{expected}; {str(exc).splitlines()[0]}") from None
    return Epoch(float(tdb.jd1), float(tdb.jd2), value.strip())


_LEAPS_READY = False


def _use_iers_leap_seconds() -> None:
    """Give ERFA the leap-second table of the bundled ``astropy-iers-data`` (ERFA's own ends in 2017).

    Done once; ``parse_epoch`` reads the same table through astropy, so the UTC a user types and the
    UTC the GUI shows agree.
    """
    global _LEAPS_READY
    if _LEAPS_READY:
        return
    import erfa
    from astropy.utils import iers

    iers.conf.auto_download = False  # no network at run time
    erfa.leap_seconds.update(iers.LeapSeconds.auto_open())
    _LEAPS_READY = True


def leap_seconds_expire() -> str:
    """The date (ISO) after which the leap-second table used for UTC is not known to be complete."""
    import erfa

    _use_iers_leap_seconds()
    return erfa.leap_seconds.expires.strftime("%Y-%m-%d")


def _texts(scale: str, digits: int, d1, d2) -> list[str]:
    import erfa

    year, month, day, hmsf = erfa.d2dtf(scale, digits, d1, d2)
    return [f"{y:04d}-{m:02d}-{d:02d} {t['h']:02d}:{t['m']:02d}:{t['s']:02d}.{t['f']:0{digits}d}"
            for y, m, d, t in zip(year, month, day, hmsf)]


def calendar_texts(jd1, jd2, digits: int = 3) -> tuple[list[str], list[str]]:
    """UTC and TDB calendar texts (``"YYYY-MM-DD hh:mm:ss.fff"``) of two-part TDB Julian dates.

    TDB -> TT by ERFA's ``dtdb`` at the geocentre (the periodic terms, up to 1.7 ms), TT -> TAI
    (32.184 s), TAI -> UTC by the leap-second table (a leap second reads ``23:59:60.xxx``). UTC is
    only defined from 1960; before 1972 its rate offsets come from ERFA's ``dat`` table.

    Parameters
    ----------
    jd1, jd2 : array_like
        TDB Julian date in two parts (the scene's ``tdb_jd1``, ``tdb_jd2``).
    digits : int
        Decimals of the second (3: milliseconds).

    Returns
    -------
    utc, tdb : list of str
        One text per date.
    """
    import warnings

    import erfa
    import numpy as np

    _use_iers_leap_seconds()
    jd1 = np.atleast_1d(np.asarray(jd1, dtype=np.float64))
    jd2 = np.atleast_1d(np.asarray(jd2, dtype=np.float64))
    tdb = _texts("TDB", digits, jd1, jd2)
    with warnings.catch_warnings():  # "dubious year": past the table's end, see leap_seconds_expire
        warnings.simplefilter("ignore", erfa.ErfaWarning)
        dtr = erfa.dtdb(jd1, jd2, 0.0, 0.0, 0.0, 0.0)  # geocentre: the UT-dependent terms vanish
        tt1, tt2 = erfa.tdbtt(jd1, jd2, dtr)
        tai1, tai2 = erfa.tttai(tt1, tt2)
        utc1, utc2 = erfa.taiutc(tai1, tai2)
        utc = _texts("UTC", digits, utc1, utc2)
    return utc, tdb
