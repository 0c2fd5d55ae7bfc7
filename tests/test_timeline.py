"""Calendar readout of the timeline: UTC and TDB of each frame, checked against astropy to 1 ms."""

from __future__ import annotations

from datetime import datetime

import numpy as np
import pytest

from pipeline.timescales import astropy_time, calendar_texts, leap_seconds_expire

# UTC instants around the 2016-12-31 leap second (23:59:60 exists), an ordinary date, the 1990s, and the
# quick example's encounter year
UTC_EPOCHS = ["2016-12-31T23:59:59.250", "2016-12-31T23:59:60.250", "2016-12-31T23:59:60.999",
              "2017-01-01T00:00:00.250", "2017-08-15T11:58:50.816", "1994-06-30T23:59:60.500",
              "2005-03-01T06:30:00.000", "2026-12-22T05:30:00.125"]


def _seconds(text: str) -> float:
    """Seconds of a 'YYYY-MM-DD hh:mm:ss.fff' text since 2000-01-01 counted on the clock face.

    A leap second (ss = 60) is counted as the 61st second of its minute, so that 23:59:60.5 and
    00:00:00.5 compare one second apart as both texts say.
    """
    day, clock = text.replace("T", " ").split(" ")
    h, m, s = clock.split(":")
    base = datetime.fromisoformat(day) - datetime(2000, 1, 1)
    return base.days * 86400.0 + int(h) * 3600 + int(m) * 60 + float(s)


@pytest.mark.parametrize("utc", UTC_EPOCHS)
def test_utc_and_tdb_texts_agree_with_astropy_to_a_millisecond(utc):
    Time = astropy_time()
    t = Time(utc, format="isot", scale="utc", precision=6)
    tdb = t.tdb
    utc_text, tdb_text = calendar_texts(tdb.jd1, tdb.jd2)
    assert abs(_seconds(utc_text[0]) - _seconds(utc)) <= 1e-3, (utc_text, utc)
    assert abs(_seconds(tdb_text[0]) - _seconds(tdb.isot)) <= 1e-3, (tdb_text, tdb.isot)


def test_leap_second_reads_60_and_tdb_runs_on():
    """Across the 2016 leap second UTC shows 23:59:60 while TDB advances evenly (no jump)."""
    Time = astropy_time()
    start = Time("2016-12-31T23:59:58.500", scale="utc").tdb
    steps = np.arange(5) * 0.5  # TDB seconds
    utc, tdb = calendar_texts(np.full(5, start.jd1), start.jd2 + steps / 86400.0)
    assert [u[11:] for u in utc] == ["23:59:58.500", "23:59:59.000", "23:59:59.500", "23:59:60.000",
                                     "23:59:60.500"]
    assert np.allclose(np.diff([_seconds(x) for x in tdb]), 0.5, atol=1e-3)
    later, _ = calendar_texts(start.jd1, start.jd2 + 2.5 / 86400.0)
    assert later[0] == "2017-01-01 00:00:00.000"


def test_utc_is_not_tdb_minus_a_constant():
    """UTC = TDB - 32.184 s - (TAI-UTC) - periodic terms: 69.18 s in 2017, 64.18 s in 2000."""
    Time = astropy_time()
    for utc, offset in (("2017-08-15T12:00:00", 69.184), ("2000-06-01T00:00:00", 64.184)):
        tdb = Time(utc, scale="utc").tdb
        utc_text, tdb_text = calendar_texts(tdb.jd1, tdb.jd2)
        assert abs(_seconds(tdb_text[0]) - _seconds(utc_text[0]) - offset) < 2e-3  # |TDB-TT| < 1.7 ms
    assert leap_seconds_expire() >= "2026-01-01"  # the bundled table, not ERFA's own (ends 2017)


def test_timeline_shows_the_frame_clock(qtbot):
    """The widget shows frame k's UTC and TDB, and follows the slider."""
    pytest.importorskip("PySide6")
    from app.timeline import Timeline

    Time = astropy_time()
    t0 = Time("2016-12-31T23:59:58.000", scale="utc").tdb
    steps = np.arange(6, dtype=float)  # one frame per TDB second across the leap second
    line = Timeline()
    qtbot.addWidget(line)
    line.set_clock(np.full(6, t0.jd1), t0.jd2 + steps / 86400.0)
    line.set_count(6, 0)
    # TAI-UTC was 36 s before the leap second: TDB = UTC + 68.184 s (+ periodic terms below 2 ms)
    assert line.clock.text() == line.clock_text(0)
    assert line.clock.text().startswith("UTC 2016-12-31 23:59:58.000  ·  TDB 2017-01-01 00:01:06.18")
    line.slider.setValue(2)
    assert line.clock.text().startswith("UTC 2016-12-31 23:59:60.000")
    line.step(1)
    assert line.clock.text().startswith("UTC 2017-01-01 00:00:00.000  ·  TDB 2017-01-01 00:01:09.18")
    line.set_count(3, 0)  # another scene with other frames: no stale times shown
    assert line.clock.text() == ""
