"""A small, exactly known navigation scenario for tests of the engine and the scan.

Two-body spacecraft orbit (:mod:`xnav.sepo.kepler`) about an Earth on a circular
heliocentric orbit (radius 1 au, 29.78 km/s, in a plane inclined by the obliquity), a
pulsar at the Crab's position spinning at the Crab's frequency, and photons drawn by
exact thinning of an inhomogeneous Poisson process (background + a two-peak template)
at the phases the *true* orbit gives. The barycentric correction of this toy world is

    t_tdb = t + r_E(t) . n / c + r_sc(t) . (n / c + v_E(t) / c^2),

the same orbit dependence as the real one (Roemer + the observer's Einstein term). It
exists so that unit tests know the answer exactly and run in seconds; the real chain
(ephemeris, Earth orientation, 70x70 gravity, simulator) is used by the pipeline, the
demo and the validation tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from xnav.constants import AU_M, C_M_S
from xnav.sepo.engine import DelayGeometry
from xnav.sepo.kepler import propagate_kepler

OBLIQUITY = np.radians(23.439281)
YEAR_S = 365.25636 * 86400.0
CRAB_RA = np.radians(83.63322)
CRAB_DEC = np.radians(22.01446)
PAPER_ELEMENTS = np.array([6922.8781e3, 0.00181017, np.radians(42.9715), np.radians(207.0229),
                           np.radians(116.9049), np.radians(22.5215)])


def _earth(t):
    lam = 1.3 + 2 * np.pi * np.asarray(t) / YEAR_S
    c, s = np.cos(lam), np.sin(lam)
    r = AU_M * np.stack([c, s * np.cos(OBLIQUITY), s * np.sin(OBLIQUITY)], axis=-1)
    v = (2 * np.pi * AU_M / YEAR_S) * np.stack([-s, c * np.cos(OBLIQUITY), c * np.sin(OBLIQUITY)], axis=-1)
    return r, v


def crab_template(phase: np.ndarray) -> np.ndarray:
    """Two wrapped Gaussian peaks (main at 0, interpulse at 0.4), mean 1 over a cycle."""
    x = np.asarray(phase) % 1.0
    g = np.zeros_like(x)
    for k in (-1, 0, 1):
        g += 1.0 * np.exp(-0.5 * ((x - 0.0 + k) / 0.02) ** 2)
        g += 0.6 * np.exp(-0.5 * ((x - 0.4 + k) / 0.035) ** 2)
    return g / (np.sqrt(2 * np.pi) * (0.02 + 0.6 * 0.035))


@dataclass
class SyntheticScenario:
    mjdref: int
    truth: np.ndarray
    t0: float
    t_start: float
    t_stop: float
    f0: float
    f1: float
    t_epoch: float
    n_hat: np.ndarray
    t: np.ndarray = field(repr=False)
    step: float = 30.0

    # the toy world's physics
    def u(self, t):
        _, vE = _earth(t)
        return self.n_hat[None, :] / C_M_S + vE / C_M_S ** 2

    def frequency(self, t):
        return self.f0 + self.f1 * (np.asarray(t, dtype=np.float64) - self.t_epoch)

    def geometry(self) -> DelayGeometry:
        return DelayGeometry(self.mjdref, self.u, self.frequency)

    def correct(self, traj, t):
        rE, _ = _earth(t)
        r, _ = traj.interpolate(t, mjdref=self.mjdref)
        return t + (rE @ self.n_hat) / C_M_S + np.einsum("ij,ij->i", r, self.u(t))

    def phase_of(self, t_tdb):
        dt = np.asarray(t_tdb, dtype=np.float64) - self.t_epoch
        p = self.f0 * dt
        ip = np.floor(p)
        frac = (p - ip) + 0.5 * self.f1 * dt * dt
        return frac - np.floor(frac)

    def trajectory(self, el):
        return propagate_kepler(el, self.mjdref, self.t0, self.t_start - 60.0, self.t_stop + 60.0,
                                step=self.step)

    def trajectories(self, elements):
        return [self.trajectory(el) for el in elements]


def make_scenario(seed: int = 1, span_s: float = 4 * 3600.0, rate_bkg: float = 600.0,
                  rate_pulsed: float = 130.0, duty: float = 0.6, mjdref: int = 58000,
                  truth=None) -> SyntheticScenario:
    """Photons over ``span_s`` seconds, observed a fraction ``duty`` of each 5800 s orbit
    (GTIs), ending at t0 (the epoch of the truth elements)."""
    rng = np.random.default_rng(seed)
    truth = PAPER_ELEMENTS.copy() if truth is None else np.asarray(truth, dtype=np.float64)
    t_start, t_stop = 1000.0, 1000.0 + span_s
    n_hat = np.array([np.cos(CRAB_DEC) * np.cos(CRAB_RA), np.cos(CRAB_DEC) * np.sin(CRAB_RA),
                      np.sin(CRAB_DEC)])
    sc = SyntheticScenario(mjdref, truth, t_stop, t_start, t_stop, 29.639022542326, -3.6867e-10,
                           t_start + span_s / 2, n_hat, np.empty(0))
    period = 5800.0
    starts = np.arange(t_start, t_stop, period)
    gti = np.stack([starts, np.minimum(starts + duty * period, t_stop)], axis=1)
    exposure = float(np.sum(gti[:, 1] - gti[:, 0]))
    gmax = float(crab_template(np.linspace(0, 1, 20001)).max())
    r_max = rate_bkg + rate_pulsed * gmax
    n = rng.poisson(r_max * exposure)
    u = rng.uniform(0.0, exposure, n)
    cum = np.concatenate([[0.0], np.cumsum(gti[:, 1] - gti[:, 0])])
    k = np.searchsorted(cum, u, side="right") - 1
    t = np.sort(gti[k, 0] + (u - cum[k]))
    truth_traj = sc.trajectory(truth)
    phase = sc.phase_of(sc.correct(truth_traj, t))
    keep = rng.uniform(0.0, r_max, t.size) < rate_bkg + rate_pulsed * crab_template(phase)
    sc.t = t[keep]
    return sc
