"""Tests of xnav.io.events: real RXTE and NICER event files, synthetic Fermi/HXMT/OGIP
layouts, exact time conversion (checked with rational arithmetic), write/read round
trips (hypothesis), and the errors a user's bad file must produce."""

from __future__ import annotations

import shutil
from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from astropy.io import fits
from hypothesis import given, settings
from hypothesis import strategies as st

from xnav.errors import XnavError
from xnav.io.events import EventList, merge_gti, read_events, write_events
from xnav.io.fitsutil import TimeRef


def _exact_local(time_value: float, timezero: float, mjdi: int, mjdf_text: str, mjdref: int):
    """Seconds since ``mjdref`` of a file TIME, in exact rational arithmetic."""
    return (Fraction(time_value) + Fraction(timezero) + Fraction(Decimal(mjdf_text)) * 86400
            - (mjdref - mjdi) * 86400)


# ------------------------------------------------------------------------- real files
def test_rxte_events_real(rxte_events):
    raw = fits.getdata(rxte_events, "XTE_SE")
    hdr = fits.getheader(rxte_events, "XTE_SE")
    ev = read_events(rxte_events, apply_gti=False)
    assert len(ev) == 25828
    assert ev.mjdref == 55576  # 2011-01-15, the data's day, not RXTE's MJDREF 49353
    assert ev.meta["timesys"] == "TT" and ev.meta["timeref"] == "LOCAL"
    assert ev.meta["telescope"] == "XTE" and ev.meta["instrument"] == "PCA"
    assert ev.meta["timezero"] == pytest.approx(3.37842846)
    assert set(ev.columns) >= {"PHA", "PCUID"}
    # every time against exact rational arithmetic on the file's own keywords: the
    # conversion rounds once at the ~1e-11 s ulp of seconds-of-day, so 1e-10 s is the bound.
    mjdf_text = fits.getheader(rxte_events, "XTE_SE").cards["MJDREFF"].image.split("=")[1].split("/")[0]
    for k in (0, 1, 12345, 25827):
        exact = _exact_local(float(raw["TIME"][k]), hdr["TIMEZERO"], 49353, mjdf_text.strip(), 55576)
        assert abs(float(Fraction(ev.t[k]) - exact)) < 1e-10
    # the file spans TSTART-TSTOP = 3,510 s
    assert hdr["TSTOP"] - hdr["TSTART"] == pytest.approx(3510.0)
    assert ev.span[1] - ev.span[0] == pytest.approx(3510.0, abs=2.0)


def test_rxte_gti_applied(rxte_events):
    """The first GTI table starts 10 s after TSTART: the events before it go."""
    g = fits.getdata(rxte_events, 2)
    raw = fits.getdata(rxte_events, 1)["TIME"]
    inside = np.zeros(raw.size, bool)
    for a, b in zip(g["Start"], g["Stop"]):
        inside |= (raw >= a) & (raw <= b)
    ev = read_events(rxte_events)
    assert len(ev) == int(inside.sum()) == 25765
    assert ev.exposure == pytest.approx(float(np.sum(g["Stop"] - g["Start"])), abs=1e-6)
    assert np.all(ev.in_gti())
    assert ev.meta["gti_extension"] == "GTI"


def test_nicer_events_real(nicer_events):
    hdr = fits.getheader(nicer_events, "EVENTS")
    raw = fits.getdata(nicer_events, "EVENTS")["TIME"]
    ev = read_events(nicer_events)
    assert len(ev) == 9369
    assert ev.mjdref == 59132
    assert ev.meta["timezero"] == -1.0  # NICER's TIMEZERO must be applied
    assert ev.meta["ra_obj"] == pytest.approx(277.6702)
    assert ev.gti.shape == (2, 2)
    # exposure = ONTIME of the file (sum of the GTIs), to float rounding (1 us)
    assert ev.exposure == pytest.approx(hdr["ONTIME"], abs=1e-6)
    exact = _exact_local(float(raw[100]), -1.0, 56658, "0.000777592592592593", 59132)
    assert abs(float(Fraction(ev.t[100]) - exact)) < 1e-10
    assert {"PI", "PHA", "DET_ID"} <= set(ev.columns)


def test_require_local_refuses_barycentred(tmp_path, nicer_events):
    ev = read_events(nicer_events, require_local=True)  # LOCAL: accepted
    out = tmp_path / "bary.evt"
    write_events(out, ev, template=nicer_events, time=ev.t + 400.0, timesys="TDB",
                 gti=ev.gti + 400.0)
    back = read_events(out)
    assert back.meta["timesys"] == "TDB" and back.meta["timeref"] == "SOLARSYSTEM"
    assert np.max(np.abs(back.t - (ev.t + 400.0))) < 1e-7  # half ulp of TIME ~2e8 s is 1.5e-8
    with pytest.raises(XnavError, match="SOLARSYSTEM.*LOCAL"):
        read_events(out, require_local=True)


def test_template_keeps_other_columns(tmp_path, nicer_events):
    ev = read_events(nicer_events)
    sub = ev.select(ev.columns["PI"] > 100)
    phase = np.linspace(0.0, 0.999, len(sub))
    out = tmp_path / "phase.evt"
    write_events(out, sub, template=nicer_events, extra_columns={"PULSE_PHASE": phase})
    src = fits.getdata(nicer_events, "EVENTS")
    new = fits.getdata(out, "EVENTS")
    assert len(new) == len(sub)
    rows = sub.rows
    assert np.array_equal(new["TIME"], src["TIME"][rows])  # untouched, bit for bit
    assert np.array_equal(new["EVENT_FLAGS"], src["EVENT_FLAGS"][rows])  # bit columns
    assert np.allclose(new["DEADTIME"], src["DEADTIME"][rows], rtol=0, atol=7e-7)  # scaled B
    assert np.array_equal(new["PULSE_PHASE"], phase)
    assert fits.getheader(out, "EVENTS")["MJDREFI"] == 56658  # the file's own MJDREF
    assert len(fits.open(out)) == len(fits.open(nicer_events))


# ------------------------------------------------------------------- synthetic layouts
def _write_table(path, *, ext="EVENTS", cols=None, header=None, gti=None, gti_name="GTI",
                 gti_header=None):
    hdus = [fits.PrimaryHDU()]
    ev = fits.BinTableHDU.from_columns(cols, name=ext)
    for k, v in (header or {}).items():
        ev.header[k] = v
    hdus.append(ev)
    if gti is not None:
        g = fits.BinTableHDU.from_columns(
            [fits.Column("START", "D", array=gti[:, 0]), fits.Column("STOP", "D", array=gti[:, 1])],
            name=gti_name)
        for k, v in (gti_header or header or {}).items():
            g.header[k] = v
        hdus.append(g)
    fits.HDUList(hdus).writeto(path)
    return path


FERMI = {"TELESCOP": "GLAST", "INSTRUME": "LAT", "TIMESYS": "TT", "TIMEREF": "LOCAL",
         "MJDREFI": 51910, "MJDREFF": 7.428703703703703e-4, "TIMEUNIT": "s"}


def test_fermi_ft1_with_weights(tmp_path):
    t = 5.0e8 + np.sort(np.random.default_rng(1).uniform(0, 5000, 200))
    w = np.random.default_rng(2).uniform(0, 1, 200)
    cols = [fits.Column("TIME", "D", array=t), fits.Column("ENERGY", "E", array=np.full(200, 1e3)),
            fits.Column("PSRJ0030+0451", "E", array=w)]
    p = _write_table(tmp_path / "ft1.fits", cols=cols, header=FERMI,
                     gti=np.array([[5.0e8, 5.0e8 + 6000]]))
    ev = read_events(p, weight_column="psrj0030+0451")
    assert np.allclose(ev.columns["WEIGHT"], w.astype(np.float32))
    assert "ENERGY" in ev.columns
    exact = _exact_local(float(t[0]), 0.0, 51910, "7.428703703703703e-4", ev.mjdref)
    assert abs(float(Fraction(ev.t[0]) - exact)) < 1e-10
    with pytest.raises(XnavError, match="weight column 'NOPE'"):
        read_events(p, weight_column="NOPE")


def test_single_mjdref_parsed_from_text(tmp_path):
    """MJDREF as one float (51910.00074287037...) steps in 0.6 us as a float64: xnav reads
    the card's text, so the times agree with the MJDREFI+MJDREFF file to 1e-10 s."""
    t = np.array([5.0e8, 5.0e8 + 10.5])
    cols = [fits.Column("TIME", "D", array=t)]
    h = {k: v for k, v in FERMI.items() if not k.startswith("MJDREF")}
    p1 = _write_table(tmp_path / "a.fits", cols=cols, header=FERMI)
    p2 = tmp_path / "b.fits"
    prim = fits.PrimaryHDU()
    ev = fits.BinTableHDU.from_columns(cols, name="EVENTS")
    for k, v in h.items():
        ev.header[k] = v
    ev.header.append(fits.Card.fromstring("MJDREF  = 51910.0007428703703703 / Fermi"))
    fits.HDUList([prim, ev]).writeto(p2)
    a, b = read_events(p1), read_events(p2)
    assert a.mjdref == b.mjdref
    assert np.max(np.abs(a.t - b.t)) < 1e-10
    assert "no GTI table" in b.meta["notes"][0]
    # and as a string value
    p3 = tmp_path / "c.fits"
    ev.header["MJDREF"] = "51910.0007428703703703"
    fits.HDUList([fits.PrimaryHDU(), ev]).writeto(p3)
    assert np.max(np.abs(read_events(p3).t - a.t)) < 1e-10


def test_fortran_strings_and_split_timezero(tmp_path):
    """MJDREFF as a Fortran-style string ('...D-04') and TIMEZERO as TIMEZERI + TIMEZERF."""
    t = np.array([5.0e8, 5.0e8 + 1.0])
    h = {**FERMI, "MJDREFF": "7.428703703703703D-04", "TIMEZERI": 2, "TIMEZERF": 0.25}
    p = _write_table(tmp_path / "f.fits", cols=[fits.Column("TIME", "D", array=t)], header=h)
    ev = read_events(p)
    assert ev.meta["timezero"] == 2.25
    exact = _exact_local(float(t[0]), 2.25, 51910, "7.428703703703703e-4", ev.mjdref)
    assert abs(float(Fraction(ev.t[0]) - exact)) < 1e-10


@pytest.mark.parametrize("gti_name", ["STDGTI", "GTI0"])
def test_hxmt_layout_and_gti_names(tmp_path, gti_name):
    hx = {"TELESCOP": "HXMT", "INSTRUME": "HE", "TIMESYS": "TT", "MJDREFI": 55927,
          "MJDREFF": 7.6601852e-4, "TIMEZERO": 0.0}
    t = 1.8e8 + np.arange(0, 100.0, 0.5)
    cols = [fits.Column("Time", "D", array=t), fits.Column("PI", "I", array=np.arange(200) % 256),
            fits.Column("Det_ID", "B", array=np.arange(200) % 18)]
    p = _write_table(tmp_path / "he.fits", ext="Events", cols=cols, header=hx,
                     gti=np.array([[1.8e8, 1.8e8 + 50.0]]), gti_name=gti_name)
    ev = read_events(p)
    assert ev.meta["telescope"] == "HXMT" and ev.meta["instrument"] == "HE"
    assert len(ev) == 101  # 0.0 .. 50.0 inclusive in 0.5 s steps
    assert ev.meta["gti_extension"] == gti_name
    assert set(ev.columns) == {"PI", "DET_ID"}


def test_unsorted_events_sorted_with_rows(tmp_path):
    t = np.array([3.0, 1.0, 2.0]) + 1e6
    p = _write_table(tmp_path / "u.fits", cols=[fits.Column("TIME", "D", array=t),
                                               fits.Column("PI", "J", array=[30, 10, 20])],
                     header={**FERMI})
    ev = read_events(p)
    assert np.all(np.diff(ev.t) > 0)
    assert list(ev.columns["PI"]) == [10, 20, 30]
    assert list(ev.rows) == [1, 2, 0]


# --------------------------------------------------------------------- EventList itself
def test_eventlist_methods():
    ev = EventList(60000, np.arange(10.0), np.array([[0.5, 3.5], [3.0, 5.0], [8.0, 9.0]]),
                   {"PI": np.arange(10)})
    assert len(ev) == 10
    assert ev.exposure == pytest.approx(4.5 + 1.0)  # overlap counted once
    g = ev.apply_gti()
    assert list(g.t) == [1, 2, 3, 4, 5, 8, 9]
    assert list(g.columns["PI"]) == [1, 2, 3, 4, 5, 8, 9]
    assert g.span == (1.0, 9.0)
    s = ev.select(np.array([9, 0]))
    assert list(s.rows) == [9, 0]
    assert np.array_equal(merge_gti(np.array([[2, 3], [0, 1], [0.5, 2.5]])), [[0, 3]])
    with pytest.raises(ValueError):
        EventList(60000, np.arange(3.0), np.zeros((1, 2)), {"PI": np.arange(2)})


# ------------------------------------------------------------------ round trips (1 ns)
@settings(max_examples=200, deadline=None)
@given(mjdi=st.integers(40000, 70000),
       mjdf=st.floats(0.0, 0.999, allow_nan=False),
       timezero=st.floats(-100.0, 100.0, allow_nan=False),
       x=st.floats(0.0, 1.0e9, allow_nan=False))
def test_timeref_conversion_exact(mjdi, mjdf, timezero, x):
    """File TIME -> seconds since the data's day is within 1e-10 s of the exact rational
    value (one rounding of ~1e-11 s), and back within half an ulp of the file value."""
    ref = TimeRef(mjdi, float(Fraction(mjdf) * 86400), timezero, "TT", "LOCAL", "")
    day = ref.data_day(x)
    t = float(ref.to_local(np.array([x]), day)[0])
    exact = Fraction(x) + Fraction(timezero) + Fraction(ref.mjdf_s) - (day - mjdi) * 86400
    assert abs(float(Fraction(t) - exact)) < 1e-10
    assert -1.0 <= t < 86400.0 + 200.0
    back = float(ref.from_local(np.array([t]), day)[0])
    assert abs(back - x) <= np.spacing(x) + 1e-10


@settings(max_examples=25, deadline=None)
@given(mjdref=st.integers(45000, 70000),
       t=st.lists(st.floats(0.0, 3 * 86400.0, allow_nan=False), min_size=1, max_size=50))
def test_write_read_round_trip_1ns(tmp_path_factory, mjdref, t):
    t = np.sort(np.array(t))
    ev = EventList(mjdref, t, np.array([[t[0], t[-1]]]),
                   {"PI": np.arange(t.size, dtype=np.int16),
                    "DET_ID": (np.arange(t.size) % 18).astype(np.uint8)},
                   {"telescope": "HXMT", "instrument": "ME", "timesys": "TT"})
    out = tmp_path_factory.mktemp("rt") / "ev.fits"
    write_events(out, ev)
    back = read_events(out)
    shift = (back.mjdref - ev.mjdref) * 86400.0
    assert len(back) == len(ev)
    assert np.max(np.abs((back.t + shift) - ev.t)) < 1e-9
    assert np.array_equal(back.columns["PI"], ev.columns["PI"])
    assert back.meta["telescope"] == "HXMT" and back.meta["instrument"] == "ME"
    hdr = fits.getheader(out, "EVENTS")
    assert hdr["TIMEREF"] == "LOCAL" and hdr["TIMEZERO"] == 0.0 and hdr["MJDREFI"] == mjdref


def test_template_time_round_trip(tmp_path, rxte_events):
    """Replacing TIME in an RXTE file keeps its MJDREF (49353): the round trip is then
    limited by the float64 step of TIME ~5.4e8 s (6e-8 s), i.e. half of it at most."""
    ev = read_events(rxte_events)
    new_t = ev.t + np.random.default_rng(0).uniform(-0.01, 0.01, len(ev))
    out = tmp_path / "t.fits"
    write_events(out, ev, template=rxte_events, time=new_t, timesys="TDB", gti=ev.gti)
    assert fits.getheader(out, "XTE_SE")["MJDREFI"] == 49353
    back = read_events(out, apply_gti=False)
    # the jitter reorders a few events: read_events sorts them and says where they came from
    assert np.max(np.abs(back.t - new_t[back.rows])) <= 0.5 * np.spacing(5.4e8) + 1e-10


# -------------------------------------------------------------------------- bad input
def test_errors_name_the_file(tmp_path, rxte_events):
    with pytest.raises(XnavError, match="no such file"):
        read_events(tmp_path / "missing.fits")
    txt = tmp_path / "notfits.evt"
    txt.write_text("hello\n")
    with pytest.raises(XnavError, match="notfits.evt"):
        read_events(txt)
    trunc = tmp_path / "trunc.fits"
    trunc.write_bytes(rxte_events.read_bytes()[: 200_000])
    with pytest.raises(XnavError, match="trunc.fits"):
        read_events(trunc)


def test_errors_header_and_columns(tmp_path):
    cols = [fits.Column("TIME", "D", array=[1.0, 2.0])]
    p = _write_table(tmp_path / "utc.fits", cols=cols, header={**FERMI, "TIMESYS": "UTC"})
    with pytest.raises(XnavError, match="TIMESYS = 'UTC'"):
        read_events(p)
    p = _write_table(tmp_path / "nomjd.fits", cols=cols,
                     header={"TIMESYS": "TT", "TELESCOP": "X"})
    with pytest.raises(XnavError, match="MJDREF"):
        read_events(p)
    p = _write_table(tmp_path / "days.fits", cols=cols, header={**FERMI, "TIMEUNIT": "d"})
    with pytest.raises(XnavError, match="TIMEUNIT"):
        read_events(p)
    p = _write_table(tmp_path / "nosys.fits", cols=cols,
                     header={k: v for k, v in FERMI.items() if k != "TIMESYS"})
    with pytest.raises(XnavError, match="TIMESYS"):
        read_events(p)
    p = _write_table(tmp_path / "notime.fits", cols=[fits.Column("PI", "J", array=[1, 2])],
                     header=FERMI)
    with pytest.raises(XnavError, match="EVENTS table has no TIME"):
        read_events(p)
    p = _write_table(tmp_path / "nan.fits", cols=[fits.Column("TIME", "D", array=[1.0, np.nan])],
                     header=FERMI)
    with pytest.raises(XnavError, match="NaN"):
        read_events(p)


def test_write_errors_leave_nothing(tmp_path, nicer_events):
    ev = read_events(nicer_events)
    out = tmp_path / "x.evt"
    with pytest.raises(XnavError, match="values for"):
        write_events(out, ev, extra_columns={"PULSE_PHASE": np.zeros(3)})
    with pytest.raises(XnavError, match="times given"):
        write_events(out, ev, time=np.zeros(3))
    with pytest.raises(ValueError, match="pass gti="):
        write_events(out, ev, template=nicer_events, time=ev.t, timesys="TDB")
    with pytest.raises(XnavError, match="does not exist"):
        write_events(tmp_path / "nodir" / "x.evt", ev)
    other = tmp_path / "other.fits"
    shutil.copy(nicer_events, other)
    small = _write_table(tmp_path / "small.fits", cols=[fits.Column("TIME", "D", array=[1.0])],
                         header=FERMI)
    with pytest.raises(XnavError, match="do not come from this file"):
        write_events(out, ev, template=small)
    assert not out.exists()
    assert {p.name for p in tmp_path.iterdir()} == {"other.fits", "small.fits"}  # no temp files


def test_in_gti_matches_brute_force_for_sorted_and_unsorted_events():
    """The sorted fast path and the general path agree with a direct interval test."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(0, 50))
        t = np.sort(rng.uniform(0, 100, n))
        k = int(rng.integers(1, 6))
        g = np.sort(rng.uniform(0, 100, 2 * k)).reshape(k, 2)
        if n and rng.random() < 0.3:  # events exactly on GTI edges are inside
            g[0, 0], g[-1, 1] = t[0], t[-1]
        ref = np.array([np.any((x >= g[:, 0]) & (x <= g[:, 1])) for x in t], dtype=bool)
        ev = EventList(0, t, g, {}, {}, "x", np.arange(n))
        assert np.array_equal(ev.in_gti(), ref)
        rev = EventList(0, t[::-1].copy(), g, {}, {}, "x", np.arange(n))
        assert np.array_equal(rev.in_gti(), ref[::-1])
        kept = ev.apply_gti()
        assert np.array_equal(kept.t, t[ref])
