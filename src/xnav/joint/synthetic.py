"""Photon sets with an exactly known answer, for the joint fit's tests and benchmarks.

The orbit is real (the propagator, with the force model given); the world around it is
simplified so that the truth is known to the last digit: a fixed pulsar direction
``n``, a constant Earth velocity ``v_E`` (so ``u = n / c + v_E / c^2`` is constant), a
constant spin frequency, and photons drawn by exact thinning of the Poisson process
``B + S p(phi)`` with ``phi = f (t + r_true(t) . u)``. Their reference phases are those of
a reference orbit: ``phi_ref = f (t + r_ref(t) . u)``, exactly what the estimator's
model of the phase shift assumes. The full chain (ephemeris, 70x70 gravity, simulator,
barycentric correction) is exercised by :mod:`xnav.joint.campaign` instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from xnav.constants import C_M_S
from xnav.joint import crlb
from xnav.joint.estimate import PhotonSet

PAPER_ELEMENTS = np.array([6922.8781e3, 0.00181017, np.radians(42.9715), np.radians(207.0229),
                           np.radians(116.9049), np.radians(22.5215)])
#: The Crab and PSR B1821-24 (ICRS, ATNF catalogue positions; see xnav.joint.crlb).
CRAB_RADEC_DEG = (83.633218, 22.014464)
B1821_RADEC_DEG = (276.1333662, -24.8696761)
V_EARTH_M_S = np.array([1.0e4, -2.5e4, -1.0e4])  # a typical |v_E| ~ 29 km/s


def unit_vector(ra_deg: float, dec_deg: float) -> np.ndarray:
    ra, dec = np.radians(ra_deg), np.radians(dec_deg)
    return np.array([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])


@dataclass
class Source:
    """One pulsar seen by one detector: direction, frequency, rates, template, GTIs."""

    name: str
    direction: np.ndarray
    frequency_hz: float
    pulsed_rate_cps: float
    background_rate_cps: float
    template: object
    gti: np.ndarray

    @property
    def u(self) -> np.ndarray:
        return self.direction / C_M_S + V_EARTH_M_S / C_M_S ** 2


def draw_photons(src: Source, truth: crlb.OrbitPartials, reference: crlb.OrbitPartials,
                 mjdref: int, rng: np.random.Generator) -> tuple[PhotonSet, np.ndarray]:
    """Photons of ``src`` along the true orbit, phased with the reference orbit.

    Returns the photon set and the true phases.
    """
    gti = np.asarray(src.gti, float)
    lengths = gti[:, 1] - gti[:, 0]
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    pmax = float(src.template.values.max())
    rmax = src.background_rate_cps + src.pulsed_rate_cps * pmax
    n = rng.poisson(rmax * cum[-1])
    x = np.sort(rng.uniform(0.0, cum[-1], n))
    k = np.searchsorted(cum, x, side="right") - 1
    t = gti[k, 0] + (x - cum[k])
    uvec = src.u
    phase = src.frequency_hz * (t + delay_along(truth, uvec, t))
    keep = rng.uniform(0.0, rmax, t.size) < (src.background_rate_cps
                                             + src.pulsed_rate_cps * src.template.pdf(phase))
    t, phase = t[keep], phase[keep]
    ref_phase = src.frequency_hz * (t + delay_along(reference, uvec, t))
    f0 = src.frequency_hz
    ps = PhotonSet(t, ref_phase, reference.trajectory,
                   lambda tt, u=uvec: np.broadcast_to(u, (np.size(tt), 3)),
                   lambda tt, f=f0: np.full(np.size(tt), f), mjdref, src.name,
                   direction=src.direction)
    return ps, phase


def delay_along(orbit: crlb.OrbitPartials, u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """r(t) . u for a constant u: the scalar delay's quintic Hermite (its derivatives
    are v . u and a . u), 3x cheaper than interpolating the position."""
    from xnav.orbit.integrators import hermite_quintic

    d = (orbit.r @ u)[:, None]
    return hermite_quintic(orbit.t, d, (orbit.v @ u)[:, None],
                           (orbit.acceleration @ u)[:, None], t)[0][:, 0]


def fisher_of_sources(sources, truth: crlb.OrbitPartials, *,
                      clock_drift: bool = False) -> tuple[np.ndarray, int]:
    """The Cramer-Rao Fisher matrix of these sources (one phase offset each; with
    ``clock_drift`` one clock-rate error shared by all) and its number of nuisances."""
    from xnav.fisher import phase_information

    tracks = []
    for s in sources:
        g = truth.dr_dtheta.transpose(0, 2, 1) @ s.u           # (N, 6)
        q = phase_information(s.template.values, s.pulsed_rate_cps, s.background_rate_cps)
        w = crlb.exposure_weights(truth.t, s.gti, crlb.GRID_STEP_S)
        inst = crlb.InstrumentTrack(s.name, s.pulsed_rate_cps, s.background_rate_cps, q,
                                    s.gti, w)
        tracks.append(crlb.PulsarTrack(s.name, s.direction, np.full(truth.t.size,
                                                                    s.frequency_hz), g, [inst]))
    return crlb.fisher_from_tracks(tracks, clock_drift_times=truth.t if clock_drift else None,
                                   epoch=truth.epoch)
