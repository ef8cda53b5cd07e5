"""Time scales: round trips to 1 ns (hypothesis) and known offsets."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from xnav.errors import XnavError
from xnav.time import (convert_to_tt, format_epoch, parse_epoch, rebase, tdb_minus_tt,
                       tdb_to_tt, tt_to_tdb, utc_to_tt)


@settings(max_examples=200, deadline=None)
@given(mjd=st.integers(40000, 70000), t=st.floats(-5 * 86400, 10 * 86400))
def test_tt_tdb_round_trip(mjd, t):
    back = tdb_to_tt(mjd, tt_to_tdb(mjd, np.array([t])))[0]
    assert abs(back - t) < 1e-9


@settings(max_examples=100, deadline=None)
@given(a=st.integers(40000, 70000), d=st.integers(-10, 10), t=st.floats(0, 86400))
def test_rebase_round_trip(a, d, t):
    # Within 10 days of the reference day seconds step in < 2e-10 s; rebasing to a day
    # years away would lose precision by construction (why mjdref must be near the data).
    b = a + d
    assert abs(rebase(rebase(t, a, b), b, a) - t) < 1e-9


def test_tdb_minus_tt_amplitude():
    # The annual term of TDB - TT is 1.657 ms; the total stays within +-1.7 ms.
    t = np.linspace(0, 365.25 * 86400, 2000)
    d = tdb_minus_tt(58000, t)
    assert 1.6e-3 < d.max() < 1.7e-3 and -1.7e-3 < d.min() < -1.6e-3


def test_tdb_matches_astropy():
    from astropy.time import Time

    t = np.array([0.0, 40000.0, 3e5])
    ours = tt_to_tdb(58000, t)
    ast = Time(np.full(3, 58000.0), t / 86400.0, format="mjd", scale="tt").tdb
    theirs = ((ast.jd1 - 2400000.5 - 58000.0) + ast.jd2) * 86400.0
    assert np.abs(ours - theirs).max() < 1e-9


def test_utc_leap_seconds():
    # 2017: TAI - UTC = 37 s, so TT - UTC = 69.184 s; 2015-06: 36 s.
    assert utc_to_tt(57999, np.array([0.0]))[0] == pytest.approx(69.184, abs=1e-12)
    assert utc_to_tt(57000, np.array([0.0]))[0] == pytest.approx(67.184, abs=1e-12)
    assert convert_to_tt(0, np.array([0.0]), "GPS")[0] == pytest.approx(51.184)


def test_parse_and_format_epoch():
    d, s = parse_epoch("2017-09-05T07:59:00")
    assert d == 58001 and s == pytest.approx(7 * 3600 + 59 * 60 + 69.184, abs=1e-9)
    assert format_epoch(d, s) == "2017-09-05T07:59:00.000"
    # an instant a few ns before midnight rounds into the next day, never to second 60
    assert format_epoch(d, 86400.0 + 69.184 - 3e-9) == "2017-09-06T00:00:00.000"
    d2, s2 = parse_epoch("MJD58001.5", scale="TT")
    assert (d2, s2) == (58001, 43200.0)
    for bad in ("2017-13-45", "yesterday", "MJDxyz", "2017-09-05T25:00:00"):
        with pytest.raises(XnavError):
            parse_epoch(bad)
    with pytest.raises(XnavError, match="unknown time scale"):
        convert_to_tt(0, 0.0, "TCG")
