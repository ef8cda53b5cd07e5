"""Joint orbit estimation: maximise a template-free pulse statistic over all six elements.

The paper scans one element at a time with the other five fixed. Here the orbit at the
epoch t0 is fitted at once by Levenberg-Marquardt on analytic derivatives, with the
statistic's own invariance to a constant phase shift playing the role of the
phase-offset nuisance (and, optionally, a clock-rate error as a fitted nuisance). The
steps move theta = the GCRS state (r, v) at t0 (``coordinates="state"``, non-singular for
every orbit) or the osculating elements (a, e, i, raan, argp, M); the result is reported
in both. Below, "theta" is either.

Statistic
---------
Photons are phased once with a reference orbit (the prior); a candidate orbit differs
from it by the phase shift ``dphi(t) = f(t) (r(t; theta) - r_ref(t)) . u(t)`` with
``u = n / c + v_E / c^2`` (the orbit-dependent delay, as in :mod:`xnav.sepo.engine`).
Per time chunk j (centre t_j, half-length h_j) the shift is the quadratic through its
values at t_j - h_j, t_j, t_j + h_j: ``dphi = a_j + b_j dt + c_j dt^2 / 2``, and the
chunk keeps the moments ``S_pjm = sum_i w_i dt_i^p exp(2 pi i m phi_i)``, p = 0, 1, 2,
so that the harmonic sums of a candidate are

    C_m = sum_j exp(i tau a_j) [S_0 + i tau b_j S_1 + (i tau c_j / 2 - tau^2 b_j^2 / 2) S_2],
    tau = 2 pi m

(second order in the within-chunk variation of the shift, which is ~1e-6 cycles for a
10 s chunk and a 10 km offset: the expansion's error is ~1e-12 of the statistic). The
statistic is ``S = (2 / N) sum_m w_m |C_m|^2`` with weights ``w_m``:

* ``z2``: ``w_m = 1`` for m <= n: the Z^2_n of Buccheri et al. (1983);
* ``chi2``: ``w_m = sinc^2(m / n_bins)`` for m < n_bins: the paper's n-bin chi-square
  averaged over the position of the bin grid. Derivation: two photons share a bin with
  probability ``max(0, 1 - n |phi - phi'|)`` over a uniform grid offset, a triangle whose
  Fourier series is ``(1/n) sum_k sinc^2(k / n) exp(2 pi i k (phi - phi'))``; so
  ``E[sum_b n_b^2] = (1/n) sum_k sinc^2(k/n) |C_k|^2`` and
  ``E[chi2] = (n / N) E[sum_b n_b^2] - N = (2 / N) sum_{k >= 1} sinc^2(k / n) |C_k|^2``.
  The binned chi-square itself is a step function of theta (a photon crossing a bin
  edge changes it by a jump) that no Newton method can use; its grid-averaged form is
  smooth and has the same expectation. Harmonics from n_bins on are dropped
  (sinc^2 vanishes at m = n_bins and its later lobes weigh < 1/pi^2).

The derivatives are analytic through the compressed data: ``dC_m / d theta = sum_j
(dC_mj / d(a, b, c)_j) d(a, b, c)_j / d theta``, where ``d(a, b, c)_j / d theta`` are the
same three-node combinations of ``f u . d r / d theta`` and ``d r(t) / d theta =
Phi_r(t, t0) J(theta)`` comes from the propagator's STM (:mod:`xnav.joint.crlb`). The
Hessian keeps every term except the second derivative of the orbit with respect to the
elements (multiplied by the per-chunk score, which averages to zero at the maximum).

Why Z^2 / 2 is a log-likelihood (the covariance)
------------------------------------------------
For a weak pulse the photon phases follow ``p(phi) = 1 + sum_m 2 Re(alpha_m^*
exp(2 pi i m phi))`` with unknown alpha_m (the template, free: "template-free"; its
phases include the constant offset). Expanding the Poisson log-likelihood to second
order in alpha and maximising over alpha gives ``max_alpha log L = sum_m |C_m|^2 / N =
Z^2 / 2``: half the statistic is the profile log-likelihood of theta with the template
and the phase offset profiled out. Its curvature ``-d^2 (S/2) / d theta^2`` is then the
observed Fisher information and its inverse the covariance (with a Gaussian prior,
``+ J^T C^-1 J``). For a strong pulse, or for the chi-square weights, S / 2 is not
exactly a log-likelihood; the covariance is then the sandwich ``F^-1 V F^-1``. Linearising
the score over photons gives ``V = kappa F`` with one scalar per photon set:

    kappa = 2 E[h(phi)^2] / sum_m w_m tau^2 |alpha_m|^2,
    h(phi) = sum_m w_m Re(i tau alpha_m^* exp(i tau phi)),

which is 1 for Z^2 in the weak-signal limit (E[h^2] = sum tau^2 |alpha|^2 / 2 for a
nearly uniform phase distribution). E[h^2] needs harmonics up to 2n of the photons,
which the compression keeps (p = 0 only). :mod:`xnav.joint.covariance` cross-checks the
result with a bootstrap of the photons.

Several event lists: each :class:`PhotonSet` has its own direction and frequency
(pulsar), reference phases and chunks; sets with the same ``group`` share one template
and phase offset (their C_m add coherently: instruments of one pulsar with the same
profile), sets in different groups add their statistics (the paper's "all detectors").

No library maximises a pulsar statistic over orbit elements through an STM; hence this
module. The bookkeeping is vectorised numpy over chunks; the photon compression is a
numba kernel (one pass over the photons, parallel over chunks).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from xnav.constants import GM_EARTH_M3_S2
from xnav.errors import XnavError
from xnav.io.events import non_decreasing
from xnav.joint import crlb

TWO_PI = 2.0 * math.pi
DEFAULT_CHUNK_S = 10.0
COORDINATES = ("state", "elements")
MAX_ITER = 50
#: Convergence: the Newton step is below this many sigma (in the curvature's metric).
STEP_TOL_SIGMA = 1e-3


# --------------------------------------------------------------------------- statistic
@dataclass(frozen=True)
class JointStatistic:
    """``z2`` (Z^2_n, ``n_harmonics``) or ``chi2`` (grid-averaged n-bin chi-square)."""

    kind: str = "z2"
    n_harmonics: int = 2
    n_bins: int = 50

    def __post_init__(self):
        if self.kind not in ("z2", "chi2"):
            raise XnavError(f"statistic {self.kind!r}: the joint fit supports z2 and chi2")
        if self.kind == "z2" and not 1 <= self.n_harmonics <= 64:
            raise XnavError(f"statistic n_harmonics = {self.n_harmonics}: expected 1..64")
        if self.kind == "chi2" and not 2 <= self.n_bins <= 256:
            raise XnavError(f"statistic n_bins = {self.n_bins}: expected 2..256")

    @property
    def weights(self) -> np.ndarray:
        if self.kind == "z2":
            return np.ones(self.n_harmonics)
        m = np.arange(1, self.n_bins)
        return np.sinc(m / self.n_bins) ** 2

    @property
    def harmonics(self) -> int:
        return self.weights.size

    def describe(self) -> str:
        return (f"Z^2_{self.n_harmonics}" if self.kind == "z2"
                else f"chi2 ({self.n_bins} bins, grid-averaged)")


# --------------------------------------------------------------------------- photons
@dataclass
class PhotonSet:
    """One event list: TT times (s since ``mjdref``), phases computed with ``reference``.

    ``u(t)``: (N, 3) s/m, ``n / c + v_E / c^2``; ``frequency(t)``: Hz. ``group``: sets with
    the same group share template and phase offset (default: the set's own name).
    """

    t: np.ndarray
    phase: np.ndarray | None      # None: compress(..., phase_of=...) computes them
    reference: object
    u: Callable
    frequency: Callable
    mjdref: int
    name: str = "events"
    group: str | None = None
    direction: np.ndarray | None = None


@nb.njit(parallel=True, cache=True)
def _chunk_moments(phase, dt, w, off, m_max, p_max):
    nchunk = off.size - 1
    s = np.zeros((nchunk, p_max + 1, m_max), dtype=np.complex128)
    for j in nb.prange(nchunk):
        for i in range(off[j], off[j + 1]):
            wi = w[i]
            if wi == 0.0:
                continue
            z = np.exp(1j * TWO_PI * phase[i])
            zm = 1.0 + 0.0j
            d = dt[i]
            for m in range(m_max):
                zm = zm * z
                v = wi * zm
                for p in range(p_max + 1):
                    s[j, p, m] += v
                    v = v * d
    return s


@nb.njit(parallel=True, cache=True)
def _chunk_moments_unit(t, phase, tc, off, m_max):
    """Unit weights, both moment sets in one pass: ``S_pjm`` (p <= 2, m <= m_max) and the
    p = 0 sums up to ``2 m_max`` (for kappa); ``dt`` formed on the fly from ``t`` and the
    chunk centres ``tc`` (no per-photon temporary)."""
    nchunk = off.size - 1
    s = np.zeros((nchunk, 3, m_max), dtype=np.complex128)
    e = np.zeros((nchunk, 2 * m_max), dtype=np.complex128)
    for j in nb.prange(nchunk):
        c = tc[j]
        for i in range(off[j], off[j + 1]):
            x = phase[i]
            z = np.exp(1j * TWO_PI * (x - np.floor(x)))
            d = t[i] - c
            d2 = d * d
            zm = 1.0 + 0.0j
            for m in range(m_max):
                zm = zm * z
                s[j, 0, m] += zm
                s[j, 1, m] += zm * d
                s[j, 2, m] += zm * d2
                e[j, m] += zm
            for m in range(m_max, 2 * m_max):
                zm = zm * z
                e[j, m] += zm
    return s, e


@dataclass
class CompressedSet:
    """Per-chunk moments of one photon set, with the reference delay at the chunk nodes.

    ``order``/``off``/``frac``/``dt`` keep the photons for the bootstrap; they are None when
    the set was compressed in streaming mode (``keep_photons=False``).
    """

    name: str
    group: str
    mjdref: int
    t_centre: np.ndarray
    h: np.ndarray
    nodes: np.ndarray            # (J, 3) node times
    fu: np.ndarray               # (J, 3, 3) f(t) u(t) at the nodes
    tau_ref: np.ndarray          # (J, 3) f u . r_ref at the nodes (cycles)
    moments: np.ndarray          # (J, 3, M)
    moments0_ext: np.ndarray     # (J, 2M) p = 0 up to 2M harmonics
    total: float
    # for the bootstrap: the photons in chunk order
    order: np.ndarray = field(repr=False, default=None)
    off: np.ndarray = field(repr=False, default=None)
    frac: np.ndarray = field(repr=False, default=None)
    dt: np.ndarray = field(repr=False, default=None)
    direction: np.ndarray | None = None
    counts: np.ndarray | None = field(repr=False, default=None)   # (J,) photons per chunk
    f_nodes: np.ndarray | None = field(repr=False, default=None)  # (J, 3) Hz at the nodes

    def subset(self, keep: np.ndarray) -> CompressedSet:
        """The chunks where ``keep`` (J,) is true (the photons are not carried)."""
        keep = np.asarray(keep, bool)
        if self.counts is None:
            raise XnavError(f"{self.name}: compressed set without per-chunk counts")
        out = CompressedSet(**self.__dict__)
        for k in ("t_centre", "h", "nodes", "fu", "tau_ref", "moments", "moments0_ext", "counts",
                  "f_nodes"):
            if getattr(self, k) is not None:
                setattr(out, k, getattr(self, k)[keep])
        out.total = float(out.counts.sum())
        out.order = out.off = out.frac = out.dt = None
        return out

    def with_weights(self, w_input_order: np.ndarray, m: int) -> CompressedSet:
        if self.frac is None:
            raise XnavError(f"{self.name}: compressed without keeping the photons "
                            "(streaming mode); compress with keep_photons=True to bootstrap")
        w = np.ascontiguousarray(np.asarray(w_input_order, float)[self.order])
        mom = _chunk_moments(self.frac, self.dt, w, self.off, m, 2)
        ext = _chunk_moments(self.frac, self.dt, w, self.off, 2 * m, 0)[:, 0, :]
        out = CompressedSet(**self.__dict__)
        out.moments, out.moments0_ext, out.total = mom, ext, float(w.sum())
        out.counts = np.add.reduceat(w, self.off[:-1]) if w.size else w
        return out


#: Photons per block of the streaming compression (about 40 MB per float64 temporary).
STREAM_BLOCK = 5_000_000


def _chunk_offsets_sorted(t: np.ndarray, chunk_s: float) -> np.ndarray:
    """Chunk boundaries of sorted times on the grid ``t[0] + k chunk_s`` (empty cells
    dropped): the same chunks as ``floor((t - t[0]) / chunk_s)``, without an N-sized array."""
    t0 = float(t[0])
    ncell = int(math.floor((float(t[-1]) - t0) / chunk_s)) + 1
    edges = t0 + chunk_s * np.arange(1, ncell)
    cut = np.searchsorted(t, edges, side="left")
    off = np.unique(np.concatenate([[0], cut, [t.size]])).astype(np.int64)
    return off


def _chunk_geometry(ps: PhotonSet, tc: np.ndarray, h: np.ndarray):
    nodes = np.stack([tc - h, tc, tc + h], axis=1)
    flat = nodes.ravel()
    u = np.asarray(ps.u(flat), float).reshape(-1, 3)
    f = np.asarray(ps.frequency(flat), float).reshape(-1)
    fu = (f[:, None] * u).reshape(-1, 3, 3)
    r_ref, _ = ps.reference.interpolate(flat, mjdref=ps.mjdref)
    tau_ref = np.einsum("ni,ni->n", r_ref, fu.reshape(-1, 3)).reshape(-1, 3)
    return nodes, fu, tau_ref, f.reshape(-1, 3)


def compress(ps: PhotonSet, stat: JointStatistic, chunk_s: float = DEFAULT_CHUNK_S,
             weights: np.ndarray | None = None, *, keep_photons: bool = True,
             phase_of: Callable | None = None, block: int = STREAM_BLOCK) -> CompressedSet:
    """Cut the photons into chunks of ``chunk_s`` s and keep their moments.

    ``keep_photons=False`` (unit weights, time-sorted photons) streams: the photons are
    visited in blocks of ``block`` whole chunks and only the chunk moments are kept, so
    the memory is that of ``ps.t`` plus a few blocks (1.6e8 photons: 1.3 GB for the times
    instead of ~15 GB). With ``phase_of`` (a function of a block of TT times returning
    their reference phases, e.g. barycentric correction + pulsar model) ``ps.phase`` may
    be None and the phases are computed block by block too. The moments are identical to
    the in-memory path's up to summation order (float64 rounding, ~1e-15 relative).
    """
    t = np.asarray(ps.t, float)
    if t.size == 0:
        raise XnavError(f"{ps.name}: no photons")
    if not chunk_s > 0:
        raise XnavError(f"chunk length {chunk_s} s must be positive")
    if ps.phase is None and phase_of is None:
        raise XnavError(f"{ps.name}: photon set without phases: give phase_of")
    streaming = (not keep_photons and weights is None and non_decreasing(t))
    if streaming:
        return _compress_stream(ps, stat, t, float(chunk_s), phase_of, int(block))
    order = np.argsort(t, kind="stable")
    t = t[order]
    frac = (np.asarray(ps.phase, float)[order] if ps.phase is not None
            else np.asarray(phase_of(t), float))
    frac = frac - np.floor(frac)
    ids = np.floor((t - t[0]) / chunk_s).astype(np.int64)
    off = np.concatenate([[0], np.nonzero(np.diff(ids))[0] + 1, [t.size]]).astype(np.int64)
    del ids
    tmin, tmax = t[off[:-1]], t[off[1:] - 1]
    tc = 0.5 * (tmin + tmax)
    h = np.maximum(0.5 * (tmax - tmin), 1e-3)
    dt = t - np.repeat(tc, np.diff(off))
    w = np.ones(t.size) if weights is None else np.asarray(weights, float)[order]
    m = stat.harmonics
    mom = _chunk_moments(frac, dt, w, off, m, 2)
    ext = _chunk_moments(frac, dt, w, off, 2 * m, 0)[:, 0, :]
    nodes, fu, tau_ref, f_nodes = _chunk_geometry(ps, tc, h)
    keep = keep_photons           # the photons in chunk order, for the bootstrap
    return CompressedSet(ps.name, ps.group or ps.name, int(ps.mjdref), tc, h, nodes, fu,
                         tau_ref, mom, ext, float(w.sum()),
                         order if keep else None, off if keep else None,
                         frac if keep else None, dt if keep else None,
                         None if ps.direction is None else np.asarray(ps.direction, float),
                         np.add.reduceat(w, off[:-1]), f_nodes)


def _compress_stream(ps, stat, t, chunk_s, phase_of, block) -> CompressedSet:
    off = _chunk_offsets_sorted(t, chunk_s)
    tmin, tmax = t[off[:-1]], t[off[1:] - 1]
    tc = 0.5 * (tmin + tmax)
    h = np.maximum(0.5 * (tmax - tmin), 1e-3)
    m = stat.harmonics
    nchunk = off.size - 1
    mom = np.empty((nchunk, 3, m), dtype=np.complex128)
    ext = np.empty((nchunk, 2 * m), dtype=np.complex128)
    j0 = 0
    while j0 < nchunk:
        # whole chunks, about ``block`` photons (at least one chunk)
        j1 = int(np.searchsorted(off, off[j0] + block, side="right")) - 1
        j1 = min(max(j1, j0 + 1), nchunk)
        i0, i1 = int(off[j0]), int(off[j1])
        tb = np.ascontiguousarray(t[i0:i1])
        ph = (np.asarray(ps.phase[i0:i1], float) if ps.phase is not None
              else np.asarray(phase_of(tb), float))
        s, e = _chunk_moments_unit(tb, np.ascontiguousarray(ph), tc[j0:j1],
                                   off[j0:j1 + 1] - i0, m)
        mom[j0:j1], ext[j0:j1] = s, e
        j0 = j1
    nodes, fu, tau_ref, f_nodes = _chunk_geometry(ps, tc, h)
    return CompressedSet(ps.name, ps.group or ps.name, int(ps.mjdref), tc, h, nodes, fu,
                         tau_ref, mom, ext, float(t.size), None, None, None, None,
                         None if ps.direction is None else np.asarray(ps.direction, float),
                         np.diff(off).astype(float), f_nodes)


# --------------------------------------------------------------------------- prior
@dataclass
class Prior:
    """A Gaussian prior on the GCRS state at t0 (m, m/s): mean (6,), covariance (6, 6)."""

    state: np.ndarray
    covariance: np.ndarray

    def __post_init__(self):
        self.state = np.asarray(self.state, float).reshape(6)
        self.covariance = np.asarray(self.covariance, float).reshape(6, 6)
        if np.any(~np.isfinite(self.covariance)) or np.any(np.diag(self.covariance) <= 0):
            raise XnavError("prior covariance: variances must be positive and finite")
        s = np.sqrt(np.diag(self.covariance))
        self._s = s
        self._inv_n = np.linalg.inv(self.covariance / np.outer(s, s))

    def terms(self, theta, coordinates: str = "elements"):
        """(log prior, gradient, Hessian) in ``theta``: Keplerian elements, or the state
        at t0 itself (``coordinates="state"``)."""
        from xnav.orbit.elements import (
            Elements,
            elements_to_state,
            jacobian_elements_to_state,
        )

        theta = np.asarray(theta, float)[:6]
        if coordinates == "state":
            x, J = theta, np.eye(6)
        else:
            el = Elements.from_array(theta)
            r, v = elements_to_state(el)
            x, J = np.concatenate([r, v]), jacobian_elements_to_state(el)
        d = (x - self.state) / self._s
        Js = J / self._s[:, None]
        Ad = self._inv_n @ d
        return -0.5 * float(d @ Ad), -Js.T @ Ad, -Js.T @ self._inv_n @ Js

    def information(self, theta, coordinates: str = "elements") -> np.ndarray:
        return -self.terms(theta, coordinates)[2]


# --------------------------------------------------------------------------- evaluation
@dataclass
class Evaluation:
    """Objective L = sum_groups S/2 (+ log prior) and its derivatives at theta."""

    theta: np.ndarray
    value: float
    grad: np.ndarray
    hess: np.ndarray
    statistic: dict               # group -> S
    group_hess: dict              # group -> Hessian of S/2
    group_sums: dict              # group -> (C (M,), N)
    chunk_a: dict                 # set -> a_j
    max_expansion: float          # max over chunks of 2 pi m (|b| h + |c| h^2 / 2)


class JointProblem:
    """Photon sets + orbit model + statistic (+ prior): evaluate L(theta) and derivatives."""

    def __init__(self, sets, stat: JointStatistic, mjdref: int, epoch: float, *,
                 force=None, prior: Prior | None = None, step: float = crlb.GRID_STEP_S,
                 clock_drift: bool = False, coordinates: str = "state"):
        from xnav.orbit.propagator import ForceModel

        self.sets = list(sets)
        if not self.sets:
            raise XnavError("the joint fit needs at least one photon set")
        self.stat = stat
        self.mjdref = int(mjdref)
        self.epoch = float(epoch)
        self.force = ForceModel() if force is None else force
        self.prior = prior
        self.step = float(step)
        lo = min(float(s.nodes.min()) for s in self.sets)
        hi = max(float(s.nodes.max()) for s in self.sets)
        self.span = (lo, hi)
        self.w = stat.weights
        self.tau = TWO_PI * np.arange(1, self.w.size + 1)
        self.nprop = 0
        if coordinates not in COORDINATES:
            raise XnavError(f"coordinates {coordinates!r}: use one of {', '.join(COORDINATES)}")
        #: what the Newton steps move: the GCRS state at t0 (default: non-singular for
        #: any orbit) or the Keplerian elements (singular at e = 0 and i = 0, where a
        #: near-circular orbit's fit ends on the e >= 0 boundary at a saddle)
        self.coordinates = coordinates
        self.clock_drift = bool(clock_drift)
        if self.clock_drift and any(s.f_nodes is None for s in self.sets):
            raise XnavError("clock drift: the compressed sets carry no frequencies at the "
                            "nodes; compress them again")
        #: parameters: the six elements, then the nuisances (clock drift, s/s)
        self.names = tuple(crlb.ELEMENT_NAMES) + (("clock_drift",) if self.clock_drift else ())
        self.npar = len(self.names)

    def restricted(self, t_lo: float, t_hi: float) -> JointProblem:
        """The same problem on the chunks whose centres lie in [t_lo, t_hi] (TT s)."""
        sets = []
        for s in self.sets:
            keep = (s.t_centre >= t_lo) & (s.t_centre <= t_hi)
            if np.any(keep):
                sets.append(s.subset(keep))
        if not sets:
            raise XnavError(f"no photons between {t_lo:.0f} s and {t_hi:.0f} s")
        return JointProblem(sets, self.stat, self.mjdref, self.epoch, force=self.force,
                            prior=self.prior, step=self.step, clock_drift=self.clock_drift,
                            coordinates=self.coordinates)

    # ------------------------------------------------------------------ coordinates
    def internal(self, elements) -> np.ndarray:
        """Keplerian elements (6, optionally followed by the nuisances) -> the vector the
        fit moves (``npar``; nuisances not given start at 0)."""
        from xnav.orbit.elements import Elements, elements_to_state

        x = np.asarray(elements, float).ravel()
        if x.size not in (6, self.npar):
            raise XnavError(f"{x.size} values given; the problem has 6 elements"
                            f"{' and ' + ', '.join(self.names[6:]) if self.npar > 6 else ''}")
        nuis = x[6:] if x.size == self.npar else np.zeros(self.npar - 6)
        head = x[:6]
        if self.coordinates == "state":
            r, v = elements_to_state(Elements.from_array(head))
            head = np.concatenate([r, v])
        return np.concatenate([head, nuis])

    def to_elements(self, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Keplerian elements + nuisances, d(those)/d theta (npar, npar), state at t0)."""
        from xnav.orbit.elements import (
            Elements,
            elements_to_state,
            jacobian_state_to_elements,
            state_to_elements,
        )

        theta = np.asarray(theta, float)
        M = np.eye(self.npar)
        if self.coordinates == "state":
            el = state_to_elements(theta[:3], theta[3:6])
            M[:6, :6] = jacobian_state_to_elements(el)
            state = theta[:6].copy()
        else:
            el = Elements.from_array(theta[:6])
            r, v = elements_to_state(el)
            state = np.concatenate([r, v])
        return np.concatenate([el.as_array(), theta[6:]]), M, state

    def state_jacobian(self, theta) -> np.ndarray:
        """d(state at t0) / d theta[:6]."""
        from xnav.orbit.elements import Elements, jacobian_elements_to_state

        if self.coordinates == "state":
            return np.eye(6)
        return jacobian_elements_to_state(Elements.from_array(np.asarray(theta, float)[:6]))

    def valid(self, theta) -> bool:
        theta = np.asarray(theta, float)
        if not np.all(np.isfinite(theta)):
            return False
        if self.coordinates == "state":
            # a bound orbit whose semi-major axis is above the Earth (the elements of
            # the state must exist: a trial step of a weakly constrained stage can land
            # far outside; it is then refused and the damping raised)
            r = float(np.linalg.norm(theta[:3]))
            energy = 0.5 * float(theta[3:6] @ theta[3:6]) - GM_EARTH_M3_S2 / r
            if not (r > 6.4e6 and energy < 0.0):
                return False
            h = np.cross(theta[:3], theta[3:6])
            p = float(h @ h) / GM_EARTH_M3_S2            # semi-latus rectum
            a = -GM_EARTH_M3_S2 / (2.0 * energy)
            e2 = max(0.0, 1.0 - p / a)
            return a > 6.4e6 and a * (1.0 - math.sqrt(e2)) > 6.4e6 * 0.98
        a, e, i = theta[0], theta[1], theta[2]
        return bool(a > 6.4e6 and 0.0 <= e < 1.0 and 0 < i < math.pi)

    # ------------------------------------------------------------------ orbit
    def orbit(self, theta) -> crlb.OrbitPartials:
        self.nprop += 1
        theta = np.asarray(theta, float)[:6]
        if self.coordinates == "state":
            return crlb.orbit_partials(None, self.mjdref, self.epoch, self.span[0], self.span[1],
                                       force=self.force, step=self.step, state=theta)
        return crlb.orbit_partials(theta, self.mjdref, self.epoch, self.span[0], self.span[1],
                                   force=self.force, step=self.step)

    def node_terms(self, part: crlb.OrbitPartials, theta=None):
        """Per set: (a, b, c) (J,) each and their theta-derivatives D (J, npar).

        The clock drift ``beta`` (s/s, about the epoch t0) shifts the phases by
        ``-f(t) beta (t - t0)``: an on-board clock running fast by ``beta`` makes every
        photon late by ``beta (t - t0)`` against the pulsar's clock.
        """
        out = []
        for s in self.sets:
            r, dr = part.sample(s.nodes.ravel())
            r = r.reshape(-1, 3, 3)
            dr = dr.reshape(-1, 3, 3, 6)
            phi = np.einsum("jki,jki->jk", r, s.fu) - s.tau_ref
            dphi = np.einsum("jkip,jki->jkp", dr, s.fu)
            if self.clock_drift:
                if theta is None or len(theta) != self.npar:
                    raise XnavError("node_terms: the clock drift needs the full parameter vector")
                dclk = -s.f_nodes * (s.nodes - self.epoch)
                phi = phi + float(theta[6]) * dclk
                dphi = np.concatenate([dphi, dclk[..., None]], axis=-1)
            out.append((_abc(phi, s.h), _abc(dphi, s.h[:, None])))
        return out

    # ------------------------------------------------------------------ statistic
    def evaluate(self, theta, part=None, nodes=None, sets=None) -> Evaluation:
        theta = np.asarray(theta, float)
        if nodes is None:
            part = self.orbit(theta) if part is None else part
            nodes = self.node_terms(part, theta)
        sets = self.sets if sets is None else sets
        w, tau = self.w, self.tau
        groups: dict = {}
        chunk_a = {}
        max_exp = 0.0
        for s, ((a, b, c), (Da, Db, Dc)) in zip(sets, nodes):
            E = np.exp(1j * np.outer(a, tau))                       # (J, M)
            S0, S1, S2 = s.moments[:, 0], s.moments[:, 1], s.moments[:, 2]
            itb = 1j * tau[None, :] * b[:, None]
            A = E * (S0 + itb * S1 + (0.5j * tau[None, :] * c[:, None]
                                      - 0.5 * (tau[None, :] * b[:, None]) ** 2) * S2)
            dA_da = 1j * tau[None, :] * A
            dA_db = E * (1j * tau[None, :] * S1 - tau[None, :] ** 2 * b[:, None] * S2)
            dA_dc = E * (0.5j * tau[None, :] * S2)
            dAbb = -(tau[None, :] ** 2) * E * S2
            C = A.sum(axis=0)
            dC = dA_da.T @ Da + dA_db.T @ Db + dA_dc.T @ Dc           # (M, 6)
            g = groups.setdefault(s.group, {"C": 0, "dC": 0, "N": 0.0, "parts": []})
            g["C"] = g["C"] + C
            g["dC"] = g["dC"] + dC
            g["N"] += s.total
            g["parts"].append((A, dA_db, dA_dc, dAbb, Da, Db, Dc))
            chunk_a[s.name] = a
            ex = float(np.max(np.abs(b) * s.h + 0.5 * np.abs(c) * s.h ** 2)) * tau[-1]
            max_exp = max(max_exp, ex)
        value = 0.0
        grad = np.zeros(self.npar)
        hess = np.zeros((self.npar, self.npar))
        stat_val, group_hess, sums = {}, {}, {}
        for name, g in groups.items():
            C, dC, N = g["C"], g["dC"], g["N"]
            S = 2.0 / N * float(np.sum(w * np.abs(C) ** 2))
            gr = 2.0 / N * np.real((np.conj(C) * w) @ dC)
            wc = w * np.conj(C)                                      # (M,)
            H = 2.0 / N * np.real((np.conj(dC) * w[:, None]).T @ dC)
            for A, dA_db, dA_dc, dAbb, Da, Db, Dc in g["parts"]:
                waa = np.real((-(self.tau ** 2) * wc)[None, :] * A).sum(axis=1)
                wab = np.real((1j * self.tau * wc)[None, :] * dA_db).sum(axis=1)
                wac = np.real((1j * self.tau * wc)[None, :] * dA_dc).sum(axis=1)
                wbb = np.real(wc[None, :] * dAbb).sum(axis=1)
                H2 = (np.einsum("j,jp,jq->pq", waa, Da, Da)
                      + np.einsum("j,jp,jq->pq", wab, Da, Db)
                      + np.einsum("j,jp,jq->pq", wab, Db, Da)
                      + np.einsum("j,jp,jq->pq", wac, Da, Dc)
                      + np.einsum("j,jp,jq->pq", wac, Dc, Da)
                      + np.einsum("j,jp,jq->pq", wbb, Db, Db))
                H = H + 2.0 / N * H2
            value += 0.5 * S
            grad += gr
            hess += H
            stat_val[name], group_hess[name], sums[name] = S, H, (C, N)
        if self.prior is not None:
            lp, gp, hp = self.prior.terms(theta[:6], self.coordinates)
            value += lp
            grad[:6] += gp
            hess[:6, :6] += hp
        return Evaluation(theta, value, grad, hess, stat_val, group_hess, sums, chunk_a,
                          max_exp)

    # ------------------------------------------------------------------ kappa
    def kappa(self, ev: Evaluation) -> dict:
        """Per group: the sandwich factor kappa (module docstring) at ``ev``."""
        w, tau = self.w, self.tau
        m = w.size
        out = {}
        by_group: dict = {}
        for s in self.sets:
            a = ev.chunk_a[s.name]
            tau2 = TWO_PI * np.arange(1, 2 * m + 1)
            C2 = (np.exp(1j * np.outer(a, tau2)) * s.moments0_ext).sum(axis=0)
            g = by_group.setdefault(s.group, [0, 0.0])
            g[0] = g[0] + C2
            g[1] += s.total
        for name, (C2, N) in by_group.items():
            alpha = C2[:m] / N
            beta = 1j * tau * np.conj(alpha) * w
            q1 = float(np.sum(w * tau ** 2 * np.abs(alpha) ** 2))
            if q1 <= 0:
                out[name] = 1.0
                continue
            mm = np.arange(1, m + 1)
            kp = mm[:, None] + mm[None, :]
            km = mm[:, None] - mm[None, :]
            tot = 0.5 * np.real(np.outer(beta, beta) * _harmonic_sum(C2, N, kp)
                                + np.outer(beta, np.conj(beta)) * _harmonic_sum(C2, N, km)).sum()
            out[name] = float(2.0 * (tot / N) / q1)
        return out


def _harmonic_sum(C, N, k):
    """sum_i exp(2 pi i k phi_i) for integer arrays k in [-K, K]: C_k, N, conj(C_-k)."""
    k = np.asarray(k)
    top = C.size - 1
    res = np.where(k == 0, N + 0j, 0j)
    res = np.where(k > 0, C[np.clip(k - 1, 0, top)], res)
    return np.where(k < 0, np.conj(C[np.clip(-k - 1, 0, top)]), res)


def _abc(phi, h):
    """Quadratic through three equally spaced nodes: a, b, c of a + b dt + c dt^2 / 2."""
    a = phi[:, 1]
    b = (phi[:, 2] - phi[:, 0]) / (2.0 * h)
    c = (phi[:, 2] - 2.0 * phi[:, 1] + phi[:, 0]) / (h * h)
    return a, b, c


# --------------------------------------------------------------------------- result
@dataclass
class JointResult:
    """What the fit did (in the manner of scipy's OptimizeResult) and the covariances.

    ``covariance``: the sandwich (robust) covariance of the elements; ``covariance_curvature``
    the inverse curvature of the log-likelihood S/2 (+ prior); ``state_covariance`` the
    sandwich mapped to the GCRS state at t0 (m, m/s) by the element Jacobian.
    """

    x: np.ndarray
    success: bool
    status: int
    message: str
    nit: int
    nfev: int
    value: float
    statistic: dict
    grad: np.ndarray
    covariance: np.ndarray
    covariance_curvature: np.ndarray
    kappa: dict
    state: np.ndarray
    state_covariance: np.ndarray
    history: list
    max_expansion: float
    evaluation: Evaluation = field(repr=False, default=None)
    orbit: crlb.OrbitPartials = field(repr=False, default=None)
    stages: list = field(default_factory=list)
    names: tuple = tuple(crlb.ELEMENT_NAMES)
    theta: np.ndarray | None = None          # the fit's own coordinates (problem.coordinates)
    element_map: np.ndarray | None = None    # d x / d theta

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def weak_axis(self, directions=(), names=()) -> dict:
        return crlb._weak_axis(self.state_covariance, list(directions), list(names))

    def as_dict(self, directions=(), names=()) -> dict:
        pos = self.state_covariance[:3, :3]
        vel = self.state_covariance[3:, 3:]
        return {
            "success": bool(self.success), "status": int(self.status), "message": self.message,
            "nit": int(self.nit), "nfev": int(self.nfev),
            "elements": dict(zip(crlb.ELEMENT_NAMES, self.x[:6].tolist())),
            "element_sigma": dict(zip(crlb.ELEMENT_NAMES, self.sigma[:6].tolist())),
            "nuisance": {n: {"value": float(self.x[k]), "sigma": float(self.sigma[k])}
                         for k, n in enumerate(self.names) if k >= 6},
            "parameters": list(self.names),
            "element_covariance": self.covariance.tolist(),
            "element_covariance_curvature": self.covariance_curvature.tolist(),
            "kappa": self.kappa, "statistic": self.statistic,
            "state_t0": {"r_m": self.state[:3].tolist(), "v_m_s": self.state[3:].tolist(),
                         "covariance": self.state_covariance.tolist(),
                         "position_axes": crlb.axes_report(pos, list(directions), list(names), "m"),
                         "velocity_axes": crlb.axes_report(vel, list(directions), list(names), "m_s"),
                         "weak_axis": self.weak_axis(directions, names)},
            "max_expansion_cycles": self.max_expansion,
            "stages": self.stages,
        }


def _solve_pd(F, g, lam):
    """(F + lam diag|F|) d = g in unit-diagonal scaling; negative curvature made positive."""
    d = np.sqrt(np.abs(np.diag(F)))
    d[d == 0] = 1.0
    Fs = F / np.outer(d, d)
    w, V = np.linalg.eigh(0.5 * (Fs + Fs.T))
    w = np.abs(w)
    w = np.maximum(w, 1e-14 * w.max())
    gs = g / d
    step = V @ ((V.T @ gs) / (w + lam))
    return step / d


def joint_fit(problem: JointProblem, theta0, *, max_iter: int = MAX_ITER,
              tol_sigma: float = STEP_TOL_SIGMA, lam0: float = 1e-3) -> JointResult:
    """Levenberg-Marquardt ascent of L = S/2 (+ log prior) from ``theta0``.

    ``theta0``: Keplerian elements at t0 (the prior's, or the paper's scans' estimate,
    ``xnav.sepo`` ``NavigationOutcome.estimate``), optionally followed by the nuisances;
    it must lie inside the statistic's peak (a delay error well below a pulse width:
    ~1e2 km for the Crab; :func:`joint_fit_staged` widens that on long arcs). The steps
    are taken in ``problem.coordinates``; the result reports Keplerian elements
    (``x``, ``covariance``) and the state at t0 (``state``, ``state_covariance``).

    Converged when an accepted Newton step is shorter than ``tol_sigma`` sigma in the
    metric of the curvature (``sqrt(d^T F d) < tol_sigma``, F = -Hessian of L).
    A fit that stops for another reason returns ``success=False`` and says why.
    """
    try:
        theta = problem.internal(theta0)
    except ValueError as exc:        # the element checks of xnav.orbit.elements
        raise XnavError(f"starting elements {np.asarray(theta0).tolist()}: {exc}") from None
    if not problem.valid(theta):
        raise XnavError(f"starting elements {np.asarray(theta0).tolist()} are not a valid orbit")
    part = problem.orbit(theta)
    ev = problem.evaluate(theta, part)
    nfev = 1
    lam = lam0
    status, message = 1, f"not converged in {max_iter} iterations"
    history = [{"value": ev.value, "lambda": lam, "step_sigma": None}]
    nit = 0
    for nit in range(1, max_iter + 1):
        F = -ev.hess
        accepted = False
        for _ in range(12):
            step = _solve_pd(F, ev.grad, lam)
            trial = theta + step
            if not problem.valid(trial):
                lam *= 10.0
                continue
            p_t = problem.orbit(trial)
            ev_t = problem.evaluate(trial, p_t)
            nfev += 1
            if ev_t.value >= ev.value - 1e-12 * abs(ev.value):
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            status, message = 2, ("no ascent direction found (damping exhausted): the start "
                                  "may be outside the statistic's peak")
            break
        metric = float(step @ F @ step)
        size = math.sqrt(abs(metric))
        theta, part, ev = trial, p_t, ev_t
        history.append({"value": ev.value, "lambda": lam, "step_sigma": size})
        lam = max(lam / 10.0, 1e-9)
        if size < tol_sigma:
            status, message = 0, f"converged: last step {size:.2g} sigma < {tol_sigma:g}"
            break
    F = -ev.hess
    w_eig = np.linalg.eigvalsh(F / np.sqrt(np.outer(np.abs(np.diag(F)), np.abs(np.diag(F)))))
    if status == 0 and w_eig.min() <= 0:
        status, message = 3, ("stopped at a point where the statistic is not a maximum "
                              "along every direction (flat weak axis): add a prior or a pulsar")
    cov_curv, cov, kap = covariances(problem, ev)
    x, M, state = problem.to_elements(theta)
    Js = problem.state_jacobian(theta)
    # the state covariance is the orbit's block of the full inverse: the nuisances are
    # marginalised, not fixed
    return JointResult(x, status == 0, status, message, nit, nfev, ev.value, ev.statistic,
                       ev.grad, M @ cov @ M.T, M @ cov_curv @ M.T, kap, state,
                       Js @ cov[:6, :6] @ Js.T, history, ev.max_expansion, ev, part,
                       names=problem.names, theta=theta, element_map=M)


#: First span of the staged fit (s about the epoch) and its growth factor per stage.
FIRST_SPAN_S = 6 * 3600.0
SPAN_FACTOR = 2.0


def joint_fit_staged(problem: JointProblem, theta0, *, first_span_s: float = FIRST_SPAN_S,
                     factor: float = SPAN_FACTOR, max_iter: int = MAX_ITER,
                     tol_sigma: float = STEP_TOL_SIGMA, log=None) -> JointResult:
    """:func:`joint_fit` on spans growing about the epoch, each started from the last.

    Why: the statistic's peak is narrow in the semi-major axis over a long arc. A start
    off by ``da`` drifts along track by ``1.5 n da t``: for 1.8 km (a 1 m/s velocity
    error) 260 km after one day but 1300 km after five, beyond the peak of the Crab's
    pulse (a few hundred km of delay for Z^2_8), so a five-day fit from such a start climbs
    a side lobe. Over ``first_span_s`` about the epoch the same start is inside the peak;
    each stage's estimate, ``factor`` times better known in ``a``, starts the next, longer
    one, up to the whole span (the last stage is the plain fit on all photons, to the
    full tolerance; earlier stages stop at 1e-2 sigma). The stages are recorded in
    ``result.stages``.
    """
    if not (first_span_s > 0 and factor > 1):
        raise XnavError(f"staged fit: first span {first_span_s} s must be positive and the "
                        f"growth factor {factor} above 1")
    lo, hi = problem.span
    ep = problem.epoch
    half = float(first_span_s)
    theta = np.asarray(theta0, float)
    stages = []
    while True:
        full = ep - half <= lo and ep + half >= hi
        sub = problem if full else problem.restricted(ep - half, ep + half)
        res = joint_fit(sub, theta, max_iter=max_iter,
                        tol_sigma=tol_sigma if full else max(tol_sigma, 1e-2))
        n = sum(s.total for s in sub.sets)
        stages.append({"half_span_s": None if full else half, "n_photons": n,
                       "status": res.status, "nit": res.nit, "message": res.message})
        if log is not None:
            log(f"stage {len(stages)}: {'all photons' if full else f'+-{half / 3600:.3g} h'} "
                f"({n:.3g} photons): {res.message}")
        if full:
            res.stages = stages
            return res
        if res.status != 2:             # a stage that found no ascent keeps its start
            theta = res.x
        half *= factor


def covariances(problem: JointProblem, ev: Evaluation):
    """(curvature covariance, sandwich covariance, kappa per group) at ``ev``."""
    F = -ev.hess
    kap = problem.kappa(ev)
    V = np.zeros((problem.npar, problem.npar))
    for name, Hg in ev.group_hess.items():
        V += kap[name] * (-Hg)
    if problem.prior is not None:
        V[:6, :6] += problem.prior.information(ev.theta[:6], problem.coordinates)
    Finv = _inverse(F)
    return Finv, Finv @ V @ Finv, kap


def _inverse(F):
    d = np.sqrt(np.abs(np.diag(F)))
    d[d == 0] = 1.0
    return np.linalg.inv(F / np.outer(d, d)) / np.outer(d, d)
