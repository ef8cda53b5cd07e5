"""Pulse profiles and periodicity statistics: folding, the paper's chi-square, Z^2_n, H-test.

Phases are float64 cycle fractions in [0, 1) (values outside are wrapped). Weights, where
given, are per-photon probabilities (e.g. Fermi-LAT weights); the weighted statistics
are normalised by sum(w^2) so that they keep the null distributions of the unweighted
ones (Kerr 2011, ApJ 732, 38).

- :func:`fold`: the profile in ``nbins`` bins (counts, or sums of weights).
- :func:`chi2_profile`: eq. 1 of Zheng et al. 2019, ``sum (P_i - Pbar)^2 / Pbar``, of one
  profile or of many at once (any leading axes); :func:`chi2_profile_weighted` uses the
  null variance of a weighted bin, sum(w^2)/nbins, in place of Pbar.
- :func:`trig_moments` / :func:`z2n`: ``Z^2_m = (2/N) sum_{k<=m} |sum_j e^{2 pi i k phi_j}|^2``
  for all m = 1..n at once (Buccheri et al. 1983).
- :func:`htest`: ``H = max_m (Z^2_m - 4 m + 4)``, m <= 20 (de Jager, Raubenheimer &
  Swanepoel 1989); weighted as Kerr 2011.
- false-alarm probabilities as natural logarithms (they reach 1e-1000 and below for
  bright pulsars): :func:`log_fap_chi2`, :func:`log_fap_z2`, :func:`log_fap_htest` (de
  Jager & Busching 2010: P = exp(-0.4 H)), and :func:`sigma_from_log_p`.

The trigonometric sums are a numba kernel rather than numpy because numpy would need
an n x N array of cos(k phi) (20 x 1e8 x 16 bytes = 32 GB for the H-test of 1e8
photons); the kernel takes one sin/cos per photon and builds the harmonics by the
angle-addition recurrence, in blocks summed in parallel (fixed block order, so results
do not depend on the thread count). The recurrence's error grows ~linearly with k: ~1e-15
at k = 20, far below the statistical fluctuation of any sum.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.special import gammaln, ndtri_exp
from scipy.stats import chi2 as _chi2

_BLOCK = 1 << 12


def _as_phases(phases) -> np.ndarray:
    ph = np.ascontiguousarray(phases, dtype=np.float64).reshape(-1)
    if ph.size and not (ph.min() >= 0.0 and ph.max() < 1.0):  # also catches NaN
        if not np.all(np.isfinite(ph)):
            raise ValueError("phases must be finite (found NaN or inf)")
        ph = ph - np.floor(ph)
        ph[ph >= 1.0] = 0.0  # -1e-17 - floor(-1e-17) rounds to 1.0
    return ph


def _as_weights(weights, n: int) -> np.ndarray | None:
    if weights is None:
        return None
    w = np.ascontiguousarray(weights, dtype=np.float64).reshape(-1)
    if w.size != n:
        raise ValueError(f"weights has {w.size} values for {n} phases")
    return w


# --------------------------------------------------------------------------------------
# folding and chi-square


@numba.njit(cache=True)
def _fold_kernel(ph, w, nbins, out):
    use_w = w.size > 0
    for i in range(ph.size):
        b = int(ph[i] * nbins)
        if b >= nbins:
            b = nbins - 1
        out[b] += w[i] if use_w else 1.0
    return out


def fold(phases, nbins: int, weights=None) -> np.ndarray:
    """Profile of ``phases`` in ``nbins`` equal bins: counts, or sums of ``weights``.

    Bin b holds b/nbins <= phase < (b+1)/nbins. Returns float64 (whole numbers when
    unweighted), shape (nbins,).
    """
    nbins = int(nbins)
    if nbins < 1:
        raise ValueError("nbins must be >= 1")
    ph = _as_phases(phases)
    w = _as_weights(weights, ph.size)
    out = np.zeros(nbins)
    return _fold_kernel(ph, np.empty(0) if w is None else w, nbins, out)


def chi2_profile(counts) -> np.ndarray | float:
    """Eq. 1 of the paper: sum_i (P_i - Pbar)^2 / Pbar over the last axis.

    ``counts`` (..., nbins) profiles of photon counts; returns (...,) (a float for one
    profile). Under the null (no pulsation) it follows chi^2 with nbins - 1 dof. An
    empty profile gives 0.
    """
    p = np.asarray(counts, dtype=np.float64)
    mean = p.mean(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(mean[..., 0] > 0, ((p - mean) ** 2).sum(axis=-1) / mean[..., 0], 0.0)
    return float(c) if c.ndim == 0 else c


def chi2_profile_weighted(wcounts, sum_w2) -> np.ndarray | float:
    """Weighted eq. 1: sum_i (W_i - Wbar)^2 / (sum_j w_j^2 / nbins).

    ``wcounts`` (..., nbins) sums of weights per bin, ``sum_w2`` (...) the sum of the
    squared weights of all photons of each profile. Under the null the variance of a bin
    is sum(w^2)/nbins, so this follows chi^2 with nbins - 1 dof; with unit weights it is
    :func:`chi2_profile`.
    """
    p = np.asarray(wcounts, dtype=np.float64)
    var = np.asarray(sum_w2, dtype=np.float64) / p.shape[-1]
    mean = p.mean(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(var > 0, ((p - mean) ** 2).sum(axis=-1) / var, 0.0)
    return float(c) if c.ndim == 0 else c


def chi2_fold(phases, nbins: int, weights=None) -> float:
    """Fold and return the (weighted) chi-square of eq. 1 in one call."""
    prof = fold(phases, nbins, weights)
    if weights is None:
        return chi2_profile(prof)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    return chi2_profile_weighted(prof, float(np.dot(w, w)))


# --------------------------------------------------------------------------------------
# Fourier statistics


def _moments_py(ph, w, nharm, block):
    # Per block: cos/sin of phi once, then harmonic by harmonic the recurrence
    # c_{k+1} = c_k c_1 - s_k s_1, s_{k+1} = s_k c_1 + c_k s_1 over the block's photons
    # (branch-free loops that vectorise; fastmath only lets the block sums reassociate,
    # there is no error-free arithmetic here). Weights ride along in c and s.
    n = ph.size
    nblocks = (n + block - 1) // block
    part = np.zeros((nblocks, 2, nharm))
    use_w = w.size > 0
    twopi = 2.0 * np.pi
    for b in numba.prange(nblocks):
        lo = b * block
        m = min(n, lo + block) - lo
        c1 = np.empty(m)
        s1 = np.empty(m)
        c = np.empty(m)
        s = np.empty(m)
        for j in range(m):
            a = twopi * ph[lo + j]
            c1[j] = math.cos(a)
            s1[j] = math.sin(a)
            wj = w[lo + j] if use_w else 1.0
            c[j] = c1[j] * wj
            s[j] = s1[j] * wj
        for k in range(nharm):
            sc = 0.0
            ss = 0.0
            for j in range(m):
                sc += c[j]
                ss += s[j]
            part[b, 0, k] = sc
            part[b, 1, k] = ss
            if k + 1 < nharm:
                for j in range(m):
                    cj = c[j]
                    sj = s[j]
                    c[j] = cj * c1[j] - sj * s1[j]
                    s[j] = sj * c1[j] + cj * s1[j]
    return part


# the same code compiled twice: threads pay off only beyond a few blocks (and cost
# much on a loaded machine for the many small sums a scan makes)
_moments_serial = numba.njit(fastmath=True, cache=True)(_moments_py)
_moments_parallel = numba.njit(parallel=True, fastmath=True, cache=True)(_moments_py)
_PARALLEL_MIN = 16 * _BLOCK


def trig_moments(phases, n: int, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """``(C, S)``: C_k = sum_j w_j cos(2 pi k phi_j), S_k likewise with sin, k = 1..n."""
    n = int(n)
    if n < 1:
        raise ValueError("the number of harmonics must be >= 1")
    ph = _as_phases(phases)
    w = _as_weights(weights, ph.size)
    if ph.size == 0:
        return np.zeros(n), np.zeros(n)
    kernel = _moments_parallel if ph.size >= _PARALLEL_MIN else _moments_serial
    part = kernel(ph, np.empty(0) if w is None else w, n, _BLOCK)
    tot = part.sum(axis=0)
    return tot[0], tot[1]


def z2n(phases, n: int, weights=None) -> np.ndarray:
    """Z^2_m for m = 1..n (array of n): (2 / sum w^2) sum_{k<=m} (C_k^2 + S_k^2).

    Unweighted, sum w^2 = N. Under the null Z^2_m follows chi^2 with 2m dof. No phases
    gives zeros.
    """
    c, s = trig_moments(phases, n, weights)
    if weights is None:
        norm = float(np.asarray(phases).size)
    else:
        w = np.asarray(weights, dtype=np.float64)
        norm = float(np.dot(w.reshape(-1), w.reshape(-1)))
    if norm == 0.0:
        return np.zeros(int(n))
    return (2.0 / norm) * np.cumsum(c * c + s * s)


def htest_from_z2(z2) -> tuple[float, int]:
    """``(H, m)`` from the cumulative Z^2_m array: H = max_m (Z^2_m - 4 m + 4)."""
    z = np.asarray(z2, dtype=np.float64)
    h = z - 4.0 * np.arange(z.size)
    i = int(np.argmax(h))
    return float(h[i]), i + 1


def htest(phases, weights=None, m: int = 20) -> tuple[float, int]:
    """H-test (de Jager et al. 1989; weighted: Kerr 2011): ``(H, m_best)``."""
    return htest_from_z2(z2n(phases, m, weights))


# --------------------------------------------------------------------------------------
# false-alarm probabilities (natural logarithms)


def _log_q_cf(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """log Q(a, x), the regularised upper incomplete gamma, by its continued fraction.

    Modified Lentz evaluation of Gamma(a, x) = e^-x x^a / (x + 1 - a - 1(1-a)/(x + 3 - a
    - ...)) (Numerical Recipes 6.2); converges quickly for x > a + 1, which is where
    Q underflows.
    """
    tiny = 1e-300
    b = x + 1.0 - a
    c = np.full_like(x, 1.0 / tiny)
    d = 1.0 / b
    h = d.copy()
    for i in range(1, 400):
        an = -i * (i - a)
        b = b + 2.0
        d = an * d + b
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = b + an / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        delta = d * c
        h = h * delta
        if np.all(np.abs(delta - 1.0) < 1e-15):
            break
    return -x + a * np.log(x) - gammaln(a) + np.log(h)


def log_fap_chi2(chi2, dof) -> np.ndarray | float:
    """ln P(X >= chi2) for X ~ chi^2(dof), finite far below 1e-308."""
    x = np.asarray(chi2, dtype=np.float64)
    k = np.asarray(dof, dtype=np.float64)
    x, k = np.broadcast_arrays(x, k)
    with np.errstate(divide="ignore"):
        out = np.asarray(_chi2.logsf(x, k), dtype=np.float64).copy()
    bad = ~np.isfinite(out) | (out < -600.0)
    if np.any(bad):
        out[bad] = _log_q_cf(0.5 * k[bad], 0.5 * x[bad])
    return float(out) if out.ndim == 0 else out


def log_fap_z2(z2, n) -> np.ndarray | float:
    """ln P(Z^2_n >= z2) under the null: chi^2 with 2n dof."""
    return log_fap_chi2(z2, 2 * np.asarray(n))


def log_fap_htest(h) -> np.ndarray | float:
    """ln P(H >= h) under the null, de Jager & Busching 2010: P = exp(-0.4 h) (m = 20).

    Their calibration is from simulations to H ~ 70; beyond it the exponential tail is
    the asymptotic law (Kerr 2011 derives it analytically).
    """
    out = -0.4 * np.maximum(np.asarray(h, dtype=np.float64), 0.0)
    return float(out) if out.ndim == 0 else out


def sigma_from_log_p(log_p, two_sided: bool = True) -> np.ndarray | float:
    """Gaussian-equivalent significance of a chance probability given as ln p.

    Two-sided (default, PINT's and most authors' convention: p = 0.3173 is 1 sigma):
    p = erfc(sigma / sqrt 2); one-sided: p = Q(sigma) = 1 - Phi(sigma). Uses scipy's
    ``ndtri_exp``, the inverse of ln Phi, which stays exact where p underflows
    (ln p = -1e5 gives 447.2 sigma), rather than ``norm.isf(p)``.
    """
    lp = np.asarray(log_p, dtype=np.float64)
    if np.any(lp > 0):
        raise ValueError("a log probability must be <= 0")
    if two_sided:
        lp = lp - math.log(2.0)
    out = -ndtri_exp(lp)
    return float(out) if np.ndim(out) == 0 else out
