"""Spherical-harmonic gravity kernels: the acceleration (and its gradient) of a field of
fully normalised Stokes coefficients at ITRS positions, compiled with numba.

:func:`accel_itrs` is the kernel the propagator calls: the acceleration (central term
included) at an ITRS position, in m/s^2; :func:`accel_and_gradient_itrs` adds the 3x3
gradient d(a)/d(r) for the variational equations (state transition matrix); the
``_prepared`` variants take the coefficients with their normalisation factors multiplied
in once per field (:func:`prepare_coefficients`, :func:`prepare_gradient_coefficients`).
The coefficients themselves (files, epochs, :class:`~xnav.orbit.forces.gravity.GravityField`)
live in :mod:`xnav.orbit.forces.gravity`, which re-exports every name here.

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

Speed (one core, 70x70, numba, CPU time measured by ``benchmarks/bench_gravity.py`` on
a shared 2-core machine): ``accel_itrs`` ~15 us per call; with the coefficients prepared
once per field (``prepare_coefficients``, ``GravityField.prepared``: the normalisation
factors multiplied into C and S) ``accel_itrs_prepared`` ~8 us and ``accel_itrs_many``
~7 us per point; the gradient ~37 us, ~23 us prepared. Gravitas (EGM96, C++) took 27 us
per point and Orekit ~55 us per call (through JPype) in the same run. The harmonics are
filled degree by degree, orders innermost, so that the loops vectorise instead of
waiting on the latency of the three-term recursion; at full order each row is summed
as soon as it is made (:func:`_accel_full_order`): ~5.2-5.5 us a point for the prepared
70x70 acceleration and ~20 us with the gradient (filled first: ~7 and ~25 us;
``benchmarks/bench_gravity.py``, docs/benchmarks.md); ``fastmath`` is limited to
contraction and reassociation (no ``nnan``/``ninf``), which changes results at the
1e-16 level only.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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


@njit(cache=True, fastmath=_FM, inline="always")
def _start_harmonics(x, y, z, radius, V, W):
    """The scaled position (x0, y0, z0 = R r / r^2, rho2 = R^2 / r^2) both fills recur
    with, and their degree-0 harmonic V_00 = R / r (W_00 = 0)."""
    r2 = x * x + y * y + z * z
    rho = radius / r2
    V[0, 0] = radius / math.sqrt(r2)
    W[0, 0] = 0.0
    return x * rho, y * rho, z * rho, radius * rho


@njit(cache=True, fastmath=_FM)
def _harmonics(x, y, z, radius, ndeg, mord, sq, isq, V, W):
    """Fill V[n, m], W[n, m] (normalised solid harmonics) for n <= ndeg, m <= min(n, mord).

    Degree by degree: the orders of one degree are independent of each other, so the
    inner loop over m vectorises (a loop along n would be bound by the latency of the
    three-term recursion).
    """
    x0, y0, z0, rho2 = _start_harmonics(x, y, z, radius, V, W)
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
def _recursion_rows(ndeg, sq, isq, K):
    """The factors of :func:`_harmonics`' recursion into rows 6-8 of ``K[n]``, n <= ndeg:
    ``K[n, 6, m] = a_nm``, ``K[n, 7, m] = b_nm`` (m <= n - 2, without the z0 and rho2 of
    the position), ``K[n, 8, 0]`` the sectoral c_n, ``K[n, 8, 1]`` the sub-diagonal
    sqrt(2n+1): the products :func:`_harmonics` forms, z0 and rho2 left out."""
    for n in range(1, ndeg + 1):
        s2n1 = sq[2 * n + 1]
        a0 = s2n1 * sq[2 * n - 1]
        b0 = s2n1 * isq[2 * n - 3] if n >= 2 else 0.0
        for m in range(0, n - 1):
            inm = isq[n - m] * isq[n + m]
            K[n, 6, m] = a0 * inm
            K[n, 7, m] = b0 * sq[n + m - 1] * sq[n - m - 1] * inm
        K[n, 8, 0] = sq[3] if n == 1 else s2n1 * isq[2 * n]
        K[n, 8, 1] = s2n1


@njit(cache=True, fastmath=_FM, inline="always")
def _row_fill(n, kn, V1, W1, V2, W2, Vn, Wn, x0, y0, z0, rho2):
    """Row n (every order m <= n) of the harmonics from rows n - 1 (``V1``, ``W1``) and
    n - 2 (``V2``, ``W2``), the recursion factors read from ``kn = K[n]`` (rows 6-8 of the
    prepared table): the forward-column recursion, the sub-diagonal and the sectoral term."""
    An = kn[6]
    Bn = kn[7]
    for m in range(0, n - 1):
        a = An[m] * z0
        b = Bn[m] * rho2
        Vn[m] = a * V1[m] - b * V2[m]
        Wn[m] = a * W1[m] - b * W2[m]
    a = kn[8, 1] * z0
    Vn[n - 1] = a * V1[n - 1]
    Wn[n - 1] = a * W1[n - 1]
    c = kn[8, 0]
    vp = V1[n - 1]
    wp = W1[n - 1]
    Vn[n] = c * (x0 * vp - y0 * wp)
    Wn[n] = c * (x0 * wp + y0 * vp)


@njit(cache=True, fastmath=_FM)
def _harmonics_tabled(x, y, z, radius, ndeg, K, V, W):
    """:func:`_harmonics` at full order (every m <= n), the recursion factors read from
    the prepared table (rows 6-8 of ``K``, :func:`prepare_coefficients`), row by row with
    :func:`_row_fill`, the fill the interleaved kernels (:func:`_accel_full_order`) use.

    Why a second fill: with every order present the inner loop's trip count is n - 1,
    with no ``min`` against an order limit, and its factors are two contiguous rows instead
    of four gathered square roots; LLVM then vectorises it fully: 2.4 us instead of 3.8 us
    at degree 71 (one core). The values agree with :func:`_harmonics`' to rounding (z0 and
    rho2 multiply in last instead of first: ``tests/test_gravity.py``)."""
    x0, y0, z0, rho2 = _start_harmonics(x, y, z, radius, V, W)
    for n in range(1, ndeg + 1):
        _row_fill(n, K[n], V[n - 1], W[n - 1], V[n - 2], W[n - 2], V[n], W[n], x0, y0, z0,
                  rho2)


@njit(cache=True, fastmath=_FM)
def _fill_prepared(r, radius, K, ndeg, mord, V, W):
    """The harmonics to degree ``ndeg``, order ``mord``, for the prepared kernels: the
    tabled full-order fill where every order is wanted, :func:`_harmonics` otherwise."""
    if mord >= ndeg:
        _harmonics_tabled(r[0], r[1], r[2], radius, ndeg, K, V, W)
    else:
        sq, isq = _sqrt_table(2 * ndeg + 8)
        _harmonics(r[0], r[1], r[2], radius, ndeg, mord, sq, isq, V, W)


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
    """(nmax+3, 9, nmax+3) products of C, S with the acceleration factors, for
    :func:`accel_itrs_prepared`: rows 0-5 of degree n <= nmax are C f1, S f1, C fm, S fm,
    C f0, S f0 (x2 where the kernel halves); rows 6-8 of degree n <= nmax + 2 are the
    recursion factors of :func:`_harmonics_tabled` (a_nm, b_nm, and the sub-diagonal and
    sectoral factors), so that a full-order fill reads them instead of gathering square
    roots (degree nmax + 2 for the gradient)."""
    sq, isq = _sqrt_table(2 * nmax + 12)
    K = np.zeros((nmax + 3, 9, nmax + 3))
    _recursion_rows(nmax + 2, sq, isq, K)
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


@njit(cache=True, fastmath=_FM, inline="always")
def _row_accel_sum(Vn, Wn, k, mtop):
    """Degree n's terms of the acceleration (x, y, z, without GM / 2R^2), orders 0..mtop,
    from row n + 1 of the harmonics (``Vn``, ``Wn``) and ``k = K[n]`` (rows 0-5)."""
    c1 = k[0]
    s1 = k[1]
    cm = k[2]
    sm = k[3]
    c0 = k[4]
    s0 = k[5]
    sx = -c1[0] * Vn[1]
    sy = -c1[0] * Wn[1]
    sz = -c0[0] * Vn[0]
    for m in range(1, mtop + 1):
        vp = Vn[m + 1]
        wp = Wn[m + 1]
        vm = Vn[m - 1]
        wm = Wn[m - 1]
        sx += -c1[m] * vp - s1[m] * wp + cm[m] * vm + sm[m] * wm
        sy += -c1[m] * wp + s1[m] * vp - cm[m] * wm + sm[m] * vm
        sz -= c0[m] * Vn[m] + s0[m] * Wn[m]
    return sx, sy, sz


@njit(cache=True, fastmath=_FM, inline="always")
def _scaled(gm, radius, ax, ay, az):
    f = 0.5 * gm / (radius * radius)
    out = np.empty(3)
    out[0] = f * ax
    out[1] = f * ay
    out[2] = f * az
    return out


@njit(cache=True, fastmath=_FM)
def _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W):
    """The acceleration from filled harmonics (rows 1..nmax + 1 of ``V``, ``W``), the
    degrees summed from the highest down."""
    ax = 0.0
    ay = 0.0
    az = 0.0
    for n in range(nmax, -1, -1):
        sx, sy, sz = _row_accel_sum(V[n + 1], W[n + 1], K[n], min(n, mmax))
        ax += sx
        ay += sy
        az += sz
    return _scaled(gm, radius, ax, ay, az)


@njit(cache=True, fastmath=_FM)
def _accel_full_order(r, gm, radius, K, nmax):
    """The full-order (m <= n) acceleration with the fill and the sum interleaved: row
    n + 1 of the harmonics is made (:func:`_row_fill`) and degree n's sum
    (:func:`_row_accel_sum`) taken from it at once, so only three rows are live, held in
    ``V``, ``W`` (3, nmax + 3) and addressed by index in turn; the degree sums wait in
    ``part`` (nmax + 1, 3) and are added from the highest degree down, the order of
    :func:`_accel_prepared_filled`.

    Why: filled first, the 72 x 72 rows of V and W (83 kB) leave the 32 kB L1 cache before
    the sum reads them back; interleaved, each row is read while it is still there. The
    same operations in the same order, so the same result to the last bit or so
    (``tests/test_gravity.py``), ~15-25 % faster (70x70, one core,
    ``benchmarks/bench_gravity.py`` before and after: ``accel_itrs_many`` 6.8-7.2 ->
    5.2-5.5 us a point; the 5-day propagation's integration 0.81-0.88 -> 0.69-0.76 s,
    ``benchmarks/bench_startup.py``'s in-process figure). The rows are indexed (``V[j]``) rather than
    rotated as views: rotated views compiled no faster than the filled-first kernel, nor
    did buffers passed in by the caller (they are allocated here, where LLVM sees them
    fresh)."""
    V = np.empty((3, nmax + 3))
    W = np.empty((3, nmax + 3))
    part = np.empty((nmax + 1, 3))
    x0, y0, z0, rho2 = _start_harmonics(r[0], r[1], r[2], radius, V, W)
    j1 = 0
    j2 = 2
    jn = 1
    for n in range(1, nmax + 2):
        _row_fill(n, K[n], V[j1], W[j1], V[j2], W[j2], V[jn], W[jn], x0, y0, z0, rho2)
        sx, sy, sz = _row_accel_sum(V[jn], W[jn], K[n - 1], n - 1)
        part[n - 1, 0] = sx
        part[n - 1, 1] = sy
        part[n - 1, 2] = sz
        j2, j1, jn = j1, jn, j2
    ax = 0.0
    ay = 0.0
    az = 0.0
    for n in range(nmax, -1, -1):
        ax += part[n, 0]
        ay += part[n, 1]
        az += part[n, 2]
    return _scaled(gm, radius, ax, ay, az)


@njit(cache=True, fastmath=_FM)
def accel_itrs_prepared(r, gm, radius, K, nmax, mmax):
    """:func:`accel_itrs` with ``K = prepare_coefficients(C, S, nmax_K)``, nmax <= nmax_K."""
    mmax = min(mmax, nmax)
    if mmax == nmax:
        return _accel_full_order(r, gm, radius, K, nmax)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    _fill_prepared(r, radius, K, nmax + 1, mmax + 1, V, W)
    return _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W)


@njit(cache=True, fastmath=_FM)
def accel_itrs_prepared_many(r, gm, radius, K, nmax, mmax):
    """:func:`accel_itrs_prepared` at each row of ``r`` (N, 3)."""
    mmax = min(mmax, nmax)
    out = np.empty((r.shape[0], 3))
    if mmax == nmax:
        for i in range(r.shape[0]):
            out[i] = _accel_full_order(r[i], gm, radius, K, nmax)
        return out
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    for i in range(r.shape[0]):
        _fill_prepared(r[i], radius, K, nmax + 1, mmax + 1, V, W)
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


@njit(cache=True, fastmath=_FM, inline="always")
def _row_gradient_sum(Vn, Wn, k, mtop):
    """Degree n's terms of the gradient's five ladder sums (d+d+, d+d-, d+dz, d-d-, d-dz),
    orders 0..mtop, from row n + 2 of the harmonics and ``k = KG[n]``."""
    kpp = k[0]
    kpm = k[1]
    kpz = k[2]
    kmm = k[3]
    kmz = k[4]
    gpp = kpp[0] * complex(Vn[2], Wn[2])
    gpm = kpm[0] * complex(Vn[0], Wn[0])
    gpz = kpz[0] * complex(Vn[1], Wn[1])
    gmm = kmm[0] * complex(Vn[2], -Wn[2])
    gmz = kmz[0] * complex(Vn[1], -Wn[1])
    if mtop >= 1:
        gpp += kpp[1] * complex(Vn[3], Wn[3])
        gpm += kpm[1] * complex(Vn[1], Wn[1])
        gpz += kpz[1] * complex(Vn[2], Wn[2])
        gmm += kmm[1] * complex(Vn[1], -Wn[1])
        gmz += kmz[1] * complex(Vn[0], Wn[0])
    for m in range(2, mtop + 1):
        gpp += kpp[m] * complex(Vn[m + 2], Wn[m + 2])
        gpm += kpm[m] * complex(Vn[m], Wn[m])
        gpz += kpz[m] * complex(Vn[m + 1], Wn[m + 1])
        gmm += kmm[m] * complex(Vn[m - 2], Wn[m - 2])
        gmz += kmz[m] * complex(Vn[m - 1], Wn[m - 1])
    return gpp, gpm, gpz, gmm, gmz


@njit(cache=True, fastmath=_FM)
def _accel_and_gradient_full_order(r, gm, radius, K, KG, nmax):
    """:func:`_accel_full_order` with the gradient: row n of the harmonics (n <= nmax + 2)
    gives the acceleration's sum of degree n - 1 and the gradient's of degree n - 2 as soon
    as it is made; both sets of degree sums are added from the highest degree down."""
    V = np.empty((3, nmax + 4))
    W = np.empty((3, nmax + 4))
    part = np.empty((nmax + 1, 3))
    gpart = np.empty((nmax + 1, 5), dtype=np.complex128)
    x0, y0, z0, rho2 = _start_harmonics(r[0], r[1], r[2], radius, V, W)
    j1 = 0
    j2 = 2
    jn = 1
    for n in range(1, nmax + 3):
        _row_fill(n, K[n], V[j1], W[j1], V[j2], W[j2], V[jn], W[jn], x0, y0, z0, rho2)
        if n - 1 <= nmax:
            sx, sy, sz = _row_accel_sum(V[jn], W[jn], K[n - 1], n - 1)
            part[n - 1, 0] = sx
            part[n - 1, 1] = sy
            part[n - 1, 2] = sz
        if n >= 2:
            g = _row_gradient_sum(V[jn], W[jn], KG[n - 2], n - 2)
            for q in range(5):
                gpart[n - 2, q] = g[q]
        j2, j1, jn = j1, jn, j2
    ax = 0.0
    ay = 0.0
    az = 0.0
    gs = np.zeros(5, dtype=np.complex128)
    for n in range(nmax, -1, -1):
        ax += part[n, 0]
        ay += part[n, 1]
        az += part[n, 2]
        for q in range(5):
            gs[q] += gpart[n, q]
    return (_scaled(gm, radius, ax, ay, az),
            _gradient_tensor(gm / (radius * radius * radius), gs[0], gs[1], gs[2], gs[3],
                             gs[4]))


@njit(cache=True, fastmath=_FM)
def accel_and_gradient_itrs_prepared(r, gm, radius, K, KG, nmax, mmax):
    """:func:`accel_and_gradient_itrs` with prepared coefficients (``prepare_coefficients``
    and ``prepare_gradient_coefficients`` of the same field, degree >= nmax)."""
    mmax = min(mmax, nmax)
    if mmax == nmax:
        return _accel_and_gradient_full_order(r, gm, radius, K, KG, nmax)
    V = np.empty((nmax + 3, nmax + 3))
    W = np.empty((nmax + 3, nmax + 3))
    _fill_prepared(r, radius, K, nmax + 2, mmax + 2, V, W)
    acc = _accel_prepared_filled(gm, radius, K, nmax, mmax, V, W)
    gs = np.zeros(5, dtype=np.complex128)
    for n in range(nmax, -1, -1):
        g = _row_gradient_sum(V[n + 2], W[n + 2], KG[n], min(n, mmax))
        for q in range(5):
            gs[q] += g[q]
    return acc, _gradient_tensor(gm / (radius * radius * radius), gs[0], gs[1], gs[2], gs[3],
                                 gs[4])
