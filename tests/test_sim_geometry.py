"""Good time: occultation, elevation and SAA intervals against independent computations.

The orbit here is two-body (its own Kepler solver below, independent of xnav.orbit), on
the paper's elements: the geometry code only needs a Trajectory. The independent checks:
a ray-sphere intersection for occultation, a tangent-ray construction for the elevation
angle, astropy's GCRS -> ITRS -> WGS84 transformation for the sub-satellite point and
matplotlib's polygon test for the SAA.
"""

from __future__ import annotations

import numpy as np
import pytest

from xnav.constants import GM_EARTH_M3_S2, R_EARTH_EQ_M
from xnav.errors import XnavError
from xnav.simulate.geometry import (FERMI_LAT_SAA_LONLAT_DEG, Screening, elevation_above_limb,
                                    good_time_intervals, intersect_intervals, point_in_polygon,
                                    screen_gtis, subtract_intervals, subsatellite_lonlat)
from xnav.trajectory import Trajectory

MJDREF = 57996  # 2017-08-31
CRAB = np.radians([83.63322, 22.01446])


def crab_direction():
    ra, dec = CRAB
    return np.array([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])


def two_body(t, t0, a=6922.8781e3, e=0.00181017, i=42.9715, raan=207.0229, argp=116.9049,
             m0=22.5215):
    i, raan, argp, m0 = np.radians([i, raan, argp, m0])
    n = np.sqrt(GM_EARTH_M3_S2 / a**3)
    M = m0 + n * (t - t0)
    E = M.copy()
    for _ in range(20):
        E = E - (E - e * np.sin(E) - M) / (1 - e * np.cos(E))
    x, y = a * (np.cos(E) - e), a * np.sqrt(1 - e * e) * np.sin(E)
    rr = a * (1 - e * np.cos(E))
    vx = -np.sqrt(GM_EARTH_M3_S2 * a) / rr * np.sin(E)
    vy = np.sqrt(GM_EARTH_M3_S2 * a) / rr * np.sqrt(1 - e * e) * np.cos(E)
    cO, sO, cw, sw, ci, si = (np.cos(raan), np.sin(raan), np.cos(argp), np.sin(argp),
                              np.cos(i), np.sin(i))
    P = np.array([cO * cw - sO * sw * ci, sO * cw + cO * sw * ci, sw * si])
    Q = np.array([-cO * sw - sO * cw * ci, -sO * sw + cO * cw * ci, cw * si])
    return Trajectory(MJDREF, t, x[:, None] * P + y[:, None] * Q,
                      vx[:, None] * P + vy[:, None] * Q, source="two-body test orbit")


@pytest.fixture(scope="module")
def orbit():
    t = np.arange(0.0, 86400.0 + 1, 10.0)
    return two_body(t, 86400.0)


@pytest.fixture(scope="module")
def good(orbit):
    return good_time_intervals(orbit, crab_direction(), 100.0, 86300.0)


def _inside(t, iv, margin=0.0):
    k = np.searchsorted(iv[:, 0], t, side="right") - 1
    ok = k >= 0
    k = np.clip(k, 0, len(iv) - 1)
    return ok & (t >= iv[k, 0] + margin) & (t <= iv[k, 1] - margin)


def test_occultation_agrees_with_a_ray_sphere_intersection(orbit):
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 86400, 5000)
    r, _ = orbit.interpolate(t)
    n = crab_direction()
    radius = R_EARTH_EQ_M + 100e3
    # the ray r + s n (s > 0) meets the sphere iff it points towards the Earth and passes
    # closer than the radius to the centre
    s_close = -r @ n
    d_close = np.linalg.norm(r + s_close[:, None] * n, axis=1)
    occulted = (s_close > 0) & (d_close < radius)
    elev = elevation_above_limb(r, n, radius)
    far = np.abs(elev) > 1e-9  # exactly grazing rays are a measure-zero set
    np.testing.assert_array_equal((elev < 0)[far], occulted[far])


def test_elevation_agrees_with_a_tangent_ray_construction(orbit):
    rng = np.random.default_rng(2)
    t = rng.uniform(0, 86400, 2000)
    r, _ = orbit.interpolate(t)
    n = crab_direction()
    d = np.linalg.norm(r, axis=1)
    down = -r / d[:, None]
    perp = n - (down @ n)[:, None] * down
    perp /= np.linalg.norm(perp, axis=1)[:, None]
    # the limb ray in the plane of (down, n): tilted from nadir by the Earth's angular radius
    rho = np.arcsin(R_EARTH_EQ_M / d)
    limb = np.cos(rho)[:, None] * down + np.sin(rho)[:, None] * perp
    elev_ref = np.arctan2(np.linalg.norm(np.cross(limb, n), axis=1), limb @ n)
    elev_ref = np.where(down @ n > np.cos(rho), -elev_ref, elev_ref)  # inside the disc
    # 1e-9 rad: float64 arccos/arctan2 of unit vectors (~1e-8 rad near 0 and pi)
    np.testing.assert_allclose(elevation_above_limb(r, n), elev_ref, atol=1e-7)


def test_subsatellite_point_agrees_with_astropy(orbit):
    import astropy.units as u
    from astropy.coordinates import GCRS, ITRS, CartesianRepresentation
    from astropy.time import Time

    from xnav.earth import EarthOrientation
    from xnav.time import configure_astropy_offline

    configure_astropy_offline()
    t = np.linspace(500.0, 86000.0, 200)
    earth = EarthOrientation(MJDREF, 0.0, 86400.0)
    lon, lat = subsatellite_lonlat(orbit, t, earth)
    r, _ = orbit.interpolate(t)
    obstime = Time(MJDREF + t / 86400.0, format="mjd", scale="tt")
    g = GCRS(CartesianRepresentation(r.T * u.m), obstime=obstime)
    loc = g.transform_to(ITRS(obstime=obstime)).earth_location
    dlon = (lon - loc.lon.deg + 180) % 360 - 180
    # 1e-4 deg = 11 m on the ground: the two IAU 2006/2000A implementations agree to
    # milliarcseconds; the float MJD time of astropy here (~1 us) moves the point 8 mm
    np.testing.assert_allclose(dlon, 0.0, atol=1e-4)
    np.testing.assert_allclose(lat, loc.lat.deg, atol=1e-4)


def test_point_in_polygon_agrees_with_matplotlib():
    from matplotlib.path import Path

    rng = np.random.default_rng(3)
    lon, lat = rng.uniform(-180, 180, 20000), rng.uniform(-45, 45, 20000)
    mine = point_in_polygon(lon, lat, FERMI_LAT_SAA_LONLAT_DEG)
    ref = Path(FERMI_LAT_SAA_LONLAT_DEG).contains_points(np.column_stack([lon, lat]))
    np.testing.assert_array_equal(mine, ref)
    assert 0.02 < mine.mean() < 0.2


def test_gtis_agree_with_independent_checks_at_sampled_times(orbit, good):
    from matplotlib.path import Path

    from xnav.earth import EarthOrientation

    n = crab_direction()
    t = np.random.default_rng(4).uniform(100.0, 86300.0, 4000)
    r, _ = orbit.interpolate(t)
    s_close = -r @ n
    d_close = np.linalg.norm(r + s_close[:, None] * n, axis=1)
    occulted = (s_close > 0) & (d_close < R_EARTH_EQ_M + 100e3)
    lon, lat = subsatellite_lonlat(orbit, t, EarthOrientation(MJDREF, 0.0, 86400.0))
    in_saa = Path(FERMI_LAT_SAA_LONLAT_DEG).contains_points(np.column_stack([lon, lat]))
    # 1 s from any edge: the edges are refined to < 10 ms, the orbit moves 7.6 km/s
    in_gti = _inside(t, good.gti, 1.0)
    near_edge = _inside(t, good.gti, -1.0) & ~in_gti
    assert not np.any(in_gti & occulted)
    assert not np.any(in_gti & in_saa)
    assert np.all(elevation_above_limb(r[in_gti], n) >= np.radians(12.0))
    # and conversely: visible (>= 12 deg) and outside the SAA means inside a GTI
    ok = (elevation_above_limb(r, n) > np.radians(12.0) + 1e-3) & ~in_saa & ~near_edge
    ok &= ~_inside(t, good.saa, -1.0) | _inside(t, good.saa, 1.0)
    assert (ok & ~_inside(t, good.saa)).sum() > 1000  # the check is not vacuous
    assert np.all(in_gti[ok & ~_inside(t, good.saa)])
    assert np.all(in_saa[_inside(t, good.saa, 1.0)])


def test_gti_edges_are_refined(orbit, good):
    n = crab_direction()
    # the elevation at the visibility window's refined edges is the 12 deg limit
    inner = good.visible[(good.visible[:, 0] > 200) & (good.visible[:, 1] < 86200)]
    r, _ = orbit.interpolate(inner.ravel())
    # 1e-6 rad ~ 1 ms of orbit motion (the elevation changes by ~1e-3 rad/s)
    np.testing.assert_allclose(elevation_above_limb(r, n), np.radians(12.0), atol=1e-6)


def test_exposure_bookkeeping(good):
    s = good.summary()
    assert s["geometric_exposure_s"] == pytest.approx(good.exposure)
    # the good time is the visible time minus the SAA overlap
    overlap = np.sum(np.diff(intersect_intervals(good.visible, good.saa), axis=1))
    assert good.exposure == pytest.approx(s["visible_s"] - overlap, abs=good.gti.shape[0] * 1.0)
    assert 0.3 < good.exposure / s["span_s"] < 0.8


def test_saa_margins_and_switching_off(orbit):
    n = crab_direction()
    base = good_time_intervals(orbit, n, 100.0, 86300.0, Screening())
    wide = good_time_intervals(orbit, n, 100.0, 86300.0,
                               Screening(saa_margin_before_s=300, saa_margin_after_s=300))
    none = good_time_intervals(orbit, n, 100.0, 86300.0, Screening(use_saa=False))
    assert wide.exposure < base.exposure < none.exposure
    assert none.exposure == pytest.approx(none.summary()["visible_s"], abs=len(none.gti))


def test_screen_gtis_trims_to_the_fraction():
    gti = np.array([[0.0, 1000.0], [2000.0, 2500.0], [3000.0, 3100.0]])
    out = screen_gtis(gti, 0.6)
    assert np.sum(out[:, 1] - out[:, 0]) == pytest.approx(0.6 * 1600.0, rel=1e-9)
    assert np.all(out[:, 0] >= gti[: len(out), 0])
    np.testing.assert_array_equal(screen_gtis(gti, 1.0), gti)
    with pytest.raises(XnavError):
        screen_gtis(gti, 0.0)


def test_interval_algebra():
    a = np.array([[0.0, 10.0], [20.0, 30.0]])
    b = np.array([[5.0, 25.0]])
    np.testing.assert_array_equal(intersect_intervals(a, b), [[5, 10], [20, 25]])
    np.testing.assert_array_equal(subtract_intervals(a, b), [[0, 5], [25, 30]])


def test_span_outside_the_orbit_is_refused(orbit):
    with pytest.raises(XnavError, match="covers only"):
        good_time_intervals(orbit, crab_direction(), -1000.0, 5000.0)
