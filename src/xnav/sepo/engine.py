"""The fast significance engine: every candidate orbit's pulse significance from photons
corrected and phased only once.

Why this exists
---------------
The paper's method re-corrects every photon to the barycentre and re-folds it for every
candidate orbit (126 candidates x 1.6e8 LE photons per pass). Only one part of the
barycentric correction depends on the spacecraft orbit, and linearly to ~1e-17 s over
the grid's 100 km offsets: ``tau_sc(t) = r_sc(t) . u(t)`` with ``u ~ n / c + v_E / c^2``
(the geometric Roemer term and the observer's part of the Einstein delay). The pipeline
(:mod:`xnav.sepo.pipeline`) takes ``u`` as the numerical gradient of the full correction
with respect to ``r_sc``, which also carries the orbit-dependent parts of the solar
Shapiro delay and of the Earth's state at the observer's TDB (~15 ps over the grid,
5e-10 cycle at the Crab's 30 Hz, measured). So the
photons are phased once with a reference orbit (the prior), and a candidate ``k``
differs from it only by the phase shift

    dphi_k(t) = f(t) * (r_k(t) - r_ref(t)) . u(t),

a smooth function of time (|dphi| < 0.02 cycles over the paper's grid).

Compression
-----------
Photons are cut into chunks of length ``L = 2 h`` in time. Per chunk ``j`` (centre
``t_j``) the shift is modelled by the quadratic through its values at
``t_j - h_j, t_j, t_j + h_j``: ``dphi = a_j + b_j dt + c_j dt^2 / 2`` (``dt = t - t_j``).
Its residual is bounded by the quadratic-interpolation remainder
``|r| <= D3 h^3 / (9 sqrt 3)`` with ``D3 = max |d^3 dphi / dt^3|``.

* Binned chi-square (the paper's statistic), computed exactly for the quadratic model:
  the photon phases are kept sorted per chunk; a bin edge ``y`` splits the chunk at
  ``searchsorted(phase, y - a - w)`` and ``searchsorted(phase, y - a + w)`` where
  ``w = |b| h + |c| h^2 / 2`` bounds the model's variation inside the chunk; only the
  few photons between the two (about ``2 w`` of the chunk's photons, ~1 per edge) get
  their shifted phase evaluated one by one. The histogram is then exact for the model,
  and the only difference from photon-level folding is a photon within ``|r|`` of an
  edge changing bin: expected count ``<= 2 r n^2 P_max``, each changing chi2 by at most
  ``(2 (P_max - P_min) + 2) / Pbar``.
* Fourier statistics (Z^2_n, H-test): per chunk the weighted moments
  ``S_pjm = sum_i w_i dt_i^p exp(2 pi i m phi_i)``, p = 0, 1, 2, so that
  ``C_m = sum_j exp(2 pi i m a_j) [S_0 + i 2 pi m b S_1 + (i pi m c - 2 pi^2 m^2 b^2) S_2]``
  (the second-order expansion of ``exp(2 pi i m (b dt + c dt^2 / 2))``). Per photon its
  error is ``E_m <= Y^3/6 + (2 pi m)^2 (|b c| h^3 / 2 + c^2 h^4 / 8) + 2 pi m |r|`` with
  ``Y = 2 pi m (|b| h + |c| h^2 / 2)``; ``|C_m|^2`` moves by at most
  ``2 |C_m| N E_m + (N E_m)^2``.

:func:`choose_half_length` picks the largest ``h`` for which these bounds keep the
statistic within ``tol`` (default 1e-6) relative of photon-level folding, given the
derivative bounds ``D1, D2, D3`` of the grid-edge candidates (the largest orbit
deviations give the largest ``|d dphi / dt|``). :meth:`SignificanceEngine.error_bound`
re-evaluates the bound for any batch actually evaluated, and the scan rebuilds the
engine with shorter chunks if it is ever exceeded.

Storage (memory)
----------------
Each photon is kept as one uint64 word: its reference phase as a 40-bit fraction of a
cycle (rounding error <= 2^-41 cycle) in the high bits and its time offset from its
chunk's centre as a 24-bit fraction of the chunk in the low bits (error <= h 2^-23 s),
so that sorting the words sorts a chunk's photons by phase: 8 bytes a photon, no time
array, no index. The representation error of a photon's phase is then at most
``q = 2^-41 + (D1 + D2 h) (h 2^-23 + |t|max 2^-52)`` cycles
(:func:`representation_error`), which the bounds add to the model residual ``|r|``
(a photon within ``|r| + q`` of an edge may change bin; the phasor error gets
``2 pi m (|r| + q)``). A float64 fraction would cost 8 bytes more a photon for an error
the bound does not see (2^-41 = 4.5e-13 cycle, 15 fs at the Crab).

Chunks are laid on a fixed lattice, ``[t_first + 2 j h, t_first + 2 (j + 1) h)`` (the
empty ones dropped), so :meth:`SignificanceEngine.from_blocks` compresses photons whose
times come block by block from the event file (:class:`xnav.io.event_stream.EventStream`)
and whose phases were computed block by block: the only per-photon array is the words.

Weights (for the bootstrap) are integer photon multiplicities (uint8, 0..255), drawn in
the engine's order (:meth:`SignificanceEngine.resampled`), with an int64 running sum every
``W_BLOCK`` = 32 photons for the bins' weighted counts: 1.25 bytes a photon per replicate.
The recipe's bootstrap pass (:meth:`SignificanceEngine.evaluate_replicates`) keeps none:
the unit-weight statistic and every replicate come from ONE pass over the chunks, each
chunk's multiplicities drawn from the replicates' uniforms (the same ones ``resampled``
would take) into a chunk-local prefix sum, and the binary searches and edge photons
shared by the replicates (5-day LE, 10 replicates: 450 s -> tens of seconds,
docs/benchmarks.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numba as nb
import numpy as np

from xnav.sepo.statistics import Statistic, from_hist_or_sums
from xnav.trajectory import Trajectory

TWO_PI = 2.0 * math.pi
# Safety factor on the orbital angular rate when bounding D3 from D2: the deviation
# between two nearby orbits oscillates at the orbital frequency, with J2 and
# eccentricity harmonics at 2x that frequency and small amplitude.
OMEGA_SAFETY = 2.0
MIN_HALF_LENGTH_S = 1e-3
MAX_HALF_LENGTH_S = 60.0
#: the candidates' per-chunk shift models (a, b, c: 24 bytes a candidate and chunk) are
#: made and used this many bytes' worth of chunks at a time: a POLAR month with drag has
#: 2.2e6 chunks, and 126 candidates' models at once were 6.8 GB
COEFFICIENT_BLOCK_BYTES = 48 << 20


@dataclass
class DelayGeometry:
    """The orbit-dependent part of the barycentric correction: ``tau_sc = r . u(t)``.

    u(t): TT s since ``mjdref`` -> (N, 3) s/m, ``n / c + v_E / c^2`` (pulsar direction,
    Earth's barycentric velocity); frequency(t): TT s -> spin frequency, Hz.
    """

    mjdref: int
    u: Callable[[np.ndarray], np.ndarray]
    frequency: Callable[[np.ndarray], np.ndarray]


# --------------------------------------------------------------------------- storage
#: Each photon is one uint64 word: its reference phase as a 40-bit fraction of a cycle
#: (bits 24-63, phi = p 2^-40, rounded: error <= 2^-41 cycle) and its time offset from
#: the chunk's centre as a 24-bit fraction of the chunk (bits 0-23: dt = (k 2^-23 - 1) h,
#: error <= h 2^-23). Sorting the words sorts the photons by phase.
PHASE_BITS = 40
DT_BITS = 24
PHASE_SCALE = 2.0 ** PHASE_BITS
INV_PHASE_SCALE = 2.0 ** -PHASE_BITS
DT_HALF = 2 ** (DT_BITS - 1)
DT_MASK = (1 << DT_BITS) - 1
#: bootstrap multiplicities (uint8) carry a cumulative sum every W_BLOCK photons (int64)
W_BLOCK = 32


def quantise_phase(frac: np.ndarray) -> np.ndarray:
    """Fractional phases (cycles, any real) as engine words (uint64) with the phase bits
    set (rounded to the nearest 2^-40 cycle, mod 1) and the time bits zero."""
    f = np.asarray(frac, dtype=np.float64)
    f = f - np.floor(f)
    p = np.rint(f * PHASE_SCALE)
    p[p >= PHASE_SCALE] = 0.0  # 1 - 2^-42 rounds to 1: the same phase as 0
    return p.astype(np.uint64) << np.uint64(DT_BITS)


def encode_offsets(dt: np.ndarray, h: float) -> np.ndarray:
    """Time offsets from the chunk centre (|dt| <= h) as the words' 24 time bits."""
    k = np.rint((np.asarray(dt, dtype=np.float64) / h + 1.0) * DT_HALF)
    return np.clip(k, 0, DT_MASK).astype(np.uint64)


def representation_error(h: float, d1: float, d2: float, t_abs: float = 0.0) -> float:
    """Per-photon phase error (cycles) of the stored photons: the 40-bit phase (2^-41
    cycle) plus the 24-bit time offset (h 2^-23, and the float64 rounding of
    ``t - t_centre`` at |t| <= ``t_abs``) times the largest slope of the phase model
    inside a chunk, ``d1 + d2 h``."""
    return 2.0 ** -(PHASE_BITS + 1) + (d1 + d2 * h) * (h * 2.0 ** -(DT_BITS - 1)
                                                        + t_abs * 2.0 ** -52)


# --------------------------------------------------------------------------- kernels
@nb.njit(parallel=True, cache=True)
def _sort_chunks(words, order, off, with_order):
    for j in nb.prange(off.size - 1):
        lo = off[j]
        hi = off[j + 1]
        if hi - lo < 2:
            continue
        if with_order:  # (the in-memory build; from blocks: _sort_words)
            idx = np.argsort(words[lo:hi], kind="mergesort")
            words[lo:hi] = words[lo:hi][idx]
            order[lo:hi] = order[lo:hi][idx]


def _sort_words(words: np.ndarray, off: np.ndarray) -> None:
    """Sort each chunk's words in place (ascending: by phase). numpy's sort of uint64
    (SIMD-vectorised) takes ~8 ns a word, numba's quicksort ~10x that (29 s for the
    5-day LE file's 1.6e8 words); the chunks are shared between threads (numpy
    releases the GIL while it sorts), as many as numba is given."""
    n_thr = max(1, min(int(nb.get_num_threads()), off.size - 1))
    bounds = np.linspace(0, off.size - 1, n_thr + 1).astype(np.int64)

    def run(j_lo, j_hi):
        for j in range(j_lo, j_hi):
            lo, hi = int(off[j]), int(off[j + 1])
            if hi - lo > 1:
                words[lo:hi].sort()

    if n_thr == 1:
        run(0, off.size - 1)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n_thr) as ex:
        list(ex.map(run, bounds[:-1], bounds[1:]))


@nb.njit(cache=True)
def _block_prefix(w, block):
    n = w.size
    nb_ = (n + block - 1) // block
    pre = np.zeros(nb_ + 1, dtype=np.int64)
    acc = 0
    for b in range(nb_):
        pre[b] = acc
        hi = min(n, (b + 1) * block)
        for i in range(b * block, hi):
            acc += w[i]
    pre[nb_] = acc
    return pre


@nb.njit(cache=True, inline="always")
def _cum(pre, w, i):
    """Sum of w[0:i] from the block prefix (at most W_BLOCK - 1 additions)."""
    b = i // W_BLOCK
    acc = pre[b]
    for k in range(b * W_BLOCK, i):
        acc += w[k]
    return float(acc)


#: the Poisson(1) cumulative distribution, P(X <= k) for k = 0..19 (1 - P(X <= 19) < 2^-53:
#: the inverse transform of a float64 uniform is exact to float64)
_POISSON1_CDF = np.cumsum([math.exp(-1.0) / math.factorial(k) for k in range(20)])
_POISSON1_CDF[-1] = 1.0


@nb.njit(cache=True)
def _poisson1(u, cdf, out):
    """Poisson(1) draws by inverse transform of uniforms ``u``: written by hand because
    numpy's Generator.poisson takes ~50 ns a draw (8 s per replicate of 1.5e8 photons),
    this ~5 ns; the uniforms come from the caller's numpy Generator."""
    for i in range(u.size):
        k = 0
        x = u[i]
        while x >= cdf[k] and k < cdf.size - 1:
            k += 1
        out[i] = k


@nb.njit(cache=True, inline="always")
def _phase_int(word):
    return np.int64(word >> np.uint64(DT_BITS))


@nb.njit(cache=True, inline="always")
def _offset(word, h):
    return (float(np.int64(word & np.uint64(DT_MASK))) / DT_HALF - 1.0) * h


@nb.njit(parallel=True, cache=True)
def _moments(words, h, w, unit, off, m_max):
    nchunk = off.size - 1
    s = np.zeros((nchunk, 3, m_max), dtype=np.complex128)
    for j in nb.prange(nchunk):
        for i in range(off[j], off[j + 1]):
            wi = 1.0 if unit else float(w[i])
            if wi == 0.0:
                continue
            z = np.exp(1j * TWO_PI * (float(_phase_int(words[i])) * INV_PHASE_SCALE))
            zm = 1.0 + 0.0j
            d = _offset(words[i], h)
            for m in range(m_max):
                zm = zm * z
                v = wi * zm
                s[j, 0, m] += v
                s[j, 1, m] += v * d
                s[j, 2, m] += v * d * d
    return s


@nb.njit(parallel=True, cache=True)
def _fourier(s, a, b, c):
    k_n, nchunk = a.shape
    m_max = s.shape[2]
    out = np.zeros((k_n, m_max), dtype=np.complex128)
    for k in nb.prange(k_n):
        acc = np.zeros(m_max, dtype=np.complex128)
        for j in range(nchunk):
            z = np.exp(1j * TWO_PI * a[k, j])
            zm = 1.0 + 0.0j
            bj = b[k, j]
            cj = c[k, j]
            for m in range(m_max):
                zm = zm * z
                tm = TWO_PI * (m + 1)
                acc[m] += zm * (s[j, 0, m] + 1j * tm * bj * s[j, 1, m]
                                + (0.5j * tm * cj - 0.5 * tm * tm * bj * bj) * s[j, 2, m])
        out[k] = acc
    return out


@nb.njit(cache=True, inline="always")
def _lower_bound(words, lo, hi, x):
    """First index in [lo, hi) whose phase (cycles) is >= x (words sorted ascending)."""
    thr = np.int64(math.ceil(x * PHASE_SCALE))
    while lo < hi:
        mid = (lo + hi) >> 1
        if _phase_int(words[mid]) < thr:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, inline="always")
def _edge_window(aj, bj, cj, h, n_bins):
    """The bin edges a candidate's shifted chunk can cross: the shift of a photon at
    offset d is ``ap + bj d + cj d^2 / 2`` with ``|d| <= h``, so it lies within ``wd`` of
    ``ap`` (the offset's fractional part). Edges y_u = (u - n) / n; the cumulative count
    G(y_u) is 0 below ap - wd and the chunk's total above 1 + ap + wd, so only the edges
    u_lo .. u_hi need a count. Returns (ap, wd, u_lo, u_hi)."""
    ap = aj - math.floor(aj)
    wd = abs(bj) * h + 0.5 * abs(cj) * h * h + 1e-13
    u_lo = max(int(math.floor((ap - wd) * n_bins)) + n_bins, 1)
    u_hi = min(int(math.ceil((1.0 + ap + wd) * n_bins)) + n_bins, 3 * n_bins)
    return ap, wd, u_lo, u_hi


@nb.njit(parallel=True, cache=True)
def _chi2_hists(words, h, w, pre, unit, off, a, b, c, n_bins, n_part):
    # Loop order: chunk outside, candidates inside, so that a chunk's photons stay in
    # cache while every candidate is counted (the binary searches are cache-bound).
    # a, b, c are (J, K) here.
    nchunk, k_n = a.shape
    n_part = max(1, min(nchunk, n_part))
    parts = np.zeros((n_part, k_n, n_bins))
    inv_n = 1.0 / n_bins
    for p in nb.prange(n_part):
        j_lo = p * nchunk // n_part
        j_hi = (p + 1) * nchunk // n_part
        for j in range(j_lo, j_hi):
            lo = off[j]
            hi = off[j + 1]
            if hi == lo:
                continue
            c_lo = 0.0 if unit else _cum(pre, w, lo)
            tot = float(hi - lo) if unit else _cum(pre, w, hi) - c_lo
            for k in range(k_n):
                bj = b[j, k]
                cj = c[j, k]
                # bin (u - 1) mod n gets G(y_u) - G(y_{u-1}) (see _edge_window)
                ap, wd, u_lo, u_hi = _edge_window(a[j, k], bj, cj, h, n_bins)
                prev = 0.0
                bidx = (u_lo - 1) % n_bins
                i0 = lo
                for u in range(u_lo, u_hi + 1):
                    y = (u - n_bins) * inv_n
                    if y <= ap - wd:
                        gu = 0.0
                    elif y > 1.0 + ap + wd:
                        gu = tot
                    else:
                        i0 = _lower_bound(words, i0, hi, y - ap - wd)
                        gu = float(i0 - lo) if unit else _cum(pre, w, i0) - c_lo
                        x1 = y - ap + wd
                        i = i0
                        while i < hi:
                            ph = float(_phase_int(words[i])) * INV_PHASE_SCALE
                            if ph >= x1:
                                break
                            d = _offset(words[i], h)
                            if ph + ap + (bj * d + 0.5 * cj * d * d) < y:
                                gu += 1.0 if unit else float(w[i])
                            i += 1
                    parts[p, k, bidx] += gu - prev
                    prev = gu
                    bidx += 1
                    if bidx == n_bins:
                        bidx = 0
                parts[p, k, bidx] += tot - prev
    out = np.zeros((k_n, n_bins))
    for p in range(n_part):
        out += parts[p]
    return out


@nb.njit(cache=True, inline="always")
def _poisson1_of(x, cdf):
    """One Poisson(1) draw by inverse transform of the uniform ``x`` (as :func:`_poisson1`)."""
    k = 0
    while x >= cdf[k] and k < cdf.size - 1:
        k += 1
    return k


@nb.njit(parallel=True, cache=True)
def _chi2_hists_replicates(words, h, u, s0, off, j0, j1, a, b, c, n_bins, cdf, parts):
    """Histograms of chunks ``j0 .. j1 - 1`` with unit weights (row 0 of ``parts``' second
    axis) and with the Poisson(1) multiplicities of R bootstrap replicates (rows 1..R),
    in ONE pass over the photons: the binary searches and the edge photons' shifted
    phases are shared by the replicates, and each replicate's counts come from a
    chunk-local prefix sum of its multiplicities (O(1) a lookup, no per-photon array
    kept). ``u`` (R, m): the replicates' uniforms for photons ``s0 .. s0 + m - 1`` (engine
    order), turned into multiplicities here (:func:`_poisson1_of`). ``a, b, c``: (J, K).
    ``parts`` is accumulated into (integer counts in float64: exact,
    whatever the partition). Same edge logic as :func:`_chi2_hists`. Layout: the
    replicate is the fastest axis of ``parts`` (P, K, n_bins, R + 1) and of the prefix
    sums, so that one edge's R + 1 counts are contiguous."""
    n_rep = u.shape[0]
    k_n = a.shape[1]
    n_part = parts.shape[0]
    nch = j1 - j0
    inv_n = 1.0 / n_bins
    for p in nb.prange(n_part):
        jl = j0 + p * nch // n_part
        jh = j0 + (p + 1) * nch // n_part
        if jh <= jl:
            continue
        cmax = 0
        for j in range(jl, jh):
            cmax = max(cmax, off[j + 1] - off[j])
        # int32 (a chunk's weighted count < 2^31; multiplicities <= 19): the chunk's
        # tables stay in the core's cache (4500 photons x 10 replicates: 360 kB)
        pre = np.empty((cmax + 1, n_rep), dtype=np.int32)
        wv = np.empty((max(cmax, 1), n_rep), dtype=np.int32)
        gr = np.zeros(n_rep, dtype=np.int64)
        prev = np.zeros(n_rep, dtype=np.int64)
        for j in range(jl, jh):
            lo = off[j]
            hi = off[j + 1]
            n = hi - lo
            if n == 0:
                continue
            for r in range(n_rep):
                acc = 0
                pre[0, r] = 0
                for i in range(n):
                    wk = _poisson1_of(u[r, lo - s0 + i], cdf)
                    wv[i, r] = wk
                    acc += wk
                    pre[i + 1, r] = acc
            for k in range(k_n):
                bj = b[j, k]
                cj = c[j, k]
                ap, wd, u_lo, u_hi = _edge_window(a[j, k], bj, cj, h, n_bins)
                prev_u = 0
                for r in range(n_rep):
                    prev[r] = 0
                bidx = (u_lo - 1) % n_bins
                i0 = lo
                for ue in range(u_lo, u_hi + 1):
                    y = (ue - n_bins) * inv_n
                    if y <= ap - wd:
                        gu = 0
                        for r in range(n_rep):
                            gr[r] = 0
                    elif y > 1.0 + ap + wd:
                        gu = n
                        for r in range(n_rep):
                            gr[r] = pre[n, r]
                    else:
                        i0 = _lower_bound(words, i0, hi, y - ap - wd)
                        gu = i0 - lo
                        for r in range(n_rep):
                            gr[r] = pre[i0 - lo, r]
                        x1 = y - ap + wd
                        i = i0
                        while i < hi:
                            ph = float(_phase_int(words[i])) * INV_PHASE_SCALE
                            if ph >= x1:
                                break
                            d = _offset(words[i], h)
                            if ph + ap + (bj * d + 0.5 * cj * d * d) < y:
                                gu += 1
                                for r in range(n_rep):
                                    gr[r] += wv[i - lo, r]
                            i += 1
                    parts[p, k, bidx, 0] += float(gu - prev_u)
                    prev_u = gu
                    for r in range(n_rep):
                        parts[p, k, bidx, 1 + r] += float(gr[r] - prev[r])
                        prev[r] = gr[r]
                    bidx += 1
                    if bidx == n_bins:
                        bidx = 0
                parts[p, k, bidx, 0] += float(n - prev_u)
                for r in range(n_rep):
                    parts[p, k, bidx, 1 + r] += float(pre[n, r] - prev[r])


# --------------------------------------------------------------------------- bounds
def phase_model_residual(h: float, d3: float) -> float:
    """Max residual (cycles) of the 3-node quadratic model of dphi over [-h, h]."""
    return d3 * h ** 3 / (9.0 * math.sqrt(3.0))


def fourier_photon_error(h, m, d1, d2, d3, q=0.0) -> float:
    """Per-photon bound on the error of the expanded harmonic-m phasor (see module doc);
    ``q``: the stored photons' phase error (:func:`representation_error`)."""
    tm = TWO_PI * m
    y = tm * (d1 * h + 0.5 * d2 * h * h)
    return (y ** 3 / 6.0 + tm * tm * (0.5 * d1 * d2 * h ** 3 + d2 * d2 * h ** 4 / 8.0)
            + tm * (phase_model_residual(h, d3) + q))


def relative_error_bound(stat: Statistic, h: float, d1: float, d2: float, d3: float,
                         total: float, value: float, hist=None, sums=None,
                         t_abs: float = 0.0) -> float:
    """Bound on |engine - photon-level| / value for chunks of half-length ``h`` s.

    ``total``: sum of weights; ``value``: the statistic (use a conservative low value);
    ``hist``: an n-bin reference profile (chi2); ``sums``: reference |C_m| (Fourier);
    ``t_abs``: the largest |t| (s since mjdref) of the photons. Every photon's phase in
    the engine is off by at most the quadratic model's residual plus the storage's
    :func:`representation_error` (40-bit phase, 24-bit time offset).
    For chi2 this is a bound on the expected change (photons are discrete).
    """
    if value <= 0:
        return math.inf
    q = representation_error(h, d1, d2, t_abs)
    if stat.kind == "chi2":
        hist = np.asarray(hist, dtype=np.float64)
        n = hist.size
        pbar = total / n
        pmax, pmin = float(hist.max()), float(hist.min())
        r = phase_model_residual(h, d3) + q
        switches = 2.0 * r * n * n * pmax
        return switches * (2.0 * (pmax - pmin) + 2.0) / pbar / value
    sums = np.abs(np.asarray(sums))
    m_top = stat.harmonics
    dz = 0.0
    for m in range(1, m_top + 1):
        e = total * fourier_photon_error(h, m, d1, d2, d3, q)
        dz += 2.0 * (2.0 * sums[m - 1] * e + e * e) / total
    return dz / value


def choose_half_length(stat: Statistic, d1: float, d2: float, d3: float, total: float,
                       value: float, hist=None, sums=None, tol: float = 1e-6,
                       span: float | None = None, t_abs: float = 0.0) -> tuple[float, float]:
    """Largest chunk half-length (s, from a geometric ladder) whose bound is <= ``tol``.

    Returns ``(h, bound)``. ``span`` caps ``h`` at half the data span.
    """
    h = MAX_HALF_LENGTH_S if span is None else min(MAX_HALF_LENGTH_S, max(span / 2, MIN_HALF_LENGTH_S))
    while h > MIN_HALF_LENGTH_S:
        bound = relative_error_bound(stat, h, d1, d2, d3, total, value, hist, sums, t_abs)
        if bound <= tol:
            return h, bound
        h /= 1.25
    h = MIN_HALF_LENGTH_S
    return h, relative_error_bound(stat, h, d1, d2, d3, total, value, hist, sums, t_abs)


def derivative_bounds(reference: Trajectory, candidates: Sequence[Trajectory],
                      t_lo: float, t_hi: float, f_max: float, u_max: float) -> tuple[float, float, float]:
    """Bounds (cycles/s, /s^2, /s^3) on the derivatives of dphi_k for ``candidates``.

    From the candidates' own samples over [t_lo, t_hi]: D1 = f |u| max|dv|, D2 = f |u|
    max|da| (finite differences of dv, times 1.2), D3 = D2 * 2 * omega_max (see
    OMEGA_SAFETY).
    """
    d1 = d2 = 0.0
    ts = reference.t[(reference.t >= t_lo) & (reference.t <= t_hi)]
    if ts.size < 8:
        ts = np.linspace(t_lo, t_hi, 64)
    r_ref, v_ref = reference.interpolate(ts)
    omega = float(np.max(np.linalg.norm(np.cross(r_ref, v_ref), axis=1)
                         / np.sum(r_ref ** 2, axis=1)))
    for traj in candidates:
        r, v = traj.interpolate(ts, mjdref=reference.mjdref)
        dv = v - v_ref
        d1 = max(d1, float(np.max(np.linalg.norm(dv, axis=1))))
        da = np.gradient(dv, ts, axis=0)
        d2 = max(d2, 1.2 * float(np.max(np.linalg.norm(da, axis=1))))
    scale = f_max * u_max
    return scale * d1, scale * d2, scale * d2 * OMEGA_SAFETY * omega


# --------------------------------------------------------------------------- engine
@dataclass
class EngineInfo:
    half_length_s: float
    n_chunks: int
    n_photons: int
    bound: float
    d: tuple


class ReferenceSummary:
    """What the chunk bound needs of the reference phases, accumulated block by block:
    the ``n_bins`` profile (chi2, and the report's prior profile) and, for Fourier
    statistics, the harmonic sums |C_m| from an even subsample of at most ~2e6 photons
    (scaled), for the bound only."""

    def __init__(self, stat: Statistic, n_total: int, n_bins: int | None = None):
        self.stat = stat
        self.n_total = int(n_total)
        self.n_bins = int(n_bins or (stat.n_bins if stat.kind == "chi2" else 50))
        self.hist = np.zeros(self.n_bins)
        self._step = max(1, self.n_total // 2_000_000)
        self._sums = np.zeros(max(stat.harmonics, 1), dtype=np.complex128)
        self._n_sub = 0
        self.count = 0

    def add(self, frac: np.ndarray) -> None:
        from xnav.sepo.statistics import bin_index, harmonic_sums

        frac = np.asarray(frac, dtype=np.float64)
        self.hist += np.bincount(bin_index(frac, self.n_bins), minlength=self.n_bins)
        if self.stat.harmonics:
            sub = frac[(-self.count) % self._step::self._step]
            if sub.size:
                self._sums += harmonic_sums(sub, self.stat.harmonics)
                self._n_sub += sub.size
        self.count += frac.size

    def summary(self):
        """``(hist, sums, value)`` of the statistic of the reference phases."""
        from xnav.sepo.statistics import chi2_from_hist

        if self.stat.kind == "chi2":
            return self.hist, None, float(chi2_from_hist(self.hist))
        sums = self._sums * (self.count / max(self._n_sub, 1))
        return None, sums, float(from_hist_or_sums(self.stat, sums=sums, total=float(self.count)))


class SignificanceEngine:
    """Compressed, once-phased photons of one instrument; evaluates candidate orbits.

    Build with :meth:`build` (arrays in memory) or :meth:`from_blocks` (times block by
    block, phases already quantised). ``evaluate(trajectories)`` returns the statistic
    of each candidate; :meth:`resampled` gives the same data with Poisson bootstrap
    multiplicities, :meth:`with_weights` with given ones.

    Memory: per photon one uint64 word (its phase and its time offset from its chunk's
    centre, see ``PHASE_BITS``), sorted by phase within each chunk: 8 bytes; a
    bootstrap replicate adds a uint8 multiplicity and an int64 cumulative sum every
    ``W_BLOCK`` photons (1.25 bytes). Engines built from arrays also keep the photons'
    input order (int64, 8 bytes) for :meth:`with_weights`.
    """

    def __init__(self, *, mjdref, stat, geometry, reference, off, words, order,
                 t_centre, half_length, weights=None, info=None, t_abs=0.0, moments=None,
                 nodes=None):
        self.mjdref = int(mjdref)
        self.stat = stat
        self.geometry = geometry
        self.reference = reference
        self.off = off
        self.words = words
        self.order = order
        self.t_centre = t_centre
        self.half_length = float(half_length)
        self.h_chunk = np.full(t_centre.size, self.half_length)
        self.info = info
        self.t_abs = float(t_abs)
        self.weights = weights
        self.unit = weights is None
        if self.unit:
            self.total = float(words.size)
            self._pre = np.zeros(1, dtype=np.int64)
            self._w = np.zeros(1, dtype=np.uint8)
        else:
            self._w = np.ascontiguousarray(weights, dtype=np.uint8)
            self._pre = _block_prefix(self._w, W_BLOCK)
            self.total = float(self._pre[-1])
        self._moments = moments
        if stat.harmonics and moments is None:
            self._moments = _moments(words, self.half_length, self._w, self.unit, off,
                                     stat.harmonics)
        if nodes is None:
            self._prepare_nodes()
        else:  # the same chunks: the node tables are shared, not recomputed
            self._h_nodes, self._nodes, self._u, self._f, self._tau_ref = nodes

    @property
    def nbytes(self) -> int:
        """Bytes held per the photons (phases, offsets, order, weights)."""
        n = self.words.nbytes + self._w.nbytes + self._pre.nbytes
        return int(n + (0 if self.order is None else self.order.nbytes))

    # ---------------------------------------------------------------- construction
    @classmethod
    def build(cls, t, phase, geometry: DelayGeometry, reference: Trajectory, stat: Statistic,
              *, edge_candidates: Sequence[Trajectory] = (), half_length: float | None = None,
              tol: float = 1e-6, mjdref: int | None = None) -> "SignificanceEngine":
        """Compress photons (TT s ``t`` since ``mjdref``, reference phases ``phase``).

        The chunk half-length comes from :func:`choose_half_length` with the derivative
        bounds of ``edge_candidates`` (the grid's extreme orbits), unless given.
        """
        t = np.asarray(t, dtype=np.float64)
        if t.size < 2 or bool(np.all(t[1:] >= t[:-1])):  # event lists come sorted
            order = np.arange(t.size, dtype=np.int64)
            ph = np.asarray(phase, dtype=np.float64)
        else:
            order = np.argsort(t, kind="stable").astype(np.int64)
            t = t[order]
            ph = np.asarray(phase, dtype=np.float64)[order]
        summ = ReferenceSummary(stat, t.size)
        summ.add(ph - np.floor(ph))
        block = 4_000_000

        def blocks():
            for s in range(0, t.size, block):
                yield t[s:s + block]

        return cls.from_blocks(quantise_phase(ph), blocks, summ, geometry, reference, stat,
                               t_first=float(t[0]), t_last=float(t[-1]),
                               edge_candidates=edge_candidates, half_length=half_length,
                               tol=tol, mjdref=mjdref, order=order)

    @classmethod
    def from_blocks(cls, words: np.ndarray, time_blocks: Callable, summary: ReferenceSummary,
                    geometry: DelayGeometry, reference: Trajectory, stat: Statistic, *,
                    t_first: float, t_last: float, edge_candidates: Sequence[Trajectory] = (),
                    half_length: float | None = None, tol: float = 1e-6,
                    mjdref: int | None = None, order: np.ndarray | None = None
                    ) -> "SignificanceEngine":
        """Compress photons whose reference phases ``words`` (:func:`quantise_phase`,
        time order) are given and whose times ``time_blocks()`` yields again, block by
        block (sorted, s since ``mjdref``). ``words`` is filled (time bits) and sorted
        in place by chunk, and becomes the engine's: pass a copy to keep it. ``summary``: the reference
        phases' :class:`ReferenceSummary`. No per-photon array but the engine's own
        (and one block of times) is held.

        Chunk ``j`` is ``[t_first + 2 j h, t_first + 2 (j + 1) h)`` (the empty ones
        dropped), centred on its middle, half-length ``h``.
        """
        mjdref = geometry.mjdref if mjdref is None else int(mjdref)
        n = int(words.size)
        span = float(t_last - t_first) if n else 0.0
        t_abs = max(abs(t_first), abs(t_last))
        times = np.array([t_first, t_last])
        d = (0.0, 0.0, 0.0)
        bound = 0.0
        if half_length is None:
            d = _bounds_for(geometry, reference, edge_candidates, times)
            # conservative reference value: half the statistic of the reference phases
            hist, sums, value = summary.summary()
            half_length, bound = choose_half_length(stat, *d, total=float(n), value=0.5 * value,
                                                    hist=hist, sums=sums, tol=tol, span=span,
                                                    t_abs=t_abs)
        length = 2.0 * half_length
        n_max = int(math.floor(span / length)) + 1
        counts = np.zeros(n_max, dtype=np.int64)
        i = 0
        for tb in time_blocks():
            tb = np.asarray(tb, dtype=np.float64)
            ids = np.clip(np.floor((tb - t_first) / length).astype(np.int64), 0, n_max - 1)
            counts += np.bincount(ids, minlength=n_max)
            words[i:i + tb.size] |= encode_offsets(tb - (t_first + (ids + 0.5) * length),
                                                   half_length)
            i += tb.size
        if i != n:
            raise ValueError(f"from_blocks: {i} times for {n} phases")
        keep = np.nonzero(counts)[0]
        off = np.concatenate([[0], np.cumsum(counts[keep])]).astype(np.int64)
        t_centre = t_first + (keep + 0.5) * length
        with_order = order is not None
        if with_order:
            _sort_chunks(words, order, off, True)
        else:
            _sort_words(words, off)
        info = EngineInfo(half_length, int(keep.size), n, bound, d)
        return cls(mjdref=mjdref, stat=stat, geometry=geometry, reference=reference, off=off,
                   words=words, order=order, t_centre=t_centre, half_length=half_length,
                   info=info, t_abs=t_abs)

    def _same(self, weights) -> "SignificanceEngine":
        return SignificanceEngine(mjdref=self.mjdref, stat=self.stat, geometry=self.geometry,
                                  reference=self.reference, off=self.off, words=self.words,
                                  order=self.order, t_centre=self.t_centre,
                                  half_length=self.half_length,
                                  weights=weights, info=self.info, t_abs=self.t_abs,
                                  moments=None if weights is not None else self._moments,
                                  nodes=(self._h_nodes, self._nodes, self._u, self._f,
                                         self._tau_ref))

    def with_weights(self, weights_input_order: np.ndarray | None) -> "SignificanceEngine":
        """The same photons with integer multiplicities (0..255) given in the order of
        the input photons (engines built by :meth:`build`, which keep that order)."""
        if weights_input_order is None:
            return self._same(None)
        if self.order is None:
            raise ValueError("with_weights: this engine does not keep the input order "
                             "(built from blocks); use resampled() or with_multiplicities()")
        return self._same(np.asarray(weights_input_order)[self.order])

    def with_multiplicities(self, w: np.ndarray) -> "SignificanceEngine":
        """The same photons with integer multiplicities (uint8) in the engine's order."""
        w = np.asarray(w)
        if w.shape != self.words.shape:
            raise ValueError(f"with_multiplicities: {w.shape} weights for {self.words.size} photons")
        return self._same(w)

    def resampled(self, rng: np.random.Generator, block: int = 1 << 20) -> "SignificanceEngine":
        """A Poisson bootstrap replicate: i.i.d. Poisson(1) multiplicities per photon,
        drawn in the engine's order (the photons are exchangeable, so the replicate has
        the distribution of one drawn in the input order), block by block as uint8 (by
        inverse transform of ``rng``'s uniforms, :func:`_poisson1`)."""
        w = np.empty(self.words.size, dtype=np.uint8)
        for s in range(0, w.size, block):
            m = min(block, w.size - s)
            _poisson1(rng.random(m), _POISSON1_CDF, w[s:s + m])
        return self._same(w)

    def evaluate_replicates(self, trajectories: Sequence[Trajectory],
                            generators: Sequence[np.random.Generator],
                            block: int = 1 << 20) -> tuple[np.ndarray, np.ndarray]:
        """The statistic of each candidate with unit weights and in R Poisson bootstrap
        replicates: ``(values (K,), replicates (R, K))``.

        Replicate ``r`` takes the next ``n_photons`` uniforms of ``generators[r]`` in the
        engine's order, exactly as ``resampled(generators[r]).evaluate(trajectories)``
        does (the same multiplicities, the same histograms to the last count), but for
        chi2 all R + 1 evaluations are ONE pass over the photons
        (:func:`_chi2_hists_replicates`): the binary searches are shared and no
        per-photon multiplicity array is kept (the uniforms are drawn ``block`` photons
        at a time). Fourier statistics (and weighted engines) take one
        :meth:`resampled` engine per replicate."""
        k_n = len(trajectories)
        n_rep = len(generators)
        if self.stat.kind != "chi2" or not self.unit:
            # the replicates share this engine's chunks and node tables, so its models
            # serve them all (made once where they fit in one block)
            coef = _CoefficientBlocks(self, trajectories)
            values = self._statistic(self._accumulated(coef), k_n)
            reps = np.empty((n_rep, k_n))
            for r, g in enumerate(generators):
                rep = self.resampled(g, block)
                reps[r] = rep._statistic(rep._accumulated(coef), k_n)
            return values, reps
        n_bins = int(self.stat.n_bins)
        off = self.off
        nchunk = off.size - 1
        coef = _CoefficientBlocks(self, trajectories)
        parts = np.zeros((2 * nb.get_num_threads(), k_n, n_bins, n_rep + 1))
        u = np.empty((n_rep, 0))
        pool = None
        if n_rep > 1 and nb.get_num_threads() > 1:
            from concurrent.futures import ThreadPoolExecutor

            pool = ThreadPoolExecutor(min(n_rep, nb.get_num_threads()))
        try:
            j0 = 0
            while j0 < nchunk:
                s0 = int(off[j0])
                j1 = max(j0 + 1, int(np.searchsorted(off, s0 + block, side="right")) - 1)
                j1 = min(j1, nchunk)
                m = int(off[j1]) - s0
                if u.shape[1] != m:
                    u = np.empty((n_rep, m))
                if pool is None:
                    for r, g in enumerate(generators):
                        g.random(out=u[r])
                else:  # numpy draws without the GIL: the generators fill their rows in parallel
                    list(pool.map(lambda r, u=u: generators[r].random(out=u[r]), range(n_rep)))
                for c0, c1, at, bt, ct in coef.transposed(j0, j1):
                    _chi2_hists_replicates(self.words, self.half_length, u, s0,
                                           off[c0:c1 + 1], 0, c1 - c0, at, bt, ct, n_bins,
                                           _POISSON1_CDF, parts)
                j0 = j1
        finally:
            if pool is not None:
                pool.shutdown()
        hists = np.ascontiguousarray(parts.sum(axis=0).transpose(2, 0, 1))  # (R + 1, K, bins)
        out = from_hist_or_sums(self.stat, hist=hists.reshape(-1, n_bins)).reshape(n_rep + 1, k_n)
        return out[0], out[1:]

    def _prepare_nodes(self):
        h = np.maximum(self.h_chunk, 1e-3)
        self._h_nodes = h
        nodes = np.stack([self.t_centre - h, self.t_centre, self.t_centre + h], axis=1).ravel()
        self._nodes = nodes
        self._u = np.asarray(self.geometry.u(nodes), dtype=np.float64).reshape(-1, 3)
        self._f = np.asarray(self.geometry.frequency(nodes), dtype=np.float64).reshape(-1)
        r_ref, _ = self.reference.interpolate(nodes, mjdref=self.mjdref)
        self._tau_ref = np.einsum("ij,ij->i", r_ref, self._u)

    # ---------------------------------------------------------------- evaluation
    def coefficients(self, trajectories: Sequence[Trajectory], j0: int = 0,
                     j1: int | None = None):
        """Per-chunk quadratic phase-shift models ``(a, b, c)``, each (K, j1 - j0), cycles,
        of chunks ``j0 .. j1 - 1`` (default: all)."""
        j1 = self.t_centre.size if j1 is None else int(j1)
        k_n = len(trajectories)
        nchunk = j1 - j0
        a = np.empty((k_n, nchunk))
        b = np.empty((k_n, nchunk))
        c = np.empty((k_n, nchunk))
        h = self._h_nodes[j0:j1]
        nodes = self._nodes[3 * j0:3 * j1]
        u = self._u[3 * j0:3 * j1]
        f = self._f[3 * j0:3 * j1]
        tau = self._tau_ref[3 * j0:3 * j1]
        for k, traj in enumerate(trajectories):
            r, _ = traj.interpolate(nodes, mjdref=self.mjdref)
            dphi = (f * (np.einsum("ij,ij->i", r, u) - tau)).reshape(-1, 3)
            a[k] = dphi[:, 1]
            b[k] = (dphi[:, 2] - dphi[:, 0]) / (2.0 * h)
            c[k] = (dphi[:, 2] - 2.0 * dphi[:, 1] + dphi[:, 0]) / (h * h)
        return a, b, c

    def _accumulate(self, a, b, c, j0: int = 0):
        """Chunks ``j0 .. j0 + J - 1``' share of each candidate's histogram (chi2: (K,
        n_bins), exact counts) or harmonic sums (Fourier: (K, M))."""
        j1 = j0 + a.shape[1]
        if self.stat.kind == "chi2":
            return _chi2_hists(self.words, self.half_length, self._w, self._pre, self.unit,
                               self.off[j0:j1 + 1], np.ascontiguousarray(a.T),
                               np.ascontiguousarray(b.T), np.ascontiguousarray(c.T),
                               int(self.stat.n_bins), 4 * nb.get_num_threads())
        return _fourier(self._moments[j0:j1], np.ascontiguousarray(a),
                        np.ascontiguousarray(b), np.ascontiguousarray(c))

    def _statistic(self, acc, k_n: int) -> np.ndarray:
        if self.stat.kind == "chi2":
            return from_hist_or_sums(self.stat, hist=acc)
        return from_hist_or_sums(self.stat, sums=acc, total=np.full(k_n, self.total))

    def _accumulated(self, coef: "_CoefficientBlocks"):
        """Histograms or harmonic sums of ``coef``'s candidates, their per-chunk models
        made a block of chunks at a time (:data:`COEFFICIENT_BLOCK_BYTES`): the same counts
        as all chunks at once (chi2: integer counts, exact; Fourier: to rounding)."""
        acc = None
        for j0, _, a, b, c in coef.blocks():
            part = self._accumulate(a, b, c, j0)
            acc = part if acc is None else acc + part
        return acc

    def histograms(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        """n-bin profiles (K, n_bins) of the candidates (chi2 engines only)."""
        if self.stat.kind == "chi2":
            return self._accumulated(_CoefficientBlocks(self, trajectories))
        a, b, c = self.coefficients(trajectories)
        return _chi2_call(self, a, b, c, 32)

    def harmonic_sums(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        """Harmonic sums C_m (K, M) of the candidates (Fourier engines only); with the
        per-chunk coefficients they give analytic derivatives for a joint fit."""
        return self._accumulated(_CoefficientBlocks(self, trajectories))

    def evaluate(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        return self._statistic(self._accumulated(_CoefficientBlocks(self, trajectories)),
                               len(trajectories))

    def error_bound(self, trajectories: Sequence[Trajectory], value: float) -> float:
        """The relative-error bound for this batch (derivative bounds from its orbits)."""
        t = self.t_centre
        d = _bounds_for(self.geometry, self.reference, trajectories, t)
        frac_hist, sums = None, None
        if self.stat.kind == "chi2":
            frac_hist = self.histograms([self.reference])[0]
        else:
            sums = self.harmonic_sums([self.reference])[0]
        return relative_error_bound(self.stat, self.half_length, *d, total=self.total,
                                    value=value, hist=frac_hist, sums=sums, t_abs=self.t_abs)


class _CoefficientBlocks:
    """An engine's chunks in blocks whose candidates' models (a, b, c) fit in
    :data:`COEFFICIENT_BLOCK_BYTES`; one block (all chunks) where they fit at once."""

    def __init__(self, engine: SignificanceEngine, trajectories: Sequence[Trajectory]):
        self.engine = engine
        self.trajectories = trajectories
        self.nchunk = int(engine.t_centre.size)
        self.step = max(1, COEFFICIENT_BLOCK_BYTES // (24 * max(1, len(trajectories))))
        self._cache = None  # the last block made, (c0, c1, at, bt, ct)
        self._single = None  # the one block, where one holds them all

    def blocks(self):
        """(j0, j1, a, b, c) per block, a, b, c (K, j1 - j0). A single block is kept once
        made, so that walking the blocks again (the bootstrap replicates) does not make
        the models again; several blocks are made on each walk (that is their point)."""
        if self.step >= self.nchunk:
            if self._single is None:
                self._single = (0, self.nchunk,
                                *self.engine.coefficients(self.trajectories, 0, self.nchunk))
            yield self._single
            return
        for j0 in range(0, self.nchunk, self.step):
            j1 = min(self.nchunk, j0 + self.step)
            yield (j0, j1, *self.engine.coefficients(self.trajectories, j0, j1))

    def transposed(self, j0: int, j1: int):
        """(c0, c1, aT, bT, cT), (c1 - c0, K) each, covering chunks j0 .. j1 - 1, the
        blocks made once each as the caller walks the chunks in order."""
        c0 = j0
        while c0 < j1:
            b0 = (c0 // self.step) * self.step
            if self._cache is None or self._cache[0] != b0:
                b1 = min(self.nchunk, b0 + self.step)
                a, b, c = self.engine.coefficients(self.trajectories, b0, b1)
                self._cache = (b0, b1, np.ascontiguousarray(a.T), np.ascontiguousarray(b.T),
                               np.ascontiguousarray(c.T))
                del a, b, c
            b0, b1, at, bt, ct = self._cache
            c1 = min(j1, b1)
            yield c0, c1, at[c0 - b0:c1 - b0], bt[c0 - b0:c1 - b0], ct[c0 - b0:c1 - b0]
            c0 = c1


def _chi2_call(engine, a, b, c, n_bins):
    return _chi2_hists(engine.words, engine.half_length, engine._w, engine._pre, engine.unit,
                       engine.off, np.ascontiguousarray(a.T), np.ascontiguousarray(b.T),
                       np.ascontiguousarray(c.T), n_bins, 4 * nb.get_num_threads())


def _bounds_for(geometry, reference, candidates, t):
    if not len(candidates):
        return (0.0, 0.0, 0.0)
    probe = np.linspace(float(t[0]), float(t[-1]), 16)
    f_max = float(np.max(np.abs(geometry.frequency(probe))))
    u_max = float(np.max(np.linalg.norm(geometry.u(probe), axis=1)))
    return derivative_bounds(reference, candidates, float(t[0]), float(t[-1]), f_max, u_max)
