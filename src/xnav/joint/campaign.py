"""Monte-Carlo campaigns: simulate and navigate many independent observations, on Dask.

One *seed* is one observation: :func:`navigate_seed` runs the simulator on the scenario
with that seed (:func:`xnav.simulate.scenario.run_scenario`, the full chain: propagated
truth, ephemeris, screening, photons, FITS files), draws a prior state from
``N(truth, C_prior)`` with a seed of its own, phases the photons once with the prior
orbit (:func:`xnav.timing.barycentric.spacecraft_to_tdb`, the pulsar model), and runs the
joint fit (:mod:`xnav.joint.estimate`) with the prior as a Gaussian term, staged
(:func:`xnav.joint.estimate.joint_fit_staged`: spans of +-``first_span_h`` about the
epoch, doubled up to all photons; ``first_span_h = 0`` fits all photons at once). The prior is a
proper random prior (its centre is a draw about the truth), so the estimate's error
against its own covariance is a fair coverage test.

:func:`run_campaign` submits the seeds to a ``dask.distributed`` cluster (a
``LocalCluster`` of processes by default, or the scheduler at an address), writes one
JSON per finished seed into the output folder, atomically, and skips seeds whose JSON
is already there: a campaign killed half-way resumes where it stopped. A seed works in
a folder of its own inside the output folder (``.seed_NNNNN.XXXX.part``: the simulated
files, removed when the seed ends); an interrupted campaign (SIGINT, SIGTERM) closes its
cluster and removes those folders and any unfinished ``.part`` file, so the output
folder holds finished seeds only; after SIGKILL (nothing can clean up) the next run
removes them before it starts. Do not run two campaigns into one folder at once.
:func:`summarise` aggregates: bias, scatter, and the coverage of the 1, 2 and 3 sigma
ellipsoids (the fraction of seeds whose chi-square of the state error against the
quoted state covariance is below the chi-square quantile of 68.27, 95.45 and 99.73 %,
for 6 degrees of freedom (state) and 3 (position)).

With ``settings["sepo"]`` the paper's one-at-a-time recipe (the SEPO navigator,
:mod:`xnav.sepo`) also runs on the same events from the same prior, and the summary puts
its coverage beside the joint estimate's (its element errors taken as independent, as
the paper quotes them).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import time as _time
from functools import partial
from pathlib import Path

import numpy as np

from xnav.errors import XnavError
from xnav.io.jsonable import plain

COVERAGE_LEVELS = (1, 2, 3)
RESULT_PATTERN = "seed_{:05d}.json"


def coverage_quantiles(dof: int) -> dict:
    from scipy.special import erf
    from scipy.stats import chi2

    return {k: float(chi2.ppf(erf(k / math.sqrt(2.0)), dof)) for k in COVERAGE_LEVELS}


def default_settings() -> dict:
    return {"prior_position_m": 1000.0, "prior_velocity_m_s": 1.0, "statistic": "z2",
            "n_harmonics": 16, "n_bins": 50, "chunk_s": 10.0, "max_iter": 50,
            "gravity_degree": None, "sepo": False, "first_span_h": None}


# ------------------------------------------------------------------ one seed
def navigate_seed(tables: dict, source: str, seed: int, outdir: str, settings: dict) -> dict:
    """Simulate the scenario with ``seed``, navigate, write ``seed_NNNNN.json``; return it."""
    from xnav.interpolation import quintic_hermite
    from xnav.io.atomic import PART_SUFFIX
    from xnav.io.event_stream import open_event_stream
    from xnav.io.par import read_par
    from xnav.joint import estimate as est
    from xnav.joint.compression import compress_blocks
    from xnav.orbit.elements import Elements, elements_to_state, state_to_elements
    from xnav.orbit.partials import orbit_partials
    from xnav.orbit.propagator import ForceModel
    from xnav.simulate.scenario import run_scenario, scenario_from_tables
    from xnav.solar_system import Ephemeris
    from xnav.time import tt_to_tdb
    from xnav.trajectory import Trajectory

    clock = _time.perf_counter()
    scn = scenario_from_tables(tables, source)
    scn.seed = int(seed)
    scn.threads = 1
    mjdref, t0, t1, te = scn.times()
    truth_el = Elements.from_km_deg(*scn.elements_km_deg)
    r_t, v_t = elements_to_state(truth_el)
    truth_state = np.concatenate([r_t, v_t])
    sp, sv = float(settings["prior_position_m"]), float(settings["prior_velocity_m_s"])
    c_prior = np.diag([sp ** 2] * 3 + [sv ** 2] * 3)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9E1]))
    prior_state = truth_state + rng.normal(0.0, 1.0, 6) * np.sqrt(np.diag(c_prior))
    prior_el = state_to_elements(prior_state[:3], prior_state[3:]).as_array()
    fm = dict(scn.force_model)
    if settings.get("gravity_degree") is not None:
        fm.update(gravity_degree=int(settings["gravity_degree"]), gravity_order=None)
    force = ForceModel(**fm)
    eph = Ephemeris()
    # the seed's files in a folder of its own inside outdir (not /tmp: a 5-day seed is
    # GBs, and a killed run's leftovers are found and removed by the next run_campaign)
    with tempfile.TemporaryDirectory(prefix=f".seed_{int(seed):05d}.", suffix=PART_SUFFIX,
                                     dir=outdir) as tmp:
        truth = run_scenario(scn, tmp, progress=False)
        model = read_par(Path(tmp) / "pulsar.par")
        ref = orbit_partials(prior_el, mjdref, te, t0 - 120.0, t1 + 120.0, force=force)
        ts = np.arange(ref.t[0], ref.t[-1], 10.0)
        r10, v10 = quintic_hermite(ref.t, ref.r, ref.v, ref.acceleration, ts)
        ref_traj = Trajectory(mjdref, ts, r10, v10, source="prior orbit")

        def u(t, model=model):
            tdb = tt_to_tdb(mjdref, np.asarray(t, float))
            n = model.direction(mjdref, tdb).reshape(-1, 3)
            _, ve = eph.posvel("earth", mjdref, tdb)
            return n / 299792458.0 + ve / 299792458.0 ** 2

        def freq(t, model=model):
            return np.asarray(model.frequency(mjdref, tt_to_tdb(mjdref, np.asarray(t, float))),
                              float).reshape(-1)

        stat = est.JointStatistic(settings["statistic"], int(settings["n_harmonics"]),
                                  int(settings["n_bins"]))
        sets = []
        n_events = {}
        for inst in scn.instruments:
            # the event file read in blocks and phased with the prior orbit block by block
            # while compressing: no per-photon array (a 5-day LE seed has 1.6e8 photons)
            stream = open_event_stream(Path(tmp) / f"{inst.name.lower()}_evt.fits",
                                       require_local=True)
            n_events[inst.name] = int(stream.n_in_gti)
            if stream.n_in_gti == 0:
                continue
            ps = est.PhotonSet(None, None, ref_traj, u, freq, mjdref, inst.name,
                               direction=np.asarray(truth["pulsar"]["direction_icrs"]))
            sets.append(compress_blocks(ps, stat, stream.blocks(mjdref), float(settings["chunk_s"]),
                                        phase_of=partial(_reference_phase, mjdref=mjdref,
                                                         traj=ref_traj, model=model, eph=eph)))
        sepo = None
        if settings.get("sepo"):
            sepo = _sepo_one_at_a_time(tmp, scn, prior_el, fm, truth_el, truth_state)
    if not sets:
        raise XnavError(f"{source}: seed {seed}: no events in any instrument")
    return fit_and_record(sets, stat, mjdref, te, force, prior_state, c_prior, truth_el,
                          truth_state, np.asarray(truth["pulsar"]["direction_icrs"]),
                          model.name, n_events, settings, seed, source, outdir, clock,
                          sepo=sepo)


def fit_and_record(sets, stat, mjdref, te, force, prior_state, c_prior, truth_el, truth_state,
                   direction, pulsar_name, n_events, settings, seed, source, outdir, clock,
                   *, sepo=None, extra: dict | None = None, prior=None, log=None) -> dict:
    """The joint fit of compressed ``sets`` from the prior, its errors against the truth,
    written to ``seed_NNNNN.json`` (atomically); returns the record. Shared by
    :func:`navigate_seed` and the streamed observations of :mod:`xnav.joint.distributed`
    (``extra``: more entries for the record). ``prior``: the prior the fit uses (default:
    the Gaussian N(prior_state, c_prior) in the state; the streamed observations pass an
    :class:`xnav.joint.distributed.ElementPrior` drawn in elements). ``log``: the fit's
    progress lines (:func:`xnav.joint.fit.joint_fit`)."""
    from xnav.io.atomic import atomic_output
    from xnav.joint import estimate as est
    from xnav.orbit.elements import element_difference, state_to_elements

    prior_el = state_to_elements(prior_state[:3], prior_state[3:]).as_array()
    prior = est.Prior(prior_state, c_prior) if prior is None else prior
    prob = est.JointProblem(sets, stat, mjdref, te, force=force, prior=prior)
    span_h = settings.get("first_span_h")
    if span_h is None or span_h > 0:  # staged: +-span_h (None: from the prior), doubled
        res = est.joint_fit_staged(prob, prior_el,
                                   first_span_s=None if span_h is None else float(span_h) * 3600.0,
                                   max_iter=int(settings["max_iter"]), log=log)
    else:
        res = est.joint_fit(prob, prior_el, max_iter=int(settings["max_iter"]), log=log)
    err = res.state - truth_state
    cov = res.state_covariance
    chi2_state = float(err @ np.linalg.solve(cov, err))
    chi2_pos = float(err[:3] @ np.linalg.solve(cov[:3, :3], err[:3]))
    el_err = element_difference(res.x[:6], truth_el.as_array())
    chi2_el = float(el_err @ np.linalg.solve(res.covariance[:6, :6], el_err))
    # in the orbit frame (the form the fit quotes first: the weak axis is straight there)
    chi2_frame = float("nan")
    if res.coordinates == "orbit_frame":
        fr_err = res.theta[:6] - res.chart.from_state(truth_state)
        chi2_frame = float(fr_err @ np.linalg.solve(res.theta_covariance[:6, :6], fr_err))
    # 2 [L(estimate) - L(truth)]: the likelihood-ratio statistic, chi2(6) by Wilks'
    # theorem without the quadratic approximation (a km-sized weak axis bends the
    # Cartesian ellipsoid: the state chi-square then overstates the error)
    lr = 2.0 * (res.value - prob.evaluate(prob.internal(truth_el.as_array())).value)
    perr = prior_state - truth_state
    out = {
        "seed": int(seed), "scenario": source, "settings": settings,
        "success": res.success, "status": res.status, "message": res.message,
        "nit": res.nit, "nfev": res.nfev, "n_events": n_events,
        "truth_state": truth_state.tolist(), "prior_state": prior_state.tolist(),
        "prior_covariance": c_prior.tolist(),
        "estimate_state": res.state.tolist(), "state_error": err.tolist(),
        "state_covariance": cov.tolist(),
        "elements_truth": truth_el.as_array().tolist(), "elements_estimate": res.x.tolist(),
        "element_covariance": res.covariance.tolist(), "kappa": res.kappa,
        "chi2_state": chi2_state, "chi2_position": chi2_pos, "chi2_elements": chi2_el,
        "chi2_orbit_frame": chi2_frame,
        "likelihood_ratio": float(lr),
        "chi2_prior_state": float(perr @ np.linalg.solve(c_prior, perr)),
        # the truth against the prior the fit used, in that prior's own form (chi2(6))
        "chi2_prior": (float(prior.chi2(truth_state)) if hasattr(prior, "chi2")
                       else float(perr @ np.linalg.solve(c_prior, perr))),
        "prior_form": (prior.describe()["form"] if hasattr(prior, "describe")
                       else "gaussian in the GCRS state"),
        "weak_axis": res.weak_axis([np.asarray(direction)], [pulsar_name]),
        "sepo": sepo, "stages": res.stages,
        "wall_s": _time.perf_counter() - clock,
    }
    if extra:
        out.update(extra)
    path = Path(outdir) / RESULT_PATTERN.format(int(seed))
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(plain(out), indent=1))
    return out


def _reference_phase(tb, *, mjdref, traj, model, eph):
    """Pulse phase (cycles, fractional) of on-board TT times with the reference orbit."""
    from xnav.timing.barycentric import spacecraft_to_tdb

    _, frac = model.phase(mjdref, spacecraft_to_tdb(tb, mjdref, traj, model, eph))
    return frac


def _sepo_one_at_a_time(folder, scn, prior_el, force_model, truth_el, truth_state) -> dict:
    """The paper's recipe (xnav.sepo: one element at a time, Gaussian fits, bootstrap
    SNR) from the same prior on the same events; its element errors (independent, as
    the paper quotes them) mapped to the state at t0 by the Jacobian."""
    from xnav.orbit.elements import (
        Elements,
        element_difference,
        elements_to_state,
        jacobian_elements_to_state,
    )
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare

    el = Elements.from_array(prior_el).to_km_deg()
    keys = ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "M_deg")
    events = [str(Path(folder) / f"{i.name.lower()}_evt.fits") for i in scn.instruments]
    try:
        cfg = config_from_tables({"inputs": {"events": events,
                                             "par": str(Path(folder) / "pulsar.par")},
                                  "prior": {"epoch": scn.epoch, **dict(zip(keys, el))},
                                  "force_model": dict(force_model)}, "campaign")
        out = prepare(cfg).run()
    except XnavError as exc:
        return {"success": False, "message": f"refused: {exc}"}
    x = np.asarray(out.estimate, float)
    sig = np.asarray(out.sigma, float)
    e = Elements.from_array(x)
    r, v = elements_to_state(e)
    J = jacobian_elements_to_state(e)
    cov = J @ np.diag(sig ** 2) @ J.T
    err = np.concatenate([r, v]) - truth_state
    try:
        c6 = float(err @ np.linalg.solve(cov, err))
        c3 = float(err[:3] @ np.linalg.solve(cov[:3, :3], err[:3]))
    except np.linalg.LinAlgError:
        c6 = c3 = math.inf
    el_err = element_difference(x, truth_el.as_array())
    return {"success": bool(out.converged), "message": out.message,
            "elements_estimate": x.tolist(), "element_sigma": sig.tolist(),
            "element_error_over_sigma": (el_err / sig).tolist(),
            "state_error": err.tolist(), "state_covariance": cov.tolist(),
            "chi2_state": c6, "chi2_position": c3}


# ------------------------------------------------------------------ many seeds
def navigate_seed_recorded(tables: dict, source: str, seed: int, outdir: str,
                           settings: dict) -> dict:
    """:func:`navigate_seed`, but a seed that raises is recorded as failed (its JSON says
    why, and the summary counts it as not converged) instead of stopping the campaign.
    A resumed campaign skips it like any finished seed; delete its file to retry it."""
    from xnav.io.atomic import atomic_output

    try:
        return navigate_seed(tables, source, seed, outdir, settings)
    except Exception as exc:  # noqa: BLE001 -- recorded, with its type and message
        out = {"seed": int(seed), "scenario": source, "settings": settings, "success": False,
               "status": -1, "message": f"failed: {type(exc).__name__}: {exc}"}
        with atomic_output(Path(outdir) / RESULT_PATTERN.format(int(seed))) as tmp:
            Path(tmp).write_text(json.dumps(plain(out), indent=1))
        return out


def finished_seeds(outdir) -> set:
    out = set()
    for p in Path(outdir).glob("seed_*.json"):
        try:
            out.add(int(p.stem.split("_")[1]))
        except ValueError:
            continue
    return out


@contextlib.contextmanager
def _children_ignore_sigint():
    """Start worker processes with SIGINT ignored (inherited; Python and asyncio then
    install no KeyboardInterrupt handler in them): a Ctrl-C, which the terminal sends to
    the whole process group, stops the campaign's main process, which closes the cluster
    cleanly, instead of printing a traceback from every worker. (A Ctrl-C during the
    second the workers take to start is ignored.)"""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: glibc's allocator settings for the LocalCluster's workers. Dask's nanny sets
#: ``MALLOC_TRIM_THRESHOLD_=65536`` before it spawns a worker
#: (``distributed.nanny.pre-spawn-environ``, so that freed memory goes back to the OS at
#: once); setting it turns glibc's dynamic mmap threshold off, so that every array above
#: 128 kB (a 100-s simulation chunk's 4e5 photon times are 3.2 MB) is mapped, faulted in
#: page by page and unmapped again, chunk after chunk. Measured on 24 h of POLAR
#: (``benchmarks/polar_split.py 24 8``, 2e8 photons, 1 then 2 workers, idle machine, three
#: runs each): 2.3-2.9e6 -> 2.8e5 minor page faults, system time 8.5-11.8 -> 2.6-3.0 s, CPU
#: 55-66 -> 51-57 s; the wall times agree within the runs' scatter. A worker keeps up to the trim
#: threshold of freed heap (128 MB) instead of returning it. Variables set in the
#: environment win, as Dask's own rule for ``pre-spawn-environ`` has it.
WORKER_MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20),
                     "MALLOC_TRIM_THRESHOLD_": str(128 << 20)}


def local_cluster(workers: int):
    """A LocalCluster of ``workers`` single-threaded processes for campaigns and split
    observations: SIGINT ignored in the workers (:func:`_children_ignore_sigint`), numba and
    BLAS on one thread each, glibc's allocator as :data:`WORKER_MALLOC_ENV`, no dashboard."""
    import dask
    from dask.distributed import LocalCluster

    spawn = dict(dask.config.get("distributed.nanny.pre-spawn-environ", None) or {})
    spawn.update(WORKER_MALLOC_ENV)
    with _children_ignore_sigint(), \
            dask.config.set({"distributed.nanny.pre-spawn-environ": spawn}):
        return LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                            dashboard_address=None,
                            env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})


def run_campaign(tables: dict, source: str, seeds, outdir, settings: dict, *,
                 scheduler: str | None = None, workers: int = 2, progress: bool = True,
                 log=None) -> list:
    """Navigate every seed not already in ``outdir`` on Dask; return the new results.

    On an interrupt (``KeyboardInterrupt``, which the CLI raises for SIGTERM too) the
    cluster is closed, then the unfinished seeds' work folders and ``.part`` files are
    removed (with a LocalCluster: its workers are gone by then) and the interrupt goes
    on up; the finished seeds' files stay, and the next run resumes after them."""
    from dask.distributed import Client, as_completed

    from xnav.io.atomic import remove_stale_parts

    say = log or (lambda m: None)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    stale = remove_stale_parts(outdir, ".seed_*")
    if stale:
        say(f"removed {len(stale)} unfinished seed file(s) or folder(s) of a killed run")
    done = finished_seeds(outdir)
    todo = [int(s) for s in seeds if int(s) not in done]
    say(f"{len(done & set(map(int, seeds)))} seed(s) already done, {len(todo)} to run")
    if not todo:
        return []
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = local_cluster(workers)
        client = Client(cluster)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), desc="campaign", unit="seed")
    results = []
    interrupted = False
    try:
        futures = [client.submit(navigate_seed_recorded, tables, source, s, str(outdir), settings,
                                 key=f"xnav-seed-{s}-{os.getpid()}", pure=False) for s in todo]
        for fut in as_completed(futures):
            results.append(fut.result())
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
        # the cluster's shutdown noise (cancelled tasks, closed comms) says nothing here
        import logging

        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        raise
    finally:
        if bar is not None:
            bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
            if interrupted:   # the workers are gone: what they left unfinished goes too
                remove_stale_parts(outdir, ".seed_*")
    return results


def load_results(outdir) -> list:
    out = []
    for p in sorted(Path(outdir).glob("seed_*.json")):
        out.append(json.loads(p.read_text()))
    return out


def summarise(results: list) -> dict:
    """Bias, scatter and coverage over seeds (state at t0: m, m/s)."""
    ok = [r for r in results if r.get("success")]
    q6, q3 = coverage_quantiles(6), coverage_quantiles(3)
    out = {"n_seeds": len(results), "n_converged": len(ok),
           "expected_coverage": {k: float(math.erf(k / math.sqrt(2.0))) for k in COVERAGE_LEVELS}}
    if not ok:
        return out
    err = np.array([r["state_error"] for r in ok], float)
    c6 = np.array([float(r["chi2_state"]) for r in ok])    # JSON keeps inf as "inf"
    c3 = np.array([float(r["chi2_position"]) for r in ok])
    ce = np.array([float(r.get("chi2_elements", "nan")) for r in ok])
    cf = np.array([float(r.get("chi2_orbit_frame", "nan")) for r in ok])
    lr = np.array([likelihood_ratio_sandwich(r) for r in ok])
    n = len(ok)
    cov = {}
    for k in COVERAGE_LEVELS:
        p = float(math.erf(k / math.sqrt(2.0)))
        cov[k] = {"state_6d": float(np.mean(c6 <= q6[k])), "position_3d": float(np.mean(c3 <= q3[k])),
                  "expected": p, "binomial_sigma": math.sqrt(p * (1 - p) / n)}
        if np.all(np.isfinite(ce)):
            cov[k]["elements_6d"] = float(np.mean(ce <= q6[k]))
        if np.all(np.isfinite(cf)):
            cov[k]["orbit_frame_6d"] = float(np.mean(cf <= q6[k]))
        if np.all(np.isfinite(lr)):
            cov[k]["likelihood_ratio_6d"] = float(np.mean(lr <= q6[k]))
    mean_cov = np.mean([np.asarray(r["state_covariance"]) for r in ok], axis=0)
    from xnav.fisher import principal_axes

    ax, vec = principal_axes(mean_cov[:3, :3])
    proj = err[:, :3] @ vec
    scatter_axes = proj.std(axis=0, ddof=1) if n > 1 else np.full(3, np.nan)
    out.update({
        "bias_state": err.mean(axis=0).tolist(),
        "bias_sigma_of_mean": (err.std(axis=0, ddof=1) / math.sqrt(n)).tolist() if n > 1 else None,
        "scatter_state": err.std(axis=0, ddof=1).tolist() if n > 1 else None,
        "mean_quoted_sigma_state": np.sqrt(np.diag(mean_cov)).tolist(),
        "position_axes_quoted_m": ax.tolist(),
        "position_axes_scatter_m": scatter_axes.tolist(),
        "coverage": {str(k): v for k, v in cov.items()},
        "one_at_a_time": _coverage_of([r["sepo"] for r in ok if r.get("sepo")]),
        "one_at_a_time_note": "the paper's recipe (xnav.sepo), same events and prior; "
                              "element errors taken as independent, as the paper quotes them",
    })
    return out


def likelihood_ratio_sandwich(r: dict) -> float:
    """The seed's likelihood ratio at the truth with its photon part divided by kappa.

    ``likelihood_ratio`` is 2 [L(estimate) - L(truth)] with L = S/2 + log prior. For a
    strong pulse S/2 is not exactly a log-likelihood: its curvature overstates the
    information by the sandwich factor kappa (:mod:`xnav.joint.estimate`), so the
    photon part is divided by kappa (one photon group: the campaign's) and the prior
    part (an exact Gaussian log-likelihood) kept: chi2(6) by Wilks' theorem.
    """
    if "likelihood_ratio" not in r:
        return float("nan")
    c = np.asarray(r["prior_covariance"], float)
    p = np.asarray(r["prior_state"], float)

    def q(x):
        d = np.asarray(x, float) - p
        return float(d @ np.linalg.solve(c, d))

    lr_prior = q(r["truth_state"]) - q(r["estimate_state"])
    kap = list(r.get("kappa", {}).values())
    k = float(np.mean(kap)) if kap else 1.0
    return (float(r["likelihood_ratio"]) - lr_prior) / k + lr_prior


def _coverage_of(rs: list):
    rs = [r for r in rs if r.get("success") is not None and "chi2_state" in r]
    if not rs:
        return None
    q6, q3 = coverage_quantiles(6), coverage_quantiles(3)
    c6 = np.array([float(r["chi2_state"]) for r in rs])    # JSON keeps inf as "inf"
    c3 = np.array([float(r["chi2_position"]) for r in rs])
    z = np.array([[float(x) for x in r["element_error_over_sigma"]] for r in rs])
    return {"n": len(rs), "n_converged": int(sum(bool(r["success"]) for r in rs)),
            "coverage": {str(k): {"state_6d": float(np.mean(c6 <= q6[k])),
                                  "position_3d": float(np.mean(c3 <= q3[k])),
                                  "per_element_within_k_sigma": np.mean(np.abs(z) <= k, axis=0).tolist()}
                         for k in COVERAGE_LEVELS}}


def format_summary(s: dict) -> str:
    lines = [f"seeds: {s['n_seeds']}, converged: {s['n_converged']}"]
    if "coverage" not in s:
        return "\n".join(lines)
    lines.append(f"{'ellipsoid':>10} {'expected':>9} {'state (6-d)':>12} {'position (3-d)':>15} "
                 f"{'elements (6-d)':>15} {'likelihood':>11} {'orbit frame':>12} {'+-1 sigma':>10}")
    for k, c in s["coverage"].items():
        el, lr = c.get("elements_6d"), c.get("likelihood_ratio_6d")
        fr = c.get("orbit_frame_6d")
        extra = (f"{100 * el:14.1f}%" if el is not None else f"{'-':>15}") + \
                (f"{100 * lr:10.1f}%" if lr is not None else f"{'-':>11}") + \
                (f"{100 * fr:11.1f}%" if fr is not None else f"{'-':>12}")
        lines.append(f"{k + ' sigma':>10} {100 * c['expected']:8.1f}% {100 * c['state_6d']:11.1f}% "
                     f"{100 * c['position_3d']:14.1f}% {extra} {100 * c['binomial_sigma']:9.1f}%")
    b = s["bias_state"]
    lines.append("bias (m, m/s): " + ", ".join(f"{x:.3g}" for x in b))
    if s.get("scatter_state"):
        lines.append("scatter (m, m/s): " + ", ".join(f"{x:.3g}" for x in s["scatter_state"]))
    lines.append("quoted sigma (m, m/s): " + ", ".join(f"{x:.3g}" for x in s["mean_quoted_sigma_state"]))
    lines.append("position principal axes, quoted vs scatter (m): " + "; ".join(
        f"{q:.3g} vs {m:.3g}" for q, m in zip(s["position_axes_quoted_m"], s["position_axes_scatter_m"])))
    o = s.get("one_at_a_time")
    if o is None:
        lines.append("one-at-a-time recipe (xnav.sepo): not run (campaign --sepo runs it)")
    else:
        lines.append(f"one-at-a-time recipe (xnav.sepo), {o['n']} seeds ({o['n_converged']} converged):")
        for k, c in o["coverage"].items():
            per = " ".join(f"{100 * x:.0f}" for x in c["per_element_within_k_sigma"])
            lines.append(f"{k + ' sigma':>10} state (6-d) {100 * c['state_6d']:5.1f}%  position (3-d) "
                         f"{100 * c['position_3d']:5.1f}%  per element a e i raan argp M: {per} %")
    return "\n".join(lines)


def plot_summary(results: list, path) -> None:
    """Histogram of the chi-square of the state errors against the chi2(6) density."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import chi2

    ok = [r for r in results if r.get("success")]
    c6 = np.array([float(r["chi2_state"]) for r in ok])
    c6 = c6[np.isfinite(c6)]
    fig, ax = plt.subplots(figsize=(6, 4))
    if c6.size:
        hi = max(25.0, float(np.percentile(c6, 99)))
        ax.hist(c6, bins=min(30, max(5, c6.size // 2)), range=(0, hi), density=True,
                alpha=0.6, label=f"{c6.size} seeds")
        x = np.linspace(0, hi, 300)
        ax.plot(x, chi2.pdf(x, 6), "k-", label="chi2, 6 dof")
        for k, q in coverage_quantiles(6).items():
            ax.axvline(q, color="0.5", ls=":", lw=1)
            ax.text(q, ax.get_ylim()[1] * 0.9, f"{k} sigma", rotation=90, va="top", fontsize=8)
    ax.set_xlabel("chi-square of the state error at t0 against its covariance")
    ax.set_ylabel("density")
    ax.legend()
    fig.tight_layout()
    from xnav.io.atomic import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, format=str(path).rsplit(".", 1)[-1])
    plt.close(fig)
