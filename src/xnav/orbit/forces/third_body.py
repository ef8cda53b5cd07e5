"""Third-body point-mass perturbations (Sun, Moon) on a geocentric orbit.

In the geocentric (non-inertial) frame a body of gravitational parameter ``gm`` at
geocentric position ``s`` accelerates the spacecraft at ``r`` by

    a = gm [ (s - r) / |s - r|^3  -  s / |s|^3 ]

(direct term minus the indirect term, the body's pull on the Earth's centre). The
positions come from the JPL ephemeris (:class:`xnav.solar_system.Ephemeris`), evaluated
for all integrator stage times in one vectorised call before integrating; these numba
kernels only do the arithmetic. The indirect term nearly cancels the direct one for the
Sun (both ~6e-3 m/s^2, difference ~5e-7 m/s^2): the cancellation costs 4 digits, leaving
a relative error ~1e-12 of the perturbation, far below anything that matters.

Hand-written because it is three lines and must run inside the numba integrator loop.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def accel_point_mass(r, s, gm):
    """Perturbing acceleration (m/s^2, (3,)) of a point mass ``gm`` at geocentric ``s``."""
    dx = s[0] - r[0]
    dy = s[1] - r[1]
    dz = s[2] - r[2]
    d2 = dx * dx + dy * dy + dz * dz
    d3 = d2 * np.sqrt(d2)
    s2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    s3 = s2 * np.sqrt(s2)
    out = np.empty(3)
    out[0] = gm * (dx / d3 - s[0] / s3)
    out[1] = gm * (dy / d3 - s[1] / s3)
    out[2] = gm * (dz / d3 - s[2] / s3)
    return out


@numba.njit(cache=True, inline="always")
def gradient_point_mass(r, s, gm):
    """d a / d r (3, 3) of :func:`accel_point_mass`: gm (3 u u^T - I) / d^3, u = (r-s)/d."""
    d = np.empty(3)
    for k in range(3):
        d[k] = r[k] - s[k]
    dn2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    dn = np.sqrt(dn2)
    f = gm / (dn2 * dn)
    g = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            g[i, j] = f * (3.0 * d[i] * d[j] / dn2 - (1.0 if i == j else 0.0))
    return g


def third_body_accel(r, s, gm):
    """Vectorised numpy version: ``r``, ``s`` (N, 3) m -> (N, 3) m/s^2."""
    r = np.asarray(r, dtype=np.float64).reshape(-1, 3)
    s = np.asarray(s, dtype=np.float64).reshape(-1, 3)
    d = s - r
    dn = np.linalg.norm(d, axis=1)[:, None]
    sn = np.linalg.norm(s, axis=1)[:, None]
    return gm * (d / dn ** 3 - s / sn ** 3)
