"""Earth orientation against astropy's own GCRS -> ITRS transformation (ERFA, IERS).

Tolerance: 1 mm on a LEO position, 1e-4 m/s on its velocity. Both use IAU 2006/2000A
and the same IERS tables; what differs is only xnav's hourly-grid interpolation of the
slow terms (< 1e-6 arcsec = 3e-5 m at 7000 km) and its neglect of precession-nutation
rates in dM/dt (< 1e-4 m/s).
"""

import numpy as np
import pytest

from xnav.earth import EarthOrientation, itrs_to_geodetic
from xnav.errors import XnavError
from xnav.time import parse_epoch


def test_gcrs_itrs_matches_astropy():
    import astropy.units as u
    from astropy.coordinates import GCRS, ITRS, CartesianDifferential, CartesianRepresentation
    from astropy.time import Time

    d, s = parse_epoch("2017-09-01T00:00:00")
    eo = EarthOrientation(d, 0.0, 5 * 86400.0)
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 5 * 86400.0, 20))
    r = rng.normal(size=(20, 3))
    r *= 6.9e6 / np.linalg.norm(r, axis=1)[:, None]
    v = np.cross(r, rng.normal(size=(20, 3)))
    v *= 7.6e3 / np.linalg.norm(v, axis=1)[:, None]
    tt = Time(np.full(t.size, float(d)), t / 86400.0, format="mjd", scale="tt")
    g = GCRS(CartesianRepresentation(r.T * u.m, differentials=CartesianDifferential(v.T * u.m / u.s)),
             obstime=tt)
    it = g.transform_to(ITRS(obstime=tt))
    ri, vi = eo.gcrs_to_itrs(t, r, v)
    assert np.abs(it.cartesian.xyz.to_value(u.m).T - ri).max() < 1e-3
    assert np.abs(it.velocity.d_xyz.to_value(u.m / u.s).T - vi).max() < 1e-4
    rg, vg = eo.itrs_to_gcrs(t, ri, vi)
    assert np.abs(rg - r).max() < 1e-6
    assert np.abs(vg - v).max() < 1e-9


def test_outside_prepared_span_refused():
    eo = EarthOrientation(58000, 0.0, 3600.0)
    with pytest.raises(XnavError, match="outside the prepared span"):
        eo.gcrs_to_itrs_matrix(np.array([10 * 86400.0]))


@pytest.mark.filterwarnings("ignore:ERFA function:erfa.ErfaWarning")  # ERFA on year 2105
def test_outside_iers_tables_refused():
    with pytest.raises(XnavError, match="IERS"):
        EarthOrientation(90000, 0.0, 3600.0)  # year 2105


def test_geodetic_of_equator_and_pole():
    lon, lat, h = itrs_to_geodetic(np.array([[6378137.0 + 500e3, 0, 0], [0, 0, 6356752.314245 + 1e3]]))
    assert abs(h[0] - 500e3) < 1e-6 and abs(lat[0]) < 1e-12 and abs(lon[0]) < 1e-12
    assert abs(h[1] - 1e3) < 1e-5 and abs(lat[1] - np.pi / 2) < 1e-12
