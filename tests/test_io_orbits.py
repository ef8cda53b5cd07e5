"""Tests of xnav.io.orbits: the real RXTE FPorbit and NICER .orb files, FT2/HXMT/OEM
layouts built from the real RXTE samples, writers read back, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from astropy.io import fits
from hypothesis import given, settings
from hypothesis import strategies as st

from xnav.constants import GM_EARTH_M3_S2, TT_MINUS_TAI_S
from xnav.errors import XnavError
from xnav.io.fitsutil import TimeRef
from xnav.io.orbits import (_iso_epochs, _oem_epoch, derive_velocity, detect_format, read_orbit,
                            write_oem, write_orbit_fits)
from xnav.time import tai_minus_utc, to_mjd
from xnav.trajectory import Trajectory


# ------------------------------------------------------------------------- real files
def test_rxte_fporbit_real(rxte_orbit):
    tr = read_orbit(rxte_orbit)
    assert detect_format(rxte_orbit) == "fporbit"
    assert tr.t.size == 2041
    assert tr.mjdref == 55576
    assert np.allclose(np.diff(tr.t), 60.0)
    # 34 h from 2011-01-15T00:01:06 TT (TIME 537667206 + MJDREFF*86400 = 60.184 s)
    assert tr.t[0] == pytest.approx((537667206.0 - 6223 * 86400) + 0.000696574074 * 86400, abs=1e-9)
    assert tr.t[-1] - tr.t[0] == pytest.approx(34 * 3600.0)
    radius = np.linalg.norm(tr.r, axis=1)
    # RXTE in January 2011: near-circular, ~470-490 km above the equatorial radius
    assert 6.84e6 < radius.min() and radius.max() < 6.87e6
    speed = np.linalg.norm(tr.v, axis=1)
    # the vis-viva speed of a near-circular orbit at that radius, to 0.3 %
    assert np.allclose(speed, np.sqrt(GM_EARTH_M3_S2 / radius), rtol=3e-3)


def test_rxte_hermite_against_samples(rxte_orbit):
    """Drop every other sample (120 s spacing) and Hermite-interpolate them back.

    The cubic Hermite error at mid-interval is h^4/384 |r''''| ~ h^4 w^4 r / 384 = 5.7 m for
    h = 120 s, w = 2 pi / 94.5 min, r = 6860 km; J2 and drag add a few per cent. Linear
    interpolation would be off by h^2 w^2 r / 8 = 15 km. Velocities: h^3 w^4 r / 24 ~ 0.6 m/s.
    """
    tr = read_orbit(rxte_orbit)
    even = Trajectory(tr.mjdref, tr.t[::2], tr.r[::2], tr.v[::2], source="even samples")
    r, v = even.interpolate(tr.t[1:-1:2])
    dr = np.linalg.norm(r - tr.r[1:-1:2], axis=1)
    dv = np.linalg.norm(v - tr.v[1:-1:2], axis=1)
    assert dr.max() < 7.0 and dv.max() < 0.8
    assert dr.max() > 1.0  # the test can see an interpolation error of that size


def test_derived_velocities_match_file(rxte_orbit):
    """Velocities derived from the FPorbit positions alone (quintic spline, 60 s) agree with
    the file's velocities: measured 0.6 mm/s inside, 1.2 mm/s at the ends; 5 mm/s bound."""
    tr = read_orbit(rxte_orbit)
    v = derive_velocity(tr.t, tr.r)
    err = np.linalg.norm(v - tr.v, axis=1)
    assert err.max() < 5e-3
    # splitting at gaps: remove 20 samples; both segments still good
    keep = np.r_[0:1000, 1020:2041]
    v2 = derive_velocity(tr.t[keep], tr.r[keep], max_gap=600.0)
    assert np.linalg.norm(v2 - tr.v[keep], axis=1).max() < 5e-3


def test_nicer_orb_real(nicer_orbit):
    tr = read_orbit(nicer_orbit)
    assert tr.t.size == 129 and tr.mjdref == 59132
    assert np.allclose(np.diff(tr.t), 10.0)
    radius = np.linalg.norm(tr.r, axis=1)
    assert 6.78e6 < radius.min() and radius.max() < 6.81e6  # the ISS, ~420 km
    assert tr.meta["telescope"] == "NICER"
    # 2020-10-10T18:31:12.540752 TT (TIME 213820205.356752 + 67.184 s)
    assert tr.t[0] == pytest.approx(213820205.3567523 + 67.184 - (59132 - 56658) * 86400, abs=1e-6)


# --------------------------------------------------------------- layouts from real data
def _hxmt_file(path, tr, cols_pos, cols_vel, pos_unit, vel_unit, ext="Orbit", extra=None):
    scale_p = 1000.0 if pos_unit == "km" else 1.0
    scale_v = 1000.0 if vel_unit == "km/s" else 1.0
    cols = [fits.Column("TIME", "D", unit="s", array=tr.t + 3600.0)]
    for k, n in enumerate(cols_pos):
        cols.append(fits.Column(n, "D", unit=pos_unit, array=tr.r[:, k] / scale_p))
    for k, n in enumerate(cols_vel):
        cols.append(fits.Column(n, "D", unit=vel_unit, array=tr.v[:, k] / scale_v))
    h = fits.BinTableHDU.from_columns(cols + (extra or []), name=ext)
    h.header["MJDREFI"] = tr.mjdref
    h.header["MJDREFF"] = 0.0
    h.header["TIMESYS"] = "TT"
    h.header["TELESCOP"] = "HXMT"
    fits.HDUList([fits.PrimaryHDU(), h]).writeto(path)
    return path


@pytest.mark.parametrize("pos,vel,pu,vu", [
    (("X", "Y", "Z"), ("VX", "VY", "VZ"), "m", "m/s"),
    (("X_J2000", "Y_J2000", "Z_J2000"), ("VX_J2000", "VY_J2000", "VZ_J2000"), "km", "km/s"),
    (("POS_X", "POS_Y", "POS_Z"), ("VEL_X", "VEL_Y", "VEL_Z"), "m", "km/s"),
])
def test_hxmt_layouts(tmp_path, rxte_orbit, pos, vel, pu, vu):
    tr = read_orbit(rxte_orbit)
    p = _hxmt_file(tmp_path / "orbit.fits", tr, pos, vel, pu, vu)
    assert detect_format(p) == "hxmt"
    back = read_orbit(p)
    assert back.mjdref == tr.mjdref
    assert np.max(np.abs(back.t - (tr.t + 3600.0))) < 1e-9
    # km -> m by one multiplication: a few ulp of 7e6 m (1e-9 m each)
    assert np.max(np.abs(back.r - tr.r)) < 1e-6
    assert np.max(np.abs(back.v - tr.v)) < 1e-9


def test_hxmt_without_velocity_columns_derives_them(tmp_path, rxte_orbit):
    tr = read_orbit(rxte_orbit)
    p = _hxmt_file(tmp_path / "pos.fits", tr, ("X", "Y", "Z"), (), "m", "m/s")
    back = read_orbit(p)
    assert np.linalg.norm(back.v - tr.v, axis=1).max() < 5e-3  # as test_derived_velocities
    assert any("derived" in n for n in back.meta["notes"])


def test_fermi_ft2_from_real_positions(tmp_path, rxte_orbit):
    """The RXTE positions in Fermi's FT2 layout (SC_DATA, START/STOP, SC_POSITION, Fermi
    MJDREF): times land where they were (< 1 ns) and the derived velocities match the
    file's own to 5 mm/s."""
    tr = read_orbit(rxte_orbit)
    ref = TimeRef(51910, 7.428703703703703e-4 * 86400, 0.0, "TT", "LOCAL", "")
    start = ref.from_local(tr.t, tr.mjdref)
    cols = [fits.Column("START", "D", unit="s", array=start),
            fits.Column("STOP", "D", unit="s", array=start + 60.0),
            fits.Column("SC_POSITION", "3D", unit="m", array=tr.r)]
    h = fits.BinTableHDU.from_columns(cols, name="SC_DATA")
    h.header.update({"MJDREFI": 51910, "MJDREFF": 7.428703703703703e-4, "TIMESYS": "TT",
                     "TELESCOP": "GLAST"})
    p = tmp_path / "ft2.fits"
    fits.HDUList([fits.PrimaryHDU(), h]).writeto(p)
    assert detect_format(p) == "ft2"
    back = read_orbit(p)
    assert back.mjdref == tr.mjdref
    assert np.max(np.abs(back.t - tr.t)) < 1e-7  # START ~3.5e8 s steps in 6e-8 s
    assert np.array_equal(back.r, tr.r)
    assert np.linalg.norm(back.v - tr.v, axis=1).max() < 5e-3


def test_nicer_quality_flag(tmp_path, rxte_orbit):
    tr = read_orbit(rxte_orbit)
    q = np.zeros(tr.t.size, dtype=np.uint8)
    q[10:15] = 1
    p = _hxmt_file(tmp_path / "q.orb", tr, ("X", "Y", "Z"), ("Vx", "Vy", "Vz"), "m", "m/s",
                   ext="ORBIT", extra=[fits.Column("QUALITY", "B", array=q)])
    back = read_orbit(p)
    assert back.t.size == tr.t.size - 5


# ----------------------------------------------------------------------- writers, OEM
def test_write_orbit_fits_round_trip(tmp_path, rxte_orbit):
    tr = read_orbit(rxte_orbit)
    p = write_orbit_fits(tmp_path / "o.fits", tr)
    back = read_orbit(p)
    assert back.mjdref == tr.mjdref
    assert np.array_equal(back.t, tr.t) and np.array_equal(back.r, tr.r)
    assert np.array_equal(back.v, tr.v)
    h = fits.getheader(p, "Orbit")
    assert h["TIMESYS"] == "TT" and h["MJDREFI"] == tr.mjdref and h["TUNIT2"] == "m"
    # with Insight-HXMT's own MJDREF: TIME ~ 2e8 s steps in 3e-8 s
    for ref in ("55927.00076601852", 55927.00076601852, (55927, 0.00076601852)):
        p2 = write_orbit_fits(tmp_path / "o2.fits", tr, mjdref_file=ref)
        h2 = fits.getheader(p2, "Orbit")
        assert h2["MJDREFI"] == 55927 and abs(h2["MJDREFF"] - 0.00076601852) < 1e-15
        back2 = read_orbit(p2)
        assert back2.mjdref == tr.mjdref
        assert np.max(np.abs(back2.t - tr.t)) < 1e-7


def test_write_oem_round_trip(tmp_path, rxte_orbit):
    tr = read_orbit(rxte_orbit)
    p = write_oem(tmp_path / "o.oem", tr)
    assert detect_format(p) == "oem"
    back = read_orbit(p)
    assert back.mjdref == tr.mjdref
    assert np.max(np.abs(back.t - tr.t)) < 1e-9  # epochs written to 1 ps
    assert np.max(np.abs(back.r - tr.r)) < 1e-6  # 1e-10 km decimals
    assert np.max(np.abs(back.v - tr.v)) < 1e-9  # 1e-13 km/s decimals


def test_oem_itrf_utc_segments_covariance(tmp_path, rxte_orbit):
    """An OEM 2.0 in UTC and ITRF2014, in two segments (one with day-of-year epochs),
    with comments and a covariance block, comes back in TT/GCRS."""
    from xnav.earth import EarthOrientation

    tr = read_orbit(rxte_orbit).sliced(0.0, 6 * 3600.0)
    eo = EarthOrientation(tr.mjdref, tr.t[0], tr.t[-1])
    ri, vi = eo.gcrs_to_itrs(tr.t, tr.r, tr.v)
    dat = tai_minus_utc(to_mjd(tr.mjdref, tr.t))
    t_utc = tr.t - TT_MINUS_TAI_S - dat
    ep = _iso_epochs(tr.mjdref, t_utc)
    half = tr.t.size // 2

    def block(i0, i1, doy=False):
        out = ["META_START", "OBJECT_NAME = RXTE", "OBJECT_ID = 1995-074A", "CENTER_NAME = EARTH",
               "REF_FRAME = ITRF2014", "TIME_SYSTEM = UTC", f"START_TIME = {ep[i0]}",
               f"STOP_TIME = {ep[i1 - 1]}", "META_STOP", "COMMENT a comment"]
        for k in range(i0, i1):
            e = ep[k]
            if doy:
                y, m, d = int(e[:4]), int(e[5:7]), int(e[8:10])
                import datetime
                e = f"{y:04d}-{datetime.date(y, m, d).timetuple().tm_yday:03d}{e[10:]}"
            r, v = ri[k] / 1e3, vi[k] / 1e3
            out.append(f"{e} {r[0]:.10f} {r[1]:.10f} {r[2]:.10f} {v[0]:.13f} {v[1]:.13f} {v[2]:.13f}")
        return out

    lines = ["CCSDS_OEM_VERS = 2.0", "CREATION_DATE = 2011-01-16T00:00:00", "ORIGINATOR = TEST", ""]
    lines += block(0, half) + ["COVARIANCE_START", "EPOCH = " + ep[0], "COV_REF_FRAME = RTN",
                               "1.0", "0.1 1.0", "COVARIANCE_STOP", ""]
    lines += block(half, tr.t.size, doy=True)
    p = tmp_path / "itrf.oem"
    p.write_text("\n".join(lines) + "\n")
    back = read_orbit(p)
    assert back.t.size == tr.t.size
    assert np.max(np.abs(back.t - tr.t)) < 1e-9
    # GCRS -> ITRS -> GCRS through the same rotation: exact but for the 1e-10 km decimals
    # and the neglected rate of precession-nutation in the velocity (~1e-11 rad/s * r).
    assert np.max(np.abs(back.r - tr.r)) < 1e-5
    assert np.max(np.abs(back.v - tr.v)) < 1e-6
    assert back.meta["object_name"] == "RXTE"


@settings(max_examples=200, deadline=None)
@given(mjdref=st.integers(40000, 70000), t=st.floats(-86400.0, 10 * 86400.0, allow_nan=False))
def test_oem_epoch_text_round_trip(mjdref, t):
    """Seconds -> ISO text (1 ps) -> seconds closes to < 1 ns (here ~1e-11 s)."""
    text = _iso_epochs(mjdref, np.array([t]))[0]
    mjd, sod = _oem_epoch("x", text, 1)
    back = (mjd - mjdref) * 86400.0 + sod
    assert abs(back - t) < 1e-9


# -------------------------------------------------------------------------- bad input
def _oem(tmp_path, meta_lines, data_lines):
    p = tmp_path / "bad.oem"
    p.write_text("\n".join(["CCSDS_OEM_VERS = 2.0", "META_START", *meta_lines, "META_STOP",
                            *data_lines]) + "\n")
    return p


GOOD_META = ["CENTER_NAME = EARTH", "REF_FRAME = EME2000", "TIME_SYSTEM = UTC"]
GOOD_DATA = ["2020-01-01T00:00:00 7000 0 0 0 7.5 0", "2020-01-01T00:01:00 6990 450 0 -0.5 7.4 0"]


def test_oem_errors(tmp_path):
    assert read_orbit(_oem(tmp_path, GOOD_META, GOOD_DATA)).t.size == 2
    with pytest.raises(XnavError, match="CENTER_NAME = 'MOON'"):
        read_orbit(_oem(tmp_path, ["CENTER_NAME = MOON", *GOOD_META[1:]], GOOD_DATA))
    with pytest.raises(XnavError, match="REF_FRAME = 'TOD'"):
        read_orbit(_oem(tmp_path, [GOOD_META[0], "REF_FRAME = TOD", GOOD_META[2]], GOOD_DATA))
    with pytest.raises(XnavError, match="TIME_SYSTEM = 'MET'"):
        read_orbit(_oem(tmp_path, GOOD_META[:2] + ["TIME_SYSTEM = MET"], GOOD_DATA))
    with pytest.raises(XnavError, match="line 7.*6 \\(or 9\\) numbers"):
        read_orbit(_oem(tmp_path, GOOD_META, ["2020-01-01T00:00:00 7000 0 0"]))
    with pytest.raises(XnavError, match="not increasing"):
        read_orbit(_oem(tmp_path, GOOD_META, GOOD_DATA[::-1]))
    with pytest.raises(XnavError, match="epoch '2020-13-01"):
        read_orbit(_oem(tmp_path, GOOD_META, ["2020-13-01T00:00:00 7000 0 0 0 7.5 0"] + GOOD_DATA))


def test_fits_and_format_errors(tmp_path, rxte_orbit):
    txt = tmp_path / "what.txt"
    txt.write_text("just text\n")
    with pytest.raises(XnavError, match="what.txt: unknown orbit format"):
        read_orbit(txt)
    with pytest.raises(XnavError, match="unknown orbit format 'gpx'"):
        read_orbit(rxte_orbit, fmt="gpx")
    with pytest.raises(XnavError, match="no such file"):
        read_orbit(tmp_path / "none.fits")
    tr = read_orbit(rxte_orbit)
    # a table without Z
    p = _hxmt_file(tmp_path / "noz.fits", tr, ("X", "Y"), ("VX", "VY", "VZ"), "m", "m/s")
    with pytest.raises(XnavError, match="noz.fits.*no position columns"):
        read_orbit(p, fmt="hxmt")
    # an unknown unit
    p = _hxmt_file(tmp_path / "unit.fits", tr, ("X", "Y", "Z"), ("VX", "VY", "VZ"), "furlong", "m/s")
    with pytest.raises(XnavError, match="unit 'furlong'"):
        read_orbit(p)
    # km values labelled m
    p = _hxmt_file(tmp_path / "kmm.fits", tr, ("X", "Y", "Z"), ("VX", "VY", "VZ"), "km", "m/s")
    with fits.open(p, mode="update") as h:
        h[1].columns["X"].unit = "m"
        h[1].header["TUNIT2"] = "m"
        h[1].header["TUNIT3"] = "m"
        h[1].header["TUNIT4"] = "m"
    with pytest.raises(XnavError, match="inside the Earth.*row 1"):
        read_orbit(p)
    # NaN and decreasing samples
    bad = Trajectory(tr.mjdref, tr.t[:10], tr.r[:10], tr.v[:10])
    p = _hxmt_file(tmp_path / "nan.fits", bad, ("X", "Y", "Z"), ("VX", "VY", "VZ"), "m", "m/s")
    with fits.open(p, mode="update") as h:
        h[1].data["Y"][3] = np.nan
    with pytest.raises(XnavError, match="NaN.*row 4"):
        read_orbit(p)
    p = _hxmt_file(tmp_path / "dec.fits", bad, ("X", "Y", "Z"), ("VX", "VY", "VZ"), "m", "m/s")
    with fits.open(p, mode="update") as h:
        h[1].data["TIME"][5] = h[1].data["TIME"][2]
    with pytest.raises(XnavError, match="not increasing"):
        read_orbit(p)
    # an event file is not an orbit file
    ev = tmp_path / "ev.fits"
    fits.HDUList([fits.PrimaryHDU(), fits.BinTableHDU.from_columns(
        [fits.Column("TIME", "D", array=[1.0])], name="EVENTS")]).writeto(ev)
    with pytest.raises(XnavError, match="no orbit table"):
        read_orbit(ev)
    with pytest.raises(XnavError, match="no SC_DATA"):
        read_orbit(ev, fmt="ft2")


def test_sp3_errors(tmp_path, sp3_file):
    with pytest.raises(XnavError, match="satellite 'G01' is not in the file"):
        read_orbit(sp3_file, satellite="G01")
    lines = sp3_file.read_text().splitlines()[:60]
    p = tmp_path / "short.sp3"
    p.write_text("\n".join(lines[:22] + ["*  2018 12 24 21 56"]) + "\n")
    with pytest.raises(XnavError, match="incomplete"):
        read_orbit(p)


def _sp3_excerpt(sp3_file, n_epochs, *, drop_v=False, timesys=None):
    """The real SP3 file's header and first ``n_epochs`` epochs, optionally without V
    records or with another time system in the %c line."""
    lines = sp3_file.read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("*"))
    head, body = lines[:first], lines[first:first + 3 * n_epochs]
    if timesys:
        k = next(i for i, ln in enumerate(head) if ln.startswith("%c"))
        head[k] = head[k][:9] + timesys + head[k][12:]
    if drop_v:
        head[0] = head[0][:2] + "P" + head[0][3:]
        body = [ln for ln in body if not ln.startswith("V")]
    return "\n".join(head + body + ["EOF"]) + "\n"


def test_sp3_without_velocities_and_time_systems(tmp_path, sp3_file):
    """Positions only: velocities derived in ITRS then rotated agree with the file's
    V records (converted) to 2 mm/s (60 s sampling, quintic spline, as for FPorbit);
    a GPS header shifts the same epochs by TAI - GPS = 19 s."""
    full = tmp_path / "full.sp3"
    full.write_text(_sp3_excerpt(sp3_file, 200))
    ponly = tmp_path / "p.sp3"
    ponly.write_text(_sp3_excerpt(sp3_file, 200, drop_v=True))
    gps = tmp_path / "gps.sp3"
    gps.write_text(_sp3_excerpt(sp3_file, 200, timesys="GPS"))
    a, b, g = read_orbit(full), read_orbit(ponly), read_orbit(gps)
    assert a.t.size == b.t.size == 200
    assert np.array_equal(a.t, b.t)
    assert np.max(np.abs(b.r - a.r)) < 1e-6
    assert np.linalg.norm(b.v - a.v, axis=1).max() < 2e-3
    assert any("derived" in n for n in b.meta["notes"])
    assert np.allclose(g.t - a.t, 19.0, rtol=0, atol=1e-9)
