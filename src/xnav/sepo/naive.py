"""The naive photon-level significance: the reference the fast engine is checked against.

For every candidate orbit each photon is corrected to the barycentre with that orbit
(``correct(trajectory, t_block) -> t_tdb``, in the pipeline the exact per-photon
correction of :mod:`xnav.timing.barycentric`), phased with the pulsar model
(``phase_of(t_tdb) -> fractional phase``) and folded: the paper's method, literally.
It streams the photons in blocks so that memory stays bounded. It is slow by design
(it does the full correction N x K times); keep it simple and obviously right.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from xnav.sepo.statistics import Statistic, bin_index, chi2_from_hist, from_hist_or_sums
from xnav.trajectory import Trajectory

DEFAULT_BLOCK = 2_000_000


def naive_phases(t: np.ndarray, trajectory: Trajectory, correct: Callable, phase_of: Callable) -> np.ndarray:
    """Fractional phases of photons ``t`` (TT s) corrected with ``trajectory``."""
    frac = np.asarray(phase_of(correct(trajectory, np.asarray(t, dtype=np.float64))), dtype=np.float64)
    return frac - np.floor(frac)


def naive_statistics(t: np.ndarray, candidates: Sequence[Trajectory], correct: Callable,
                     phase_of: Callable, stat: Statistic, weights: np.ndarray | None = None,
                     block: int = DEFAULT_BLOCK) -> np.ndarray:
    """The statistic of each candidate orbit by photon-level correction and folding."""
    t = np.asarray(t, dtype=np.float64)
    out = np.empty(len(candidates))
    total = float(t.size if weights is None else np.sum(weights))
    m_top = stat.harmonics
    for k, traj in enumerate(candidates):
        hist = np.zeros(max(stat.n_bins, 1))
        sums = np.zeros(max(m_top, 1), dtype=np.complex128)
        for s in range(0, t.size, block):
            tb = t[s:s + block]
            wb = None if weights is None else np.asarray(weights[s:s + block], dtype=np.float64)
            frac = naive_phases(tb, traj, correct, phase_of)
            if stat.kind == "chi2":
                hist += np.bincount(bin_index(frac, stat.n_bins), weights=wb, minlength=stat.n_bins)
            else:
                z = np.exp(2j * np.pi * frac)
                zm = np.ones_like(z)
                for m in range(m_top):
                    zm = zm * z
                    sums[m] += zm.sum() if wb is None else np.dot(wb, zm)
        if stat.kind == "chi2":
            out[k] = float(chi2_from_hist(hist))
        else:
            out[k] = float(from_hist_or_sums(stat, sums=sums, total=total))
    return out
