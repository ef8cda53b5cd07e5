"""One observation too big for one process: simulate, phase and compress it in time
ranges on Dask workers, merge the compressed sets, fit once.

A month of POLAR data is ~1e10 photons (4000 counts/s): 80 GB as an event file, hours
of one core. Campaign mode never writes it: each *part* (a time range of the
observation's good time) is simulated chunk by chunk (:mod:`xnav.simulate.photons`;
with an incident-angle response, :mod:`xnav.simulate.response`), phased with the
seed's reference (prior) orbit and reduced to the per-chunk moments of
:func:`xnav.joint.compression.compress_blocks`; only those moments leave the worker
(a month: ~1.3e5 chunks of 10 s, ~0.2 GB). The parts' sets are concatenated
(:func:`merge_sets`) and the joint fit runs once on them
(:func:`xnav.joint.campaign.fit_and_record`).

The same answer whatever the split: every simulation chunk (``chunk_s`` of good time,
:func:`xnav.simulate.photons.chunk_intervals`) draws from a random stream of its own,
``SeedSequence([seed, instrument, chunk index])``, so a chunk's photons do not depend on
which part simulates it; the compression grid is anchored at the observation's start
(``t_origin``); parts are cut only at gaps of the good time longer than the compression
chunk, so that no compression chunk is shared by two parts. The merged set of any split
is the unsplit one, chunk for chunk (tested on 1 and 2 workers, and 1 and 3 parts).

Phasing: the reference phase of every photon is the Chebyshev series of the spin phase
against on-board TT along the reference orbit, per simulation chunk
(:class:`xnav.simulate.photons.PhaseChain` on the reference orbit, checked to 10 ps at
points the fit did not use, as the simulator's own), evaluated by a Clenshaw kernel:
~10x cheaper per photon than the grid-interpolated barycentric correction plus the
timing model, and equal to it within that tolerance.

Hand-written: Dask distributes the tasks; no library splits an orbit's photon stream.
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
import tempfile
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np

from xnav.errors import XnavError

#: photons per block handed to the compression (~16 MB of times)
BLOCK_PHOTONS = 2_000_000
#: the table a campaign scenario adds for an incident-angle response ([response])
RESPONSE_TABLE = "response"


# ------------------------------------------------------------------ the observation
@dataclass
class Observation:
    """Everything a part needs, fixed for every seed: the scenario, the true orbit, the
    pulsar, the good time and its simulation chunks per instrument, the response."""

    source: str
    scenario: object
    mjdref: int
    t0: float
    t1: float
    te: float
    truth: object                 # Trajectory
    par_text: str
    direction: np.ndarray
    gti: dict                     # instrument name -> (K, 2)
    chunks: dict                  # instrument name -> (J, 2) simulation chunks
    response: object | None = None
    track: object | None = None   # response.RateTrack along the true orbit
    templates: dict = field(default_factory=dict)   # name -> tuple of Template
    meta: dict = field(default_factory=dict)

    @property
    def instruments(self):
        return list(self.scenario.instruments)

    def n_photons_expected(self) -> float:
        n = 0.0
        for inst in self.instruments:
            c = self.chunks[inst.name]
            span = float(np.sum(c[:, 1] - c[:, 0])) if c.size else 0.0
            rate = inst.pulsed_rate_cps
            if self.track is not None:   # the mean relative pulsed rate over good time
                mid = 0.5 * (c[:, 0] + c[:, 1])
                rate *= float(np.average(self.track.rates.sum(1)[np.searchsorted(
                    self.track.t, mid).clip(0, self.track.t.size - 1)], weights=c[:, 1] - c[:, 0]))
            n += span * (rate + inst.background_rate_cps)
        return n

    def part_bounds(self, n_parts: int, chunk_s: float) -> np.ndarray:
        """``n_parts + 1`` time boundaries, each in a gap of the good time longer than
        ``chunk_s`` (so that no compression chunk straddles two parts), near equal
        shares of the good time. Fewer parts when there are fewer such gaps."""
        n_parts = int(n_parts)
        if n_parts < 1:
            raise XnavError(f"split into {n_parts} parts: need at least 1")
        g = np.concatenate([v for v in self.gti.values() if v.size]).reshape(-1, 2)
        g = g[np.argsort(g[:, 0])]
        lo, hi = self.t0 - 1.0, self.t1 + 1.0
        if n_parts == 1 or g.shape[0] < 2:
            return np.array([lo, hi])
        ends = np.maximum.accumulate(g[:, 1])
        gaps = g[1:, 0] - ends[:-1]
        ok = np.nonzero(gaps > 2.0 * chunk_s)[0]
        if not ok.size:
            return np.array([lo, hi])
        cum = np.cumsum(g[:, 1] - g[:, 0])
        targets = cum[-1] * np.arange(1, n_parts) / n_parts
        picks = sorted({int(ok[np.argmin(np.abs(cum[ok] - x))]) for x in targets})
        cuts = [0.5 * (ends[k] + g[k + 1, 0]) for k in picks]
        return np.array([lo, *cuts, hi])


def split_tables(tables: dict) -> tuple[dict, dict | None]:
    """The scenario's tables and its ``[response]`` table (None when absent)."""
    t = dict(tables)
    resp = t.pop(RESPONSE_TABLE, None)
    if resp is not None and not isinstance(resp, dict):
        raise XnavError(f"[{RESPONSE_TABLE}] must be a table (e.g. model = \"polar\")")
    return t, resp


def response_from_table(table: dict, where: str):
    """An :class:`~xnav.simulate.response.AngleResponse` from a ``[response]`` table:
    ``model = "polar"`` and any of its fields (``theta_max_deg``, ``passive_side_al_cm``, ...)."""
    from xnav.simulate.response import AngleResponse

    d = dict(table)
    model = str(d.pop("model", "polar")).lower()
    if model != "polar":
        raise XnavError(f"{where}: [{RESPONSE_TABLE}] model = {model!r}: only \"polar\" is known")
    known = set(AngleResponse.__dataclass_fields__)
    unknown = set(d) - known
    if unknown:
        raise XnavError(f"{where}: [{RESPONSE_TABLE}]: unknown key(s) {', '.join(sorted(unknown))}; "
                        f"known: model, {', '.join(sorted(known))}")
    for k in ("band_kev", "sub_bands_kev"):
        if k in d:
            d[k] = tuple(float(x) for x in d[k])
    try:
        return AngleResponse(**d)
    except (TypeError, ValueError) as exc:
        raise XnavError(f"{where}: [{RESPONSE_TABLE}]: {exc}") from None


def build_observation(tables: dict, source: str, *, log=None) -> Observation:
    """The true orbit, pulsar, good time and chunks of a scenario (``[response]``: the
    incident-angle response of a zenith-pointing instrument applies to every instrument)."""
    from xnav.simulate import geometry, photons
    from xnav.simulate.response import RateTrack
    from xnav.simulate.scenario import scenario_from_tables, true_orbit

    say = log or (lambda m: None)
    scn_tables, resp_table = split_tables(tables)
    scn = scenario_from_tables(scn_tables, source)
    if scn.noise.describe() != photons.NoiseModel().describe():
        raise XnavError(f"{source}: [noise]: the streamed observation simulates no timing "
                        "noise or clock error; remove the [noise] table")
    mjdref, t0, t1, te = scn.times()
    model = _model(scn.par_text())
    say("true orbit: propagating ...")
    truth = true_orbit(scn, mjdref, t0, t1, te)
    direction = model.direction(mjdref, np.array([0.5 * (t0 + t1)])).reshape(3)
    response = track = None
    if resp_table is not None:
        response = response_from_table(resp_table, source)
        track = RateTrack.along(response, truth, direction, t0 - 60.0, t1 + 60.0)
    gti, chunks, templates = {}, {}, {}
    say("good time ...")
    for inst in scn.instruments:
        photons.check_rates(inst)
        g = geometry.good_time_intervals(truth, direction, t0, t1, scn.screening,
                                         elevation_min_deg=inst.elevation_min_deg).gti
        if track is not None:     # and inside the response's field of view
            g = geometry.intersect_intervals(g, _field_of_view(track, response))
        factor = inst.screening_factor if scn.apply_screening_factor else 1.0
        g = geometry.screen_gtis(g, factor)
        gti[inst.name] = g
        chunks[inst.name] = photons.chunk_intervals(g, scn.chunk_s)
        templates[inst.name] = (response.band_templates if response is not None
                                else (scn.template_for(inst),))
    return Observation(source, scn, mjdref, t0, t1, te, truth, scn.par_text(), direction,
                       gti, chunks, response, track, templates)


def _field_of_view(track, response) -> np.ndarray:
    """Intervals where the incident angle is below the response's theta_max (linear
    crossing between the track's samples)."""
    lim = math.radians(response.theta_max_deg)
    inside = track.theta <= lim
    t, th = track.t, track.theta
    edges = np.nonzero(np.diff(inside.astype(np.int8)))[0]
    cross = t[edges] + (lim - th[edges]) / (th[edges + 1] - th[edges]) * (t[edges + 1] - t[edges])
    pts = np.concatenate([[t[0]] if inside[0] else [], cross, [t[-1]] if inside[-1] else []])
    return pts.reshape(-1, 2)


@functools.lru_cache(maxsize=4)
def _model(par_text: str):
    from xnav.io.par import read_par

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "pulsar.par"
        p.write_text(par_text)
        return read_par(p)


@functools.lru_cache(maxsize=1)
def _ephemeris():
    from xnav.solar_system import Ephemeris

    return Ephemeris()


# ------------------------------------------------------------------ a seed's prior
def draw_prior(obs: Observation, seed: int, settings: dict, *, with_prior: bool = False):
    """(truth elements, truth state, prior state, prior covariance) of ``seed``: the
    prior drawn from N(truth, C_prior) as :func:`xnav.joint.campaign.navigate_seed` does.

    With ``settings["prior_elements_sigma"]`` the prior is drawn and applied in
    non-singular elements (:class:`ElementPrior`); the covariance returned is its
    linearisation in the state at the prior's mean (for the record: the fit uses the
    :class:`ElementPrior` itself). ``with_prior=True`` appends the prior the fit must use
    (an :class:`ElementPrior`, or an :class:`xnav.joint.estimate.Prior` in the state)."""
    from xnav.joint.estimate import Prior
    from xnav.orbit.elements import Elements, elements_to_state

    truth_el = Elements.from_km_deg(*obs.scenario.elements_km_deg)
    r_t, v_t = elements_to_state(truth_el)
    truth_state = np.concatenate([r_t, v_t])
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9E1]))
    if settings.get("prior_elements_sigma") is not None:
        prior = ElementPrior.drawn(truth_el.as_array(),
                                   prior_element_covariance(settings["prior_elements_sigma"]),
                                   rng)
        out = (truth_el, truth_state, prior.state.copy(), prior.covariance.copy())
        return (*out, prior) if with_prior else out
    sp, sv = float(settings["prior_position_m"]), float(settings["prior_velocity_m_s"])
    c_prior = np.diag([sp ** 2] * 3 + [sv ** 2] * 3)
    prior_state = truth_state + rng.normal(0.0, 1.0, 6) * np.sqrt(np.diag(c_prior))
    out = (truth_el, truth_state, prior_state, c_prior)
    return (*out, Prior(prior_state, c_prior)) if with_prior else out


def prior_element_covariance(sig: dict) -> np.ndarray:
    """An element-space prior (a, e, i, raan, argp, M) from 1-sigma values: ``a_m``,
    ``e``, ``i_deg``, ``raan_deg``, ``argp_deg`` and ``u_deg`` (the argument of latitude
    argp + M, the along-track angle, independent of argp: a near-circular orbit fixes u,
    not argp and M apart).

    Why such a prior: over a month the along-track drift of a semi-major-axis error,
    ``1.5 n (da / a) t``, leaves the statistic's peak (~0.02 cycle of the Crab, ~200 km
    of delay) for ``da`` > ~100 m, while the data fix i, raan and e only to ~10 km:
    an isotropic Cartesian prior cannot be both loose enough to test those and tight
    enough in ``a`` (``da = 2 dr`` radially) to start inside the peak. The covariance is
    mapped to the non-singular elements of :class:`ElementPrior` (linearly, at the
    truth), where the prior is drawn and applied."""
    try:
        a, e = float(sig["a_m"]), float(sig["e"])
        i, raan = math.radians(float(sig["i_deg"])), math.radians(float(sig["raan_deg"]))
        argp, u = math.radians(float(sig["argp_deg"])), math.radians(float(sig["u_deg"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise XnavError(f"prior_elements_sigma: need a_m, e, i_deg, raan_deg, argp_deg, "
                        f"u_deg as numbers ({exc})") from None
    if not all(x > 0 and math.isfinite(x) for x in (a, e, i, raan, argp, u)):
        raise XnavError("prior_elements_sigma: every sigma must be a positive number")
    c = np.diag([a * a, e * e, i * i, raan * raan, 0.0, 0.0])
    c[4, 4] = argp * argp
    c[5, 5] = u * u + argp * argp   # M = u - argp
    c[4, 5] = c[5, 4] = -argp * argp
    return c


def nonsingular_elements(el) -> np.ndarray:
    """(a, e cos argp, e sin argp, i, raan, u = argp + M) of Keplerian elements (a, e, i,
    raan, argp, M): regular at e = 0 (the inclination, 42.8 deg here, keeps raan defined)."""
    a, e, i, raan, argp, m = np.asarray(el, float).reshape(6)
    return np.array([a, e * math.cos(argp), e * math.sin(argp), i, raan, argp + m])


def elements_from_nonsingular(ns) -> np.ndarray:
    a, ex, ey, i, raan, u = np.asarray(ns, float).reshape(6)
    argp = math.atan2(ey, ex)
    return np.array([a, math.hypot(ex, ey), i, raan, argp, u - argp])


def _nonsingular_jacobian(el) -> np.ndarray:
    """d (a, ex, ey, i, raan, u) / d (a, e, i, raan, argp, M)."""
    _, e, _, _, argp, _ = np.asarray(el, float).reshape(6)
    J = np.zeros((6, 6))
    J[0, 0] = J[3, 2] = J[4, 3] = 1.0
    J[1, 1], J[1, 4] = math.cos(argp), -e * math.sin(argp)
    J[2, 1], J[2, 4] = math.sin(argp), e * math.cos(argp)
    J[5, 4] = J[5, 5] = 1.0
    return J


class ElementPrior:
    """A Gaussian prior in the non-singular elements (a, e cos argp, e sin argp, i, raan,
    u = argp + M) at t0, with the interface of :class:`xnav.joint.estimate.Prior`
    (``terms_state``, ``information_state``, ``state``, ``covariance``).

    Why not that Prior (a Gaussian in the GCRS state, J C J^T): a prior tens of km wide
    but 50 m in a is a curved, thin shell in the state. A position 50 km off across the
    orbit changes a at second order by (50 km)^2 / a ~ 0.4 km, 8 sigma of a 50 m prior;
    linearised, the state Gaussian puts the truth of a draw that is 1.6 sigma off in the
    elements 11 sigma away (POLAR month seed 2: chi2 122.8 for 6 dof; docs/paper-
    reproduction.md section 3), and the fit stops between that prior and the photons.
    Here the residual is formed in the elements of the state (exact, no linearisation);
    the curvature is the Gauss-Newton (Fisher) one, J^T C^-1 J at the point evaluated.
    Written here because no orbit library offers a prior in elements for a custom fit."""

    def __init__(self, mean_ns, cov_ns):
        from xnav.orbit.elements import (
            Elements,
            elements_to_state,
            jacobian_elements_to_state,
        )

        self.mean = np.asarray(mean_ns, float).reshape(6)
        self.cov = np.asarray(cov_ns, float).reshape(6, 6)
        if np.any(~np.isfinite(self.cov)) or np.any(np.diag(self.cov) <= 0):
            raise XnavError("element prior covariance: variances must be positive and finite")
        self._s = np.sqrt(np.diag(self.cov))
        self._inv_n = np.linalg.inv(self.cov / np.outer(self._s, self._s))
        el = elements_from_nonsingular(self.mean)
        r, v = elements_to_state(Elements.from_array(el))
        self.state = np.concatenate([r, v])
        # d state / d ns at the mean: the state covariance, linearised (for the record and
        # the first span of joint_fit_staged)
        D = jacobian_elements_to_state(Elements.from_array(el)) @ np.linalg.inv(
            _nonsingular_jacobian(el))
        self.covariance = D @ self.cov @ D.T

    @classmethod
    def drawn(cls, truth_el, cov_el, rng) -> ElementPrior:
        """The prior of one seed: its mean drawn from N(ns(truth), C) with C the element
        covariance ``cov_el`` mapped linearly at the truth (one draw of 6 normals)."""
        M = _nonsingular_jacobian(truth_el)
        C = M @ np.asarray(cov_el, float) @ M.T
        mean = nonsingular_elements(truth_el) + np.linalg.cholesky(C) @ rng.normal(0.0, 1.0, 6)
        return cls(mean, C)

    def residual(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(ns(x) - mean (angles wrapped), d ns / d state at x)."""
        from xnav.orbit.elements import jacobian_state_to_elements, state_to_elements

        x = np.asarray(x, float).reshape(6)
        el = state_to_elements(x[:3], x[3:]).as_array()
        d = nonsingular_elements(el) - self.mean
        d[4:] = (d[4:] + math.pi) % (2.0 * math.pi) - math.pi
        return d, _nonsingular_jacobian(el) @ jacobian_state_to_elements(el)

    def terms_state(self, x, J):
        """(log prior, gradient, Gauss-Newton Hessian) at the state ``x`` in coordinates
        whose Jacobian d x / d theta is ``J``."""
        d, Jn = self.residual(x)
        ds = d / self._s
        Js = (Jn @ np.asarray(J, float)) / self._s[:, None]
        Ad = self._inv_n @ ds
        return -0.5 * float(ds @ Ad), -Js.T @ Ad, -Js.T @ self._inv_n @ Js

    def information_state(self, J, x=None) -> np.ndarray:
        """The prior's information in coordinates with Jacobian d state / d theta = J, at
        the state ``x`` (default: the prior's mean)."""
        _, Jn = self.residual(self.state if x is None else x)
        Js = (Jn @ np.asarray(J, float)) / self._s[:, None]
        return Js.T @ self._inv_n @ Js

    def chi2(self, x) -> float:
        """(ns(x) - mean)^T C^-1 (ns(x) - mean): chi2(6) for the truth of a drawn prior."""
        ds = self.residual(x)[0] / self._s
        return float(ds @ self._inv_n @ ds)

    def describe(self) -> dict:
        return {"form": "gaussian in (a, e cos argp, e sin argp, i, raan, argp + M)",
                "mean": self.mean.tolist(), "sigma": self._s.tolist()}


def fit_force_model(obs: Observation, settings: dict) -> dict:
    fm = dict(obs.scenario.force_model)
    if settings.get("gravity_degree") is not None:
        fm.update(gravity_degree=int(settings["gravity_degree"]), gravity_order=None)
    return fm


def reference_orbit(obs: Observation, prior_state: np.ndarray, settings: dict):
    """The prior's orbit over the span (the fit's force model), sampled as the truth is."""
    from xnav.orbit.elements import state_to_elements
    from xnav.simulate.scenario import true_orbit

    el = state_to_elements(prior_state[:3], prior_state[3:]).to_km_deg()
    scn = copy.copy(obs.scenario)
    scn.elements_km_deg = tuple(float(x) for x in el)
    scn.force_model = fit_force_model(obs, settings)
    scn.orbit_file = None
    traj = true_orbit(scn, obs.mjdref, obs.t0, obs.t1, obs.te)
    traj.source = "prior orbit"
    return traj


# ------------------------------------------------------------------ one part
#: Photons per tile of the Chebyshev evaluation.
_PHASE_TILE = 256


@nb.njit(cache=True)
def _clenshaw_phase(t, start, mid, half, coef, out):
    """Chebyshev series of the chunk each (sorted) ``t`` falls in: ``out[i]``.

    The photons of a chunk are taken a tile at a time and the recurrence runs term by
    term across the tile: the same operations in the same order for every photon (so
    the same bits as one photon at a time), but the photons are independent SIMD lanes
    instead of one chain of dependent multiply-adds (6x faster, docs/benchmarks.md)."""
    nch = start.size
    m = coef.shape[1]
    x = np.empty(_PHASE_TILE)
    b1 = np.empty(_PHASE_TILE)
    b2 = np.empty(_PHASE_TILE)
    j = 0
    i0 = 0
    while i0 < t.size:
        while j + 1 < nch and start[j + 1] <= t[i0]:
            j += 1
        i1 = i0 + 1
        if j + 1 < nch:
            nxt = start[j + 1]
            while i1 < t.size and i1 - i0 < _PHASE_TILE and t[i1] < nxt:
                i1 += 1
        else:
            i1 = min(t.size, i0 + _PHASE_TILE)
        n = i1 - i0
        c_mid = mid[j]
        c_half = half[j]
        for i in range(n):
            x[i] = (t[i0 + i] - c_mid) / c_half
            b1[i] = 0.0
            b2[i] = 0.0
        for k in range(m - 1, 0, -1):
            ck = coef[j, k]
            for i in range(n):
                b0 = 2.0 * x[i] * b1[i] - b2[i] + ck
                b2[i] = b1[i]
                b1[i] = b0
        c0 = coef[j, 0]
        for i in range(n):
            out[i0 + i] = x[i] * b1[i] - b2[i] + c0
        i0 = i1


class ChunkPhase:
    """Reference phase (cycles) of sorted on-board TT times from per-chunk series."""

    def __init__(self, chunks, coef):
        self.start = np.ascontiguousarray(chunks[:, 0])
        self.mid = np.ascontiguousarray(0.5 * (chunks[:, 0] + chunks[:, 1]))
        self.half = np.ascontiguousarray(0.5 * (chunks[:, 1] - chunks[:, 0]))
        self.coef = np.ascontiguousarray(coef)

    def __call__(self, t):
        t = np.ascontiguousarray(np.asarray(t, float))
        out = np.empty(t.size)
        if t.size:
            j0 = max(int(np.searchsorted(self.start, t[0], side="right")) - 1, 0)
            _clenshaw_phase(t, self.start[j0:], self.mid[j0:], self.half[j0:],
                            self.coef[j0:], out)
        return out


def _u_of(t, *, model, mjdref, eph):
    from xnav.time import tt_to_tdb

    tdb = tt_to_tdb(mjdref, np.asarray(t, float))
    n = model.direction(mjdref, tdb).reshape(-1, 3)
    _, ve = eph.posvel("earth", mjdref, tdb)
    return n / 299792458.0 + ve / 299792458.0 ** 2


def _freq_of(t, *, model, mjdref):
    from xnav.time import tt_to_tdb

    return np.asarray(model.frequency(mjdref, tt_to_tdb(mjdref, np.asarray(t, float))),
                      float).reshape(-1)


def _chunk_generators(seed: int, inst_index: int, first: int, n: int):
    return [np.random.default_rng(np.random.SeedSequence([int(seed), int(inst_index), j]))
            for j in range(first, first + n)]


def part_photons(obs: Observation, seed: int, inst_index: int, lo: float, hi: float):
    """Yield (times, n_pulsed) of each simulation chunk of instrument ``inst_index``
    starting in [lo, hi), in time order (true TT = on-board TT: no clock error)."""
    from xnav.simulate import photons
    from xnav.simulate.response import simulate_pulsed

    inst = obs.instruments[inst_index]
    allc = obs.chunks[inst.name]
    sel = np.nonzero((allc[:, 0] >= lo) & (allc[:, 0] < hi))[0]
    if not sel.size:
        return
    first = int(sel[0])
    chunks = allc[sel]
    model = _model(obs.par_text)
    chain = photons.PhaseChain.from_orbit(obs.truth, model, _ephemeris(), obs.mjdref)
    rchunks, coef, _, f_bary = chain.fit_refined(chunks)
    owner = np.searchsorted(chunks[:, 0], rchunks[:, 0], side="right") - 1
    gens = _chunk_generators(seed, inst_index, first, len(chunks))
    templates = obs.templates[inst.name]
    noise = photons.NoiseModel()
    for k in range(len(rchunks)):
        g = gens[owner[k]]
        a, b = float(rchunks[k, 0]), float(rchunks[k, 1])
        if obs.track is None:
            res = photons.simulate_chunk(g, a, b, coef[k], float(f_bary[k]), inst,
                                         templates[0], noise)
            yield res["TIME"], res["n_pulsed"]
            continue
        n_bg = g.poisson(inst.background_rate_cps * (b - a))
        t_bg = a + (b - a) * g.random(n_bg)
        t_pu = simulate_pulsed(g, a, b, coef[k], float(f_bary[k]), inst.pulsed_rate_cps,
                               obs.track, templates)
        t = np.concatenate([t_bg, t_pu])
        t.sort()
        yield t, int(t_pu.size)


def compress_part(obs: Observation, seed: int, lo: float, hi: float, ref_traj,
                  settings: dict) -> dict:
    """Simulate, phase (reference orbit) and compress every instrument's chunks that start
    in [lo, hi): ``{"sets": {name: CompressedSet}, "n_events": {...}, ...}``."""
    from xnav.joint import estimate as est
    from xnav.joint.compression import compress_blocks
    from xnav.simulate import photons

    clock = _time.perf_counter()
    model = _model(obs.par_text)
    eph = _ephemeris()
    stat = est.JointStatistic(settings["statistic"], int(settings["n_harmonics"]),
                              int(settings["n_bins"]))
    chunk_s = float(settings["chunk_s"])
    out = {"sets": {}, "n_events": {}, "n_pulsed": {}}
    for i, inst in enumerate(obs.instruments):
        allc = obs.chunks[inst.name]
        sel = (allc[:, 0] >= lo) & (allc[:, 0] < hi)
        if not np.any(sel):
            continue
        rchain = photons.PhaseChain.from_orbit(ref_traj, model, eph, obs.mjdref)
        rchunks, rcoef, _, _ = rchain.fit_refined(allc[sel])
        phase_of = ChunkPhase(rchunks, rcoef)
        counts = {"n": 0, "pulsed": 0}

        def blocks(i=i, counts=counts):
            buf, size = [], 0
            for t, n_pu in part_photons(obs, seed, i, lo, hi):
                counts["n"] += t.size
                counts["pulsed"] += n_pu
                buf.append(t)
                size += t.size
                if size >= BLOCK_PHOTONS:
                    yield np.concatenate(buf)
                    buf, size = [], 0
            if buf:
                yield np.concatenate(buf)

        ps = est.PhotonSet(None, None, ref_traj,
                           functools.partial(_u_of, model=model, mjdref=obs.mjdref, eph=eph),
                           functools.partial(_freq_of, model=model, mjdref=obs.mjdref),
                           obs.mjdref, inst.name, direction=np.asarray(obs.direction))
        try:
            cs = compress_blocks(ps, stat, blocks(), chunk_s, phase_of=phase_of, t_origin=obs.t0)
        except XnavError:
            if counts["n"] == 0:      # a part of occultations only: nothing to keep
                continue
            raise
        out["sets"][inst.name] = cs
        out["n_events"][inst.name] = counts["n"]
        out["n_pulsed"][inst.name] = counts["pulsed"]
    out["wall_s"] = _time.perf_counter() - clock
    return out


# ------------------------------------------------------------------ merging
_PER_CHUNK = ("t_centre", "h", "nodes", "fu", "tau_ref", "moments", "moments0_ext", "counts",
              "f_nodes", "chunk_hist")


def merge_sets(parts: list):
    """The parts' compressed sets of one instrument, in time order, as one set."""
    from xnav.joint.compression import CompressedSet

    parts = sorted((p for p in parts if p is not None), key=lambda p: float(p.t_centre[0]))
    if not parts:
        raise XnavError("merge_sets: no compressed parts")
    out = CompressedSet(**parts[0].__dict__)
    for k in _PER_CHUNK:
        vals = [getattr(p, k) for p in parts]
        if all(v is not None for v in vals):
            setattr(out, k, np.concatenate(vals))
    tc = out.t_centre
    if tc.size > 1 and np.any(np.diff(tc) <= 0):
        raise XnavError("merge_sets: the parts overlap in time (a chunk in two parts)")
    out.total = float(sum(p.total for p in parts))
    if all(p.profile is not None for p in parts):
        out.profile = np.sum([p.profile for p in parts], axis=0)
    out.order = out.off = out.frac = out.dt = None
    return out


def merge_parts(obs: Observation, results: list) -> tuple[list, dict, dict]:
    """Compressed sets per instrument (merged over parts), events and pulsed counts."""
    sets, n_ev, n_pu = [], {}, {}
    for inst in obs.instruments:
        mine = [r["sets"][inst.name] for r in results if inst.name in r["sets"]]
        n_ev[inst.name] = int(sum(r["n_events"].get(inst.name, 0) for r in results))
        n_pu[inst.name] = int(sum(r["n_pulsed"].get(inst.name, 0) for r in results))
        if mine:
            sets.append(merge_sets(mine))
    return sets, n_ev, n_pu


# ------------------------------------------------------------------ on Dask
def _client(scheduler, workers):
    from dask.distributed import Client

    from xnav.joint.campaign import local_cluster

    if scheduler:
        return Client(scheduler), None
    cluster = local_cluster(workers)
    return Client(cluster), cluster


def compress_observation(obs: Observation, seed: int, ref_traj, settings: dict, *,
                         n_parts: int = 2, client=None, log=None) -> dict:
    """Every part of the observation compressed (on ``client``'s workers, or here when
    None) and merged: ``{"sets": [...], "n_events", "n_pulsed", "parts", "part_wall_s"}``.
    ``log(message)``: told as each part finishes (photons, wall time, the time left at the
    rate so far), so that a month's seed is not silent for a quarter of an hour."""
    bounds = obs.part_bounds(n_parts, float(settings["chunk_s"]))
    spans = list(itertools.pairwise(bounds))
    clock = _time.perf_counter()
    results: list = [None] * len(spans)
    if log is not None and len(spans) < int(n_parts):
        log(f"seed {seed}: {len(spans)} part(s), not the {int(n_parts)} asked for: the good "
            f"time has {len(spans) - 1} gap(s) longer than a {float(settings['chunk_s']):g} s "
            "chunk to cut at")

    def done(k, res):
        results[k] = res
        if log is None:
            return
        n = sum(r is not None for r in results)
        el = _time.perf_counter() - clock
        ph = sum(res["n_events"].values())
        log(f"seed {seed}: part {k + 1} of {len(spans)} compressed ({ph:.4g} photons, "
            f"{res['wall_s']:.0f} s); {n} of {len(spans)} done in {el:.0f} s"
            + (f", ~{el * (len(spans) - n) / n:.0f} s to go" if n < len(spans) else ""))

    if client is None:
        for k, (lo, hi) in enumerate(spans):
            done(k, compress_part(obs, seed, lo, hi, ref_traj, settings))
    else:
        from dask.distributed import as_completed

        o, r = client.scatter([obs, ref_traj], broadcast=True)
        futs = [client.submit(compress_part, o, seed, float(lo), float(hi), r, settings,
                              pure=False) for lo, hi in spans]
        index = {f.key: k for k, f in enumerate(futs)}
        for fut in as_completed(futs):
            done(index[fut.key], fut.result())
    sets, n_ev, n_pu = merge_parts(obs, results)
    return {"sets": sets, "n_events": n_ev, "n_pulsed": n_pu, "parts": len(spans),
            "part_wall_s": [float(r["wall_s"]) for r in results],
            "bounds": [float(x) for x in bounds]}


def navigate_observation(obs: Observation, seed: int, outdir, settings: dict, *,
                         n_parts: int = 2, client=None, log=None) -> dict:
    """One seed of a streamed observation: prior, reference orbit, the split compression,
    the joint fit; writes ``seed_NNNNN.json`` (:func:`xnav.joint.campaign.fit_and_record`)."""
    from xnav.joint import estimate as est
    from xnav.joint.campaign import fit_and_record
    from xnav.orbit.propagator import ForceModel

    clock = _time.perf_counter()
    truth_el, truth_state, prior_state, c_prior, prior = draw_prior(obs, seed, settings,
                                                                    with_prior=True)
    ref = reference_orbit(obs, prior_state, settings)
    tic = _time.perf_counter()
    comp = compress_observation(obs, seed, ref, settings, n_parts=n_parts, client=client,
                                log=log)
    compress_s = _time.perf_counter() - tic
    if log is not None:
        log(f"seed {seed}: {sum(comp['n_events'].values()):.4g} photons compressed in "
            f"{compress_s:.0f} s; the joint fit on all of them")
    if not comp["sets"]:
        raise XnavError(f"{obs.source}: seed {seed}: no events in any instrument")
    stat = est.JointStatistic(settings["statistic"], int(settings["n_harmonics"]),
                              int(settings["n_bins"]))
    force = ForceModel(**fit_force_model(obs, settings))
    model = _model(obs.par_text)
    extra = {"streamed": {"parts": comp["parts"], "part_wall_s": comp["part_wall_s"],
                          "compress_wall_s": compress_s, "n_pulsed": comp["n_pulsed"],
                          "n_chunks": {s.name: int(s.t_centre.size) for s in comp["sets"]},
                          "response": None if obs.response is None else obs.response.describe()}}
    return fit_and_record(comp["sets"], stat, obs.mjdref, obs.te, force, prior_state, c_prior,
                          truth_el, truth_state, obs.direction, model.name, comp["n_events"],
                          settings, seed, obs.source, outdir, clock, extra=extra, prior=prior)


def run_streamed_campaign(tables: dict, source: str, seeds, outdir, settings: dict, *,
                          scheduler: str | None = None, workers: int = 2, n_parts: int = 2,
                          log=None) -> list:
    """Seeds one after another, each observation's compression split over the cluster's
    workers in ``n_parts`` time ranges; finished seeds (their JSON) are skipped."""
    import json

    from xnav.io.atomic import atomic_output
    from xnav.io.jsonable import plain
    from xnav.joint.campaign import RESULT_PATTERN, finished_seeds

    say = log or (lambda m: None)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    done = finished_seeds(outdir)
    todo = [int(s) for s in seeds if int(s) not in done]
    say(f"{len(done & set(map(int, seeds)))} seed(s) already done, {len(todo)} to run")
    if not todo:
        return []
    obs = build_observation(tables, source, log=say)
    say(f"{sum(len(c) for c in obs.chunks.values())} simulation chunks, "
        f"~{obs.n_photons_expected():.3g} photons per seed")
    client, cluster = _client(scheduler, workers)
    results = []
    try:
        for s in todo:
            try:
                r = navigate_observation(obs, s, outdir, settings, n_parts=n_parts, client=client,
                                         log=log)
            except Exception as exc:  # noqa: BLE001 -- recorded, as campaigns do
                r = {"seed": s, "scenario": source, "settings": settings, "success": False,
                     "status": -1, "message": f"failed: {type(exc).__name__}: {exc}"}
                with atomic_output(outdir / RESULT_PATTERN.format(s)) as tmp:
                    Path(tmp).write_text(json.dumps(plain(r), indent=1))
            say(f"seed {s}: {r.get('message', '')} ({r.get('wall_s', float('nan')):.0f} s)")
            results.append(r)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results


# ------------------------------------------------------------------ the bound
def observation_bound(obs: Observation, *, profile: str = "response",
                      prior_state_covariance=None, span=None, partials=None):
    """The Cramer-Rao bound (:mod:`xnav.joint.crlb`) of the observation with its
    incident-angle response: on each 60 s node of the partials the phase information is
    ``q(t) = Q(p_theta(t), S0 R(theta(t)), B)`` (:func:`xnav.fisher.phase_information`,
    tabulated every 0.5 deg of theta), folded into the node's exposure weight.

    ``profile``: ``"response"`` (rate and profile vary with theta), ``"on_axis_profile"``
    (the rate varies, the profile is the on-axis one: isolates the mixing of profiles)
    or ``"constant"`` (the on-axis rate and profile at every angle: no angle response).
    ``span``: (start, stop) TT s, a sub-span of the observation (default: all of it).
    """
    from xnav.fisher import phase_information
    from xnav.joint import crlb
    from xnav.simulate.response import zenith_angle

    if obs.response is None:
        raise XnavError(f"{obs.source}: no [response] table: use xnav crlb")
    if profile not in ("response", "on_axis_profile", "constant"):
        raise XnavError(f"observation_bound: profile {profile!r} unknown")
    scn = obs.scenario
    if partials is None:
        partials = crlb.scenario_partials(scn)
    lo, hi = (obs.t0, obs.t1) if span is None else (float(span[0]), float(span[1]))
    base = crlb.pulsar_track(scn, partials, _ephemeris(), span=(obs.t0, obs.t1))
    resp = obs.response
    grid = np.radians(np.arange(0.0, resp.theta_max_deg + 0.25, 0.5))
    rel = resp.relative_rate(grid)
    p0 = resp.profile(0.0)
    r, _ = partials.trajectory.interpolate(partials.t)
    th = zenith_angle(r, obs.direction)
    insts = []
    for inst in obs.instruments:
        q_tab = np.zeros(grid.size)
        for k, g in enumerate(grid):
            if profile == "constant":
                q_tab[k] = phase_information(p0, inst.pulsed_rate_cps, inst.background_rate_cps)
            elif rel[k] > 0:
                p = resp.profile(g) if profile == "response" else p0
                q_tab[k] = phase_information(p, inst.pulsed_rate_cps * rel[k],
                                             inst.background_rate_cps)
        q_t = np.interp(th, grid, q_tab, right=0.0)
        gti = geometry_clip(obs.gti[inst.name], lo, hi)
        w = crlb.exposure_weights(partials.t, gti, crlb.GRID_STEP_S) * q_t
        insts.append(crlb.InstrumentTrack(inst.name, inst.pulsed_rate_cps,
                                          inst.background_rate_cps, 1.0, gti, w))
    track = crlb.PulsarTrack(base.name, base.direction, base.frequency, base.g, insts,
                             f"{profile}: {resp.describe()['model']}")
    return crlb.scenario_bound([track], partials, prior_state_covariance=prior_state_covariance)


def geometry_clip(gti: np.ndarray, lo: float, hi: float) -> np.ndarray:
    g = np.clip(np.asarray(gti, float).reshape(-1, 2), lo, hi)
    return g[g[:, 1] > g[:, 0]]
