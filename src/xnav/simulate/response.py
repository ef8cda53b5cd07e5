"""The incident-angle response of a wide-field detector: POLAR on Tiangong-2.

POLAR (Produit et al. 2018, NIM A 877, 259; Kole et al. 2017, NIM A 872, 28) is a
Compton polarimeter of 1600 plastic scintillator bars (5.8 x 5.8 x 176 mm, a 40 x 40
array read by 25 multi-anode photomultipliers), 50-500 keV, with a field of view of
more than 2 pi sr (the paper, its Section 1 and 5: "about 200 cm^2", "~4000
counts/s" of background), fixed to Tiangong-2 and pointing to the local zenith. The
Crab is not pointed at: its angle ``theta`` to the instrument's axis sweeps 0-180 deg
along every 92-minute orbit, and the detector's effective area and the spectrum of the
photons it records change with it. The profile a month of data folds is then a mixture
of the Crab's energy-dependent profiles, weighted by spectra that differ from one
orbit phase to the next (the paper's Section 5: "the obtained different profiles are
mixed and become broader"; Li et al. 2017, ICRC 2017, PoS 301, 820, show POLAR's Crab
profile per incident angle and per channel).

No response matrix of POLAR is published in a form this module can use. The model
here is explicit and physical, and every number that is not POLAR's own is an
assumption, said so below:

* **geometry**: the bars' array is a box ``L x L x H`` (L = 40 x 0.58 cm = 23.2 cm,
  the gaps between modules ignored; H = 17.6 cm, the bars' length). Its projected
  area toward ``theta`` is ``L^2 max(cos theta, 0) + L H (4 / pi) sin theta`` (the top
  face, plus the side faces averaged over azimuth: the mean of ``|cos phi| + |sin phi|``
  is 4/pi; POLAR's roll about the zenith is not modelled). Below the instrument's
  horizon (theta > 90 deg) only the sides see the source; beyond ``theta_max_deg``
  (110 deg: a cap of 8.4 sr, "more than 2 pi sr") Tiangong-2 itself is taken as
  opaque (assumed). In practice the Earth (its limb is 107-110 deg from the zenith at
  390 km, with 100 km of atmosphere) hides the Crab first: the occultation of
  :mod:`xnav.simulate.geometry` is applied as for any instrument.
* **interaction**: the chance that a photon interacts in the plastic is
  ``1 - exp(-mu(E) rho l(theta))`` with ``l = V / A_proj(theta)`` the mean chord of
  the box along the direction (Cauchy); ``mu`` of polyvinyltoluene (C9H10, the
  EJ-248M of the bars, rho = 1.023 g/cm^3), total with coherent scattering, from
  XrayDB (Elam et al. tables, :mod:`xraydb`).
* **passive material**: photons first cross aluminium-equivalent housing,
  ``passive_top_al_cm`` over the top (0.1 cm: a thin cover, assumed) along
  ``t / cos theta`` and ``passive_side_al_cm`` on the sides (0.3 cm: the walls and
  the passive shielding outside the field of view, assumed) along
  ``t / (sin theta pi / 4)`` (the flux-weighted mean incidence cosine of a side face
  is ``sin theta pi / 4``); ``mu`` of Al from XrayDB. This is what hardens the
  recorded spectrum at large angles.
* **trigger**: a Compton scatter deposits up to the Compton edge
  ``E_C = 2 E^2 / (m_e c^2 + 2 E)``; with the deposit taken as uniform in
  ``[0, E_C]`` (an approximation of Klein-Nishina's at these energies) the fraction above
  a ``threshold_kev`` trigger threshold (5 keV, assumed) is ``1 - E_th / E_C``: this is
  what makes POLAR's efficiency fall below ~60 keV.
* **normalisation**: an overall event-selection efficiency scales the product so that
  the on-axis area, averaged over the Crab's pulsed photon spectrum (power law
  ``photon_index``), is ``on_axis_area_cm2`` (200 cm^2, the paper's figure).
* **the profile per energy**: the band is cut into ``sub_bands_kev``; each sub-band's
  Crab profile is :func:`xnav.simulate.templates.crab_band` (the library Crab with the
  published rise of P2/P1 with energy). That trend is valid to 300 keV: above it the
  ratio is held at its 300 keV value (assumed: P2 keeps rising toward the MeV range in
  Kuiper et al. 2001, so the real mixing is, if anything, stronger).

With the photon spectrum ``N(E)``, sub-band ``k`` contributes ``R_k(theta) =
int_k N A(theta, E) dE / int N A(0, E) dE`` of the on-axis pulsed rate, so the pulsed
rate at ``theta`` is ``S0 sum_k R_k(theta)`` and its profile ``sum_k R_k p_k / sum_k
R_k``: the larger angles cross more aluminium and longer plastic, the recorded
spectrum hardens, and P2 and the bridge grow against P1. The unpulsed background
(~4000 counts/s, mostly not from the Crab) is taken as independent of the Crab's angle
(assumed).

Hand-written (no library models a Compton polarimeter's angular response); the
attenuation coefficients come from XrayDB.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from xnav.errors import XnavError

#: electron rest energy (keV)
ME_C2_KEV = 510.99895
#: the P2/P1 trend of :func:`xnav.simulate.templates.crab_p2p1` holds to this energy
PROFILE_TREND_MAX_KEV = 300.0


@dataclass(frozen=True)
class AngleResponse:
    """A box-shaped plastic-scintillator detector's area and spectrum against the
    incident angle (see the module docstring for the model and what is assumed)."""

    band_kev: tuple = (50.0, 500.0)
    photon_index: float = 2.1
    side_cm: float = 40 * 0.58
    height_cm: float = 17.6
    formula: str = "C9H10"
    density_g_cm3: float = 1.023
    passive_top_al_cm: float = 0.1
    passive_side_al_cm: float = 0.3
    threshold_kev: float = 5.0
    theta_max_deg: float = 110.0
    on_axis_area_cm2: float = 200.0
    sub_bands_kev: tuple = (50.0, 85.0, 145.0, 250.0, 500.0)
    n_energy: int = 256

    def __post_init__(self):
        lo, hi = self.band_kev
        edges = np.asarray(self.sub_bands_kev, float)
        if not (0 < lo < hi and math.isfinite(hi)):
            raise XnavError(f"angle response: band_kev {self.band_kev} must be [lo, hi] keV, 0 < lo < hi")
        if edges.size < 2 or np.any(np.diff(edges) <= 0) or edges[0] != lo or edges[-1] != hi:
            raise XnavError(f"angle response: sub_bands_kev {self.sub_bands_kev} must increase "
                            f"from {lo:g} to {hi:g} keV")
        for name in ("side_cm", "height_cm", "density_g_cm3", "on_axis_area_cm2"):
            if not getattr(self, name) > 0:
                raise XnavError(f"angle response: {name} must be > 0, got {getattr(self, name)}")
        if not (self.passive_top_al_cm >= 0 and self.passive_side_al_cm >= 0
                and self.threshold_kev >= 0):
            raise XnavError("angle response: passive_top_al_cm, passive_side_al_cm and "
                            "threshold_kev must be >= 0")
        if not 0 < self.theta_max_deg <= 180:
            raise XnavError(f"angle response: theta_max_deg {self.theta_max_deg} must be in (0, 180]")

    # ------------------------------------------------------------ physics
    def projected_area_cm2(self, theta) -> np.ndarray:
        """Geometric area of the bars' box seen from ``theta`` (rad), 0 beyond theta_max."""
        th = np.asarray(theta, float)
        L, H = self.side_cm, self.height_cm
        a = L * L * np.maximum(np.cos(th), 0.0) + L * H * (4.0 / math.pi) * np.sin(th)
        return np.where(th <= math.radians(self.theta_max_deg), np.maximum(a, 0.0), 0.0)

    def energies_kev(self) -> np.ndarray:
        return np.geomspace(self.band_kev[0], self.band_kev[1], int(self.n_energy))

    def raw_area_cm2(self, theta, e_kev) -> np.ndarray:
        """Unnormalised effective area (cm^2), shape (len(theta), len(e_kev))."""
        th = np.atleast_1d(np.asarray(theta, float))[:, None]
        e = np.atleast_1d(np.asarray(e_kev, float))[None, :]
        mu_ps, mu_al = _attenuation(self.formula, self.density_g_cm3, tuple(e.ravel()))
        mu_ps, mu_al = mu_ps[None, :], mu_al[None, :]      # 1/cm
        L, H = self.side_cm, self.height_cm
        top = L * L * np.maximum(np.cos(th), 0.0)
        side = L * H * (4.0 / math.pi) * np.sin(th)
        proj = top + side
        with np.errstate(divide="ignore", invalid="ignore"):
            chord = np.where(proj > 0, L * L * H / proj, 0.0)
            c_top = np.maximum(np.cos(th), 1e-9)
            c_side = np.maximum(np.sin(th) * math.pi / 4.0, 1e-9)
            trans = np.where(proj > 0, (
                top * np.exp(-mu_al * self.passive_top_al_cm / c_top)
                + side * np.exp(-mu_al * self.passive_side_al_cm / c_side)) / proj, 0.0)
        interact = 1.0 - np.exp(-mu_ps * chord)
        edge = 2.0 * e * e / (ME_C2_KEV + 2.0 * e)
        trigger = np.clip(1.0 - self.threshold_kev / edge, 0.0, 1.0)
        out = proj * trans * interact * trigger
        return np.where(th <= math.radians(self.theta_max_deg), out, 0.0)

    def spectrum(self, e_kev) -> np.ndarray:
        """The Crab's pulsed photon spectrum, up to a constant: ``E^-photon_index``."""
        return np.asarray(e_kev, float) ** (-self.photon_index)

    @functools.cached_property
    def _norm(self) -> float:
        e = self.energies_kev()
        n = self.spectrum(e)
        a0 = self.raw_area_cm2([0.0], e)[0]
        return self.on_axis_area_cm2 / (np.trapezoid(n * a0, e) / np.trapezoid(n, e))

    def area_cm2(self, theta, e_kev) -> np.ndarray:
        """Effective area (cm^2) at ``theta`` (rad) and ``e_kev``: (len(theta), len(e))."""
        return self._norm * self.raw_area_cm2(theta, e_kev)

    def mean_area_cm2(self, theta) -> np.ndarray:
        """The area averaged over the pulsed spectrum at each ``theta`` (rad)."""
        e = self.energies_kev()
        n = self.spectrum(e)
        return np.trapezoid(n * self.area_cm2(theta, e), e, axis=1) / np.trapezoid(n, e)

    def band_rates(self, theta) -> np.ndarray:
        """``R_k(theta)``, (len(theta), K): each sub-band's share of the on-axis pulsed
        rate (so ``sum_k R_k(0) = 1``)."""
        edges = np.asarray(self.sub_bands_kev, float)
        out = []
        th = np.atleast_1d(np.asarray(theta, float))
        for lo, hi in itertools.pairwise(edges):
            e = np.geomspace(lo, hi, max(int(self.n_energy) // (edges.size - 1), 16))
            n = self.spectrum(e)
            out.append(np.trapezoid(n * self.area_cm2(th, e), e, axis=1))
        e = self.energies_kev()
        ref = np.trapezoid(self.spectrum(e) * self.area_cm2([0.0], e)[0], e)
        return np.stack(out, axis=1) / ref

    def relative_rate(self, theta) -> np.ndarray:
        """Pulsed rate at ``theta`` over the on-axis pulsed rate."""
        return self.band_rates(theta).sum(axis=1)

    @functools.cached_property
    def band_templates(self) -> tuple:
        """The Crab profile of each sub-band (:func:`xnav.simulate.templates.crab_band`;
        the trend held at 300 keV above it, see the module docstring)."""
        from xnav.simulate.templates import band_log_mean_kev, crab_band

        edges = np.asarray(self.sub_bands_kev, float)
        out = []
        for lo, hi in itertools.pairwise(edges):
            band = (float(lo), float(hi))
            if band_log_mean_kev(band, self.photon_index) > PROFILE_TREND_MAX_KEV:
                band = (min(float(lo), PROFILE_TREND_MAX_KEV - 50.0), PROFILE_TREND_MAX_KEV)
            out.append(crab_band(band, self.photon_index))
        return tuple(out)

    def profile(self, theta: float) -> np.ndarray:
        """The pulsed profile at one angle ``theta`` (rad): the sub-bands' profiles mixed
        by their rates (mean 1). Raises where the source is not seen at all."""
        w = self.band_rates([theta])[0]
        if not w.sum() > 0:
            raise XnavError(f"angle response: no effective area at theta = "
                            f"{math.degrees(theta):.1f} deg")
        v = sum(wk * t.values for wk, t in zip(w, self.band_templates))
        return v / np.mean(v)

    def describe(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["band_kev"] = list(self.band_kev)
        d["sub_bands_kev"] = list(self.sub_bands_kev)
        d["model"] = "box of plastic bars: projected area x interaction x passive Al x trigger"
        return d


@functools.lru_cache(maxsize=64)
def _attenuation(formula: str, density: float, e_kev: tuple):
    """Linear attenuation coefficients (1/cm) of the plastic and of aluminium (XrayDB)."""
    import xraydb

    e_ev = np.asarray(e_kev, float) * 1e3
    mu_ps = np.asarray(xraydb.material_mu(formula, e_ev, density=density), float)
    mu_al = np.asarray(xraydb.material_mu("Al", e_ev, density=2.699), float)
    return mu_ps, mu_al


# ------------------------------------------------------------------ along an orbit
def zenith_angle(r_gcrs_m: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Angle (rad) between the local (geocentric) zenith of positions (N, 3) and a unit
    direction: the incident angle of a zenith-pointing instrument."""
    r = np.asarray(r_gcrs_m, float).reshape(-1, 3)
    n = np.asarray(direction, float).reshape(3)
    c = (r @ (n / np.linalg.norm(n))) / np.linalg.norm(r, axis=1)
    return np.arccos(np.clip(c, -1.0, 1.0))


@dataclass
class RateTrack:
    """The sub-band rates ``R_k`` along an orbit on a regular time grid (TT s), for the
    simulator (linear in time between grid samples: that piecewise-linear intensity is
    the model's definition) and for the bound."""

    t: np.ndarray            # (N,) grid
    theta: np.ndarray        # (N,) rad
    rates: np.ndarray        # (N, K)

    @classmethod
    def along(cls, response: AngleResponse, trajectory, direction, t0: float, t1: float,
              step_s: float = 10.0) -> RateTrack:
        n = max(math.ceil((t1 - t0) / step_s), 1)
        t = np.linspace(t0, t1, n + 1)
        r, _ = trajectory.interpolate(t)
        th = zenith_angle(r, direction)
        # the response on a 0.1-deg table of theta, interpolated (R_k is smooth in theta)
        grid = np.radians(np.arange(0.0, 180.0 + 1e-9, 0.1))
        table = response.band_rates(grid)
        rates = np.stack([np.interp(th, grid, table[:, k]) for k in range(table.shape[1])], 1)
        return cls(t, th, rates)

    def _bracket(self, a: float, b: float) -> slice:
        """The grid samples that bracket [a, b] (clipped to the grid)."""
        i0 = max(int(np.searchsorted(self.t, a, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(self.t, b, side="left")) + 1, self.t.size)
        return slice(i0, i1)

    def at(self, t: np.ndarray, k: int) -> np.ndarray:
        """Sub-band ``k``'s rate at times ``t``: linear between the grid samples, on the
        samples that bracket ``t`` only, so that a call costs its own points and not the
        track's length (a month at 10 s is 2.7e5 samples, called once a chunk and band:
        interpolating on the whole track was POLAR's month's largest cost). The same
        values as on the whole grid: the same bracketing samples, the same formula."""
        t = np.asarray(t, float)
        if t.size == 0:
            return np.zeros(0)
        w = self._bracket(t.min(), t.max())
        return np.interp(t, self.t[w], self.rates[w, k])

    def max_in(self, a: float, b: float) -> np.ndarray:
        """Per sub-band, the largest rate over [a, b] (the grid samples bracketing it:
        the piecewise-linear rate peaks at a sample or at an end)."""
        return self.rates[self._bracket(a, b)].max(axis=0)


def simulate_pulsed(rng: np.random.Generator, a: float, b: float, coef: np.ndarray,
                    f_bary: float, on_axis_pulsed_cps: float, track: RateTrack,
                    templates) -> np.ndarray:
    """Pulsed photon times (true TT, sorted) in [a, b) with the angle-dependent rate and
    profile: sub-band ``k`` is a Poisson process of intensity ``S0 R_k(t) p_k(phi(t))
    dphi/dt``, drawn at its largest rate over the chunk with its own profile and thinned
    by ``R_k(t) / max R_k`` (exact for any rate bounded by the maximum)."""
    from numpy.polynomial import chebyshev as C

    from xnav.simulate.photons import _solve_times

    rmax = track.max_in(a, b)
    pa, pb = C.chebval(-1.0, coef), C.chebval(1.0, coef)
    k0, k1 = int(np.floor(pa)), int(np.ceil(pb))
    out = []
    for k, tpl in enumerate(templates):
        if not rmax[k] > 0:
            continue
        n = rng.poisson(on_axis_pulsed_cps * rmax[k] / f_bary * (k1 - k0))
        cyc = rng.integers(k0, k1, n).astype(np.float64)
        u = rng.random(n)
        u.sort()
        phi = cyc + tpl.inverse_cdf(u)
        phi = phi[(phi >= pa) & (phi < pb)]
        phi.sort()
        t = _solve_times(phi, coef, a, b)
        keep = rng.random(t.size) * rmax[k] < track.at(t, k)
        out.append(t[keep])
    if not out:
        return np.zeros(0)
    t = np.concatenate(out)
    t.sort()
    return t
