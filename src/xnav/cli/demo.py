"""``xnav demo``: the whole navigation chain on an embedded default, printed against the truth.

Default: simulate (``xnav.simulate``) an Insight-HXMT LE observation of the Crab on the
paper's orbit (the last 12 hours before the paper's epoch 2017-09-05T07:59 UTC), start
from a prior off by known amounts inside the grid, and navigate the same photons twice:

1. the paper's recipe (``xnav.sepo``: one element at a time, the other five held, Gaussian
   fits, bootstrap SNR), printed in the paper's Table 4 layout against the truth. To
   finish in about a minute on two cores it uses a shorter span (12 h instead of 5 days),
   the paper's grid ranges with twice its steps, 4 bootstrap replicates and at most 2
   Gauss-Seidel passes (all stated on screen);
2. the joint estimate (``xnav.joint.estimate``: all six elements at once by
   Levenberg-Marquardt through the propagator's STM, sandwich covariance) from the same
   prior, on the photons and reference phases the recipe already computed, with a weak
   Gaussian prior on the state at t0 (default 30 km, 30 m/s per axis: over 12 h one
   pulsar leaves a position direction the photons do not fix, which the demo shows with
   the photons-only Cramer-Rao bound and a photons-only fit). Printed in the same layout,
   with the state error at t0 along the joint covariance's principal axes, the
   likelihood-ratio check and the Cramer-Rao bound of the same span
   (``xnav.joint.crlb``).

``--full`` runs the paper's 5 days, grid and 10 replicates (tens of minutes).

``--rxte`` runs the first version of the demo instead: it folds the real RXTE PCA
observation of PSR B1509-58 with the photon timing chain (event and orbit readers,
barycentric correction, par-file phase, folding statistics). The files are looked for in
a folder ``rxte_b1509`` of the shared data, which is searched for, in order, in
``$XNAV_SHARED_DATA`` (the ``data`` folder itself or the ``shared`` folder above it),
``./shared/data`` and ``../shared/data`` relative to the current directory, and
``../shared/data`` relative to the repository (or installed package). Without it the
command says what it needs and exits with status 2.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

from xnav.cli.common import command, parser, sigma_pair
from xnav.errors import XnavError

FOLDER = "rxte_b1509"
FILES = {"events": "B1509_RXTE_short.fits", "orbit": "FPorbit_Day6223",
         "par": "J1513-5908_PKS_alldata_white.par"}


def candidate_folders(env=None, cwd=None) -> list[Path]:
    """Where the shared data folder may be, most specific first."""
    env = os.environ if env is None else env
    cwd = Path.cwd() if cwd is None else Path(cwd)
    out = []
    if env.get("XNAV_SHARED_DATA"):
        base = Path(env["XNAV_SHARED_DATA"]).expanduser()
        out += [base, base / "data"]
    out += [cwd / "shared" / "data", cwd / ".." / "shared" / "data"]
    here = Path(__file__).resolve()
    # src/xnav/cli/demo.py -> repository root is parents[3]; site-packages/xnav/cli -> parents[2]
    for up in (3, 2):
        if len(here.parents) > up:
            out.append(here.parents[up] / ".." / "shared" / "data")
    seen, unique = set(), []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            unique.append(r)
    return unique


def find_data(env=None, cwd=None, folders=None) -> dict[str, Path]:
    """Paths of the three RXTE files, or XnavError naming what is needed and where."""
    tried = candidate_folders(env, cwd) if folders is None else [Path(f) for f in folders]
    for base in tried:
        folder = base / FOLDER
        paths = {k: folder / v for k, v in FILES.items()}
        if all(p.is_file() for p in paths.values()):
            return paths
    raise XnavError(
        f"the demo needs the RXTE PSR B1509-58 files {', '.join(FILES.values())} in a folder "
        f"'{FOLDER}' of the shared data (set XNAV_SHARED_DATA to the folder that contains "
        f"'{FOLDER}'); looked in: {', '.join(str(p) for p in tried)}")


def rxte_fold(args):
    """The first demo: fold the real RXTE PSR B1509-58 data and print the statistics."""
    from xnav.cli.fold import fold_statistics
    from xnav.cli.phase import timing_chain

    paths = find_data()
    chain_args = SimpleNamespace(events=str(paths["events"]), orbit=str(paths["orbit"]),
                                 par=str(paths["par"]), ephem=None, max_gap=600.0,
                                 grid_step=20.0, planets=False)
    chain = timing_chain(chain_args, "demo")
    stats = fold_statistics(chain.phase_frac, args.nbins)
    ev = chain.events
    prof = stats["profile"]
    peak = max(range(len(prof)), key=prof.__getitem__)
    h = stats["htest"]
    print(f"xnav demo: RXTE PCA, {chain.model.name} (PSR B1509-58), {stats['n_events']} events, "
          f"{ev.exposure:.0f} s, MJD {ev.mjdref + ev.span[0] / 86400:.4f}")
    print(f"  barycentric correction: DE421, grid error bound {chain.error_bound_ns:.3g} ns")
    print(f"  H-test     H = {h['H']:.1f} (m = {h['m']}), {h['sigma']:.1f} sigma, on the events "
          "inside the GTI (PINT 1.1.8 on all 25,828 events of the file: 727.8)")
    print(f"  chi2       {stats['chi2']:.1f} for {stats['chi2_dof']} dof ({args.nbins} bins), "
          f"log10 FAP {stats['log10_fap_chi2']:.1f}")
    print(f"  profile    {args.nbins} bins, peak in bin {peak} "
          f"(phase {(peak + 0.5) / args.nbins:.3f}), max/min = "
          f"{max(prof) / max(min(prof), 1.0):.2f}")
    print("             " + " ".join(str(int(x)) for x in prof))
    return 0


DEFAULT_OFFSET = "40,0,0.05,0,0,0.2"
#: 1-sigma of the joint fit's Gaussian prior on the state at t0, per axis (m, m/s): weak
#: (a ground-tracked orbit is known far better), larger than the default prior's offset
#: (24.5 km, 27 m/s in the state), so that the prior does not pretend to know the truth.
DEFAULT_PRIOR_SIGMA = "30000,30"
PAPER_EPOCH = "2017-09-05T07:59:00"
PAPER_ELEMENTS_KM_DEG = (6922.8781, 0.00181017, 42.9715, 207.0229, 116.9049, 22.5215)
#: The joint statistic: template-free Z^2 with 16 harmonics (docs/benchmarks.md: within
#: 1.17 of the bound on every axis on the Crab, where 8 harmonics lose up to 1.65), 10 s chunks.
JOINT_HARMONICS = 16
JOINT_CHUNK_S = 10.0


def _offset(text):
    try:
        off = [float(x) for x in text.split(",")]
    except ValueError:
        off = []
    if len(off) != 6:
        raise XnavError(f"--offset {text!r}: give six numbers a_m,e,i_deg,raan_deg,"
                        "argp_deg,M_deg")
    return off


def navigation_demo(args, say=print) -> dict:
    """Simulate, run the paper's recipe and the joint fit on the same photons, print the
    answer at a glance (at most 25 lines) and write the report with everything else;
    returns ``{"truth", "sepo", "joint", "demo", "report"}`` (SI units; ``joint``: see
    :func:`joint_navigation`; ``demo``: the JSON written beside the report, as a dict)."""
    import json
    import math
    import tempfile
    import time

    import numpy as np

    from xnav.report.html import check_output, write_report
    from xnav.report.sepo_table import table
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.result import build_result, dumps, provenance, report_keys
    from xnav.simulate import instruments as instr_mod
    from xnav.simulate.scenario import Scenario, run_scenario

    off = _offset(args.offset)
    prior_sigma = sigma_pair(args.prior_sigma, "--prior-sigma")
    out_dir = Path(args.out)
    check_output(out_dir, "--out")
    full = args.full
    start = "2017-08-31T10:00:00" if full else (args.start or "2017-09-04T20:00:00")
    elements = PAPER_ELEMENTS_KM_DEG
    grid_steps = 1.0 if full else 2.0
    boot = 10 if full else 4
    iters = (4 if full else 2) if args.passes is None else args.passes
    span = ("the paper's 5 days" if full else
            ("12 h, not the paper's 5 days: --full for those" if not args.start
             else "shorter than the paper's 5 days"))
    log = []            # the full printout: into the report

    def detail(text=""):
        log.extend(str(text).splitlines() or [""])

    def both(text):
        detail(text)
        say(text)

    both(f"xnav demo: Insight-HXMT LE, Crab, {start} to {PAPER_EPOCH} UTC on the paper's "
         f"orbit ({span}); seed {args.seed}")
    detail(f"  grid: the paper's Table 3 ranges, steps x{grid_steps:g}; {boot} bootstrap "
           "replicates; " + (f"at most {iters} Gauss-Seidel passes" if iters else
                             "one pass at the prior (the paper's method)") + "; chi2 with 50 bins")
    detail(f"  prior = truth + (a {off[0]:g} m, e {off[1]:g}, i {off[2]:g} deg, raan {off[3]:g} deg, "
           f"argp {off[4]:g} deg, M {off[5]:g} deg)")
    t_all = time.perf_counter()
    walls = {}
    with tempfile.TemporaryDirectory(prefix="xnav-demo-") as tmp:
        scn = Scenario(instruments=[instr_mod.get_instrument("LE")], start=start,
                       end="2017-09-05T08:00:00", epoch=PAPER_EPOCH, elements_km_deg=elements,
                       seed=args.seed)
        t = time.perf_counter()
        summary = run_scenario(scn, tmp, progress=False)
        walls["simulate"] = time.perf_counter() - t
        keys = ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "M_deg")
        prior = {k: el + d for k, el, d in zip(keys, elements, (off[0] / 1e3, *off[1:]))}
        lo = {"a_m": (-200, 200, 20), "e": (-0.0018, 0.0182, 0.001), "i_deg": (-0.5, 0.5, 0.05),
              "raan_deg": (-1, 1, 0.1), "argp_deg": (-1, 1, 0.1), "M_deg": (-1, 1, 0.1)}
        grid = {k: [v[0], v[1], v[2] * grid_steps] for k, v in lo.items()}
        cfg = config_from_tables({
            "inputs": {"events": [str(Path(tmp) / "le_evt.fits")], "par": str(Path(tmp) / "pulsar.par")},
            "prior": {"epoch": PAPER_EPOCH, **prior}, "grid": grid,
            "navigation": {"bootstrap": boot, "max_iterations": iters, "seed": args.seed}},
            "demo")
        prep = prepare(cfg)
        n_events = int(prep.times[0].size)
        detail(f"  simulated {n_events} LE events in {walls['simulate']:.0f} s; navigating ...")
        t = time.perf_counter()
        from xnav.cli.navigate import progress_bar

        bar, update = progress_bar(not args.no_progress, "SEPO candidates")
        try:
            outcome = prep.run(progress=update)
        finally:
            if bar is not None:
                bar.close()
        tr = summary.get("true_elements", {}) if isinstance(summary, dict) else {}
        truth = np.array([tr.get("a_m", elements[0] * 1e3), tr.get("e", elements[1]),
                          tr.get("i_rad", math.radians(elements[2])),
                          tr.get("raan_rad", math.radians(elements[3])),
                          tr.get("argp_rad", math.radians(elements[4])),
                          tr.get("M_rad", math.radians(elements[5]))])
        walls["recipe"] = time.perf_counter() - t
        result = build_result(outcome, settings=cfg.settings(), hashes=prep.hashes,
                              mjdref=prep.mjdref, t0=prep.t0, truth=truth,
                              extra=report_keys(prep, {"prior orbit": outcome.prior,
                                                       "solution": outcome.estimate}))
        detail(f"  navigated in {walls['recipe']:.0f} s; engine: {outcome.engine_info}")
        detail("")
        detail("The paper's recipe (xnav.sepo: one element at a time, the other five held)")
        detail(table(result, against="truth"))
        detail("  paper (LE, 5 days) 3-sigma errors: a 11.75 m, e 1.03e-3, i 0.02, raan 0.06, "
               "argp 0.09, M 0.09 deg")
        detail("  bootstrap spread of the fitted optima (1 sigma): " + ", ".join(
            f"{k} {v:.3g}" for k, v in result.get("combined_bootstrap_sigma", {}).items()))
        detail("")
        t = time.perf_counter()
        joint = joint_navigation(prep, truth, prior_sigma, scn)
        joint["wall_s"] = walls["joint"] = time.perf_counter() - t
        detail(format_joint(joint))
        jres = joint.get("result")
        if jres is not None:
            jres.update(report_keys(prep, {"solution": joint["estimate"]}))
        walls["total"] = time.perf_counter() - t_all
        detail(f"  total {walls['total']:.0f} s")
        truth_text = (Path(tmp) / "truth.json").read_text()
    doc = {"xnav_result": "demo", "version": 1, "sepo": result, "joint": jres,
           "bound": _bound_json(joint.get("crlb")),
           "truth": {"elements": truth.tolist(),
                     "source": "the demo's own simulation (truth.json beside the report)"},
           "prior_sigma": list(prior_sigma), "offset": off, "wall_s": walls, "log": log,
           "provenance": provenance()}
    text = dumps(_plain(doc))
    doc = json.loads(text)
    out_dir.mkdir(exist_ok=True)
    from xnav.io.atomic import atomic_output as atomic

    with atomic(out_dir / "truth.json") as tmp_path:
        Path(tmp_path).write_text(truth_text)
    with atomic(out_dir / "result.json") as tmp_path:
        Path(tmp_path).write_text(text)
    report = write_report(doc, out_dir / "report.html",
                          sources={"result.json": (str(out_dir / "result.json"),
                                                   hashlib_sha256(text))})
    for line in glance(doc, walls, n_events):
        say(line)
    say(f"report: {report.resolve()}")
    say("  (beside it: result.json, for xnav report, and the simulation's truth.json)")
    return {"truth": truth, "sepo": result, "joint": joint, "demo": doc, "report": report}


def _plain(x):
    """numpy arrays and scalars -> lists and floats, recursively (for the JSON)."""
    import numpy as np

    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def hashlib_sha256(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


def _bound_json(b) -> dict | None:
    """The bound with the prior, for the report: its state covariance at t0 (SI)."""
    if not b or "error" in b:
        return {"error": b["error"]} if b else None
    wp = b["with_prior"]
    return {"label": "Cramer-Rao bound", "state_covariance": wp["state_covariance"],
            "element_sigma": wp["element_sigma"], "exposure_s": b["exposure_s"],
            "photons_only_position_axes_m": b["photons_only"]["position_axes"],
            "note": "the same span and prior, at the truth"}


def glance(doc: dict, walls: dict, n_events: int) -> list[str]:
    """The demo's answer in a few lines, from the JSON it writes (the report's numbers)."""
    import numpy as np

    from xnav.report.html import model, summary, verdict

    rep = model(doc, source="the demo's result")
    rows = {r["key"]: r for r in summary(rep)}
    name = rep.pulsar[0] if rep.pulsar else "the pulsar"
    lines = [f"  {n_events:,} LE events simulated in {walls['simulate']:.0f} s; recipe "
             f"{walls['recipe']:.0f} s, joint {walls['joint']:.0f} s (total {walls['total']:.0f} s)"]

    def err(r):
        return (f"|dr| {r['dr_m'] / 1e3:7.3f} km, |dv| {r['dv_m_s']:7.3f} m/s"
                if "dr_m" in r else "no state")

    def s3(r):
        sd = r.get("sigma_state")
        if sd is None or not np.all(np.isfinite(sd)):
            return "3-sigma unknown (a fit failed)"
        return ("3-sigma x,y,z " + ", ".join(f"{3 * v / 1e3:.3g}" for v in sd[:3]) + " km; "
                "vx,vy,vz " + ", ".join(f"{3 * v:.3g}" for v in sd[3:]) + " m/s")

    if "prior" in rows:
        lines.append(f"prior:  {err(rows['prior'])} from the truth (the starting orbit)")
    for key, what in (("recipe", "recipe"), ("joint", "joint")):
        r = rows.get(key)
        if r is None:
            lines.append(f"{what}: no estimate: see the report")
            continue
        lines.append(f"{what + ':':<8}{err(r)}; quoted {s3(r)}" if key == "recipe"
                     else f"{what + ':':<8}{err(r)}; {s3(r)}")
    b = rows.get("bound")
    if b is not None:
        lines.append(f"bound:  {s3(b)} (Cramer-Rao, same span and prior, at the truth)")
    j = rows.get("joint")
    if j is not None and j.get("axes"):
        w = j["axes"][0]
        bw = b["axes"][0]["sigma"] if b is not None and b.get("axes") else None
        lines.append(f"weak axis: {3 * w['sigma'] / 1e3:.3g} km (3 sigma, joint) at "
                     f"{w.get('angle_deg', float('nan')):.1f} deg to the {name} direction; error "
                     f"along it {w['error'] / 1e3:.3g} km" + (f"; bound {3 * bw / 1e3:.3g} km"
                                                              if bw else ""))
    lines.append(verdict(rep))
    return lines


def joint_navigation(prep, truth_elements, prior_sigma, scn=None) -> dict:
    """The joint fit (:mod:`xnav.joint.estimate`) on the photons of ``prep`` (the recipe's
    :class:`xnav.sepo.pipeline.Prepared`, after ``run``: its event times, its reference
    orbit and the photons' phases on it, its barycentric geometry ``u`` and frequency),
    started from the same prior elements, with a Gaussian prior of ``prior_sigma`` =
    (m, m/s) per axis on the state at t0 centred on the prior orbit; and, for comparison,
    the same fit with the photons only, and (with ``scn``) the Cramer-Rao bound of the
    scenario's span at the truth (:mod:`xnav.joint.crlb`), photons only and with the prior.

    Returns a dict in SI units (elements m, -, rad): ``estimate``, ``sigma`` (sandwich),
    ``error`` (estimate - truth), ``state``/``state_error``/``state_covariance`` at t0,
    ``position_axes``/``velocity_axes`` (1-sigma, directions, the error along each),
    ``weak_axis``, ``chi2_state`` (6-d, linearised), ``likelihood_ratio`` (2 [L(estimate)
    - L(truth)], parametrisation-free), ``status``/``message``/``success``, ``photons_only``
    and ``crlb`` (None where not computed, with the reason).
    """
    import numpy as np
    from scipy.stats import chi2 as chi2_dist

    from xnav.fisher import principal_axes
    from xnav.joint import estimate as est
    from xnav.orbit.elements import Elements, element_difference, elements_to_state

    if prep.reference is None or not prep.phases:
        raise XnavError("joint_navigation: run the recipe first (prep.run()): it phases the "
                        "photons with the prior orbit")
    truth_elements = np.asarray(truth_elements, float)
    model, mjdref = prep.model, prep.mjdref
    direction = np.asarray(model.direction(mjdref, np.array([prep.t0])), float).reshape(3)
    geo = prep.geometry()
    stat = est.JointStatistic("z2", JOINT_HARMONICS)
    # The reference orbit is the recipe's (60 s samples, cubic Hermite); the fit's model
    # orbit is quintic Hermite on the same 60 s nodes. At the prior they differ by at
    # most 0.32 m over the 12 h (measured): 1.1 ns of delay, 3.6e-8 Crab cycles, against
    # joint sigmas of kilometres: no need to resample the reference.
    sets = [est.compress(est.PhotonSet(t, ph, prep.reference, geo.u, geo.frequency, mjdref,
                                       name, direction=direction), stat, JOINT_CHUNK_S)
            for name, t, ph in zip(prep.names, prep.times, prep.phases) if t.size]
    r_t, v_t = elements_to_state(Elements.from_array(truth_elements))
    truth_state = np.concatenate([r_t, v_t])
    r_p, v_p = elements_to_state(Elements.from_array(prep.prior))
    prior_state = np.concatenate([r_p, v_p])
    sr, sv = prior_sigma
    c_prior = np.diag([sr ** 2] * 3 + [sv ** 2] * 3)
    perr = prior_state - truth_state
    out = {"statistic": stat.describe(), "chunk_s": JOINT_CHUNK_S, "pulsar": model.name,
           "direction": direction, "n_photons": int(sum(s.total for s in sets)),
           "n_chunks": int(sum(s.t_centre.size for s in sets)),
           "prior_sigma": (sr, sv), "prior_state": prior_state, "truth_state": truth_state,
           "truth": truth_elements, "prior_state_error": perr,
           "chi2_prior": float(perr @ np.linalg.solve(c_prior, perr))}

    def fit(prior):
        prob = est.JointProblem(sets, stat, mjdref, prep.t0, force=prep.force, prior=prior)
        try:
            res = est.joint_fit_staged(prob, prep.prior)
        except (np.linalg.LinAlgError, XnavError) as exc:
            return prob, None, f"failed: {type(exc).__name__}: {exc}"
        return prob, res, res.message

    # the photons alone: shows what they fix and what they leave (the weak direction)
    _, res0, msg0 = fit(None)
    out["photons_only"] = {"success": False, "status": -1, "message": msg0}
    if res0 is not None:
        out["photons_only"].update(success=bool(res0.success), status=int(res0.status),
                                   nit=int(res0.nit), state_error=res0.state - truth_state,
                                   weak_axis=res0.weak_axis([direction], [model.name]))

    prob, res, msg = fit(est.Prior(prior_state, c_prior))
    out.update(success=False, status=-1, message=msg)
    if res is not None:
        err_state = res.state - truth_state
        cov = res.state_covariance
        axes = {"position_axes": None, "velocity_axes": None}
        for key, sl in (("position_axes", slice(0, 3)), ("velocity_axes", slice(3, 6))):
            if not np.all(np.isfinite(cov[sl, sl])):
                continue
            ax, vec = principal_axes(cov[sl, sl])
            along = err_state[sl] @ vec
            axes[key] = [{"sigma": float(s), "direction": vec[:, k], "error": float(along[k]),
                          "angle_to_pulsar_deg": float(np.degrees(np.arccos(
                              min(1.0, abs(float(vec[:, k] @ direction))))))}
                         for k, s in enumerate(ax)]
        try:
            chi2_state = float(err_state @ np.linalg.solve(cov, err_state))
        except np.linalg.LinAlgError:
            chi2_state = float("inf")
        lr = 2.0 * (res.value - prob.evaluate(prob.internal(truth_elements)).value)
        out.update({
            "success": bool(res.success), "status": int(res.status), "message": res.message,
            "nit": int(res.nit), "nfev": int(res.nfev), "propagations": int(prob.nprop),
            "kappa": res.kappa, "estimate": res.x, "sigma": res.sigma,
            "covariance": res.covariance, "error": element_difference(res.x, truth_elements),
            "state": res.state, "state_error": err_state, "state_covariance": cov,
            "weak_axis": res.weak_axis([direction], [model.name]),
            "chi2_state": chi2_state, "likelihood_ratio": float(lr),
            "likelihood_ratio_p": float(chi2_dist.sf(lr, 6)), **axes})
        from xnav.time import format_epoch, to_mjd

        out["result"] = {
            "xnav_result": "joint", "version": 1,
            "epoch_t0": {"utc": format_epoch(mjdref, prep.t0),
                         "mjd_tt": float(to_mjd(mjdref, prep.t0)), "mjdref": int(mjdref),
                         "t_tt_s": float(prep.t0)},
            "statistic_kind": stat.describe(), "pulsar": model.name,
            "n_events": {s.name: int(s.total) for s in sets},
            "prior_elements": np.asarray(prep.prior).tolist(),
            "start_elements": np.asarray(prep.prior).tolist(),
            "prior": {"source": "the demo's Gaussian prior about the prior orbit",
                      "sigma_position_m": [sr] * 3, "sigma_velocity_m_s": [sv] * 3},
            "settings": {"harmonics": JOINT_HARMONICS, "chunk_s": JOINT_CHUNK_S,
                         "prior_sigma": [sr, sv]},
            "input_sha256": prep.hashes,
            "likelihood_ratio": float(lr), "likelihood_ratio_p": float(chi2_dist.sf(lr, 6)),
            **res.as_dict([direction], [model.name])}
    out["crlb"] = None if scn is None else _bound(scn, prep, c_prior)
    return out


def _bound(scn, prep, c_prior) -> dict:
    """Cramer-Rao bound of the scenario's span at the truth: photons only and with the prior."""
    from xnav.joint import crlb

    try:
        part = crlb.scenario_partials(scn)
        _, t0, t1, _ = scn.times()
        track = crlb.pulsar_track(scn, part, prep.ephemeris, span=(t0, t1))
        alone = crlb.scenario_bound([track], part)
        with_prior = crlb.scenario_bound([track], part, prior_state_covariance=c_prior)
    except XnavError as exc:
        return {"error": str(exc)}
    return {"photons_only": {"weak_axis": alone.weak_axis(), "element_sigma": alone.element_sigma,
                             "position_axes": _axes(alone.state_covariance[:3, :3])},
            "with_prior": {"weak_axis": with_prior.weak_axis(),
                           "element_sigma": with_prior.element_sigma,
                           "state_covariance": with_prior.state_covariance,
                           "position_axes": _axes(with_prior.state_covariance[:3, :3]),
                           "velocity_axes": _axes(with_prior.state_covariance[3:, 3:])},
            "exposure_s": sum(i.exposure_s for i in track.instruments)}


def _axes(cov3):
    """1-sigma principal semi-axes of a 3x3 covariance; infinite where it is not finite
    (a bound with a direction the photons do not constrain at all)."""
    import numpy as np

    from xnav.fisher import principal_axes

    if not np.all(np.isfinite(cov3)):
        return np.full(3, np.inf)
    return principal_axes(cov3)[0]


def _elements_row(label, what, values):
    """One row of the paper's Table 4 layout (xnav.report.sepo_table), SI values."""
    from xnav.report.sepo_table import SCALE
    from xnav.sepo.scan import DISPLAY, ELEMENTS

    cells = []
    for k, n in enumerate(ELEMENTS):
        v = None if values is None else float(values[k])
        cells.append("      -" if v is None else f"{v * DISPLAY[n][1] * SCALE[k]:9.4g}")
    return f"{label:<14}{what:<18}" + "".join(f"{c:>11}" for c in cells)


def _km(x):
    return f"{x / 1e3:.3g} km" if abs(x) < float("inf") else "infinite"


def format_joint(j: dict) -> str:
    """The joint block of the demo: same layout as the recipe's table, then the state."""
    import math

    import numpy as np

    from xnav.report.sepo_table import HEAD, UNITS

    name = j["pulsar"]
    sr, sv = j["prior_sigma"]
    pe = j["prior_state_error"]
    head = (f"The joint estimate (xnav.joint: all six elements at once, Levenberg-Marquardt "
            f"through the STM), same photons, same prior; {j['statistic']}, "
            f"{j['chunk_s']:g} s chunks ({j['n_chunks']} chunks)")
    lines = [head]
    b = j.get("crlb")
    if b and "error" not in b:
        w = b["photons_only"]["weak_axis"]
        ang = w["angle_to_pulsar_deg"].get(name)
        lines.append(f"  photons alone: Cramer-Rao bound (at the truth, {b['exposure_s']:.0f} s of "
                     "good time) 1-sigma position axes at t0 "
                     + ", ".join(_km(x) for x in b["photons_only"]["position_axes"])
                     + (f"; the largest (weak) one at {ang:.1f} deg to the {name} direction"
                        if ang is not None else ""))
    elif b:
        lines.append(f"  Cramer-Rao bound: not computed: {b['error']}")
    po = j["photons_only"]
    if po.get("weak_axis"):
        lines.append(f"  photons-only joint fit: {po['message']} (status {po['status']}); "
                     f"|dr| = {_km(float(np.linalg.norm(po['state_error'][:3])))} from the "
                     f"truth, weak axis {_km(po['weak_axis']['sigma_m'])}")
    else:
        lines.append(f"  photons-only joint fit: {po['message']}")
    lines.append(f"  so the fit adds a Gaussian prior on the state at t0, centred on the prior "
                 f"orbit: {sr / 1e3:g} km and {sv:g} m/s (1 sigma) per axis, weak, as from ground "
                 f"tracking; the prior orbit is {_km(float(np.linalg.norm(pe[:3])))}, "
                 f"{float(np.linalg.norm(pe[3:])):.3g} m/s from the truth (chi2 "
                 f"{j['chi2_prior']:.2f} for 6 dof under that prior)")
    if j.get("estimate") is None:
        lines.append(f"  joint fit with the prior: {j['message']}: NO JOINT ESTIMATE")
        return "\n".join(lines)
    conv = "converged" if j["success"] else "NOT CONVERGED"
    lines.append(f"  fit with the prior: {conv} (status {j['status']}: {j['message']}); "
                 f"{j['nit']} iterations, {j['propagations']} STM propagations, kappa "
                 + ", ".join(f"{k} {v:.3f}" for k, v in j["kappa"].items())
                 + (f"; {j['wall_s']:.0f} s" if "wall_s" in j else ""))
    lines.append("")
    lines.append(f"{'Payload':<14}{'':<18}" + "".join(f"{h:>11}" for h in HEAD))
    lines.append(f"{'':<14}{'':<18}" + "".join(f"{u:>11}" for u in UNITS))
    label = "+".join(str(k) for k in j["kappa"]) + " joint"
    sig = np.asarray(j["sigma"])
    lines.append(_elements_row(label, "error vs truth", j["error"]))
    lines.append(_elements_row("", "error (1 sigma)", sig))
    lines.append(_elements_row("", "error (3 sigma)", 3 * sig))
    z = np.asarray(j["error"]) / sig
    lines.append(f"{'':<14}{'error / sigma':<18}" + "".join(f"{x:>11.2f}" for x in z))
    lines.append("")
    sd = np.sqrt(np.diag(j["state_covariance"]))
    lines.append("3-sigma state errors at t0 (GCRS): x, y, z = "
                 + ", ".join(f"{3 * v / 1e3:.3f}" for v in sd[:3]) + " km; vx, vy, vz = "
                 + ", ".join(f"{3 * v:.3f}" for v in sd[3:]) + " m/s")
    de = j["state_error"]
    lines.append(f"state error vs truth at t0: |dr| = {float(np.linalg.norm(de[:3])) / 1e3:.3f} km, "
                 f"|dv| = {float(np.linalg.norm(de[3:])):.3f} m/s")
    pa, va = j["position_axes"], j["velocity_axes"]
    if pa is None or va is None:
        lines.append("the joint state covariance is not finite: no principal axes")
        return "\n".join(lines)
    lines.append("position principal axes (1 sigma): " + ", ".join(
        f"{a['sigma'] / 1e3:.3g} km ({a['angle_to_pulsar_deg']:.1f} deg to {name})"
        for a in pa))
    lines.append("  error along them: " + ", ".join(
        f"{a['error'] / 1e3:.3g} km ({a['error'] / a['sigma']:.2f} sigma)" for a in pa))
    lines.append("velocity principal axes (1 sigma): " + ", ".join(
        f"{a['sigma']:.3g} m/s" for a in va) + "; error along them: " + ", ".join(
        f"{a['error']:.3g} m/s ({a['error'] / a['sigma']:.2f} sigma)" for a in va))
    lines.append(f"weak axis: {_km(j['weak_axis']['sigma_m'])}, "
                 f"{j['weak_axis']['angle_to_pulsar_deg'].get(name, math.nan):.1f} deg to the "
                 f"{name} direction")
    lines.append(f"chi2 of the state error against the joint covariance: {j['chi2_state']:.3g} "
                 f"for 6 dof (linearised at the estimate); likelihood ratio 2[L(estimate) - "
                 f"L(truth)] = {j['likelihood_ratio']:.3g} for 6 dof (p = "
                 f"{j['likelihood_ratio_p']:.2g}; no linearisation)")
    if j["chi2_state"] > 3 * max(j["likelihood_ratio"], 6.0):
        lines.append("  the two disagree: over an error of tens of km along the weak axis the "
                     "log-likelihood is not quadratic in the elements, so the Gaussian ellipsoid "
                     "at the estimate is too thin on its tightest axes; the likelihood ratio "
                     "does not linearise")
    if b and "error" not in b:
        wp = b["with_prior"]
        lines.append(_elements_row("Cramer-Rao", "bound (1 sigma)", wp["element_sigma"])
                     + "   (same span and prior, at the truth)")
        lines.append("  bound, position axes: " + ", ".join(_km(x) for x in wp["position_axes"])
                     + "; velocity axes: " + ", ".join(f"{x:.3g} m/s" for x in wp["velocity_axes"]))
    return "\n".join(lines)


def build_parser():
    p = parser("demo", "simulate an Insight-HXMT LE Crab observation and navigate it (the "
                       "paper's SEPO recipe and the joint estimate)")
    p.add_argument("--full", action="store_true", help="the paper's 5 days, grid and 10 replicates")
    p.add_argument("--offset", default=DEFAULT_OFFSET, metavar="a_m,e,i,raan,argp,M",
                   help=f"prior minus truth (m, -, deg x4; default {DEFAULT_OFFSET})")
    p.add_argument("--prior-sigma", default=DEFAULT_PRIOR_SIGMA, metavar="R_M,V_M_S",
                   help="1-sigma per axis of the joint fit's Gaussian prior on the state at t0 "
                        f"(m, m/s; default {DEFAULT_PRIOR_SIGMA})")
    p.add_argument("--start", help="start of the simulated span (UTC; default 12 h before the epoch)")
    p.add_argument("--passes", type=int, metavar="N",
                   help="Gauss-Seidel passes (0: the paper's single pass at the prior)")
    p.add_argument("--seed", type=int, default=1, help="simulation and bootstrap seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", default="xnav-demo", metavar="DIR",
                   help="write report.html, result.json and truth.json into this folder "
                        "(created if missing; default ./xnav-demo)")
    p.add_argument("--rxte", action="store_true",
                   help="instead: fold the real RXTE PSR B1509-58 data (the first demo)")
    p.add_argument("--nbins", type=int, default=20, help="profile bins for --rxte (default 20)")
    return p


@command("demo")
def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.rxte:
        return rxte_fold(args)
    navigation_demo(args)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
