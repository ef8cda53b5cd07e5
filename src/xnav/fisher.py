"""Fisher information and Cramer-Rao bounds for navigation with pulsar photons.

The photon arrival process is an inhomogeneous Poisson process with rate

    lambda(t) = B + S p(phi(t)),   phi(t) = phi_model(t) + f(t) tau(theta, t) + phi_0,

where ``p`` is the pulse template normalised to unit mean over a cycle, S the pulsed
and B the background count rate (counts/s), ``f`` the spin frequency and
``tau(theta, t)`` the part of the barycentric delay that depends on the orbit
parameters ``theta`` (the geometric delay ``n . r_sc / c`` and ``r_sc . v_E / c^2``).
The Fisher information of a Poisson process is

    I_jk = int (d lambda / d theta_j)(d lambda / d theta_k) / lambda dt
         = int S^2 p'(phi)^2 / (B + S p(phi)) f^2 g_j(t) g_k(t) dt,   g_j = d tau / d theta_j.

Because the phase turns over thousands of times while ``g`` changes (an orbit takes
~95 minutes, a Crab cycle 34 ms), the phase factor averages to its mean over a cycle:

    I_jk = Q f^2 int_GTI g_j g_k dt,   Q = S^2 int_0^1 p'(phi)^2 / (B + S p(phi)) dphi,

with ``Q`` in counts/s per cycle^2. A constant phase offset ``phi_0`` (what a
template-free statistic cannot fix) enters with ``f g_0 = 1``; it is a nuisance and is
marginalised by inverting the full matrix. The *one-at-a-time* bound (the paper's way of
quoting errors: every other parameter held at its true value) is ``1/sqrt(I_jj)``.

No library computes this for an orbit with a pulsar, hence this module; the
derivation follows e.g. Golshan & Sheikh (2007) and Emadzadeh & Speyer (2011) for TOA
bounds, extended to orbit elements through the state transition matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xnav.constants import C_M_S


def phase_information(pdf: np.ndarray, pulsed_rate: float, background_rate: float) -> float:
    """Q = S^2 int p'^2 / (B + S p) dphi for a template sampled on a uniform phase grid.

    ``pdf``: template values on ``M`` equally spaced phases in [0, 1) (any normalisation:
    it is rescaled to unit mean). The derivative is spectral (exact for a band-limited
    template). Returns counts/s per cycle^2.
    """
    p = np.asarray(pdf, dtype=np.float64)
    if p.ndim != 1 or p.size < 8 or np.any(p < 0) or not np.all(np.isfinite(p)):
        raise ValueError("pdf must be a 1-d array of >= 8 finite non-negative values")
    p = p / p.mean()
    m = p.size
    k = np.fft.rfftfreq(m, d=1.0 / m)
    dp = np.fft.irfft(2j * np.pi * k * np.fft.rfft(p), n=m)
    lam = background_rate + pulsed_rate * p
    if np.any(lam <= 0):
        raise ValueError("the rate B + S p(phi) must be positive everywhere (add background)")
    return float(pulsed_rate**2 * np.mean(dp**2 / lam))


def delay_partials(n_hat: np.ndarray, dr_dtheta: np.ndarray,
                   v_earth: np.ndarray | None = None) -> np.ndarray:
    """g(t) = d tau / d theta (s per unit of theta) from position partials.

    ``n_hat``: (3,) or (N,3) pulsar direction; ``dr_dtheta``: (N,3,P) partials of the
    GCRS position (m per unit theta); ``v_earth``: optional (N,3) SSB velocity of the
    Earth (m/s) for the ``r . v_E / c^2`` term (a 1e-4 relative correction).
    """
    n = np.broadcast_to(np.asarray(n_hat, float), (dr_dtheta.shape[0], 3))
    w = n / C_M_S
    if v_earth is not None:
        w = w + np.asarray(v_earth, float) / C_M_S**2
    return np.einsum("ni,nip->np", w, dr_dtheta)


def fisher_matrix(g: np.ndarray, dt: np.ndarray, frequency: float, q: float,
                  phase_offset: bool = True) -> np.ndarray:
    """I = Q f^2 sum_n g_n g_n^T dt_n, with a leading phase-offset row/column if asked.

    ``g``: (N,P) delay partials at sample times; ``dt``: (N,) exposure (s) each sample
    stands for (zero outside the good time); ``frequency`` in Hz; ``q`` from
    :func:`phase_information`. Parameter order: [phi_0 (cycles)], theta_1..theta_P.
    """
    g = np.asarray(g, float)
    dt = np.asarray(dt, float)
    cols = frequency * g
    if phase_offset:
        cols = np.column_stack([np.ones(g.shape[0]), cols])
    return q * np.einsum("np,nq,n->pq", cols, cols, dt)


@dataclass
class CramerRaoBound:
    """Bounds on orbit parameters from a Fisher matrix (phase offset marginalised)."""

    fisher: np.ndarray          # full matrix, [phi_0], theta
    covariance: np.ndarray      # joint bound on theta (nuisances marginalised)
    one_at_a_time: np.ndarray   # 1/sqrt(I_jj): each parameter alone, others known
    phase_offset: bool

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


def cramer_rao(fisher: np.ndarray, phase_offset: bool = True) -> CramerRaoBound:
    """Joint and one-at-a-time bounds from :func:`fisher_matrix` output."""
    return marginal_bound(fisher, 1 if phase_offset else 0)


def principal_axes(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1-sigma semi-axes (descending) and their unit directions (columns) of a covariance."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    order = np.argsort(w)[::-1]
    return np.sqrt(np.clip(w[order], 0, None)), v[:, order]


def marginal_bound(fisher: np.ndarray, n_nuisance: int = 1) -> CramerRaoBound:
    """Joint and one-at-a-time bounds with the first ``n_nuisance`` parameters marginalised.

    :func:`cramer_rao` for several nuisances (one phase offset per pulsar, or per
    instrument when instruments do not share it). The same treatment of directions
    without information: their variance is infinite, never a pseudo-inverse's number.
    """
    fisher = np.asarray(fisher, float)
    k = int(n_nuisance)
    # Scale to unit diagonal before inverting: elements differ by 10 orders of magnitude.
    d = np.sqrt(np.diag(fisher))
    if np.any(d == 0):
        raise ValueError("a parameter has zero information (no exposure, or no lever arm)")
    w, vec = np.linalg.eigh(fisher / np.outer(d, d))
    null = w <= 1e-12 * w.max()
    cov_full = (vec[:, ~null] / w[~null]) @ vec[:, ~null].T / np.outer(d, d)
    # A direction the photons cannot constrain at all (e.g. a delay partial that is
    # constant in time, degenerate with the phase offset) gets an infinite variance,
    # never the finite number a pseudo-inverse would quote.
    unconstrained = (vec[:, null] ** 2).sum(axis=1) > 1e-12
    cov_full[unconstrained, :] = np.inf
    cov_full[:, unconstrained] = np.inf
    return CramerRaoBound(fisher, cov_full[k:, k:], 1.0 / d[k:], k > 0)


def gaussian_prior_information(jacobian: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """Fisher information J^T C^-1 J that a Gaussian prior on y = y(theta) adds to theta.

    ``covariance``: (M, M) covariance of the prior on y (e.g. the state at t0, m and m/s);
    ``jacobian``: (M, P) d y / d theta at the prior's centre. Add the result to the
    theta block of a Fisher matrix (a prior is information like any other, Van Trees).
    """
    J = np.asarray(jacobian, float)
    C = np.asarray(covariance, float)
    s = np.sqrt(np.diag(C))
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("the prior covariance must have positive finite variances")
    Cn = C / np.outer(s, s)
    Js = J / s[:, None]
    return Js.T @ np.linalg.solve(Cn, Js)
