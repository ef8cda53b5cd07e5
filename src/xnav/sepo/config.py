"""The navigator's configuration: one TOML file (tomllib), command-line overrides, and the
checks that run before any work.

Layout (every table but ``[inputs]`` optional; units in the key names)::

    [inputs]
    events = ["le_evt.fits", "me_evt.fits"]   # one file per instrument
    par = "pulsar.par"
    # orbit = "orbit.fits"                    # seed the prior from this file's state at t0

    [prior]                                   # elements at t0 (GCRS osculating)
    epoch = "2017-09-05T07:59:00"             # UTC; default: the end of the data
    a_km = 6922.8781
    e = 0.00181017
    i_deg = 42.9715
    raan_deg = 207.0229
    argp_deg = 116.9049
    M_deg = 22.5215

    [force_model]                             # xnav.orbit.propagator.ForceModel fields
    gravity_degree = 70
    [propagation]
    step_s = 60
    batch = "exact"                           # how the candidates of a scan are propagated:
                                              # exact (default): each with the full force
                                              # model; variational: xnav.orbit.batch, the
                                              # field beyond J2 and the Sun and Moon
                                              # linearised about the batch's mean state;
                                              # interpolated: xnav.sepo.candidates, 7
                                              # candidates at Chebyshev nodes and a check
                                              # one exact, the others interpolated in the
                                              # scanned element (see "batch" below)

    [grid]                                    # deviations from the prior: [min, max, step]
    a_m = [-200, 200, 20]
    e = [-0.0018, 0.0182, 0.001]
    i_deg = [-0.5, 0.5, 0.05]
    raan_deg = [-1, 1, 0.1]
    argp_deg = [-1, 1, 0.1]
    M_deg = [-1, 1, 0.1]
    e_mode = "clip"                           # how the e range sits about the prior e:
                                              # clip (default): centred, clipped at e = 0
                                              # keeping its width (the paper's 0..0.02);
                                              # mirror: centred, continued through e = 0 as
                                              # (|e|, w + pi, M - pi); shift: the deviations
                                              # added to the prior e (the old behaviour).
                                              # See xnav.sepo.scan.

    [statistic]
    kind = "chi2"                             # chi2 (the paper's) | z2 | htest
    n_bins = 50                               # the paper does not state its bin count
    n_harmonics = 2                           # for z2

    [navigation]
    bootstrap = 10
    max_iterations = 8
    seed = 1
    tolerance = 1e-6                          # engine vs photon-level, relative
    engine_memory_gb = 2.0                    # the engines kept between scans (8 bytes
                                              # a photon); those beyond it are rebuilt
                                              # for each scan (xnav.sepo.scan.navigate)
    pattern_moves = false                     # true: after each pass, a scan along the
                                              # pass's move (Hooke-Jeeves; not the
                                              # paper's, see xnav.sepo.scan)

Relative paths are taken from the folder of the TOML file.

``[propagation] batch``: ``"exact"`` (default) propagates every candidate with the full
force model; ``"variational"`` (:mod:`xnav.orbit.batch`) linearises the field beyond J2
and the Sun and Moon about the scan's centre, several times cheaper for a 70x70 field.
Measured on the recipe's answer (docs/benchmarks.md, "The candidates' batch", full force
model in truth and fit, one bootstrap pass of the paper's grid): the estimates move by
<= 0.011 sigma over 1 day and <= 0.039 sigma over 2 days, growing ~4x per doubling of the
span, so exact stays the default; variational is fine for spans up to ~2 days.
``"interpolated"`` (:mod:`xnav.sepo.candidates`) propagates with the full force model only
the Chebyshev nodes of each scan's range and one check candidate (8 propagations instead
of 21), interpolates the others in the scanned element, and falls back to the exact batch
for any scan whose check candidate errs by more than 1 m (measured in docs/benchmarks.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from xnav.errors import XnavError
from xnav.io.tomlfile import read_toml
from xnav.sepo.scan import E_MODES, Grid
from xnav.sepo.statistics import Statistic

ELEMENT_KEYS = ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "M_deg")
GRID_KEYS = ("a_m", "e", "i_deg", "raan_deg", "argp_deg", "M_deg")
_TABLES = {
    "inputs": {"events", "par", "orbit"},
    "prior": {"epoch", *ELEMENT_KEYS},
    "force_model": None,  # checked by ForceModel
    "propagation": {"step_s", "batch"},
    "grid": {*GRID_KEYS, "e_mode"},
    "statistic": {"kind", "n_bins", "n_harmonics"},
    "navigation": {"bootstrap", "max_iterations", "seed", "tolerance", "engine_memory_gb",
                   "pattern_moves"},
}


@dataclass
class NavigationConfig:
    source: str
    events: list[Path]
    par: Path
    orbit: Path | None = None
    epoch: str | None = None
    elements: np.ndarray | None = None  # SI (m, rad)
    force_model: dict = field(default_factory=dict)
    step_s: float = 60.0
    batch: str = "exact"  # candidates' propagation: exact | variational | interpolated (module doc)
    grid: Grid = field(default_factory=Grid.paper)
    statistic: Statistic = field(default_factory=Statistic)
    bootstrap: int = 10
    max_iterations: int = 8
    seed: int = 1
    tolerance: float = 1e-6
    engine_memory_gb: float = 2.0  # engines kept between scans (xnav.sepo.scan.navigate)
    pattern_moves: bool = False  # a pattern move after each pass (xnav.sepo.scan)

    def settings(self) -> dict:
        return {
            "events": [str(p) for p in self.events], "par": str(self.par),
            "orbit": None if self.orbit is None else str(self.orbit), "epoch": self.epoch,
            "prior_elements": None if self.elements is None else _display_elements(self.elements),
            "force_model": dict(self.force_model), "step_s": self.step_s, "batch": self.batch,
            "grid": self.grid.as_dict(), "statistic": self.statistic.as_dict(),
            "bootstrap": self.bootstrap, "max_iterations": self.max_iterations,
            "seed": self.seed, "tolerance": self.tolerance,
            "engine_memory_gb": self.engine_memory_gb, "pattern_moves": self.pattern_moves,
        }


def _display_elements(el) -> dict:
    return {"a_km": el[0] / 1e3, "e": el[1], "i_deg": math.degrees(el[2]),
            "raan_deg": math.degrees(el[3]), "argp_deg": math.degrees(el[4]),
            "M_deg": math.degrees(el[5])}


def elements_from_table(t: dict, where: str) -> np.ndarray:
    missing = [k for k in ELEMENT_KEYS if k not in t]
    if missing:
        raise XnavError(f"{where}: missing {', '.join(missing)} (give all six elements, or "
                        "[inputs] orbit to seed the prior from an orbit file)")
    try:
        if any(isinstance(t[k], bool) for k in ELEMENT_KEYS):
            raise TypeError
        v = [float(t[k]) for k in ELEMENT_KEYS]
    except (TypeError, ValueError):
        raise XnavError(f"{where}: the elements must be numbers") from None
    check_elements_km_deg(v, where)
    return np.array([v[0] * 1e3, v[1], *(math.radians(x) for x in v[2:])])


def check_elements_km_deg(v, where: str) -> None:
    """Refuse elements (a km, e, i, RAAN, argp, M deg) that are no Earth orbit above ground."""
    a, e, i = v[0], v[1], v[2]
    if not all(math.isfinite(x) for x in v):
        raise XnavError(f"{where}: the elements must be finite numbers (got {list(v)})")
    if not (a > 6400 and 0 <= e < 1 and a * (1 - e) > R_SURFACE_KM and a * (1 + e) < 2e6):
        raise XnavError(f"{where}: a_km = {a} and e = {e} do not describe an Earth orbit "
                        f"(need 0 <= e < 1, perigee a(1-e) > {R_SURFACE_KM:g} km, apogee below "
                        "2e6 km)")
    if not 0 <= i <= 180:
        raise XnavError(f"{where}: i_deg = {i} must be in [0, 180]")
    if not all(-360 <= x <= 360 for x in v[3:]):
        raise XnavError(f"{where}: raan_deg, argp_deg and M_deg must be in [-360, 360] "
                        f"(got {v[3]}, {v[4]}, {v[5]})")


#: The Earth's equatorial radius, km: a perigee below it is underground.
R_SURFACE_KM = 6378.137


def force_model_from_table(table, where: str) -> dict:
    """A ``[force_model]`` table checked against :class:`~xnav.orbit.propagator.ForceModel`:
    known fields, each of its field's type (bool, int, finite number, string), and
    ``ForceModel.validate``. Returns the table as a dict."""
    import dataclasses

    from xnav.orbit.propagator import ForceModel

    if not isinstance(table, dict):
        raise XnavError(f"{where}: must be a table of ForceModel fields")
    fields = {f.name: f for f in dataclasses.fields(ForceModel)}
    for k, v in table.items():
        if k not in fields:
            raise XnavError(f"{where}: unknown field {k!r} (known: {', '.join(fields)})")
        d = fields[k].default
        if isinstance(d, bool):
            ok = isinstance(v, bool)
        elif isinstance(d, int):
            ok = type(v) is int and (k != "gravity_degree" or 0 <= v <= 360)
        elif isinstance(d, float) or k in ("area_m2", "mass_kg"):
            ok = type(v) in (int, float) and math.isfinite(v)
        elif k == "gravity_order":
            ok = type(v) is int
        else:  # strings (model names, file paths)
            ok = isinstance(v, str)
        if not ok:
            raise XnavError(f"{where}: {k} = {v!r} has the wrong type or value (the field's "
                            f"default is {d!r})")
    try:
        ForceModel(**table).validate(where)
    except TypeError as exc:
        raise XnavError(f"{where}: {exc}") from None
    return dict(table)


def _number(x, where, kind=float):
    """A TOML number as ``kind``: finite; an integer for ``int`` (no bool, no string)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise XnavError(f"{where}: expected a number, got {x!r}")
    if not math.isfinite(x) or (kind is int and x != int(x)):
        raise XnavError(f"{where}: expected a finite {'integer' if kind is int else 'number'}, "
                        f"got {x!r}")
    return kind(x)


def load_config(path) -> NavigationConfig:
    """Read and check a navigation TOML file (raises XnavError naming file and field)."""
    path = Path(path)
    data = read_toml(path, "configuration")
    return config_from_tables(data, str(path), base=path.parent)


def config_from_tables(data: dict, source: str, base: Path = Path(".")) -> NavigationConfig:
    for name, table in data.items():
        if name not in _TABLES:
            raise XnavError(f"{source}: unknown table [{name}] (known: {', '.join(_TABLES)})")
        if not isinstance(table, dict):
            raise XnavError(f"{source}: [{name}] must be a table")
        known = _TABLES[name]
        if known is not None:
            bad = sorted(set(table) - known)
            if bad:
                raise XnavError(f"{source}: [{name}] unknown key(s) {', '.join(bad)} "
                                f"(known: {', '.join(sorted(known))})")
    inputs = data.get("inputs", {})
    ev = inputs.get("events")
    if ev is None:
        raise XnavError(f"{source}: [inputs] events is required (a list of event files)")
    ev = [ev] if isinstance(ev, str) else ev
    if not (isinstance(ev, list) and ev and all(isinstance(p, str) and p for p in ev)):
        raise XnavError(f"{source}: [inputs] events must be a file name or a list of file names")
    if "par" not in inputs:
        raise XnavError(f"{source}: [inputs] par is required (the pulsar's .par file)")
    for key in ("par", "orbit"):
        if key in inputs and not (isinstance(inputs[key], str) and (inputs[key] or key == "orbit")):
            raise XnavError(f"{source}: [inputs] {key} must be a file name (a string)")
    cfg = NavigationConfig(source=source, events=[base / p for p in ev], par=base / inputs["par"],
                           orbit=base / inputs["orbit"] if inputs.get("orbit") else None)
    prior = data.get("prior", {})
    cfg.epoch = prior.get("epoch")
    if cfg.epoch is not None:
        from xnav.time import parse_epoch

        if not isinstance(cfg.epoch, str):
            raise XnavError(f"{source} [prior] epoch must be a string, e.g. "
                            "\"2017-09-05T07:59:00\" (UTC) or \"MJD 57999.33\"")
        try:
            day, _ = parse_epoch(cfg.epoch, "UTC")
        except XnavError as exc:
            raise XnavError(f"{source} [prior] epoch: {exc}") from None
        if not 0 <= day <= 100_000:
            raise XnavError(f"{source} [prior] epoch {cfg.epoch!r} is not a plausible date")
    if any(k in prior for k in ELEMENT_KEYS):
        cfg.elements = elements_from_table(prior, f"{source} [prior]")
    cfg.force_model = force_model_from_table(data.get("force_model", {}), f"{source} [force_model]")
    prop = data.get("propagation", {})
    cfg.step_s = _number(prop.get("step_s", 60.0), f"{source} [propagation] step_s")
    from xnav.orbit.batch import METHODS as _PROPAGATOR_METHODS

    METHODS = (*_PROPAGATOR_METHODS, "interpolated")
    cfg.batch = prop.get("batch", "exact")
    if not (isinstance(cfg.batch, str) and cfg.batch in METHODS):
        raise XnavError(f"{source} [propagation] batch = {cfg.batch!r}: expected one of "
                        f"{', '.join(repr(m) for m in METHODS)}")
    g = data.get("grid", {})
    default = Grid.paper()
    lo, hi, st = default.lo.copy(), default.hi.copy(), default.step.copy()
    for k, key in enumerate(GRID_KEYS):
        if key in g:
            v = g[key]
            if not (isinstance(v, list) and len(v) == 3):
                raise XnavError(f"{source} [grid] {key}: expected [min, max, step]")
            v = [_number(x, f"{source} [grid] {key}") for x in v]
            if not (v[0] <= v[1] and v[2] > 0):
                raise XnavError(f"{source} [grid] {key}: need min <= max and step > 0, got {v}")
            fac = 1.0 if key in ("a_m", "e") else math.pi / 180
            lo[k], hi[k], st[k] = (x * fac for x in v)
    e_mode = g.get("e_mode", "clip")
    if not (isinstance(e_mode, str) and e_mode in E_MODES):
        raise XnavError(f"{source} [grid] e_mode = {e_mode!r}: expected one of "
                        f"{', '.join(repr(m) for m in E_MODES)}")
    cfg.grid = Grid(lo, hi, st, e_mode=e_mode)
    s = data.get("statistic", {})
    if not isinstance(s.get("kind", "chi2"), str):
        raise XnavError(f"{source} [statistic] kind must be a string (chi2, z2 or htest)")
    try:
        cfg.statistic = Statistic(s.get("kind", "chi2"),
                                  _number(s.get("n_bins", 50), f"{source} [statistic] n_bins", int),
                                  _number(s.get("n_harmonics", 2), f"{source} [statistic] n_harmonics", int))
    except XnavError as exc:
        raise XnavError(f"{source} [statistic]: {exc}") from None
    nav = data.get("navigation", {})
    cfg.bootstrap = _number(nav.get("bootstrap", 10), f"{source} [navigation] bootstrap", int)
    cfg.max_iterations = _number(nav.get("max_iterations", 8), f"{source} [navigation] max_iterations", int)
    cfg.seed = _number(nav.get("seed", 1), f"{source} [navigation] seed", int)
    cfg.tolerance = _number(nav.get("tolerance", 1e-6), f"{source} [navigation] tolerance")
    cfg.engine_memory_gb = _number(nav.get("engine_memory_gb", 2.0),
                                   f"{source} [navigation] engine_memory_gb")
    cfg.pattern_moves = nav.get("pattern_moves", False)
    if not isinstance(cfg.pattern_moves, bool):
        raise XnavError(f"{source} [navigation] pattern_moves = {cfg.pattern_moves!r}: expected "
                        "true or false")
    if cfg.bootstrap < 2:
        raise XnavError(f"{source} [navigation] bootstrap = {cfg.bootstrap}: need >= 2 replicates for an error")
    if cfg.max_iterations < 0:
        raise XnavError(f"{source} [navigation] max_iterations must be >= 0 (0: one pass at "
                        "the prior, the paper's method)")
    if not (cfg.step_s > 0):
        raise XnavError(f"{source} [propagation] step_s must be > 0")
    if cfg.seed < 0:
        raise XnavError(f"{source} [navigation] seed = {cfg.seed}: must be >= 0")
    if not cfg.tolerance > 0:
        raise XnavError(f"{source} [navigation] tolerance = {cfg.tolerance}: must be > 0")
    if not (math.isfinite(cfg.engine_memory_gb) and cfg.engine_memory_gb > 0):
        raise XnavError(f"{source} [navigation] engine_memory_gb = {cfg.engine_memory_gb}: must "
                        "be > 0 (GB of photon engines kept in memory between scans, 8 bytes a "
                        "photon; engines beyond it are rebuilt for each scan)")
    return cfg


def apply_overrides(cfg: NavigationConfig, *, events=None, prior=None, par=None,
                    statistic=None, bootstrap=None) -> NavigationConfig:
    """Command-line overrides: ``prior`` is an orbit file, or 'a_km,e,i,raan,argp,M'."""
    cfg = replace(cfg)
    if events:
        cfg.events = [Path(p) for p in events]
    if par:
        cfg.par = Path(par)
    if prior:
        if Path(prior).exists():
            cfg.orbit, cfg.elements = Path(prior), None
        else:
            parts = prior.split(",")
            if len(parts) != 6:
                raise XnavError(f"--prior {prior!r}: give an orbit file or six comma-separated "
                                "elements a_km,e,i_deg,raan_deg,argp_deg,M_deg")
            cfg.elements = elements_from_table(dict(zip(ELEMENT_KEYS, parts)), "--prior")
    if statistic:
        cfg.statistic = Statistic(statistic, cfg.statistic.n_bins, cfg.statistic.n_harmonics)
    if bootstrap is not None:
        cfg.bootstrap = int(bootstrap)
    return cfg


def check_files(cfg: NavigationConfig) -> None:
    for p, what in [(p, "event file") for p in cfg.events] + [(cfg.par, "par file")] + (
            [(cfg.orbit, "orbit file")] if cfg.orbit else []):
        if not Path(p).is_file():
            raise XnavError(f"{cfg.source}: {what} {p} not found: fix the path in [inputs]")
    if cfg.elements is None and cfg.orbit is None:
        raise XnavError(f"{cfg.source}: no prior orbit: give the six elements in [prior] or "
                        "an orbit file in [inputs] orbit (or --prior)")
