"""Photon compression for the joint fit: chunk moments of the phases, in one pass.

Per time chunk j (centre t_j, half-length h_j) the photons are reduced to the moments
``S_pjm = sum_i w_i dt_i^p exp(2 pi i m phi_i)`` (p = 0, 1, 2; m = 1..M) and the p = 0
sums up to 2M harmonics (for the sandwich factor kappa), with the reference delay
``f u . r_ref`` and ``f u`` at the chunk's three nodes: all that
:class:`xnav.joint.estimate.JointProblem` needs to evaluate the statistic of any nearby
orbit (see :mod:`xnav.joint.estimate` for the expansion). The photons themselves are kept
only for the bootstrap (``keep_photons=True``); the streaming path visits time-sorted
photons in blocks (a chunk cut by a block boundary is carried into the next) and phases
each block on the fly, so that no per-photon array is held.

The moments are a numba kernel (one pass over the photons, parallel over chunks,
vectorised across photons within a chunk): no library computes per-chunk trigonometric
moments with their time weights.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from xnav.errors import XnavError
from xnav.io.events import non_decreasing
from xnav.joint.statistic import JointStatistic

TWO_PI = 2.0 * math.pi
DEFAULT_CHUNK_S = 10.0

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


#: Photons per tile of the moment kernel: the tile's six float64 arrays (12 kB) stay in
#: L1 while the harmonic recursion runs over them.
MOMENT_TILE = 256

#: Reassociation (so that the tile's sums vectorise) and fused multiply-adds; no
#: approximate functions, no assumption that values are finite.
_FAST = {"reassoc", "contract", "nsz"}


@nb.njit(parallel=True, cache=True, fastmath=_FAST)
def _moments(phase, t, tc, w, off, m_max):
    """Both moment sets of every chunk in one pass: ``S_pjm = sum_i w_i d_i^p z_i^m``
    (p <= 2, 1 <= m <= m_max) and the p = 0 sums up to ``2 m_max`` (for kappa), with
    ``z_i = exp(2 pi i phase_i)`` and ``d_i = t_i - tc_j``; ``w`` of size 0: unit weights.

    Parallel over chunks; within a chunk, tiles of :data:`MOMENT_TILE` photons. Each tile
    takes ``cos``/``sin`` once per photon and then runs the recursion ``z^m = z^(m-1) z``
    harmonic by harmonic across the tile, so that the complex products and the six sums
    are SIMD lanes over photons (the per-photon loop over harmonics they replace ran
    one photon at a time: 2.5-3x slower, docs/benchmarks.md). The same recursion as
    that loop; fused multiply-adds and the sums' reassociation change the rounding only
    (~1e-14 of the largest moment, tests/test_compression_kernels.py)."""
    nchunk = off.size - 1
    unit = w.size == 0
    s = np.zeros((nchunk, 3, m_max), dtype=np.complex128)
    e = np.zeros((nchunk, 2 * m_max), dtype=np.complex128)
    if m_max < 1:
        return s, e
    for j in nb.prange(nchunk):
        c = tc[j]
        zr = np.empty(MOMENT_TILE)
        zi = np.empty(MOMENT_TILE)
        cr = np.empty(MOMENT_TILE)
        ci = np.empty(MOMENT_TILE)
        d1 = np.empty(MOMENT_TILE)
        d2 = np.empty(MOMENT_TILE)
        acc = np.zeros((6, m_max))
        acce = np.zeros((2, m_max))
        for a0 in range(off[j], off[j + 1], MOMENT_TILE):
            n = min(MOMENT_TILE, off[j + 1] - a0)
            for i in range(n):
                x = phase[a0 + i]
                x = TWO_PI * (x - np.floor(x))
                zr[i] = math.cos(x)
                zi[i] = math.sin(x)
                cr[i] = 1.0 if unit else w[a0 + i]     # w z^0: each harmonic rotates first
                ci[i] = 0.0
                d = t[a0 + i] - c
                d1[i] = d
                d2[i] = d * d
            for m in range(m_max):
                s0r = 0.0
                s0i = 0.0
                s1r = 0.0
                s1i = 0.0
                s2r = 0.0
                s2i = 0.0
                for i in range(n):
                    r = cr[i] * zr[i] - ci[i] * zi[i]
                    q = cr[i] * zi[i] + ci[i] * zr[i]
                    cr[i] = r
                    ci[i] = q
                    s0r += r
                    s0i += q
                    s1r += r * d1[i]
                    s1i += q * d1[i]
                    s2r += r * d2[i]
                    s2i += q * d2[i]
                acc[0, m] += s0r
                acc[1, m] += s0i
                acc[2, m] += s1r
                acc[3, m] += s1i
                acc[4, m] += s2r
                acc[5, m] += s2i
            for m in range(m_max):
                s0r = 0.0
                s0i = 0.0
                for i in range(n):
                    r = cr[i] * zr[i] - ci[i] * zi[i]
                    q = cr[i] * zi[i] + ci[i] * zr[i]
                    cr[i] = r
                    ci[i] = q
                    s0r += r
                    s0i += q
                acce[0, m] += s0r
                acce[1, m] += s0i
        for m in range(m_max):
            s[j, 0, m] = complex(acc[0, m], acc[1, m])
            s[j, 1, m] = complex(acc[2, m], acc[3, m])
            s[j, 2, m] = complex(acc[4, m], acc[5, m])
            e[j, m] = s[j, 0, m]
            e[j, m_max + m] = complex(acce[0, m], acce[1, m])
    return s, e


@nb.njit(cache=True)
def _chunk_offsets(t, origin, chunk_s):
    """Offsets of the runs of sorted ``t`` with equal ``floor((t - origin) / chunk_s)``:
    ``[0, ..., t.size]``, one pass and no per-photon temporary (the same floor, so the
    same cells as computing the cell of every photon first)."""
    off = np.empty(t.size + 1, np.int64)
    k = 0
    off[0] = 0
    if t.size == 0:
        return off[:1]
    last = math.floor((t[0] - origin) / chunk_s)
    for i in range(1, t.size):
        c = math.floor((t[i] - origin) / chunk_s)
        if c != last:
            k += 1
            off[k] = i
            last = c
    k += 1
    off[k] = t.size
    return off[:k + 1].copy()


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
    profile: np.ndarray | None = field(repr=False, default=None)  # counts per reference-phase bin
    #: (J, profile bins x PROFILE_FINE) counts per chunk in fine reference-phase bins, so
    #: that the profile of any nearby orbit is the chunks' histograms shifted by a_j
    chunk_hist: np.ndarray | None = field(repr=False, default=None)

    def shifted_profile(self, a: np.ndarray) -> np.ndarray:
        """The profile (``profile.size`` bins) of the photons with their phases shifted by
        ``a`` (J,) cycles per chunk: the photons folded with another orbit, whose phase
        shift within a 10 s chunk varies by ~1e-6 cycle. Each chunk's fine histogram is
        moved by its shift with a linear split between the two fine bins it lands across,
        so the result is the exact fold smoothed by at most one fine bin (1/PROFILE_FINE
        of a profile bin)."""
        if self.chunk_hist is None:
            raise XnavError(f"{self.name}: compressed without per-chunk histograms")
        H = self.chunk_hist
        nf = H.shape[1]
        s = np.asarray(a, float) * nf
        k = np.floor(s).astype(np.int64)
        w = (s - k)[:, None]
        idx = (np.arange(nf)[None, :] + k[:, None]) % nf
        out = np.zeros(nf)
        np.add.at(out, idx.ravel(), (H * (1.0 - w)).ravel())
        np.add.at(out, ((idx + 1) % nf).ravel(), (H * w).ravel())
        return out.reshape(self.profile.size, -1).sum(axis=1)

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
        out.profile = out.chunk_hist = None
        return out

    def with_weights(self, w_input_order: np.ndarray, m: int) -> CompressedSet:
        if self.frac is None:
            raise XnavError(f"{self.name}: compressed without keeping the photons "
                            "(streaming mode); compress with keep_photons=True to bootstrap")
        w = np.ascontiguousarray(np.asarray(w_input_order, float)[self.order])
        mom, ext = _moments(self.frac, self.dt, np.zeros(self.off.size - 1), w, self.off, m)
        out = CompressedSet(**self.__dict__)
        out.moments, out.moments0_ext, out.total = mom, ext, float(w.sum())
        out.counts = np.add.reduceat(w, self.off[:-1]) if w.size else w
        return out


#: Fine bins per profile bin in the per-chunk histograms of :func:`compress_blocks`.
PROFILE_FINE = 16

#: Unit weights for :func:`_moments`.
_UNIT = np.zeros(0)

#: Photons per block of the streaming compression (about 40 MB per float64 temporary).
STREAM_BLOCK = 5_000_000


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

    ``keep_photons=False`` (unit weights, time-sorted photons whose phases ``phase_of``
    computes: a function of a block of TT times returning their reference phases, e.g.
    barycentric correction + pulsar model) streams through :func:`compress_blocks` in
    blocks of ``block`` photons: only the chunk moments are kept, so the memory is that of
    ``ps.t`` plus a block (1.6e8 photons: 1.3 GB for the times instead of ~15 GB). The
    moments are identical to the in-memory path's up to summation order (float64
    rounding, ~1e-15 relative).
    """
    t = np.asarray(ps.t, float)
    if t.size == 0:
        raise XnavError(f"{ps.name}: no photons")
    if not chunk_s > 0:
        raise XnavError(f"chunk length {chunk_s} s must be positive")
    if ps.phase is None and phase_of is None:
        raise XnavError(f"{ps.name}: photon set without phases: give phase_of")
    streaming = (not keep_photons and weights is None and ps.phase is None
                 and non_decreasing(t))
    if streaming:
        block = int(block)
        return compress_blocks(ps, stat, (t[i:i + block] for i in range(0, t.size, block)),
                               float(chunk_s), phase_of=phase_of)
    order = np.argsort(t, kind="stable")
    t = t[order]
    frac = (np.asarray(ps.phase, float)[order] if ps.phase is not None
            else np.asarray(phase_of(t), float))
    frac = frac - np.floor(frac)
    off = _chunk_offsets(t, float(t[0]), float(chunk_s))
    tmin, tmax = t[off[:-1]], t[off[1:] - 1]
    tc = 0.5 * (tmin + tmax)
    h = np.maximum(0.5 * (tmax - tmin), 1e-3)
    dt = t - np.repeat(tc, np.diff(off))
    w = np.ones(t.size) if weights is None else np.asarray(weights, float)[order]
    m = stat.harmonics
    mom, ext = _moments(frac, dt, np.zeros(off.size - 1), w, off, m)
    nodes, fu, tau_ref, f_nodes = _chunk_geometry(ps, tc, h)
    keep = keep_photons           # the photons in chunk order, for the bootstrap
    return CompressedSet(ps.name, ps.group or ps.name, int(ps.mjdref), tc, h, nodes, fu,
                         tau_ref, mom, ext, float(w.sum()),
                         order if keep else None, off if keep else None,
                         frac if keep else None, dt if keep else None,
                         None if ps.direction is None else np.asarray(ps.direction, float),
                         np.add.reduceat(w, off[:-1]), f_nodes)


def compress_blocks(ps: PhotonSet, stat: JointStatistic, blocks, chunk_s: float = DEFAULT_CHUNK_S,
                    *, phase_of: Callable, t_origin: float | None = None,
                    profile_bins: int = 0) -> CompressedSet:
    """:func:`compress` in streaming mode over an iterable of time-ordered blocks of TT
    times (e.g. :meth:`xnav.io.event_stream.EventStream.blocks`): no array of all the
    photons exists at any time. Chunks lie on the grid ``t_origin + k chunk_s`` (default
    origin: the first photon, as :func:`compress`), so the result equals
    ``compress(..., keep_photons=False)`` on the concatenated times to rounding. A chunk
    cut by a block boundary is carried into the next block.

    ``profile_bins`` > 0: ``result.profile`` holds the photons' histogram in that many
    phase bins of the reference phases (the profile folded with the reference orbit, at
    no extra cost)."""
    if not chunk_s > 0:
        raise XnavError(f"chunk length {chunk_s} s must be positive")
    m = stat.harmonics
    nb_prof = int(profile_bins)
    profile = np.zeros(nb_prof, dtype=np.int64) if nb_prof > 0 else None
    nfine = nb_prof * PROFILE_FINE
    parts = []
    carry = np.zeros(0)
    origin = None if t_origin is None else float(t_origin)
    last_t = -np.inf

    def reduce(t):
        off = _chunk_offsets(t, origin, float(chunk_s))
        tmin, tmax = t[off[:-1]], t[off[1:] - 1]
        tc = 0.5 * (tmin + tmax)
        h = np.maximum(0.5 * (tmax - tmin), 1e-3)
        ph = np.ascontiguousarray(np.asarray(phase_of(t), float))
        s, e = _moments(ph, t, tc, _UNIT, off, m)
        hist = None
        if profile is not None:
            frac = ph - np.floor(ph)
            fine = np.minimum((frac * nfine).astype(np.int64), nfine - 1)
            profile[:] += np.bincount(fine // PROFILE_FINE, minlength=nb_prof)
            chunk = np.repeat(np.arange(off.size - 1), np.diff(off))
            hist = np.bincount(chunk * nfine + fine, minlength=(off.size - 1) * nfine)
            hist = hist.reshape(-1, nfine).astype(np.int32)
        parts.append((tc, h, s, e, np.diff(off).astype(float), hist))

    for tb in blocks:
        tb = np.asarray(tb, float)
        if tb.size == 0:
            continue
        if tb[0] < last_t or not non_decreasing(tb):
            raise XnavError(f"{ps.name}: the photons are not in time order")
        last_t = float(tb[-1])
        t = np.concatenate([carry, tb]) if carry.size else np.ascontiguousarray(tb)
        if origin is None:
            origin = float(t[0])
        last_id = math.floor((t[-1] - origin) / chunk_s)
        cut = int(np.searchsorted(t, origin + last_id * chunk_s, side="left"))
        # rounding at the cell edge: the same test as reduce() makes
        while cut > 0 and math.floor((t[cut - 1] - origin) / chunk_s) >= last_id:
            cut -= 1
        while cut < t.size and math.floor((t[cut] - origin) / chunk_s) < last_id:
            cut += 1
        if cut > 0:
            reduce(t[:cut])
        carry = t[cut:].copy()
    if carry.size:
        reduce(carry)
    if not parts:
        raise XnavError(f"{ps.name}: no photons")
    tc, h, mom, ext, counts = (np.concatenate([p[k] for p in parts]) for k in range(5))
    hist = np.concatenate([p[5] for p in parts]) if profile is not None else None
    nodes, fu, tau_ref, f_nodes = _chunk_geometry(ps, tc, h)
    return CompressedSet(ps.name, ps.group or ps.name, int(ps.mjdref), tc, h, nodes, fu,
                         tau_ref, mom, ext, float(counts.sum()), None, None, None, None,
                         None if ps.direction is None else np.asarray(ps.direction, float),
                         counts, f_nodes, profile, hist)
