"""Pulse significance statistics from photon phases, Fourier sums or histograms.

The three statistics the SEPO navigator maximises:

* ``chi2``: the paper's eq. (1), ``sum_b (P_b - Pbar)^2 / Pbar`` of an ``n``-bin
  profile (bin ``b`` holds the phases with ``floor(n * phase) == b``);
* ``z2``: Rayleigh/Buccheri ``Z^2_n = (2/N) sum_{m=1..n} |sum_i w_i exp(2 pi i m phi_i)|^2``;
* ``htest``: de Jager's H = max_{1<=m<=20} (Z^2_m - 4 m + 4).

A property of the binned chi2 that matters for navigation: it is not invariant under a
constant phase shift. A sharp peak (the Crab's main peak has HWHM ~0.015 cycle) split
across two bins gives a lower chi2 than the same peak inside one bin, so an orbit error
that mostly shifts the mean phase (short spans) can *raise* chi2 (seen on a 5-minute
simulated span: +8 % at M - 0.8 deg, 32 bins). Z^2_n and H are shift-invariant.

They are computed here from the two compressed forms the fast engine produces (a
histogram, or the harmonic sums ``C_m``) and, for the naive reference path, directly
from photon phases. ``xnav.profile`` holds the user-facing folding tools; this module
keeps the navigator's own small, weight-aware versions so that the engine and its
reference are computed by one definition (the test suite checks them against
``xnav.profile`` when it is installed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xnav.errors import XnavError

KINDS = ("chi2", "z2", "htest")
HTEST_MAX_HARMONICS = 20


@dataclass(frozen=True)
class Statistic:
    """Which significance to maximise.

    kind: ``chi2`` (the paper's), ``z2`` or ``htest``; ``n_bins`` for chi2;
    ``n_harmonics`` for z2 (H-test always uses 20).
    """

    kind: str = "chi2"
    n_bins: int = 50
    n_harmonics: int = 2

    def __post_init__(self):
        if self.kind not in KINDS:
            raise XnavError(f"statistic kind {self.kind!r}: expected one of {', '.join(KINDS)}")
        if self.kind == "chi2" and not (2 <= int(self.n_bins) <= 4096):
            raise XnavError(f"statistic n_bins = {self.n_bins}: expected 2..4096")
        if self.kind == "z2" and not (1 <= int(self.n_harmonics) <= 64):
            raise XnavError(f"statistic n_harmonics = {self.n_harmonics}: expected 1..64")

    @property
    def harmonics(self) -> int:
        """Number of Fourier harmonics the statistic needs (0 for the binned chi2)."""
        if self.kind == "z2":
            return int(self.n_harmonics)
        if self.kind == "htest":
            return HTEST_MAX_HARMONICS
        return 0

    def describe(self) -> str:
        if self.kind == "chi2":
            return f"chi2 ({self.n_bins} bins)"
        if self.kind == "z2":
            return f"Z^2_{self.n_harmonics}"
        return "H-test (20 harmonics)"

    def as_dict(self) -> dict:
        return {"kind": self.kind, "n_bins": int(self.n_bins), "n_harmonics": int(self.n_harmonics)}


def chi2_from_hist(hist: np.ndarray) -> np.ndarray:
    """The paper's chi-square of histograms ``(..., n_bins)`` of (weighted) counts."""
    hist = np.asarray(hist, dtype=np.float64)
    n = hist.shape[-1]
    mean = hist.sum(axis=-1, keepdims=True) / n
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sum((hist - mean) ** 2, axis=-1) / mean[..., 0]
    return np.where(mean[..., 0] > 0, out, 0.0)


def z2_from_sums(sums: np.ndarray, total: float | np.ndarray, n: int) -> np.ndarray:
    """Z^2_n from harmonic sums ``(..., M)`` (M >= n) and the total weight."""
    p = np.abs(np.asarray(sums)[..., :n]) ** 2
    return 2.0 * p.sum(axis=-1) / np.asarray(total, dtype=np.float64)


def htest_from_sums(sums: np.ndarray, total: float | np.ndarray) -> np.ndarray:
    """de Jager's H from harmonic sums ``(..., >=20)``."""
    p = 2.0 * np.abs(np.asarray(sums)[..., :HTEST_MAX_HARMONICS]) ** 2
    z = np.cumsum(p, axis=-1) / np.asarray(total, dtype=np.float64)[..., None]
    m = np.arange(1, HTEST_MAX_HARMONICS + 1)
    return np.max(z - 4.0 * m + 4.0, axis=-1)


def from_hist_or_sums(stat: Statistic, hist=None, sums=None, total=None) -> np.ndarray:
    if stat.kind == "chi2":
        return chi2_from_hist(hist)
    if stat.kind == "z2":
        return z2_from_sums(sums, total, stat.n_harmonics)
    return htest_from_sums(sums, total)


def bin_index(phase: np.ndarray, n_bins: int) -> np.ndarray:
    """Bin of each phase (any real number; taken modulo 1): ``floor(n * frac)``."""
    frac = phase - np.floor(phase)
    b = np.floor(frac * n_bins).astype(np.int64)
    return np.minimum(b, n_bins - 1)


def harmonic_sums(phase: np.ndarray, m_max: int, weights: np.ndarray | None = None) -> np.ndarray:
    """``sum_i w_i exp(2 pi i m phi_i)`` for m = 1..m_max (photon level, the reference)."""
    out = np.empty(m_max, dtype=np.complex128)
    z = np.exp(2j * np.pi * np.asarray(phase, dtype=np.float64))
    for m in range(1, m_max + 1):
        zm = np.exp(2j * np.pi * m * np.asarray(phase, dtype=np.float64)) if m > 1 else z
        out[m - 1] = zm.sum() if weights is None else np.dot(weights, zm)
    return out


def from_phases(stat: Statistic, phase: np.ndarray, weights: np.ndarray | None = None) -> float:
    """The statistic of photon phases directly (the naive path's definition)."""
    phase = np.asarray(phase, dtype=np.float64)
    if stat.kind == "chi2":
        hist = np.bincount(bin_index(phase, stat.n_bins), weights=weights, minlength=stat.n_bins)
        return float(chi2_from_hist(hist))
    total = float(phase.size if weights is None else np.sum(weights))
    sums = harmonic_sums(phase, stat.harmonics, weights)
    return float(from_hist_or_sums(stat, sums=sums, total=total))
