"""Solar radiation pressure on a cannonball, with the Earth's conical shadow.

    a = nu * P_1AU (AU / |r - s|)^2 * Cr * A / m * (r - s) / |r - s|

with P_1AU = 4.56e-6 N/m^2 (solar constant / c, as Montenbruck & Gill and Orekit use),
``s`` the geocentric Sun, and ``nu`` the visible fraction of the solar disc: the conical
shadow model of Montenbruck & Gill, *Satellite Orbits*, sec. 3.4.2 (eqs. 3.79-3.86),
with the Sun and the Earth as spheres of apparent radii a = asin(R_sun/|s-r|) and
b = asin(R_earth/|r|) separated by the angle c: nu = 1 (c >= a + b), 0 (c <= b - a),
1 - b^2/a^2 (annular, c <= a - b) and otherwise 1 - (overlap area)/(pi a^2) in the
penumbra. The Earth's flattening matters: at latitude 40 deg the limb is ~11 km below
the equatorial radius, which moves a LEO shadow boundary by ~1.4 s and a 0.02 m^2/kg
orbit by ~1 m per day. :func:`occulting_radius` gives the ellipsoid's radius at the
latitude of the grazing point (the part of ``r`` perpendicular to the Sun line), which
is what the propagator uses (Orekit's model, which also shadows with the ellipsoid,
then agrees to ~0.1 s in the penumbra timing).

Hand-written because it must run inside the numba integrator loop.
"""

from __future__ import annotations

import numba
import numpy as np

from xnav.constants import AU_M, R_EARTH_EQ_M, R_SUN_M, SOLAR_PRESSURE_1AU_N_M2


@numba.njit(cache=True)
def shadow_fraction(r, s, r_sun, r_occ):
    """Visible fraction (0..1) of the solar disc from ``r`` (geocentric, m), Sun at ``s``."""
    dsx = s[0] - r[0]
    dsy = s[1] - r[1]
    dsz = s[2] - r[2]
    ds = np.sqrt(dsx * dsx + dsy * dsy + dsz * dsz)
    rn = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    a = np.arcsin(min(1.0, r_sun / ds))
    b = np.arcsin(min(1.0, r_occ / rn))
    cosc = -(r[0] * dsx + r[1] * dsy + r[2] * dsz) / (rn * ds)
    cosc = min(1.0, max(-1.0, cosc))
    c = np.arccos(cosc)
    if c >= a + b:
        return 1.0
    if c <= b - a:
        return 0.0
    if c <= a - b:
        return 1.0 - (b * b) / (a * a)
    x = (c * c + a * a - b * b) / (2.0 * c)
    y = np.sqrt(max(0.0, a * a - x * x))
    area = a * a * np.arccos(min(1.0, max(-1.0, x / a))) \
        + b * b * np.arccos(min(1.0, max(-1.0, (c - x) / b))) - c * y
    return 1.0 - area / (np.pi * a * a)


@numba.njit(cache=True)
def occulting_radius(r, s, pole, a_eq, flattening):
    """Geocentric radius (m) of the ellipsoid at the latitude of the limb point that
    grazes the Sun line from ``r``: the direction of r minus its component along the Sun
    direction. ``pole`` is the unit vector of the Earth's axis in the frame of r and s."""
    sn = np.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    u0, u1, u2 = s[0] / sn, s[1] / sn, s[2] / sn
    d = r[0] * u0 + r[1] * u1 + r[2] * u2
    p0, p1, p2 = r[0] - d * u0, r[1] - d * u1, r[2] - d * u2
    pn = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if pn == 0.0:
        return a_eq
    sl = (p0 * pole[0] + p1 * pole[1] + p2 * pole[2]) / pn
    e2 = flattening * (2.0 - flattening)
    return a_eq * np.sqrt((1.0 - e2) / (1.0 - e2 * (1.0 - sl * sl)))


@numba.njit(cache=True)
def accel_srp(r, s, cr_area_over_mass, p_1au, r_sun, r_occ):
    """SRP acceleration (m/s^2, (3,)) of a cannonball with Cr*A/m (m^2/kg)."""
    out = np.zeros(3)
    nu = shadow_fraction(r, s, r_sun, r_occ)
    if nu <= 0.0:
        return out
    d0 = r[0] - s[0]
    d1 = r[1] - s[1]
    d2 = r[2] - s[2]
    dn2 = d0 * d0 + d1 * d1 + d2 * d2
    dn = np.sqrt(dn2)
    f = nu * p_1au * (AU_M * AU_M / dn2) * cr_area_over_mass / dn
    out[0] = f * d0
    out[1] = f * d1
    out[2] = f * d2
    return out


def srp_accel(r, s, cr_area_over_mass, p_1au=SOLAR_PRESSURE_1AU_N_M2, r_sun=R_SUN_M,
              r_occ=R_EARTH_EQ_M):
    """Vectorised wrapper over points: ``r``, ``s`` (N, 3) -> (N, 3) m/s^2."""
    r = np.asarray(r, dtype=np.float64).reshape(-1, 3)
    s = np.asarray(s, dtype=np.float64).reshape(-1, 3)
    return np.array([accel_srp(r[i], s[i], cr_area_over_mass, p_1au, r_sun, r_occ)
                     for i in range(r.shape[0])])
