"""From a configuration to a navigation: read and check every input, propagate the
candidates, phase the photons once, build the engines, run the scans.

All checks (files, pulsar identity, grid around the prior, prior epoch covered, events
inside the orbit) run in :func:`prepare` before anything expensive. The orbit-dependent
part of the barycentric correction that the engine needs (``u``, the gradient of the
correction with respect to the spacecraft position, ~``n / c + v_E / c^2``, and the spin
frequency at the photons' TDB) comes from :func:`xnav.timing.barycentric.exact_correction`
evaluated with the reference (prior) orbit; the photons' reference phases from
:func:`xnav.timing.barycentric.spacecraft_to_tdb` and :meth:`TimingModel.phase`, streamed
in blocks of ``BLOCK`` photons so that memory stays bounded by the event list itself.

The recipe's engines (:meth:`Prepared.instruments`) phase the photons block by block
(``ENGINE_BLOCK``) straight into the engine's 8-byte words and read the times again for
the chunking: with ``prepare(cfg, streaming=True)`` (``xnav navigate``) no per-photon array
but the words is ever held (the bootstrap pass draws its replicates chunk by chunk,
:meth:`SignificanceEngine.evaluate_replicates`), and with several instruments that do not fit
together only one engine at a time (:func:`xnav.sepo.scan.navigate`, docs/benchmarks.md).
The engine's geometry (u, f at three nodes a chunk) comes from a 20 s table of it
(:meth:`Prepared.geometry` with ``tabulate=True``).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from xnav.errors import XnavError
from xnav.sepo.candidates import BatchStats, interpolated_states
from xnav.sepo.config import NavigationConfig, check_files
from xnav.sepo.engine import DelayGeometry, SignificanceEngine
from xnav.sepo.scan import InstrumentInput, navigate
from xnav.trajectory import Trajectory

BLOCK = 4_000_000
#: photons phased and compressed at a time by the recipe's engine (its temporaries:
#: ~100 MB, against 8 bytes a photon kept)
ENGINE_BLOCK = 1 << 20
MAX_POINTING_OFFSET_DEG = 0.5
PROPAGATION_MARGIN_S = 120.0
GRADIENT_STEP_M = 1.0e5
#: spacing (s) of the table of the engine's geometry (u, f) along the span
GEOMETRY_STEP_S = 20.0


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class Prepared:
    cfg: NavigationConfig
    mjdref: int
    t0: float
    t_start: float
    t_stop: float
    model: object
    ephemeris: object
    force: object
    prior: np.ndarray
    names: list
    times: list | None  # TT s since mjdref, one array per instrument (None: streamed)
    hashes: dict = field(default_factory=dict)
    reference: Trajectory | None = None
    n_outside_gti: dict = field(default_factory=dict)  # file -> events left out (outside the GTIs)
    phases: list = field(default_factory=list)
    #: with ``prepare(..., streaming=True)``: one :class:`xnav.io.event_stream.EventStream`
    #: per instrument; the times are read from the files block by block
    streams: list = field(default_factory=list)
    #: (instrument, n_bins) -> counts folded with ``reference`` (kept by the streaming
    #: compression, so that the report's prior profile costs no pass over the photons)
    reference_profiles: dict = field(default_factory=dict)
    #: ``[propagation] batch = "interpolated"``: how its scans went (xnav.sepo.candidates)
    batch_stats: BatchStats = field(default_factory=BatchStats)

    def n_events(self, k: int) -> int:
        """Events (inside the GTIs) of instrument ``k``."""
        return int(self.streams[k].n_in_gti if self.times is None else self.times[k].size)

    def time_blocks(self, k: int, block: int = BLOCK):
        """The times of instrument ``k`` (TT s since ``mjdref``, sorted), block by block:
        slices of the array in memory, or read from the file when streamed."""
        if self.times is None:
            yield from self.streams[k].blocks(self.mjdref, block)
            return
        t = self.times[k]
        for s in range(0, t.size, block):
            yield t[s:s + block]

    def load_times(self) -> list:
        """The times of every instrument in memory (the recipe's engine and the bootstrap
        keep every photon); read from the files once when streamed."""
        if self.times is None:
            self.times = [s.times(self.mjdref) for s in self.streams]
        return self.times

    # ------------------------------------------------------------------ orbits
    def family(self, elements, centre=None) -> list[Trajectory]:
        """Candidate orbits (elements at t0, (K, 6)) propagated over the data span.

        ``[propagation] batch`` (:mod:`xnav.sepo.config`) says how a batch of K > 1 is
        propagated: ``"exact"`` (every candidate with the full force model) or
        ``"variational"`` (:mod:`xnav.orbit.batch`), linearised about the orbit of
        ``centre`` (six elements; the scan's centre, where its optimum is expected, so
        that the candidates the Gaussian fit's peak rests on are the most accurate; the
        error grows as the square of the offset from it) or, without one, about the mean
        of the batch's initial states. A single orbit is always propagated exactly."""
        from xnav.orbit.elements import elements_to_state_many
        from xnav.orbit.propagator import propagate_batch

        els = np.atleast_2d(np.asarray(elements, dtype=np.float64))
        r, v = elements_to_state_many(els)
        states = np.concatenate([r, v], axis=1)
        method = getattr(self.cfg, "batch", "exact") if states.shape[0] > 1 else "exact"
        extra = {}
        if method == "variational":
            if centre is None:
                ref = states.mean(axis=0)
            else:
                rc, vc = elements_to_state_many(np.atleast_2d(np.asarray(centre, np.float64)))
                ref = np.concatenate([rc[0], vc[0]])
            extra = {"method": method, "reference": ref}
        elif method == "interpolated":
            # the density ratio along the first candidate's path, as the exact batch takes it
            extra = {"reference": states[0]}
        lo = self.t_start - PROPAGATION_MARGIN_S
        hi = self.t_stop + PROPAGATION_MARGIN_S

        def propagate(e):
            rr, vv = elements_to_state_many(np.atleast_2d(e))
            st = np.concatenate([rr, vv], axis=1)
            parts = []
            if lo < self.t0:
                parts.append(propagate_batch(st, self.mjdref, self.t0, lo, step=self.cfg.step_s,
                                             force=self.force, **extra))
            if hi > self.t0:
                parts.append(propagate_batch(st, self.mjdref, self.t0, hi, step=self.cfg.step_s,
                                             force=self.force, **extra))
            return (np.concatenate([p.t for p in parts]),
                    np.concatenate([p.y for p in parts], axis=1))

        if method == "interpolated":
            t, y = interpolated_states(els, propagate, self.batch_stats)
        else:
            t, y = propagate(els)
        return [Trajectory(self.mjdref, t, y[k, :, :3], y[k, :, 3:], source=f"candidate {k}")
                for k in range(els.shape[0])]

    # ------------------------------------------------------------------ timing
    def correct(self, trajectory, t):
        """Photon-level barycentric TDB with ``trajectory`` (the naive path's correction)."""
        from xnav.timing.barycentric import spacecraft_to_tdb

        return spacecraft_to_tdb(t, self.mjdref, trajectory, self.model, self.ephemeris)

    def phase_of(self, t_tdb):
        return self.model.phase(self.mjdref, t_tdb)[1]

    def geometry(self, tabulate: bool = False) -> DelayGeometry:
        """``u(t)``: the gradient of the whole barycentric correction with respect to the
        spacecraft position, by central differences of :func:`exact_correction` with the
        reference orbit shifted by +-GRADIENT_STEP_M along each axis. To first order it
        is ``n / c + v_E / c^2``; the differences also capture the orbit-dependent
        parts of the solar Shapiro delay and of the Earth's state at the observer's TDB
        (together ~15 ps over the grid, measured, 4e-10 cycle at 30 Hz). The correction
        is linear in the offset to ~1e-17 s over 100 km; rounding gives ~1e-13 s."""
        from xnav.timing.barycentric import correction_gradient

        u, frequency = correction_gradient(self.mjdref, self.reference, self.model,
                                           self.ephemeris, GRADIENT_STEP_M)
        if tabulate:
            u, frequency = self._tabulated(u, frequency)
        return DelayGeometry(self.mjdref, u, frequency)

    def _tabulated(self, u, frequency):
        """``u`` and ``frequency`` evaluated every ``GEOMETRY_STEP_S`` over the span (with
        the propagation margin) and interpolated by a not-a-knot cubic spline: the
        recipe's engines ask for them at three nodes a chunk (1e5 nodes for the 5-day
        LE file, 28 s of ephemeris and correction evaluations; the table, 1/20 of it).
        Both are smooth on the orbit's time scale (u ~ n / c + v_E / c^2 plus the
        orbit-dependent Shapiro and TDB parts, ~1e-5 of it; f the spin-down at the
        Roemer-shifted TDB). Measured on 1 day of LE (2e4 random times): the table
        differs from the direct evaluation by <= 8.2e-19 s/m, which is the rounding
        noise of the central differences themselves (against a 10x longer difference
        step, 1e6 m, the direct evaluation is off by 4.5e-19 s/m and the table by
        4.4e-19: no worse), and |df| / f <= 2.3e-16."""
        from xnav.spline import CubicSpline

        # the reference orbit's own nodes bound the table: its propagation from t0 with the
        # step shortened to divide the span ends within rounding of t_start - margin, and
        # a table node a few ulp outside it was refused ("covers only", 5-day seeds)
        lo = max(self.t_start - PROPAGATION_MARGIN_S, float(np.min(self.reference.t)))
        hi = min(self.t_stop + PROPAGATION_MARGIN_S, float(np.max(self.reference.t)))
        n = max(8, int(math.ceil((hi - lo) / GEOMETRY_STEP_S)) + 1)
        grid = np.linspace(lo, hi, n)
        su = CubicSpline(grid, np.asarray(u(grid), dtype=np.float64))
        sf = CubicSpline(grid, np.asarray(frequency(grid), dtype=np.float64))
        return (lambda t: su(np.asarray(t, dtype=np.float64)),
                lambda t: sf(np.asarray(t, dtype=np.float64)))

    def reference_phases(self, t) -> np.ndarray:
        out = np.empty(t.size)
        for s in range(0, t.size, BLOCK):
            out[s:s + BLOCK] = self.phase_of(self.correct(self.reference, t[s:s + BLOCK]))
        return out

    def phase_pass(self, k: int):
        """Instrument ``k``'s photons phased with the reference orbit, block by block
        (:meth:`time_blocks`): the engine words (:func:`xnav.sepo.engine.quantise_phase`,
        time order, 8 bytes a photon), the :class:`~xnav.sepo.engine.ReferenceSummary`
        (its profile is kept in ``reference_profiles`` for the report) and the first and
        last times. No other per-photon array is held, but for times already in memory
        (``prepare(..., streaming=False)``), whose float phases are kept in ``phases``
        as before (the demo's joint fit reuses them)."""
        from xnav.sepo.engine import ReferenceSummary, quantise_phase

        n = self.n_events(k)
        n_bins = int(getattr(self.cfg.statistic, "n_bins", 50) or 50)
        summ = ReferenceSummary(self.cfg.statistic, n, n_bins)
        words = np.empty(n, dtype=np.uint64)
        keep = self.times is not None
        full = np.empty(n) if keep else None
        i, first, last = 0, math.inf, -math.inf
        for tb in self.time_blocks(k, ENGINE_BLOCK):
            ph = self.phase_of(self.correct(self.reference, tb))
            frac = ph - np.floor(ph)
            words[i:i + tb.size] = quantise_phase(frac)
            summ.add(frac)
            if keep:
                full[i:i + tb.size] = ph
            first, last = min(first, float(tb[0])), max(last, float(tb[-1]))
            i += tb.size
        if i != n:
            raise XnavError(f"{self.cfg.events[k]}: read {i} events inside the GTIs, "
                            f"expected {n}; the file changed during the run")
        if keep:
            while len(self.phases) <= k:
                self.phases.append(None)
            self.phases[k] = full
        self.reference_profiles[(self.names[k], n_bins)] = summ.hist.astype(np.int64)
        return words, summ, first, last

    def instruments(self) -> list[InstrumentInput]:
        """One :class:`~xnav.sepo.scan.InstrumentInput` per event file; its ``build``
        phases the photons block by block (:meth:`phase_pass`) and compresses them
        (:meth:`SignificanceEngine.from_blocks`, a second pass over the times only).
        A rebuild (shorter chunks) phases them again: the first engine's words are
        sorted by chunk and no per-photon copy is kept."""
        geo = self.geometry(tabulate=True)
        out = []
        for k, name in enumerate(self.names):
            state: dict = {}

            def build(edges, k=k, state=state):
                if "words" not in state:
                    state["words"], state["summary"], state["first"], state["last"] = \
                        self.phase_pass(k)
                words = state.pop("words")  # the engine sorts it in place: consumed
                return SignificanceEngine.from_blocks(
                    words, lambda: self.time_blocks(k, ENGINE_BLOCK), state["summary"], geo, self.reference,
                    self.cfg.statistic, t_first=state["first"], t_last=state["last"],
                    edge_candidates=edges, tol=self.cfg.tolerance, mjdref=self.mjdref)
            out.append(InstrumentInput(name, build, self.n_events(k)))
        return out

    def run(self, progress=None):
        if self.reference is None:
            self.reference = self.family(self.prior[None, :])[0]
        out = navigate(self.instruments(), self.family, self.prior, self.cfg.grid,
                       bootstrap=self.cfg.bootstrap, max_iterations=self.cfg.max_iterations,
                       seed=self.cfg.seed, tol=self.cfg.tolerance, progress=progress,
                       engine_memory=self.cfg.engine_memory_gb * 1e9,
                       pattern=self.cfg.pattern_moves)
        if out.message.startswith("NOT converged"):  # the passes ran out (not a failed fit)
            out.message += NOT_CONVERGED_HINT[self.cfg.statistic.kind == "chi2"]
        return out


#: what an unconverged run of the passes says next (measured on 5-day seeds,
#: docs/paper-reproduction.md section 6): [True] with the binned chi-square, [False] else
NOT_CONVERGED_HINT = {
    True: ("; note: the binned chi-square is not shift-invariant, and from a prior off the "
           "truth its passes can climb towards a constant phase shift of the photons (a peak "
           "moved into a bin) instead of the orbit: [statistic] kind = \"z2\" has no such "
           "maximum; [navigation] pattern_moves = true speeds the passes along correlated "
           "elements; the joint estimate (xnav navigate --joint) fits all six at once"),
    False: ("; note: one element at a time crawls along correlated elements (M against "
            "argp; i with a, RAAN and argp): on the paper's 5-day Crab case a pass shrinks "
            "the move along i-a-RAAN by only 0.06-0.08 %, so max_iterations would have to be "
            "~10^3 (benchmarks/gs_quadratic_model.py); [navigation] pattern_moves = true "
            "helps, the joint estimate (xnav navigate --joint) fits all six at once"),
}


def _separation_deg(ra1, dec1, ra2, dec2) -> float:
    c = (math.sin(dec1) * math.sin(dec2) + math.cos(dec1) * math.cos(dec2) * math.cos(ra1 - ra2))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def check_pulsar(events, model, path) -> None:
    """Refuse an event file whose target is not the par file's pulsar."""
    ra, dec = events.meta.get("ra_obj"), events.meta.get("dec_obj")
    if ra is not None and dec is not None:
        sep = _separation_deg(math.radians(float(ra)), math.radians(float(dec)), model.ra, model.dec)
        if sep > MAX_POINTING_OFFSET_DEG:
            raise XnavError(
                f"{path}: RA_OBJ/DEC_OBJ ({float(ra):.4f}, {float(dec):.4f}) deg is {sep:.2f} deg "
                f"from the pulsar {model.name} of the par file ({math.degrees(model.ra):.4f}, "
                f"{math.degrees(model.dec):.4f}): these events are not of that pulsar; use the "
                "matching .par")
        return
    obj = str(events.meta.get("object") or "").strip().upper().replace("PSR", "").strip()
    name = str(model.name).strip().upper().replace("PSR", "").strip()
    if obj and obj[:1] in "JB" and name[:1] in "JB" and obj[1:5] != name[1:5]:
        raise XnavError(f"{path}: OBJECT {obj!r} does not match the par file's pulsar "
                        f"{model.name!r}: use the matching .par")


def _stderr(msg: str) -> None:
    import sys

    print(msg, file=sys.stderr)


def prepare(cfg: NavigationConfig, log=_stderr, *, streaming: bool = False) -> Prepared:
    """Read and check every input before any work (raises XnavError).

    Navigation uses the events inside the GTIs only; ``log`` (default: a line on
    stderr; None: quiet) is told how many of each file's events it left out, and
    ``Prepared.n_outside_gti`` keeps the counts.

    ``streaming``: the event files are checked in one pass of blocks
    (:func:`xnav.io.event_stream.open_event_stream`) and their times are not loaded
    (``Prepared.times`` is None; ``time_blocks`` reads them again block by block), so the
    memory does not grow with the number of photons (the joint estimate's path)."""
    from xnav.io.events import read_events
    from xnav.io.par import read_par
    from xnav.orbit.elements import state_to_elements
    from xnav.orbit.propagator import ForceModel
    from xnav.solar_system import Ephemeris
    from xnav.time import parse_epoch, rebase

    check_files(cfg)
    model = read_par(cfg.par)
    evs, names, outside = [], [], {}
    for p in cfg.events:
        if streaming:
            from xnav.io.event_stream import open_event_stream

            ev = open_event_stream(p, require_local=True)
            n_all = ev.n_rows
        else:
            ev = read_events(p, require_local=True, apply_gti=False)
            n_all = len(ev)
            ev = ev.apply_gti()
        outside[str(p)] = n_all - len(ev)
        if outside[str(p)] and log is not None:
            log(f"{p}: {outside[str(p)]} of {n_all} events lie outside the GTIs; left out")
        if len(ev) < 100:
            raise XnavError(f"{p}: only {len(ev)} events inside the GTIs; need at least 100")
        check_pulsar(ev, model, p)
        evs.append(ev)
        name = str(ev.meta.get("instrument") or Path(p).stem).strip() or Path(p).stem
        while name in names:
            name += "'"
        names.append(name)
    mjdref = evs[0].mjdref
    if streaming:
        times = None
        shift = [(ev.mjdref - mjdref) * 86400.0 for ev in evs]
        t_start = min(ev.t_first + d for ev, d in zip(evs, shift))
        t_stop = max(ev.t_last + d for ev, d in zip(evs, shift))
    else:
        times = [np.sort(rebase(ev.t, ev.mjdref, mjdref)) for ev in evs]
        t_start = min(float(t[0]) for t in times)
        t_stop = max(float(t[-1]) for t in times)
    if cfg.epoch:
        day, sec = parse_epoch(cfg.epoch)
        t0 = float(rebase(sec, day, mjdref))
    else:
        t0 = t_stop
    try:
        force = ForceModel(**cfg.force_model)
    except TypeError as exc:
        raise XnavError(f"{cfg.source} [force_model]: {exc}") from None
    force.validate(f"{cfg.source} [force_model]")
    if cfg.elements is not None:
        prior = np.asarray(cfg.elements, dtype=np.float64)
    else:
        from xnav.io.orbits import read_orbit

        orbit = read_orbit(cfg.orbit)
        orbit.check_coverage(np.array([t0]), mjdref=mjdref, what="the prior epoch t0")
        for k, p in enumerate(cfg.events):
            if streaming:
                for t in evs[k].blocks(mjdref):
                    orbit.check_coverage(t, mjdref=mjdref, what=f"events of {p}")
            else:
                orbit.check_coverage(times[k], mjdref=mjdref, what=f"events of {p}")
        r, v = orbit.interpolate(np.array([t0]), mjdref=mjdref)
        prior = state_to_elements(r[0], v[0]).as_array()
    cfg.grid.validate(prior, f"{cfg.source} [grid]")
    hashes = {str(p): sha256(p) for p in [*cfg.events, cfg.par] + ([cfg.orbit] if cfg.orbit else [])}
    return Prepared(cfg, mjdref, t0, t_start, t_stop, model, Ephemeris(), force, prior, names,
                    times, hashes, n_outside_gti=outside, streams=evs if streaming else [])
