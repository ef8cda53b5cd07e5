"""The Earth's gravity field: spherical-harmonic coefficients and their acceleration.

What it does
------------
* Reads fully normalised Stokes coefficients from ICGEM ``.gfc`` files (static ``gfc``
  lines and the time-variable ``gfct``/``trnd``/``acos``/``asin`` lines of EIGEN-6S,
  evaluated at an epoch the caller chooses) and from EGM-style text files
  (``n m C S [sigC sigS]``, GM and R given by the caller).
* :class:`GravityField` holds GM, R and the (nmax+1, nmax+1) arrays ``C[n, m]``,
  ``S[n, m]``. ``GravityField.load()`` with no path gives the EIGEN-6S truncated to
  degree 70 shipped in ``xnav/data/eigen6s_n70.gfc``.
* :func:`accel_itrs` is the numba kernel the propagator calls: the acceleration (central
  term included) at an ITRS position, in m/s^2. :func:`accel_and_gradient_itrs` adds
  the 3x3 gradient d(a)/d(r) for the variational equations (state transition matrix).

Why it is hand-written
----------------------
No installed library offers a compiled, allocation-light kernel callable from numba
code: Orekit's Holmes-Featherstone model costs a JVM round trip per call, ``gravitas``
is compiled with EGM96 only and cannot take other coefficients. The propagator calls
this ~94,000 times per 5-day orbit, and many times more for grids of candidates.

The recursion
-------------
Cunningham's solid harmonics V_nm + i W_nm = (R/r)^(n+1) P_nm(sin phi) e^(i m lambda) in
Cartesian form (Montenbruck & Gill 2000, sec. 3.2.4), written for *fully normalised*
harmonics Vbar = N_nm V so that the recursion coefficients are ratios of square roots:

    Vbar_mm     = c_m (x0 Vbar_{m-1,m-1} - y0 Wbar_{m-1,m-1}),  c_1 = sqrt(3), c_m = sqrt((2m+1)/(2m))
    Vbar_{n,m}  = a_nm z0 Vbar_{n-1,m} - b_nm rho2 Vbar_{n-2,m}
    a_nm = sqrt((2n+1)(2n-1)/((n-m)(n+m))),  b_nm = sqrt((2n+1)(n+m-1)(n-m-1)/((n-m)(n+m)(2n-3)))

with x0 = R x / r^2 (etc.) and rho2 = R^2/r^2. This is the normalised forward-column
recursion of Holmes & Featherstone (2002) in Cartesian variables: it has no 1/cos(phi)
and so no singularity at the poles, and the normalised values stay O(1) (no factorials):
tests check it to degree 240 at the poles. The acceleration uses the exact ladder
identities d/dx (V+iW)_nm = 1/2 (-(V+iW)_{n+1,m+1} + (n-m+2)(n-m+1)(V+iW)_{n+1,m-1}) etc.
with the normalisation ratios N_nm / N_{n+1,m'} folded in. The square roots are taken
from a table of sqrt(k), k < 2 nmax + 8, built on each call (2 nmax sqrt calls), so the
kernel needs no global state and no precomputed tables passed in.

Time-variable coefficients
--------------------------
EIGEN-6S gives, to degree 50, G(t) = gfct + trnd (t - t0) + sum_p [acos_p cos(2 pi (t - t0)/p)
+ asin_p sin(2 pi (t - t0)/p)] with t in Julian years (365.25 d) from t0 = 2005-01-01 and
p = 1 and 0.5 years. ``load(epoch_mjd=...)`` applies them at that epoch (Orekit does the
same at each date). ``epoch_mjd=None`` keeps the static part at t0 (the ``gfct`` values).
What the static choice costs: between the t0 values and 2017-09-01 the coefficients
differ by up to 2.7e-10 (C20: trend -1.26e-11/yr over 12.7 yr plus the annual and
semi-annual terms), which changes the acceleration at 7000 km by 3e-8 m/s^2 (measured),
i.e. metres along-track within a day: pass the epoch of the data. Orekit counts t0 from
noon (12:00 TT) of the yyyymmdd date, xnav from 00:00; that half day moves the
coefficients by < 2e-12 (see the validation tests).

Speed (one core, 70x70, numba, CPU time measured by ``benchmarks/bench_gravity.py`` on
a shared 2-core machine): ``accel_itrs`` ~15 us per call; with the coefficients prepared
once per field (``prepare_coefficients``, ``GravityField.prepared``: the normalisation
factors multiplied into C and S) ``accel_itrs_prepared`` ~8 us and ``accel_itrs_many``
~7 us per point; the gradient ~37 us, ~23 us prepared. Gravitas (EGM96, C++) took 27 us
per point and Orekit ~55 us per call (through JPype) in the same run. The harmonics are
filled degree by degree, orders innermost, so that the loops vectorise instead of
waiting on the latency of the three-term recursion; ``fastmath`` is limited to
contraction and reassociation (no ``nnan``/``ninf``), which changes results at the
1e-16 level only.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
from numba import njit

from xnav.errors import XnavError

DATA_DIR = Path(__file__).resolve().parents[2] / "data"
DEFAULT_FIELD = DATA_DIR / "eigen6s_n70.gfc"

JULIAN_YEAR_DAYS = 365.25
# fused multiply-add and reassociation let LLVM vectorise the sums; no "nnan"/"ninf", so
# NaN inputs still propagate to the output
_FM = {"contract", "reassoc"}


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, fastmath=_FM)
def _sqrt_table(n):
    sq = np.empty(n)
    isq = np.empty(n)
    sq[0] = 0.0
    isq[0] = 0.0
    for k in range(1, n):
        sq[k] = math.sqrt(k)
        isq[k] = 1.0 / sq[k]
    return sq, isq


@njit(cache=True, fastmath=_FM)
def _harmonics(x, y, z, radius, ndeg, mord, sq, isq, V, W):
    """Fill V[n, m], W[n, m] (normalised solid harmonics) for n <= ndeg, m <= min(n, mord).

    Degree by degree: the orders of one degree are independent of each other, so the
    inner loop over m vectorises (a loop along n would be bound by the latency of the
    three-term recursion).
    """
    r2 = x * x + y * y + z * z
    rho = radius / r2
    x0 = x * rho
    y0 = y * rho
    z0 = z * rho
    rho2 = radius * rho
    V[0, 0] = radius / math.sqrt(r2)
    W[0, 0] = 0.0
    for n in range(1, ndeg + 1):
        s2n1 = sq[2 * n + 1]
        a0 = s2n1 * sq[2 * n - 1] * z0
        b0 = s2n1 * isq[2 * n - 3] * rho2 if n >= 2 else 0.0
        for m in range(0, min(n - 2, mord) + 1):
            inm = isq[n - m] * isq[n + m]
            a = a0 * inm
            b = b0 * sq[n + m - 1] * sq[n - m - 1] * inm
            V[n, m] = a * V[n - 1, m] - b * V[n - 2, m]
            W[n, m] = a * W[n - 1, m] - b * W[n - 2, m]
        m = n - 1
        if m <= mord:
            a = s2n1 * z0
            V[n, m] = a * V[n - 1, m]
            W[n, m] = a * W[n - 1, m]
        if n <= mord:
            c = sq[3] if n == 1 else s2n1 * isq[2 * n]
            vp = V[n - 1, n - 1]
            wp = W[n - 1, n - 1]
            V[n, n] = c * (x0 * vp - y0 * wp)
            W[n, n] = c * (x0 * wp + y0 * vp)


@njit(cache=True, fastmath=_FM)
def _accel_core(r, gm, radius, C, S, nmax, mmax, sq, isq, V, W):
    mmax = min(mmax, nmax)
    _harmonics(r[0], r[1], r[2], radius, nmax + 1, mmax + 1, sq, isq, V, W)
    return _accel_core_filled(gm, radius, C, S, nmax, mmax, sq, V, W, isq)


@njit(cache=True, fastmath=_FM)
def _accel_core_filled(gm, radius, C, S, nmax, mmax, sq, V, W, isq):
    # degree by degree from the highest (small terms first), orders inner (contiguous)
    ax = 0.0
    ay = 0.0
    az = 0.0
    for n in range(nmax, -1, -1):
        q = sq[2 * n + 1] * isq[2 * n + 3]  # sqrt((2n+1)/(2n+3))
        Vn = V[n + 1]
        Wn = W[n + 1]
        Cn = C[n]
        Sn = S[n]
        # m = 0 (S_n0 = 0; N_n0 lacks the sqrt(2) of the other orders)
        c = Cn[0]
        f1 = q * sq[n + 2] * sq[n + 1] * isq[2]
        sx = -2.0 * c * f1 * Vn[1]
        sy = -2.0 * c * f1 * Wn[1]
        sz = -c * q * (n + 1) * Vn[0]
        if n >= 1 and mmax >= 1:
            # m = 1: its (m - 1) = 0 terms carry the extra sqrt(2)
            c = Cn[1]
            s = Sn[1]
            f1 = q * sq[n + 3] * sq[n + 2]
            fm = q * sq[n + 1] * sq[n] * sq[2]
            f0 = q * sq[n + 2] * sq[n]
            sx += f1 * (-c * Vn[2] - s * Wn[2]) + fm * (c * Vn[0] + s * Wn[0])
            sy += f1 * (-c * Wn[2] + s * Vn[2]) + fm * (-c * Wn[0] + s * Vn[0])
            sz -= f0 * (c * Vn[1] + s * Wn[1])
        for m in range(2, min(n, mmax) + 1):
            c = Cn[m]
            s = Sn[m]
            f1 = q * sq[n + m + 2] * sq[n + m + 1]
            fm = q * sq[n - m + 2] * sq[n - m + 1]
            f0 = q * sq[n + m + 1] * sq[n - m + 1]
            vp = Vn[m + 1]
            wp = Wn[m + 1]
            vm = Vn[m - 1]
            wm = Wn[m - 1]
            sx += f1 * (-c * vp - s * wp) + fm * (c * vm + s * wm)
            sy += f1 * (-c * wp + s * vp) + fm * (-c * wm + s * vm)
            sz -= f0 * (c * Vn[m] + s * Wn[m])
        ax += sx
        ay += sy
        az += sz
    k = gm / (radius * radius)
    out = np.empty(3)
    out[0] = 0.5 * k * ax
    out[1] = 0.5 * k * ay
    out[2] = k * az
    return out


@njit(cache=True, fastmath=_FM)
def accel_itrs(r, gm, radius, C, S, nmax, mmax):
    """Gravity acceleration (m/s^2, central term included) at ITRS position ``r`` (m).

    ``C``, ``S``: fully normalised coefficients indexed ``[n, m]``; terms of degree
    <= ``nmax`` and order <= ``mmax`` are summed. ``r`` is float64[3]; returns float64[3].
    """
    sq, isq = _sqrt_table(2 * nmax + 8)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    return _accel_core(r, gm, radius, C, S, nmax, mmax, sq, isq, V, W)


@njit(cache=True, fastmath=_FM)
def accel_itrs_many(r, gm, radius, C, S, nmax, mmax):
    """:func:`accel_itrs` at each row of ``r`` (N, 3); returns (N, 3).

    Prepares the coefficients once (:func:`prepare_coefficients`) for the whole batch.
    """
    K = prepare_coefficients(C, S, nmax)
    return accel_itrs_prepared_many(r, gm, radius, K, nmax, mmax)


@njit(cache=True, fastmath=_FM)
def _gradient_tensor(k, gpp, gpm, gpz, gmm, gmz):
    """The symmetric 3x3 gradient from the five complex second-derivative sums (scale k)."""
    G = np.empty((3, 3))
    G[0, 0] = k * 0.25 * (gpp.real + 2.0 * gpm.real + gmm.real)
    G[1, 1] = k * -0.25 * (gpp.real - 2.0 * gpm.real + gmm.real)
    G[2, 2] = k * -gpm.real
    G[0, 1] = G[1, 0] = k * 0.25 * (gpp.imag - gmm.imag)
    G[0, 2] = G[2, 0] = k * 0.5 * (gpz.real + gmz.real)
    G[1, 2] = G[2, 1] = k * 0.5 * (gpz.imag - gmz.imag)
    return G


@njit(cache=True, fastmath=_FM)
def accel_and_gradient_itrs(r, gm, radius, C, S, nmax, mmax):
    """Acceleration (3,) m/s^2 and its gradient d a_i / d r_j (3, 3) in 1/s^2, ITRS.

    Second derivatives from the ladder operators d+ = dx + i dy, d- = dx - i dy, dz
    acting on Z_nm = V_nm + i W_nm (unnormalised: d+ Z_nm = -Z_{n+1,m+1},
    d- Z_nm = (n-m+2)(n-m+1) Z_{n+1,m-1}, dz Z_nm = -(n-m+1) Z_{n+1,m}; for m = 0,
    d- Z_n0 = -conj(Z_{n+1,1})), with the normalisation ratios folded in, so the
    gradient comes from the same recursion taken to degree nmax + 2.
    """
    mmax = min(mmax, nmax)
    sq, isq = _sqrt_table(2 * nmax + 12)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    _harmonics(r[0], r[1], r[2], radius, nmax + 2, mmax + 2, sq, isq, V, W)
    acc = _accel_core_filled(gm, radius, C, S, nmax, mmax, sq, V, W, isq)
    gpp = 0j
    gpm = 0j
    gmm = 0j
    gpz = 0j
    gmz = 0j
    for n in range(nmax, -1, -1):
        q2 = sq[2 * n + 1] * isq[2 * n + 5]
        for m in range(0, min(n, mmax) + 1):
            cs = complex(C[n, m], -S[n, m])
            a1 = sq[n + m + 1] * sq[n + m + 2]
            b1 = sq[n - m + 1] * sq[n - m + 2]
            half = 1.0 if m > 0 else isq[2]
            zp2 = complex(V[n + 2, m + 2], W[n + 2, m + 2])
            zp1 = complex(V[n + 2, m + 1], W[n + 2, m + 1])
            z0 = complex(V[n + 2, m], W[n + 2, m])
            gpp += cs * (half * q2 * a1 * sq[n + m + 3] * sq[n + m + 4]) * zp2
            gpm -= cs * (q2 * a1 * b1) * z0
            gpz += cs * (half * q2 * a1 * sq[n + m + 3] * sq[n - m + 1]) * zp1
            if m >= 2:
                f = q2 * b1 * sq[n - m + 3] * sq[n - m + 4]
                if m == 2:
                    f *= sq[2]
                gmm += cs * f * complex(V[n + 2, m - 2], W[n + 2, m - 2])
                gmz -= cs * (q2 * sq[n + m + 1] * sq[n - m + 1] * sq[n - m + 2]
                             * sq[n - m + 3]) * complex(V[n + 2, m - 1], W[n + 2, m - 1])
            elif m == 1:
                z1c = complex(V[n + 2, 1], -W[n + 2, 1])
                gmm -= cs * (q2 * sq[n + 2] * sq[n + 3] * sq[n] * sq[n + 1]) * z1c
                gmz -= cs * (q2 * (n + 2) * sq[n] * sq[n + 1]
                             * sq[2]) * complex(V[n + 2, 0], W[n + 2, 0])
            else:
                gmm += cs * (q2 * isq[2] * sq[n + 1] * sq[n + 2] * sq[n + 3] * sq[n + 4]) \
                    * complex(V[n + 2, 2], -W[n + 2, 2])
                gmz += cs * (q2 * isq[2] * (n + 1) * sq[n + 2] * sq[n + 3]) \
                    * complex(V[n + 2, 1], -W[n + 2, 1])
    return acc, _gradient_tensor(gm / (radius * radius * radius), gpp, gpm, gpz, gmm, gmz)


@njit(cache=True, fastmath=_FM)
def accel_and_gradient_itrs_many(r, gm, radius, C, S, nmax, mmax):
    """:func:`accel_and_gradient_itrs` for each row of ``r`` (N, 3): (N, 3) and (N, 3, 3)."""
    a = np.empty((r.shape[0], 3))
    G = np.empty((r.shape[0], 3, 3))
    for i in range(r.shape[0]):
        a[i], G[i] = accel_and_gradient_itrs(r[i], gm, radius, C, S, nmax, mmax)
    return a, G


# ----------------------------------------------------------------- prepared coefficients
# The factors N_nm / N_{n+1,m'} (and their second-order counterparts) depend only on
# (n, m): multiplied into the coefficients once per field, they leave the per-position
# work to the recursion and one multiply-add per term (about twice as fast at 70x70).
@njit(cache=True, fastmath=_FM)
def prepare_coefficients(C, S, nmax):
    """(nmax+1, 6, nmax+2) products of C, S with the acceleration factors, for
    :func:`accel_itrs_prepared`: rows C f1, S f1, C fm, S fm, C f0, S f0 (x2 where the
    kernel halves)."""
    sq, isq = _sqrt_table(2 * nmax + 8)
    K = np.zeros((nmax + 1, 6, nmax + 2))
    for n in range(nmax + 1):
        q = sq[2 * n + 1] * isq[2 * n + 3]
        for m in range(n + 1):
            f1 = q * sq[n + m + 2] * sq[n + m + 1]
            fm = q * sq[n - m + 2] * sq[n - m + 1]
            f0 = 2.0 * q * sq[n + m + 1] * sq[n - m + 1]
            if m == 0:
                f1 *= 2.0 * isq[2]
                fm = 0.0
            elif m == 1:
                fm *= sq[2]
            c = C[n, m]
            s = S[n, m]
            K[n, 0, m] = c * f1
            K[n, 1, m] = s * f1
            K[n, 2, m] = c * fm
            K[n, 3, m] = s * fm
            K[n, 4, m] = c * f0
            K[n, 5, m] = s * f0
    return K


@njit(cache=True, fastmath=_FM)
def _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W):
    ax = 0.0
    ay = 0.0
    az = 0.0
    for n in range(nmax, -1, -1):
        Vn = V[n + 1]
        Wn = W[n + 1]
        k = K[n]
        c1 = k[0]
        s1 = k[1]
        cm = k[2]
        sm = k[3]
        c0 = k[4]
        s0 = k[5]
        sx = -c1[0] * Vn[1]
        sy = -c1[0] * Wn[1]
        sz = -c0[0] * Vn[0]
        for m in range(1, min(n, mmax) + 1):
            vp = Vn[m + 1]
            wp = Wn[m + 1]
            vm = Vn[m - 1]
            wm = Wn[m - 1]
            sx += -c1[m] * vp - s1[m] * wp + cm[m] * vm + sm[m] * wm
            sy += -c1[m] * wp + s1[m] * vp - cm[m] * wm + sm[m] * vm
            sz -= c0[m] * Vn[m] + s0[m] * Wn[m]
        ax += sx
        ay += sy
        az += sz
    f = 0.5 * gm / (radius * radius)
    out = np.empty(3)
    out[0] = f * ax
    out[1] = f * ay
    out[2] = f * az
    return out


@njit(cache=True, fastmath=_FM)
def accel_itrs_prepared(r, gm, radius, K, nmax, mmax):
    """:func:`accel_itrs` with ``K = prepare_coefficients(C, S, nmax_K)``, nmax <= nmax_K."""
    mmax = min(mmax, nmax)
    sq, isq = _sqrt_table(2 * nmax + 8)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    _harmonics(r[0], r[1], r[2], radius, nmax + 1, mmax + 1, sq, isq, V, W)
    return _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W)


@njit(cache=True, fastmath=_FM)
def accel_itrs_prepared_many(r, gm, radius, K, nmax, mmax):
    """:func:`accel_itrs_prepared` at each row of ``r`` (N, 3)."""
    mmax = min(mmax, nmax)
    sq, isq = _sqrt_table(2 * nmax + 8)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    out = np.empty((r.shape[0], 3))
    for i in range(r.shape[0]):
        _harmonics(r[i, 0], r[i, 1], r[i, 2], radius, nmax + 1, mmax + 1, sq, isq, V, W)
        out[i] = _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W)
    return out


@njit(cache=True, fastmath=_FM)
def prepare_gradient_coefficients(C, S, nmax):
    """(nmax+1, 5, nmax+1) complex: (C - iS) times the factors of the second-derivative
    ladder terms d+d+, d+d-, d+dz, d-d-, d-dz (signs included), for
    :func:`accel_and_gradient_itrs_prepared`."""
    sq, isq = _sqrt_table(2 * nmax + 12)
    KG = np.zeros((nmax + 1, 5, nmax + 1), dtype=np.complex128)
    for n in range(nmax + 1):
        q2 = sq[2 * n + 1] * isq[2 * n + 5]
        for m in range(n + 1):
            cs = complex(C[n, m], -S[n, m])
            a1 = sq[n + m + 1] * sq[n + m + 2]
            b1 = sq[n - m + 1] * sq[n - m + 2]
            half = 1.0 if m > 0 else isq[2]
            KG[n, 0, m] = cs * (half * q2 * a1 * sq[n + m + 3] * sq[n + m + 4])
            KG[n, 1, m] = -cs * (q2 * a1 * b1)
            KG[n, 2, m] = cs * (half * q2 * a1 * sq[n + m + 3] * sq[n - m + 1])
            if m >= 2:
                f = q2 * b1 * sq[n - m + 3] * sq[n - m + 4]
                if m == 2:
                    f *= sq[2]
                KG[n, 3, m] = cs * f
                KG[n, 4, m] = -cs * (q2 * sq[n + m + 1] * sq[n - m + 1] * sq[n - m + 2]
                                     * sq[n - m + 3])
            elif m == 1:
                KG[n, 3, m] = -cs * (q2 * sq[n + 2] * sq[n + 3] * sq[n] * sq[n + 1])
                KG[n, 4, m] = -cs * (q2 * (n + 2) * sq[n] * sq[n + 1] * sq[2])
            else:
                KG[n, 3, m] = cs * (q2 * isq[2] * sq[n + 1] * sq[n + 2] * sq[n + 3] * sq[n + 4])
                KG[n, 4, m] = cs * (q2 * isq[2] * (n + 1) * sq[n + 2] * sq[n + 3])
    return KG


@njit(cache=True, fastmath=_FM)
def accel_and_gradient_itrs_prepared(r, gm, radius, K, KG, nmax, mmax):
    """:func:`accel_and_gradient_itrs` with prepared coefficients (``prepare_coefficients``
    and ``prepare_gradient_coefficients`` of the same field, degree >= nmax)."""
    mmax = min(mmax, nmax)
    sq, isq = _sqrt_table(2 * nmax + 12)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    _harmonics(r[0], r[1], r[2], radius, nmax + 2, mmax + 2, sq, isq, V, W)
    acc = _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W)
    gpp = 0j
    gpm = 0j
    gmm = 0j
    gpz = 0j
    gmz = 0j
    for n in range(nmax, -1, -1):
        Vn = V[n + 2]
        Wn = W[n + 2]
        k = KG[n]
        kpp = k[0]
        kpm = k[1]
        kpz = k[2]
        kmm = k[3]
        kmz = k[4]
        gpp += kpp[0] * complex(Vn[2], Wn[2])
        gpm += kpm[0] * complex(Vn[0], Wn[0])
        gpz += kpz[0] * complex(Vn[1], Wn[1])
        gmm += kmm[0] * complex(Vn[2], -Wn[2])
        gmz += kmz[0] * complex(Vn[1], -Wn[1])
        if n >= 1 and mmax >= 1:
            gpp += kpp[1] * complex(Vn[3], Wn[3])
            gpm += kpm[1] * complex(Vn[1], Wn[1])
            gpz += kpz[1] * complex(Vn[2], Wn[2])
            gmm += kmm[1] * complex(Vn[1], -Wn[1])
            gmz += kmz[1] * complex(Vn[0], Wn[0])
        for m in range(2, min(n, mmax) + 1):
            gpp += kpp[m] * complex(Vn[m + 2], Wn[m + 2])
            gpm += kpm[m] * complex(Vn[m], Wn[m])
            gpz += kpz[m] * complex(Vn[m + 1], Wn[m + 1])
            gmm += kmm[m] * complex(Vn[m - 2], Wn[m - 2])
            gmz += kmz[m] * complex(Vn[m - 1], Wn[m - 1])
    return acc, _gradient_tensor(gm / (radius * radius * radius), gpp, gpm, gpz, gmm, gmz)


# ----------------------------------------------------------------------------- field
@dataclass(frozen=True)
class GravityField:
    """A spherical-harmonic gravity field, fully normalised coefficients ``C[n, m]``, ``S[n, m]``.

    ``gm`` m^3/s^2 and ``radius`` m are the model's own (never mix another GM in).
    """

    gm: float
    radius: float
    nmax: int
    C: np.ndarray
    S: np.ndarray
    tide_system: str = "unknown"
    source: str = ""
    epoch_mjd: float | None = None
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        C = np.ascontiguousarray(self.C, dtype=np.float64)
        S = np.ascontiguousarray(self.S, dtype=np.float64)
        n = int(self.nmax)
        if C.shape != (n + 1, n + 1) or S.shape != (n + 1, n + 1):
            raise ValueError(f"C and S must be ({n + 1}, {n + 1}) arrays, got {C.shape}, {S.shape}")
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "S", S)
        object.__setattr__(self, "nmax", n)
        object.__setattr__(self, "gm", float(self.gm))
        object.__setattr__(self, "radius", float(self.radius))

    # -- construction
    @classmethod
    def load(cls, path: str | os.PathLike | None = None, nmax: int | None = 70,
             epoch_mjd: float | None = None, fmt: str | None = None,
             gm: float | None = None, radius: float | None = None) -> "GravityField":
        """Read a field; ``path=None`` is the shipped EIGEN-6S to degree 70.

        ``fmt`` is ``"icgem"`` or ``"egm"`` (guessed from the content when None). EGM files
        carry no GM or R: pass ``gm`` and ``radius``. ``epoch_mjd`` (TT MJD) evaluates
        time-variable ICGEM terms at that date; None keeps their reference-epoch values.
        """
        path = DEFAULT_FIELD if path is None else Path(path)
        if not Path(path).is_file():
            raise XnavError(f"{path}: gravity field file not found; give the path of an ICGEM "
                            ".gfc or EGM coefficient file")
        if fmt is None:
            with open(path, "rb") as fh:
                head = fh.read(200_000).decode("latin-1")
            fmt = "icgem" if re.search(r"^\s*end_of_head", head, re.M) else "egm"
        if fmt == "icgem":
            return read_icgem(path, nmax=nmax, epoch_mjd=epoch_mjd)
        if fmt == "egm":
            if gm is None or radius is None:
                raise XnavError(f"{path}: EGM-format coefficient files give no GM or reference "
                                "radius: pass gm= (m^3/s^2) and radius= (m) of that model")
            return read_egm(path, gm=gm, radius=radius, nmax=nmax)
        raise XnavError(f"{path}: unknown gravity file format {fmt!r}; use 'icgem' or 'egm'")

    def truncated(self, nmax: int) -> "GravityField":
        if nmax > self.nmax:
            raise XnavError(f"{self.source}: the field stops at degree {self.nmax}, "
                            f"cannot give degree {nmax}")
        return replace(self, nmax=int(nmax), C=self.C[: nmax + 1, : nmax + 1].copy(),
                       S=self.S[: nmax + 1, : nmax + 1].copy())

    # -- evaluation
    def _degrees(self, nmax, mmax):
        n = self.nmax if nmax is None else int(nmax)
        if n > self.nmax or n < 0:
            raise XnavError(f"{self.source}: degree {n} requested, the field has 0..{self.nmax}")
        m = n if mmax is None else min(int(mmax), n)
        return n, m

    @cached_property
    def prepared(self) -> np.ndarray:
        """:func:`prepare_coefficients` of this field (computed once, then kept)."""
        return prepare_coefficients(self.C, self.S, self.nmax)

    @cached_property
    def prepared_gradient(self) -> np.ndarray:
        """:func:`prepare_gradient_coefficients` of this field (computed once, then kept)."""
        return prepare_gradient_coefficients(self.C, self.S, self.nmax)

    def acceleration(self, r_itrs, nmax: int | None = None, mmax: int | None = None) -> np.ndarray:
        """Acceleration (m/s^2) at ITRS positions ``r_itrs`` (m), shape (3,) or (N, 3)."""
        n, m = self._degrees(nmax, mmax)
        r = np.ascontiguousarray(r_itrs, dtype=np.float64)
        if r.ndim == 1:
            return accel_itrs_prepared(r, self.gm, self.radius, self.prepared, n, m)
        return accel_itrs_prepared_many(r.reshape(-1, 3), self.gm, self.radius, self.prepared,
                                        n, m).reshape(r.shape)

    def acceleration_and_gradient(self, r_itrs, nmax: int | None = None,
                                  mmax: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Acceleration (3,) m/s^2 and gradient d a / d r (3, 3) 1/s^2 at one ITRS position."""
        n, m = self._degrees(nmax, mmax)
        r = np.ascontiguousarray(r_itrs, dtype=np.float64)
        return accel_and_gradient_itrs_prepared(r, self.gm, self.radius, self.prepared,
                                                self.prepared_gradient, n, m)


# ----------------------------------------------------------------------------- readers
_FLOAT = re.compile(r"[dD]")


def _num(text: str, path, lineno, what) -> float:
    try:
        return float(_FLOAT.sub("e", text))
    except ValueError:
        raise XnavError(f"{path}: line {lineno}: {what} {text!r} is not a number; "
                        "fix or replace the coefficient file") from None


def _date_to_mjd(text: str, path, lineno) -> float:
    m = re.fullmatch(r"(\d{4})(\d{2})(\d{2})(?:\.(\d+))?", text.strip())
    if not m:
        raise XnavError(f"{path}: line {lineno}: reference epoch t0 {text!r} is not yyyymmdd")
    import erfa

    y, mo, d = int(m.group(1)), int(m.group(2)), int(m.group(3))
    jd1, jd2 = erfa.cal2jd(y, mo, d)
    return float(jd1 + jd2 - 2400000.5)


def read_icgem(path, nmax: int | None = None, epoch_mjd: float | None = None) -> GravityField:
    """Read an ICGEM ``.gfc`` file (format 1.0 with EIGEN-6S style time-variable lines).

    Required header keys: ``earth_gravity_constant``, ``radius``, ``max_degree``; ``norm``
    must be ``fully_normalized`` (``unnormalized`` is converted). Coefficients above
    ``nmax`` are skipped while reading.
    """
    path = Path(path)
    header: dict[str, str] = {}
    with open(path, "r", encoding="latin-1") as fh:
        lines = fh.readlines()
    body_start = None
    in_head = False
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("begin_of_head"):
            in_head = True
            continue
        if s.startswith("end_of_head"):
            body_start = i + 1
            break
        parts = s.split()
        if len(parts) >= 2 and (in_head or parts[0] in (
                "earth_gravity_constant", "radius", "max_degree", "norm", "tide_system",
                "modelname", "product_type", "errors", "format")):
            header[parts[0]] = parts[1]
    if body_start is None:
        raise XnavError(f"{path}: no 'end_of_head' line: not an ICGEM .gfc file "
                        "(for 'n m C S' tables use fmt='egm' with gm= and radius=)")
    for key in ("earth_gravity_constant", "radius", "max_degree"):
        if key not in header:
            raise XnavError(f"{path}: header keyword {key!r} is missing; an ICGEM file must "
                            "give earth_gravity_constant, radius and max_degree")
    gm = _num(header["earth_gravity_constant"], path, 0, "earth_gravity_constant")
    radius = _num(header["radius"], path, 0, "radius")
    file_nmax = int(_num(header["max_degree"], path, 0, "max_degree"))
    norm = header.get("norm", "fully_normalized")
    if norm not in ("fully_normalized", "unnormalized"):
        raise XnavError(f"{path}: header 'norm {norm}' is not supported; "
                        "use fully_normalized or unnormalized coefficients")
    if not (gm > 0 and radius > 0 and file_nmax >= 0):
        raise XnavError(f"{path}: header earth_gravity_constant, radius and max_degree must be "
                        "positive")
    n_out = file_nmax if nmax is None else int(nmax)
    if n_out > file_nmax:
        raise XnavError(f"{path}: degree {n_out} requested but max_degree is {file_nmax}")
    C = np.zeros((n_out + 1, n_out + 1))
    S = np.zeros((n_out + 1, n_out + 1))
    ntv = 0
    last_t0: dict[tuple[int, int], float] = {}
    for lineno, line in enumerate(lines[body_start:], start=body_start + 1):
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key not in ("gfc", "gfct", "trnd", "dot", "acos", "asin"):
            continue
        if len(parts) < 5:
            raise XnavError(f"{path}: line {lineno}: '{key}' line needs L M C S, "
                            f"found {line.strip()!r}")
        n, m = int(parts[1]), int(parts[2])
        if m > n or n < 0 or m < 0:
            raise XnavError(f"{path}: line {lineno}: degree {n} order {m} is impossible")
        if n > n_out:
            continue
        c = _num(parts[3], path, lineno, "C")
        s = _num(parts[4], path, lineno, "S")
        if key in ("gfc", "gfct"):
            C[n, m] = c
            S[n, m] = s
            if key == "gfct":
                if len(parts) < 8:
                    raise XnavError(f"{path}: line {lineno}: gfct line lacks its t0 field")
                if (n, m) in last_t0:
                    raise XnavError(f"{path}: line {lineno}: a second gfct line for degree {n} "
                                    f"order {m}: piecewise (ICGEM 2.0, per-interval) time-"
                                    "variable fields are not supported; use a static field "
                                    "or one evaluated at your epoch")
                last_t0[(n, m)] = _date_to_mjd(parts[7], path, lineno)
            continue
        ntv += 1
        if epoch_mjd is None:
            continue
        t0 = last_t0.get((n, m))
        if t0 is None:
            raise XnavError(f"{path}: line {lineno}: '{key}' for degree {n} order {m} comes "
                            "before its gfct line")
        dt = (float(epoch_mjd) - t0) / JULIAN_YEAR_DAYS
        if key in ("trnd", "dot"):
            C[n, m] += c * dt
            S[n, m] += s * dt
        else:
            if len(parts) < 8:
                raise XnavError(f"{path}: line {lineno}: {key} line lacks its period field")
            period = _num(parts[7], path, lineno, "period")
            arg = 2.0 * math.pi * dt / period
            f = math.cos(arg) if key == "acos" else math.sin(arg)
            C[n, m] += c * f
            S[n, m] += s * f
    if norm == "unnormalized":
        C, S = _normalise(C, S)
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(S))):
        raise XnavError(f"{path}: coefficients contain NaN or infinite values")
    if C[0, 0] == 0.0:
        C[0, 0] = 1.0  # some files omit the (0, 0) term, which is 1 by definition
    return GravityField(gm=gm, radius=radius, nmax=n_out, C=C, S=S,
                        tide_system=header.get("tide_system", "unknown"),
                        source=str(path), epoch_mjd=epoch_mjd,
                        meta={"modelname": header.get("modelname", ""),
                              "time_variable_lines": ntv, "max_degree_in_file": file_nmax})


def _normalise(C, S):
    """Unnormalised -> fully normalised: Cbar = C / N_nm (log-gamma, fine to degree ~150)."""
    n_max = C.shape[0] - 1
    Cn, Sn = C.copy(), S.copy()
    for n in range(n_max + 1):
        for m in range(n + 1):
            logn = 0.5 * (math.log((2.0 if m else 1.0) * (2 * n + 1))
                          + math.lgamma(n - m + 1) - math.lgamma(n + m + 1))
            f = math.exp(-logn)
            Cn[n, m] *= f
            Sn[n, m] *= f
    return Cn, Sn


def read_egm(path, gm: float, radius: float, nmax: int | None = None,
             tide_system: str = "unknown") -> GravityField:
    """Read an EGM-style table: one ``n m C S [sigC sigS]`` line per coefficient, fully
    normalised, Fortran ``D`` exponents allowed. GM (m^3/s^2) and R (m) come from the caller."""
    path = Path(path)
    rows = []
    with open(path, "r", encoding="latin-1") as fh:
        for lineno, line in enumerate(fh, start=1):
            parts = line.replace(",", " ").split()
            if not parts or parts[0].startswith("#"):
                continue
            if len(parts) < 4:
                raise XnavError(f"{path}: line {lineno}: expected 'n m C S', found {line.strip()!r}")
            try:
                n, m = int(parts[0]), int(parts[1])
            except ValueError:
                raise XnavError(f"{path}: line {lineno}: degree/order {parts[0]!r} {parts[1]!r} "
                                "are not integers; is this an EGM coefficient table?") from None
            if m > n or m < 0:
                raise XnavError(f"{path}: line {lineno}: degree {n} order {m} is impossible")
            rows.append((n, m, _num(parts[2], path, lineno, "C"), _num(parts[3], path, lineno, "S")))
    if not rows:
        raise XnavError(f"{path}: no coefficient lines found")
    file_nmax = max(r[0] for r in rows)
    n_out = file_nmax if nmax is None else int(nmax)
    if n_out > file_nmax:
        raise XnavError(f"{path}: degree {n_out} requested but the file stops at {file_nmax}")
    C = np.zeros((n_out + 1, n_out + 1))
    S = np.zeros((n_out + 1, n_out + 1))
    for n, m, c, s in rows:
        if n <= n_out:
            C[n, m] = c
            S[n, m] = s
    C[0, 0] = 1.0 if C[0, 0] == 0.0 else C[0, 0]
    if not (gm > 0 and radius > 0):
        raise XnavError(f"{path}: gm and radius must be positive (got {gm}, {radius})")
    return GravityField(gm=gm, radius=radius, nmax=n_out, C=C, S=S, tide_system=tide_system,
                        source=str(path))
