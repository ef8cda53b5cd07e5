"""Earth orientation: GCRS <-> ITRS with IAU 2006/2000A, offline, on a grid.

The rotation is ``r_itrs = W(xp, yp, s') R3(ERA) Q(X, Y, s) r_gcrs`` (IERS Conventions
2010, CIO-based). A full ERFA evaluation per integrator stage would be far too slow
(the nutation series dominate), so the slowly varying quantities are computed on an
hourly grid and interpolated with cubic splines:

* X, Y, s of the CIP/CIO (``erfa.xys06a``): the shortest significant nutation periods
  are >= 5.6 days, so an hourly cubic spline reproduces them to < 1e-6 arcsec;
* UT1 - TT (smooth across leap seconds) and the polar motion x_p, y_p, from the IERS
  tables shipped by ``astropy-iers-data`` (astropy interpolates the daily values);

while the fast part, the Earth rotation angle ERA(UT1), is evaluated exactly at each
time. Nothing is downloaded; times outside the IERS tables raise an error naming them.
"""

from __future__ import annotations

import erfa
import numpy as np
from scipy.interpolate import CubicSpline

from xnav.constants import F_EARTH_WGS84, R_EARTH_EQ_M
from xnav.errors import XnavError
from xnav.time import configure_astropy_offline, split_jd, to_mjd

# d(ERA)/d(UT1) in rad/s (IERS Conventions 2010, eq. 5.15).
ERA_RATE_RAD_S = 2.0 * np.pi * 1.00273781191135448 / 86400.0
_ARCSEC = np.pi / (180.0 * 3600.0)


class EarthOrientation:
    """GCRS <-> ITRS rotation for TT times in ``[t_start, t_stop]`` s since ``mjdref``.

    Parameters
    ----------
    mjdref : int
        Integer MJD (TT) the times count from.
    t_start, t_stop : float
        TT seconds since ``mjdref``; the grid adds a 2-hour margin either side.
    grid_step : float
        Spacing of the interpolation grid, s (default one hour).
    """

    def __init__(self, mjdref: int, t_start: float, t_stop: float, *, grid_step: float = 3600.0):
        from astropy.time import Time
        from astropy.utils import iers

        configure_astropy_offline()
        self.mjdref = int(mjdref)
        lo, hi = min(t_start, t_stop), max(t_start, t_stop)
        n = int(np.ceil((hi - lo + 4 * 3600.0) / grid_step)) + 1
        tg = lo - 2 * 3600.0 + grid_step * np.arange(max(n, 4))
        self.t_min, self.t_max = float(tg[0]), float(tg[-1])
        jd1, jd2 = split_jd(self.mjdref, tg)
        x, y, s = erfa.xys06a(jd1, jd2)
        table = iers.earth_orientation_table.get()
        t_ast = Time(jd1, jd2, format="jd", scale="tt")
        try:
            dut1, status = table.ut1_utc(t_ast, return_status=True)
            pm_x, pm_y, status2 = table.pm_xy(t_ast, return_status=True)
        except Exception as exc:  # pragma: no cover - astropy internals
            raise XnavError(f"Earth orientation (IERS) unavailable: {exc}") from None
        if np.any(status != 0) or np.any(status2 != 0):
            raise XnavError(
                f"the IERS tables of astropy-iers-data do not cover MJD "
                f"{to_mjd(self.mjdref, lo):.3f}-{to_mjd(self.mjdref, hi):.3f}: "
                "update astropy-iers-data (pip install -U astropy-iers-data)")
        ut1 = Time(jd1, jd2, format="jd", scale="tt").utc
        # UT1 - TT = (UTC - TT) + (UT1 - UTC), smooth across leap seconds.
        utc_minus_tt = ((ut1.jd1 - jd1) + (ut1.jd2 - jd2)) * 86400.0
        ut1_minus_tt = utc_minus_tt + np.asarray(dut1.to_value("s"), dtype=float)
        self._x = CubicSpline(tg, x)
        self._y = CubicSpline(tg, y)
        self._s = CubicSpline(tg, s)
        self._dut = CubicSpline(tg, ut1_minus_tt)
        self._xp = CubicSpline(tg, np.asarray(pm_x.to_value("arcsec")) * _ARCSEC)
        self._yp = CubicSpline(tg, np.asarray(pm_y.to_value("arcsec")) * _ARCSEC)

    def _check(self, t: np.ndarray) -> None:
        if t.size and (t.min() < self.t_min or t.max() > self.t_max):
            raise XnavError(
                f"Earth orientation asked for MJD {to_mjd(self.mjdref, t.min()):.4f}-"
                f"{to_mjd(self.mjdref, t.max()):.4f}, outside the prepared span "
                f"{to_mjd(self.mjdref, self.t_min):.4f}-{to_mjd(self.mjdref, self.t_max):.4f}")

    def components(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Q, era, W): celestial-to-intermediate matrix (N,3,3), ERA (N,), polar motion (N,3,3)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        self._check(t)
        jd1, jd2 = split_jd(self.mjdref, t)
        q = erfa.c2ixys(self._x(t), self._y(t), self._s(t))
        u1, u2 = split_jd(self.mjdref, t + self._dut(t))
        era = erfa.era00(u1, u2)
        w = erfa.pom00(self._xp(t), self._yp(t), erfa.sp00(jd1, jd2))
        return q, era, w

    def gcrs_to_itrs_matrix(self, t) -> np.ndarray:
        """Rotation matrices M (N,3,3) with r_itrs = M @ r_gcrs at TT times ``t``."""
        q, era, w = self.components(t)
        return erfa.c2tcio(q, era, w)

    def gcrs_to_itrs_matrix_and_rate(self, t) -> tuple[np.ndarray, np.ndarray]:
        """M and dM/dt (N,3,3); dM/dt = W dR3(ERA)/dt Q (precession-nutation and polar
        motion rates, ~1e-11 rad/s, are neglected: < 1e-4 m/s on LEO velocities)."""
        q, era, w = self.components(t)
        m = erfa.c2tcio(q, era, w)
        c, s = np.cos(era), np.sin(era)
        dr = np.zeros(era.shape + (3, 3))
        dr[..., 0, 0] = -s
        dr[..., 0, 1] = c
        dr[..., 1, 0] = -c
        dr[..., 1, 1] = -s
        dm = ERA_RATE_RAD_S * np.einsum("nij,njk,nkl->nil", w, dr, q)
        return m, dm

    def gcrs_to_itrs(self, t, r, v=None):
        """ITRS position (and velocity, if ``v`` is given) from GCRS ones at times ``t``."""
        r = np.asarray(r, dtype=np.float64).reshape(-1, 3)
        if v is None:
            m = self.gcrs_to_itrs_matrix(t)
            return np.einsum("nij,nj->ni", m, r), None
        m, dm = self.gcrs_to_itrs_matrix_and_rate(t)
        v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
        return (np.einsum("nij,nj->ni", m, r),
                np.einsum("nij,nj->ni", m, v) + np.einsum("nij,nj->ni", dm, r))

    def itrs_to_gcrs(self, t, r, v=None):
        """GCRS position (and velocity) from ITRS ones: r_g = M^T r_i, v_g = M^T (v_i - dM r_g)."""
        r = np.asarray(r, dtype=np.float64).reshape(-1, 3)
        if v is None:
            m = self.gcrs_to_itrs_matrix(t)
            return np.einsum("nji,nj->ni", m, r), None
        m, dm = self.gcrs_to_itrs_matrix_and_rate(t)
        v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
        rg = np.einsum("nji,nj->ni", m, r)
        vg = np.einsum("nji,nj->ni", m, v - np.einsum("nij,nj->ni", dm, rg))
        return rg, vg


def itrs_to_geodetic(r_itrs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """WGS84 geodetic longitude (rad, east), latitude (rad) and height (m) of ITRS points."""
    r = np.asarray(r_itrs, dtype=np.float64).reshape(-1, 3)
    lon, lat, h = erfa.gc2gde(R_EARTH_EQ_M, F_EARTH_WGS84, r)
    return lon, lat, h
