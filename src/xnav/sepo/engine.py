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

Weights (for the bootstrap) are integer photon multiplicities.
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


@dataclass
class DelayGeometry:
    """The orbit-dependent part of the barycentric correction: ``tau_sc = r . u(t)``.

    u(t): TT s since ``mjdref`` -> (N, 3) s/m, ``n / c + v_E / c^2`` (pulsar direction,
    Earth's barycentric velocity); frequency(t): TT s -> spin frequency, Hz.
    """

    mjdref: int
    u: Callable[[np.ndarray], np.ndarray]
    frequency: Callable[[np.ndarray], np.ndarray]


# --------------------------------------------------------------------------- kernels
@nb.njit(parallel=True, cache=True)
def _sort_chunks(phase, dt, order, off):
    for j in nb.prange(off.size - 1):
        lo = off[j]
        hi = off[j + 1]
        idx = np.argsort(phase[lo:hi], kind="mergesort")
        phase[lo:hi] = phase[lo:hi][idx]
        dt[lo:hi] = dt[lo:hi][idx]
        order[lo:hi] = order[lo:hi][idx]


@nb.njit(parallel=True, cache=True)
def _moments(phase, dt, w, unit, off, m_max):
    nchunk = off.size - 1
    s = np.zeros((nchunk, 3, m_max), dtype=np.complex128)
    for j in nb.prange(nchunk):
        for i in range(off[j], off[j + 1]):
            wi = 1.0 if unit else float(w[i])
            if wi == 0.0:
                continue
            z = np.exp(1j * TWO_PI * phase[i])
            zm = 1.0 + 0.0j
            d = float(dt[i])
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
def _lower_bound(arr, lo, hi, x):
    """First index in [lo, hi) with arr[index] >= x (arr sorted ascending)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if arr[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(parallel=True, cache=True)
def _chi2_hists(phase, dt, cw, unit, off, a, b, c, hw, n_bins, n_part):
    # Loop order: chunk outside, candidates inside, so that a chunk's photons stay in
    # cache while every candidate is counted (the binary searches are cache-bound).
    # a, b, c are (J, K) here.
    nchunk, k_n = a.shape
    n_part = max(1, min(nchunk, n_part))
    parts = np.zeros((n_part, k_n, n_bins))
    n3 = 3 * n_bins + 1
    inv_n = 1.0 / n_bins
    for p in nb.prange(n_part):
        j_lo = p * nchunk // n_part
        j_hi = (p + 1) * nchunk // n_part
        for j in range(j_lo, j_hi):
            lo = off[j]
            hi = off[j + 1]
            if hi == lo:
                continue
            h = hw[j]
            tot = float(hi - lo) if unit else cw[hi] - cw[lo]
            for k in range(k_n):
                aj = a[j, k]
                bj = b[j, k]
                cj = c[j, k]
                ap = aj - math.floor(aj)
                w = abs(bj) * h + 0.5 * abs(cj) * h * h + 1e-13
                # edges y_u = (u - n) / n; the cumulative count G(y_u) is 0 below
                # ap - w and tot above 1 + ap + w; only the edges between need a count,
                # and bin (u - 1) mod n gets G(y_u) - G(y_{u-1}).
                u_lo = max(int(math.floor((ap - w) * n_bins)) + n_bins, 1)
                u_hi = min(int(math.ceil((1.0 + ap + w) * n_bins)) + n_bins, n3 - 1)
                prev = 0.0
                bidx = (u_lo - 1) % n_bins
                i0 = lo
                for u in range(u_lo, u_hi + 1):
                    y = (u - n_bins) * inv_n
                    if y <= ap - w:
                        gu = 0.0
                    elif y > 1.0 + ap + w:
                        gu = tot
                    else:
                        i0 = _lower_bound(phase, i0, hi, y - ap - w)
                        gu = float(i0 - lo) if unit else cw[i0] - cw[lo]
                        x1 = y - ap + w
                        i = i0
                        while i < hi and phase[i] < x1:
                            d = float(dt[i])
                            if phase[i] + ap + (bj * d + 0.5 * cj * d * d) < y:
                                gu += 1.0 if unit else cw[i + 1] - cw[i]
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


# --------------------------------------------------------------------------- bounds
def phase_model_residual(h: float, d3: float) -> float:
    """Max residual (cycles) of the 3-node quadratic model of dphi over [-h, h]."""
    return d3 * h ** 3 / (9.0 * math.sqrt(3.0))


def fourier_photon_error(h, m, d1, d2, d3) -> float:
    """Per-photon bound on the error of the expanded harmonic-m phasor (see module doc)."""
    tm = TWO_PI * m
    y = tm * (d1 * h + 0.5 * d2 * h * h)
    return (y ** 3 / 6.0 + tm * tm * (0.5 * d1 * d2 * h ** 3 + d2 * d2 * h ** 4 / 8.0)
            + tm * phase_model_residual(h, d3))


def relative_error_bound(stat: Statistic, h: float, d1: float, d2: float, d3: float,
                         total: float, value: float, hist=None, sums=None) -> float:
    """Bound on |engine - photon-level| / value for chunks of half-length ``h`` s.

    ``total``: sum of weights; ``value``: the statistic (use a conservative low value);
    ``hist``: an n-bin reference profile (chi2); ``sums``: reference |C_m| (Fourier).
    For chi2 this is a bound on the expected change (photons are discrete).
    """
    if value <= 0:
        return math.inf
    if stat.kind == "chi2":
        hist = np.asarray(hist, dtype=np.float64)
        n = hist.size
        pbar = total / n
        pmax, pmin = float(hist.max()), float(hist.min())
        r = phase_model_residual(h, d3)
        switches = 2.0 * r * n * n * pmax
        return switches * (2.0 * (pmax - pmin) + 2.0) / pbar / value
    sums = np.abs(np.asarray(sums))
    m_top = stat.harmonics
    dz = 0.0
    for m in range(1, m_top + 1):
        e = total * fourier_photon_error(h, m, d1, d2, d3)
        dz += 2.0 * (2.0 * sums[m - 1] * e + e * e) / total
    return dz / value


def choose_half_length(stat: Statistic, d1: float, d2: float, d3: float, total: float,
                       value: float, hist=None, sums=None, tol: float = 1e-6,
                       span: float | None = None) -> tuple[float, float]:
    """Largest chunk half-length (s, from a geometric ladder) whose bound is <= ``tol``.

    Returns ``(h, bound)``. ``span`` caps ``h`` at half the data span.
    """
    h = MAX_HALF_LENGTH_S if span is None else min(MAX_HALF_LENGTH_S, max(span / 2, MIN_HALF_LENGTH_S))
    while h > MIN_HALF_LENGTH_S:
        bound = relative_error_bound(stat, h, d1, d2, d3, total, value, hist, sums)
        if bound <= tol:
            return h, bound
        h /= 1.25
    h = MIN_HALF_LENGTH_S
    return h, relative_error_bound(stat, h, d1, d2, d3, total, value, hist, sums)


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


class SignificanceEngine:
    """Compressed, once-phased photons of one instrument; evaluates candidate orbits.

    Build with :meth:`build`. ``evaluate(trajectories)`` returns the statistic of each
    candidate; ``with_weights(w)`` gives the same data with bootstrap multiplicities.
    """

    def __init__(self, *, mjdref, stat, geometry, reference, off, phase, dt, order,
                 t_centre, h_chunk, half_length, weights=None, info=None):
        self.mjdref = int(mjdref)
        self.stat = stat
        self.geometry = geometry
        self.reference = reference
        self.off = off
        self.phase = phase
        self.dt = dt
        self.order = order
        self.t_centre = t_centre
        self.h_chunk = h_chunk
        self.half_length = float(half_length)
        self.info = info
        self.weights = weights
        self.unit = weights is None
        if self.unit:
            self.total = float(phase.size)
            self._cw = np.zeros(1)
            w_for = np.zeros(1, dtype=np.float64)
        else:
            w_for = np.ascontiguousarray(weights, dtype=np.float64)
            self.total = float(w_for.sum())
            self._cw = np.concatenate([[0.0], np.cumsum(w_for)])
        self._moments = None
        if stat.harmonics:
            self._moments = _moments(phase, dt, w_for, self.unit, off, stat.harmonics)
        self._prepare_nodes()

    # ---------------------------------------------------------------- construction
    @classmethod
    def build(cls, t, phase, geometry: DelayGeometry, reference: Trajectory, stat: Statistic,
              *, edge_candidates: Sequence[Trajectory] = (), half_length: float | None = None,
              tol: float = 1e-6, mjdref: int | None = None) -> "SignificanceEngine":
        """Compress photons (TT s ``t`` since ``mjdref``, reference phases ``phase``).

        The chunk half-length comes from :func:`choose_half_length` with the derivative
        bounds of ``edge_candidates`` (the grid's extreme orbits), unless given.
        """
        mjdref = geometry.mjdref if mjdref is None else int(mjdref)
        t = np.asarray(t, dtype=np.float64)
        frac = np.asarray(phase, dtype=np.float64)
        frac = frac - np.floor(frac)
        if t.size < 2 or bool(np.all(t[1:] >= t[:-1])):  # event lists come sorted
            order = np.arange(t.size, dtype=np.int64)
        else:
            order = np.argsort(t, kind="stable").astype(np.int64)
            t = t[order]
            frac = frac[order]
        span = float(t[-1] - t[0]) if t.size else 0.0
        d = (0.0, 0.0, 0.0)
        bound = 0.0
        if half_length is None:
            d = _bounds_for(geometry, reference, edge_candidates, t)
            # conservative reference value: half the statistic of the reference phases
            hist, sums, value = _reference_summary(stat, frac)
            half_length, bound = choose_half_length(stat, *d, total=float(t.size),
                                                    value=0.5 * value, hist=hist, sums=sums,
                                                    tol=tol, span=span)
        length = 2.0 * half_length
        ids = np.floor((t - t[0]) / length).astype(np.int64)
        starts = np.concatenate([[0], np.nonzero(np.diff(ids))[0] + 1, [t.size]]).astype(np.int64)
        tmin = t[starts[:-1]]
        tmax = t[starts[1:] - 1]
        t_centre = 0.5 * (tmin + tmax)
        h_chunk = 0.5 * (tmax - tmin)
        dt = (t - np.repeat(t_centre, np.diff(starts))).astype(np.float32)
        _sort_chunks(frac, dt, order, starts)
        info = EngineInfo(half_length, int(starts.size - 1), int(t.size), bound, d)
        return cls(mjdref=mjdref, stat=stat, geometry=geometry, reference=reference, off=starts,
                   phase=frac, dt=dt, order=order, t_centre=t_centre, h_chunk=h_chunk,
                   half_length=half_length, info=info)

    def with_weights(self, weights_input_order: np.ndarray | None) -> "SignificanceEngine":
        """The same photons with multiplicities (given in the order of the input photons)."""
        w = None if weights_input_order is None else np.asarray(weights_input_order)[self.order]
        return SignificanceEngine(mjdref=self.mjdref, stat=self.stat, geometry=self.geometry,
                                  reference=self.reference, off=self.off, phase=self.phase,
                                  dt=self.dt, order=self.order, t_centre=self.t_centre,
                                  h_chunk=self.h_chunk, half_length=self.half_length,
                                  weights=w, info=self.info)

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
    def coefficients(self, trajectories: Sequence[Trajectory]):
        """Per-chunk quadratic phase-shift models ``(a, b, c)``, each (K, J), cycles."""
        k_n = len(trajectories)
        nchunk = self.t_centre.size
        a = np.empty((k_n, nchunk))
        b = np.empty((k_n, nchunk))
        c = np.empty((k_n, nchunk))
        h = self._h_nodes
        for k, traj in enumerate(trajectories):
            r, _ = traj.interpolate(self._nodes, mjdref=self.mjdref)
            dphi = (self._f * (np.einsum("ij,ij->i", r, self._u) - self._tau_ref)).reshape(-1, 3)
            a[k] = dphi[:, 1]
            b[k] = (dphi[:, 2] - dphi[:, 0]) / (2.0 * h)
            c[k] = (dphi[:, 2] - 2.0 * dphi[:, 1] + dphi[:, 0]) / (h * h)
        return a, b, c

    def evaluate_coefficients(self, a, b, c) -> np.ndarray:
        """Statistic for each candidate given its per-chunk shift models."""
        a = np.ascontiguousarray(a)
        b = np.ascontiguousarray(b)
        c = np.ascontiguousarray(c)
        if self.stat.kind == "chi2":
            hists = _chi2_call(self, a, b, c, int(self.stat.n_bins))
            return from_hist_or_sums(self.stat, hist=hists)
        sums = _fourier(self._moments, a, b, c)
        return from_hist_or_sums(self.stat, sums=sums, total=np.full(a.shape[0], self.total))

    def histograms(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        """n-bin profiles (K, n_bins) of the candidates (chi2 engines only)."""
        a, b, c = self.coefficients(trajectories)
        return _chi2_call(self, a, b, c, int(self.stat.n_bins if self.stat.kind == "chi2" else 32))

    def harmonic_sums(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        """Harmonic sums C_m (K, M) of the candidates (Fourier engines only); with the
        per-chunk coefficients they give analytic derivatives for a joint fit."""
        a, b, c = self.coefficients(trajectories)
        return _fourier(self._moments, a, b, c)

    def evaluate(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        a, b, c = self.coefficients(trajectories)
        return self.evaluate_coefficients(a, b, c)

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
                                    value=value, hist=frac_hist, sums=sums)


def _chi2_call(engine, a, b, c, n_bins):
    return _chi2_hists(engine.phase, engine.dt, engine._cw, engine.unit, engine.off,
                       np.ascontiguousarray(a.T), np.ascontiguousarray(b.T),
                       np.ascontiguousarray(c.T), engine.h_chunk, n_bins,
                       4 * nb.get_num_threads())


def _bounds_for(geometry, reference, candidates, t):
    if not len(candidates):
        return (0.0, 0.0, 0.0)
    probe = np.linspace(float(t[0]), float(t[-1]), 16)
    f_max = float(np.max(np.abs(geometry.frequency(probe))))
    u_max = float(np.max(np.linalg.norm(geometry.u(probe), axis=1)))
    return derivative_bounds(reference, candidates, float(t[0]), float(t[-1]), f_max, u_max)


def _reference_summary(stat: Statistic, frac: np.ndarray):
    from xnav.sepo.statistics import bin_index, chi2_from_hist, harmonic_sums, from_hist_or_sums

    if stat.kind == "chi2":
        hist = np.bincount(bin_index(frac, stat.n_bins), minlength=stat.n_bins).astype(float)
        return hist, None, float(chi2_from_hist(hist))
    # |C_m| for the bound only: an even subsample of at most 2e6 photons, scaled.
    step = max(1, frac.size // 2_000_000)
    sub = frac[::step]
    sums = harmonic_sums(sub, stat.harmonics) * (frac.size / sub.size)
    return None, sums, float(from_hist_or_sums(stat, sums=sums, total=float(frac.size)))
