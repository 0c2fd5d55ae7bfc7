"""Quantity and date parsing at the project boundary (reference values: IAU 2012 B2 au, SI prefixes)."""

import math

import pytest

from pipeline.timescales import DateError, parse_epoch
from pipeline.units import AU_M, Bound, UnitError, parse_quantity


@pytest.mark.parametrize("text,dim,si", [
    ("50 km", "length", 5e4), ("3.45 um", "length", 3.45e-6), ("3.45 µm", "length", 3.45e-6),
    ("1.644641475071416 au", "length", 1.644641475071416 * AU_M), ("10 km/s", "speed", 1e4),
    ("120 s", "time", 120.0), ("2.26 h", "time", 2.26 * 3600), ("1 ms", "time", 1e-3),
    ("180 deg", "angle", math.pi), ("3600 arcsec", "angle", math.pi / 180), ("-1e-3 rad", "angle", -1e-3),
    ("1.32712440018e20 m3/s2", "gm", 1.32712440018e20), ("20 ke-", "electrons", 2e4),
])
def test_parse_quantity_to_si(text, dim, si):
    assert parse_quantity(text, dim) == pytest.approx(si, rel=1e-15)


@pytest.mark.parametrize("value,why", [
    ("50", "unit"), (50, "bare number"), ("50 kg", "got unit 'kg'"), ("km", "expected"), ("", "expected"),
    (True, "bare number"), ("1e400 km", "not finite"), ("5 0 km", "expected"),
])
def test_parse_quantity_rejects(value, why):
    with pytest.raises(UnitError, match=why):
        parse_quantity(value, "length")


def test_bounds_reject_negative_distance():
    with pytest.raises(UnitError, match="> 0 m"):
        parse_quantity("-50 km", "length", Bound(gt=0))


def test_epoch_needs_time_scale_and_converts_utc():
    tdb = parse_epoch("2017-08-15T12:00:00 TDB")
    assert (tdb.jd1 + tdb.jd2) == 2457981.0
    utc = parse_epoch("2017-08-15T12:00:00 UTC")
    # TDB - UTC in 2017 = 37 s leap seconds + 32.184 s (TT - TAI) + periodic term of < 2 ms (USNO circular 179)
    assert utc.seconds_since(tdb) == pytest.approx(69.184, abs=2e-3)
    for bad in ("2017-08-15T12:00:00", "2017-08-15T12:00:00 XYZ", "2017-13-15T12:00:00 TDB", "yesterday TDB"):
        with pytest.raises(DateError):
            parse_epoch(bad)
