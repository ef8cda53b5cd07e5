"""The paper's SEPO grid search: one element at a time, Gaussian fit, bootstrap errors.

For each of the six elements (a, e, i, raan, argp, M) in turn, the other five held at
the current centre, the candidate orbits along the grid are evaluated by the
significance engines (one per instrument; the combined statistic is their sum, the
paper's "all detectors"). A Gaussian with a constant offset,

    S(x) = c0 + A exp(-(x - mu)^2 / (2 s^2)),  W = 2 sqrt(2 ln 2) s (FWHM),

is fitted (``scipy.optimize.curve_fit``) to significance against deviation; ``mu`` is
the optimum.

Errors (the paper's recipe, eq. 3-4, made precise here):

* bootstrap: B replicates of each instrument's photons, drawn with replacement as
  Poisson(1) multiplicities per photon (the Poisson bootstrap, which for N ~ 1e8 is
  indistinguishable from the multinomial one and needs no sort; drawn in the engine's
  order, :meth:`SignificanceEngine.resampled`), and the same scan re-evaluated on each
  replicate: ``S_b(x_k)``. The bootstrap pass evaluates the six scans and every
  replicate of an instrument in one pass over its photons
  (:meth:`SignificanceEngine.evaluate_replicates`; replicate ``b`` of instrument ``i``
  takes the rng's uniforms from ``b N + N_1 + ... + N_{i-1}`` on, N the photons of all
  instruments: the draws of a loop over replicates and instruments);
* noise of the scan shape: ``s_S = sqrt(mean_k var_b(S_b(x_k) - mean_k' S_b(x_k')))``
  (each replicate's common level removed: a change of the total count moves every grid
  point together and cannot move the optimum);
* ``SNR = A / s_S``, filtered as the paper: ``SNR_f = 1000 SNR / (1000 + SNR)``;
* ``sigma = (W / 2) / SNR_f``, reported also at 3 sigma.

The spread of the replicates' own fitted optima (``bootstrap_sigma``) is reported next to
it as an independent check of the recipe.

The eccentricity's grid (a measured defect, fixed; see docs/paper-reproduction.md): the
paper's e range -0.0018..+0.0182 about its e = 0.0018 is the absolute range 0..0.02.
Shifting those deviations to another prior (e = 0.0048: 0.003..0.023) leaves the
physically allowed values below the prior outside the grid. ``Grid.e_mode`` says how
the e range is laid: ``"clip"`` (default) centres a window of the configured width
``max - min`` on the prior and clips it at e = 0 keeping the width (the paper's 0..0.02
for any prior e <= 0.01); ``"mirror"`` centres it on the prior and continues through
e = 0 along the scan's line in the (e cos w, e sin w) plane: a candidate with e < 0 is
the orbit (|e|, w + pi, M - pi), exactly the same orbit, so the scan is two-sided and
the Gaussian sees both flanks; ``"shift"`` is the old behaviour, kept for measurements.

The e = 0 boundary (clip): when the grid starts at e = 0 and the fitted Gaussian's peak
lies below it, the constrained optimum is the boundary itself. The fit is still made
on the one-sided scan (the peak free to sit below the first point), the estimate is
e = 0, the unconstrained centre is reported (``fit.centre_unconstrained``), and the
error is the recipe's (W/2)/SNR_f with the amplitude the scan shows above its floor at
the boundary (what the data can see), not the extrapolated peak's.

Grid edges: every scan says whether its optimum sits on the first or last grid point
(``grid_edge``: ``"lower"``, ``"upper"``, ``"e = 0"``), the outcome collects them and its
message names them: an optimum on a grid edge is a bound, not a measurement.

Iteration: the centre moves to the six optima and the scans are repeated until every
optimum moves by less than a tenth of its error (``max_iterations`` caps it; the
result says whether it converged).

Pattern moves (``pattern=True``; not the paper's, off by default): one element at a time
crawls along a valley where elements trade against each other (argp and M on a
near-circular orbit, a with them over 5 days): measured on a 5-day LE seed with Z^2_16,
eight passes each moved the centre the same way by 2-4 km and ended 28.8 km from the
truth, still climbing; with pattern moves the same run ended 20.4 km off, its objective
82 below the truth's instead of 335 (all detectors: 311 below instead of 1128, 19.0 km
either way): a faster climb, still not converged in 8 passes
(docs/paper-reproduction.md section 6). After each pass's six
scans, a pattern move (Hooke and Jeeves, J. ACM 8, 212, 1961) scans the line through the
pass's start and its end, ``centre + t (centre - start)`` for ``t`` in ``PATTERN_T``,
fits the same Gaussian to the summed statistic along ``t`` and moves the centre to its
optimum (to the line's end when the optimum lies beyond it); a move that the fitted
optimum does not support (no fit) goes to the line's best point, and ``t = 0`` (staying)
is a candidate like the others. It costs one scan a pass. A pass that moved an angle by
more than pi / 2 (a mirrored e through 0 rewrites argp and M by pi) makes no pattern move.
"""

from __future__ import annotations

import copy
import math
import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit

from xnav.errors import XnavError
from xnav.sepo.engine import SignificanceEngine

ELEMENTS = ("a", "e", "i", "raan", "argp", "M")
#: display unit and SI -> display factor of each element
DISPLAY = {"a": ("m", 1.0), "e": ("", 1.0), "i": ("deg", 180 / math.pi),
           "raan": ("deg", 180 / math.pi), "argp": ("deg", 180 / math.pi),
           "M": ("deg", 180 / math.pi)}
FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
E_MODES = ("clip", "mirror", "shift")
SNR_CAP = 1000.0
#: the pattern move's line, in units of a pass's move: t = -1 is the pass's start, 0 its end
PATTERN_T = np.linspace(-1.0, 4.0, 21)


@dataclass
class Grid:
    """Deviation grid per element (SI: m, -, rad): ``lo``, ``hi``, ``step`` arrays of 6."""

    lo: np.ndarray
    hi: np.ndarray
    step: np.ndarray
    e_mode: str = "clip"  # how the e range is laid about the prior (module docstring)

    def __post_init__(self):
        self.lo = np.asarray(self.lo, dtype=np.float64)
        self.hi = np.asarray(self.hi, dtype=np.float64)
        self.step = np.asarray(self.step, dtype=np.float64)
        if self.e_mode not in E_MODES:
            raise XnavError(f"grid e_mode {self.e_mode!r}: expected one of {', '.join(E_MODES)}")

    def e_values(self, e_centre: float) -> np.ndarray:
        """The e values (signed in ``mirror`` mode) the e scan visits about ``e_centre``."""
        n = int(round((self.hi[1] - self.lo[1]) / self.step[1]))
        width = n * self.step[1]
        if self.e_mode == "shift":
            start = e_centre + self.lo[1]
        elif self.e_mode == "mirror":
            start = e_centre - 0.5 * width
        else:  # clip: centred, clipped at e = 0 keeping the width
            start = max(0.0, e_centre - 0.5 * width)
        return start + self.step[1] * np.arange(n + 1)

    @classmethod
    def paper(cls) -> "Grid":
        """The paper's Table 3."""
        d = math.radians
        return cls(lo=[-200.0, -0.0018, d(-0.5), d(-1.0), d(-1.0), d(-1.0)],
                   hi=[200.0, 0.0182, d(0.5), d(1.0), d(1.0), d(1.0)],
                   step=[20.0, 0.001, d(0.05), d(0.1), d(0.1), d(0.1)])

    def deviations(self, k: int) -> np.ndarray:
        n = int(round((self.hi[k] - self.lo[k]) / self.step[k]))
        return self.lo[k] + self.step[k] * np.arange(n + 1)

    def validate(self, prior: np.ndarray, where: str = "grid") -> None:
        for k, name in enumerate(ELEMENTS):
            unit, fac = DISPLAY[name]
            if not (np.isfinite(self.step[k]) and self.step[k] > 0):
                raise XnavError(f"{where}: {name} step must be > 0 (got {self.step[k] * fac:g} {unit})")
            if not self.lo[k] <= 0.0 <= self.hi[k]:
                raise XnavError(
                    f"{where}: the {name} range [{self.lo[k] * fac:g}, {self.hi[k] * fac:g}] {unit} "
                    "does not contain the prior (deviation 0): make min <= 0 <= max")
            n = (self.hi[k] - self.lo[k]) / self.step[k]
            if n < 4 or n > 2000:
                raise XnavError(f"{where}: {name} has {n + 1:.0f} grid points; a Gaussian fit "
                                "needs at least 5 (and at most 2001)")
        e = np.abs(self.e_values(prior[1])) if self.e_mode == "mirror" else self.e_values(prior[1])
        if np.count_nonzero((e >= 0) & (e < 1)) < 5:
            raise XnavError(f"{where}: fewer than 5 eccentricities of the e grid lie in [0, 1) "
                            f"around the prior e = {prior[1]:g}")

    def as_dict(self) -> dict:
        out = {}
        for k, name in enumerate(ELEMENTS):
            unit, fac = DISPLAY[name]
            out[name] = {"min": self.lo[k] * fac, "max": self.hi[k] * fac,
                         "step": self.step[k] * fac, "unit": unit or "1"}
        out["e"]["mode"] = self.e_mode
        return out


@dataclass
class GaussianFit:
    ok: bool
    offset: float = math.nan
    amplitude: float = math.nan
    centre: float = math.nan
    sigma: float = math.nan
    message: str = ""
    at_boundary: bool = False  # peak below a physical lower bound: the optimum is the bound
    centre_unconstrained: float = math.nan

    @property
    def fwhm(self) -> float:
        return FWHM_PER_SIGMA * self.sigma

    def __call__(self, x):
        return self.offset + self.amplitude * np.exp(-0.5 * ((np.asarray(x) - self.centre) / self.sigma) ** 2)

    def as_dict(self) -> dict:
        return {"ok": self.ok, "offset": self.offset, "amplitude": self.amplitude,
                "centre": self.centre, "sigma": self.sigma, "fwhm": self.fwhm,
                "message": self.message, "at_boundary": self.at_boundary,
                "centre_unconstrained": self.centre_unconstrained}


def _gauss(x, c0, amp, mu, s):
    return c0 + amp * np.exp(-0.5 * ((x - mu) / s) ** 2)


def fit_gaussian(x: np.ndarray, y: np.ndarray, lower_bound: float | None = None) -> GaussianFit:
    """Least-squares Gaussian + constant; ``ok`` False (with a message) if it fails or
    if the optimum falls outside the scanned range.

    ``lower_bound``: a physical lower limit of x that the scan starts at (e = 0). A peak
    fitted below it is then not a failure: the constrained optimum is the bound
    (``at_boundary``; ``centre`` = the bound, ``centre_unconstrained`` = the fit's).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    good = np.isfinite(y)
    x, y = x[good], y[good]
    if x.size < 5:
        return GaussianFit(False, message="fewer than 5 finite points")
    span = float(x.max() - x.min())
    scale = float(np.max(np.abs(y))) or 1.0
    ys = y / scale
    k = int(np.argmax(ys))
    p0 = [float(ys.min()), float(ys.max() - ys.min()) or 1e-12, float(x[k]), span / 4]
    lo = [-np.inf, 0.0, float(x.min()) - span, span / 1000]
    hi = [np.inf, np.inf, float(x.max()) + span, 10 * span]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            p, _ = curve_fit(_gauss, x, ys, p0=p0, bounds=(lo, hi), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        return GaussianFit(False, message=f"Gaussian fit failed: {exc}")
    fit = GaussianFit(True, p[0] * scale, p[1] * scale, float(p[2]), float(p[3]))
    fit.centre_unconstrained = fit.centre
    if (lower_bound is not None and fit.centre < x.min()
            and abs(x.min() - lower_bound) <= 1e-9 * max(span, abs(lower_bound), 1e-300)):
        fit.at_boundary = True
        fit.centre = float(lower_bound)
        fit.message = ("peak below the physical lower bound the scan starts at: the "
                       "optimum is the bound")
        return fit
    if not (x.min() <= fit.centre <= x.max()):
        fit.ok = False
        fit.message = "optimum outside the scanned range: widen the grid or re-centre"
    return fit


def snr_filtered(snr: float) -> float:
    """The paper's eq. (4): SNR limited to a maximum of 1000."""
    return SNR_CAP * snr / (SNR_CAP + snr)


@dataclass
class ElementResult:
    """One element's scan for one instrument (or the combination)."""

    element: str
    centre: float
    deviations: np.ndarray
    values: np.ndarray
    fit: GaussianFit
    boot_values: np.ndarray | None = None  # (B, n)
    snr: float = math.nan
    snr_filtered: float = math.nan
    noise: float = math.nan
    sigma: float = math.nan
    bootstrap_sigma: float = math.nan

    @property
    def optimum(self) -> float:
        return self.fit.centre

    @property
    def grid_edge(self) -> str | None:
        """``"e = 0"``, ``"lower"`` or ``"upper"`` when the optimum sits on that end of the
        grid (within half a step of the first or last point, or beyond it; without a
        fit, the best grid point), else None."""
        x = np.asarray(self.deviations, dtype=np.float64)
        if x.size < 2:
            return None
        if self.fit.at_boundary:
            return "e = 0"
        half = 0.5 * float(np.min(np.diff(x)))
        c = self.fit.centre if np.isfinite(self.fit.centre) else (
            float(x[int(np.nanargmax(self.values))]) if np.any(np.isfinite(self.values)) else math.nan)
        if not np.isfinite(c):
            return None
        if c <= x[0] + half:
            return "lower"
        if c >= x[-1] - half:
            return "upper"
        return None

    def as_dict(self) -> dict:
        unit, fac = DISPLAY[self.element]
        return {
            "element": self.element, "unit": unit or "1",
            "centre": self.centre * fac, "deviations": (self.deviations * fac).tolist(),
            "values": self.values.tolist(), "fit": _fit_display(self.fit, fac),
            "optimum_deviation": self.fit.centre * fac, "snr": self.snr,
            "snr_filtered": self.snr_filtered, "scan_noise": self.noise,
            "sigma": self.sigma * fac, "sigma3": 3 * self.sigma * fac,
            "bootstrap_sigma": self.bootstrap_sigma * fac, "grid_edge": self.grid_edge,
            "bootstrap_values": None if self.boot_values is None else self.boot_values.tolist(),
        }


def _fit_display(fit: GaussianFit, fac: float) -> dict:
    d = fit.as_dict()
    for key in ("centre", "sigma", "fwhm", "centre_unconstrained"):
        d[key] = d[key] * fac
    return d


def errors_from_scan(element: str, centre: float, x: np.ndarray, y: np.ndarray,
                     boot: np.ndarray | None, lower_bound: float | None = None) -> ElementResult:
    """Gaussian fit and the paper's error recipe (see module docstring).

    ``lower_bound``: the deviation of a physical lower limit the scan starts at (the e = 0
    boundary): see :func:`fit_gaussian`.
    """
    fit = fit_gaussian(x, y, lower_bound)
    res = ElementResult(element, centre, np.asarray(x), np.asarray(y), fit, boot)
    if boot is None or boot.shape[0] < 2 or not fit.ok:
        return res
    d = boot - boot.mean(axis=1, keepdims=True)
    res.noise = float(np.sqrt(np.mean(np.var(d, axis=0, ddof=1))))
    if res.noise > 0:
        # at the boundary the scan shows the Gaussian's flank only: its height above the
        # floor at the bound is the signal the data carry
        amp = float(fit(fit.centre) - fit.offset) if fit.at_boundary else fit.amplitude
        res.snr = amp / res.noise
        res.snr_filtered = snr_filtered(res.snr)
        res.sigma = 0.5 * fit.fwhm / res.snr_filtered
    opt = []
    for b in range(boot.shape[0]):
        fb = fit_gaussian(x, boot[b], lower_bound)
        if fb.ok:
            opt.append(fb.centre)
    if len(opt) >= 2:
        res.bootstrap_sigma = float(np.std(opt, ddof=1))
    return res


@dataclass
class InstrumentInput:
    """One instrument's once-phased photons and how to (re)build its engine."""

    name: str
    build: Callable[[Sequence], SignificanceEngine]  # edge candidates -> engine
    n_photons: int


@dataclass
class PassResult:
    centre: np.ndarray
    scans: dict  # instrument name or "combined" -> list of 6 ElementResult
    moves: np.ndarray  # optimum deviation / sigma (combined)
    #: the pass's pattern move (``navigate(pattern=True)``): the line's ``t`` values, the
    #: summed statistic along it, the Gaussian fit, the step taken (in units of the
    #: pass's move) and the move itself (SI elements)
    pattern: dict | None = None

    def pattern_dict(self) -> dict | None:
        if self.pattern is None:
            return None
        d = self.pattern
        return {"t": np.asarray(d["t"], float).tolist(),
                "values": np.asarray(d["values"], float).tolist(),
                "fit": d["fit"].as_dict(), "step": float(d["step"]),
                "direction": np.asarray(d["direction"], float).tolist()}


@dataclass
class NavigationOutcome:
    prior: np.ndarray
    estimate: np.ndarray
    sigma: np.ndarray
    per_instrument: dict  # name -> (estimate (6,), sigma (6,), bootstrap_sigma (6,))
    passes: list
    converged: bool
    message: str
    engine_info: dict = field(default_factory=dict)
    final: PassResult | None = None  # the bootstrap pass the estimate and errors come from
    grid_edges: dict = field(default_factory=dict)  # element -> edge its final optimum sits on


def candidates_for(centre: np.ndarray, grid: Grid, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Deviations and candidate element vectors along element ``k`` (e kept in [0, 1)).

    For e the values come from :meth:`Grid.e_values`; a signed e < 0 (``mirror``) is
    written as the same orbit (|e|, argp + pi, M - pi).
    """
    if k != 1:
        dev = grid.deviations(k)
        els = np.repeat(centre[None, :], dev.size, axis=0)
        els[:, k] += dev
        return dev, els
    e = grid.e_values(centre[1])
    dev = e - centre[1]
    els = np.repeat(centre[None, :], dev.size, axis=0)
    els[:, 1] = e
    if grid.e_mode == "mirror":
        els = canonical(els)
    keep = (els[:, 1] >= 0.0) & (els[:, 1] < 1.0)
    return dev[keep], els[keep]


def canonical(els: np.ndarray) -> np.ndarray:
    """Element vectors with e < 0 written as the same orbits with e >= 0:
    (e, w, M) -> (-e, w + pi, M - pi) (the perifocal position and velocity change sign,
    the rotation by pi restores them: exactly the same state)."""
    els = np.array(els, dtype=np.float64, copy=True)
    one = els.ndim == 1
    els = np.atleast_2d(els)
    neg = els[:, 1] < 0
    els[neg, 1] = -els[neg, 1]
    els[neg, 4] = np.mod(els[neg, 4] + math.pi, 2 * math.pi)
    els[neg, 5] = np.mod(els[neg, 5] - math.pi, 2 * math.pi)
    return els[0] if one else els


def _e_bound(grid: Grid, centre_e: float) -> float | None:
    """The deviation of e = 0 when the clip-mode e grid starts there (else None)."""
    if grid.e_mode != "clip":
        return None
    return -centre_e if grid.e_values(centre_e)[0] == 0.0 else None


#: bytes an engine holds per photon (:class:`SignificanceEngine`: one uint64 word)
ENGINE_BYTES_PER_PHOTON = 8
#: the engines' photons kept in memory between scans at most (bytes, all instruments);
#: beyond it an instrument's engine is built for each use and freed after it
ENGINE_MEMORY_BYTES = 2.0e9


def _generator_at(rng: np.random.Generator, offset: int) -> np.random.Generator:
    """A Generator whose next uniforms are those ``rng`` gives after ``offset`` more
    (one 64-bit draw per float64 uniform), ``rng`` itself untouched."""
    bg = type(rng.bit_generator)()
    bg.state = rng.bit_generator.state
    bg.advance(int(offset))
    return np.random.Generator(bg)


def navigate(instruments: Sequence[InstrumentInput], family: Callable, prior: np.ndarray,
             grid: Grid, *, bootstrap: int = 10, max_iterations: int = 8, seed: int = 1,
             tol: float = 1e-6, progress: Callable | None = None,
             engine_memory: float = ENGINE_MEMORY_BYTES,
             pattern: bool = False) -> NavigationOutcome:
    """Run the SEPO scans from ``prior`` (6 elements, SI) until converged.

    ``family(elements (K, 6)) -> list[Trajectory]``: candidate orbits over the data span;
    a ``family`` with a ``centre`` keyword is also given the scan's centre (six elements:
    the orbit a linearised batch propagation is best taken about, see
    :meth:`xnav.sepo.pipeline.Prepared.family`).
    ``progress(n)``: called with the number of candidate evaluations done.
    ``max_iterations=0`` is the paper's method exactly: one bootstrap pass of the six
    scans at the prior, no iteration.
    ``engine_memory``: bytes of engine words (8 a photon) kept between scans; when the
    instruments' engines do not fit together, those that do not are built for each use
    and freed after it (the bootstrap pass uses each once: its peak is then the largest
    instrument's engine, not the sum; ``NavigationOutcome.engine_info[name]["resident"]``).
    ``pattern``: a pattern move after each pass (module docstring).

    Each pass scans the six elements in turn and moves the centre to each optimum as
    soon as it is found (Gauss-Seidel: with the elements correlated -- argp and M are
    nearly degenerate for e ~ 0.002 -- moving all six at once from one set of scans
    overshoots and diverges). When a pass moves every element by less than a tenth of
    its error (errors from the latest bootstrap pass; the first pass always triggers
    one), a bootstrap pass rescans all six at the centre with ``bootstrap`` replicates:
    its optima and errors are the result, and it is converged when each of its optima
    lies within a tenth of its error of the centre.
    """
    prior = np.asarray(prior, dtype=np.float64)
    grid.validate(prior)
    import inspect

    try:
        with_centre = "centre" in inspect.signature(family).parameters
    except (TypeError, ValueError):
        with_centre = False
    family_of = family

    def family(els, centre):  # noqa: F811 (the caller's family, told the centre if it takes it)
        return family_of(els, centre=centre.copy()) if with_centre else family_of(els)

    rng = np.random.default_rng(seed)
    centre = prior.copy()
    engines: dict = {}
    info: dict = {}
    passes: list = []
    sigma = None
    converged = False
    final = None
    names = [inst.name for inst in instruments]

    # Memory: an engine holds 8 bytes a photon. Engines are kept between scans while
    # they fit in ``engine_memory`` bytes together (with room for the largest of the
    # others, built for each use and freed after it); the bootstrap pass needs each
    # engine once (one fused pass over its photons for the six scans and every
    # replicate), so at most one engine is held at a time when they do not all fit.
    sizes = {inst.name: ENGINE_BYTES_PER_PHOTON * int(inst.n_photons) for inst in instruments}
    resident: set = set()
    if sum(sizes.values()) <= engine_memory:
        resident = set(names)
    else:
        used = 0
        for inst in sorted(instruments, key=lambda i: sizes[i.name]):
            rest = max([sizes[n] for n in names if n != inst.name and n not in resident] or [0])
            if used + sizes[inst.name] + rest <= engine_memory:
                resident.add(inst.name)
                used += sizes[inst.name]

    def engine_for(inst, families):
        """The instrument's engine, (re)built so that the a-priori chunk bound holds for
        the grid-edge candidates of every family in ``families``."""
        edges = [t for trajs in families for t in (trajs[0], trajs[-1])]
        eng = engines.get(inst.name)
        if eng is None:
            engines[inst.name] = eng = inst.build(edges)
            d = info.setdefault(inst.name, {"rebuilds": 0, "bound_relative": 0.0,
                                             "n_photons": inst.n_photons})
            if "_v0" not in d:
                d["_v0"] = float(eng.evaluate([eng.reference])[0])
            d.update(half_length_s=eng.half_length, n_chunks=int(eng.off.size - 1),
                     bytes_per_photon=eng.nbytes / max(inst.n_photons, 1),
                     resident=inst.name in resident)
        d = info[inst.name]
        bound = eng.error_bound(edges, 0.5 * d["_v0"])
        if bound > tol:  # the a-priori chunk bound must hold for these candidates
            del engines[inst.name]  # free the photons before they are compressed again
            eng = None
            engines[inst.name] = eng = inst.build(edges)
            d["rebuilds"] += 1
            d["half_length_s"] = eng.half_length
            d["n_chunks"] = int(eng.off.size - 1)
            bound = eng.error_bound(edges, 0.5 * d["_v0"])
        d["bound_relative"] = max(d["bound_relative"], float(bound))
        return eng

    def release(inst):
        if inst.name not in resident:
            engines.pop(inst.name, None)

    def scan_all(centre, n_boot):
        devs, trajs = [], []
        for k in range(6):
            dev, els = candidates_for(centre, grid, k)
            devs.append(dev)
            trajs.append(family(els, centre))
        flat = [t for tt in trajs for t in tt]
        cut = np.cumsum([0] + [len(tt) for tt in trajs])
        n_tot = sum(int(inst.n_photons) for inst in instruments)
        values, boots = {}, {}
        first = 0  # replicate b of instrument i: the rng's uniforms from b n_tot + first
        for inst in instruments:
            eng = engine_for(inst, trajs)
            if eng.words.size != inst.n_photons:
                raise ValueError(f"{inst.name}: engine of {eng.words.size} photons, "
                                 f"expected {inst.n_photons}")
            gens = [_generator_at(rng, b * n_tot + first) for b in range(n_boot)]
            v, bt = eng.evaluate_replicates(flat, gens)
            values[inst.name] = [v[cut[k]:cut[k + 1]] for k in range(6)]
            boots[inst.name] = [bt[:, cut[k]:cut[k + 1]] for k in range(6)]
            first += int(inst.n_photons)
            del eng
            release(inst)
        rng.bit_generator.advance(n_boot * n_tot)
        if progress:
            for _ in range(n_boot + 1):
                progress(len(flat))
        scans = {}
        for name in names + ["combined"]:
            if name == "combined" and len(names) == 1:  # the same scans: the same fits
                scans[name] = [copy.copy(r) for r in scans[names[0]]]
                continue
            rows = []
            for k, el in enumerate(ELEMENTS):
                src = names if name == "combined" else [name]
                y = sum(values[n][k] for n in src)
                bt = sum(boots[n][k] for n in src) if n_boot else None
                lb = _e_bound(grid, centre[1]) if k == 1 else None
                rows.append(errors_from_scan(el, centre[k], devs[k], y, bt, lb))
            scans[name] = rows
        return scans

    def summed(trajs):
        """The statistic summed over the instruments for the candidates ``trajs``."""
        y = 0.0
        for inst in instruments:
            y = y + engine_for(inst, [trajs]).evaluate(trajs)
            release(inst)
        if progress:
            progress(len(trajs))
        return y

    def pattern_move(start, centre):
        """The pass's pattern move: the new centre and its record (None: no move to make)."""
        move = centre - start
        if (not np.all(np.isfinite(move)) or not np.any(move)
                or np.any(np.abs(move[2:]) > 0.5 * math.pi)):
            return centre, None
        els = centre[None, :] + PATTERN_T[:, None] * move[None, :]
        keep = (els[:, 1] >= 0.0) & (els[:, 1] < 1.0)
        if grid.e_mode == "mirror":
            els, keep = canonical(els), np.ones(els.shape[0], bool)
        t, els = PATTERN_T[keep], els[keep]
        if t.size < 5:
            return centre, None
        y = summed(family(els, centre))
        fit = fit_gaussian(t, y)
        if fit.ok:
            step = fit.centre
        elif np.isfinite(fit.centre):  # beyond the line: to its end, rescanned next pass
            step = float(np.clip(fit.centre, t[0], t[-1]))
        else:
            step = float(t[int(np.argmax(y))])
        new = centre + step * move
        if grid.e_mode == "mirror":
            new = canonical(new)
        new[1] = max(new[1], 0.0)
        return new, {"t": t, "values": np.asarray(y, float), "fit": fit, "step": step,
                     "direction": move}

    def bootstrap_pass(centre):
        """A bootstrap pass at ``centre``; its moves: each combined optimum's distance from
        the centre in its own sigma (nan where the fit failed)."""
        scans = scan_all(centre, bootstrap)
        comb = scans["combined"]
        return PassResult(centre.copy(), scans, np.abs(np.array([r.optimum for r in comb]))
                          / np.array([r.sigma for r in comb]))

    if max_iterations == 0:  # the paper's method exactly: one set of scans at the prior
        final = bootstrap_pass(centre)
        bad = [r.element for r in final.scans["combined"] if not r.fit.ok]
        msg = ("single pass at the prior (no iteration)" +
               (f"; the Gaussian fit of {', '.join(bad)} failed" if bad else ""))
        return _outcome(prior, centre, passes, final, False, msg, info)
    for it in range(max_iterations):
        start = centre.copy()
        rows = []
        for k, el in enumerate(ELEMENTS):
            dev, els = candidates_for(centre, grid, k)
            y = summed(family(els, centre))
            r = errors_from_scan(el, centre[k], dev, y, None,
                                 _e_bound(grid, centre[1]) if k == 1 else None)
            rows.append(r)
            if r.fit.ok:
                step = r.optimum
            elif np.isfinite(r.fit.centre):
                # optimum beyond the grid: move to the grid's edge and rescan next pass
                step = float(np.clip(r.fit.centre, dev[0], dev[-1]))
            else:  # no fit at all: move to the best grid point
                step = float(dev[int(np.argmax(y))])
            centre[k] += step
            if grid.e_mode == "mirror":
                centre[:] = canonical(centre)
            centre[1] = max(centre[1], 0.0)
        record = None
        if pattern:
            centre, record = pattern_move(start, centre)
        move = centre - start
        moves = np.abs(move) / sigma if sigma is not None else np.full(6, np.inf)
        passes.append(PassResult(start, {"combined": rows}, moves, record))
        if sigma is None or np.all(moves < 0.1):
            final = bootstrap_pass(centre)
            comb = final.scans["combined"]
            bad = [r.element for r in comb if not r.fit.ok]
            if bad:
                return _outcome(prior, centre, passes, final, False,
                                f"bootstrap pass: the Gaussian fit of {', '.join(bad)} failed", info)
            sigma = np.array([r.sigma for r in comb])
            if bootstrap >= 2 and np.all(final.moves < 0.1):
                converged = True
                break
    if converged:
        msg = (f"converged after {len(passes)} pass(es): every optimum within 0.1 sigma "
               "of the centre")
    else:
        # the answer and its errors where the passes stopped: a bootstrap pass at the last
        # centre (a bootstrap pass from an earlier centre would report the estimate of a
        # pass the later ones have already moved away from)
        moved = final is None or not np.array_equal(final.centre, centre)
        reached = "no bootstrap pass was reached" if final is None else None
        if moved:
            final = bootstrap_pass(centre)
        msg = (f"NOT converged after {len(passes)} passes" + (f" ({reached})" if reached else "")
               + f": the bootstrap pass at the last centre has its optima at "
               f"{np.round(final.moves, 2).tolist()} sigma from it")
    return _outcome(prior, centre, passes, final, converged, msg, info)


def _outcome(prior, centre, passes, final, converged, msg, info) -> NavigationOutcome:
    for d in info.values():
        d.pop("_v0", None)
    if final is None:
        return NavigationOutcome(prior, centre.copy(), np.full(6, np.nan), {}, passes, False,
                                 msg, info)
    comb = final.scans["combined"]
    edges = {r.element: r.grid_edge for r in comb if r.grid_edge is not None}
    if edges:
        msg += ("; optimum on a grid edge (a bound, not a measurement: widen or re-centre "
                "the grid): " + ", ".join(f"{k} ({v})" for k, v in edges.items()))
    est = canonical(final.centre + np.array([r.optimum if r.fit.ok else 0.0 for r in comb]))
    sig = np.array([r.sigma for r in comb])
    per = {}
    for name, rows in final.scans.items():
        if name == "combined":
            continue
        per[name] = (canonical(final.centre + np.array([r.optimum if r.fit.ok else np.nan
                                                         for r in rows])),
                     np.array([r.sigma for r in rows]), np.array([r.bootstrap_sigma for r in rows]))
    return NavigationOutcome(prior, est, sig, per, passes + [final], converged, msg, info, final,
                             edges)
