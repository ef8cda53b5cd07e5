"""Benchmark: the joint fit against the paper's grid scan (same photons, same run), and a
Monte-Carlo campaign against the Cramer-Rao bound.

1. ``timing``: simulate an Insight-HXMT LE Crab observation of ``--hours`` ending at the
   paper's epoch (the paper's rates), prepare it with the SEPO pipeline
   (:func:`xnav.sepo.pipeline.prepare`: read, propagate the prior, phase once), then time
   (a) one pass of the paper's full grid (126 candidates: batch propagation + engine
   build + evaluation, :mod:`xnav.sepo`) and (b) the joint fit of all six elements from
   the same prior on the same phased photons (compression + Levenberg-Marquardt with
   STM propagations), and print the ratio.
2. ``campaign``: ``--seeds`` observations of ``--hours`` through ``xnav.joint.campaign``
   on a Dask LocalCluster (``--workers``), then: coverage of the 1/2/3-sigma ellipsoids;
   the scatter of the position errors along the bound's principal axes against the
   bound (the issue's "CRLB vs Monte-Carlo within 20 %"); the quoted covariance against
   the bound, axis by axis (the issue's "efficiency within 1.5x"). The bound is
   ``xnav.joint.crlb`` for the same scenario and the same Gaussian prior.

    python benchmarks/bench_joint.py timing [--hours 12] [--gravity-degree 70]
    python benchmarks/bench_joint.py campaign [--hours 6] [--seeds 20] [--workers 2] [--out DIR]
    python benchmarks/bench_joint.py efficiency --out DIR [--hours 6] [--seeds 10] (same settings)

The issue's full version (50 seeds of 5-day LE: 1.6e8 events per seed) is
``campaign --hours 118 --seeds 50 --gravity-degree 70`` on a cluster (``--scheduler``).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PAPER_EPOCH = "2017-09-05T07:59:00"
PAPER_END = "2017-09-05T08:00:00"


def _start(hours: float) -> str:
    from xnav.time import format_epoch, parse_epoch

    day, sec = parse_epoch(PAPER_END)
    return format_epoch(day, sec - hours * 3600.0)


def scenario_tables(hours: float, degree: int) -> dict:
    return {"simulation": {"start": _start(hours), "end": PAPER_END, "instruments": ["LE"]},
            "orbit": {"epoch": PAPER_EPOCH, "force_model": {"gravity_degree": degree}}}


def timing(args) -> int:
    import numba

    from xnav.joint import estimate as est
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.scan import Grid, candidates_for
    from xnav.simulate.scenario import run_scenario, scenario_from_tables

    print(f"threads: numba {numba.get_num_threads()}")
    folder = Path(tempfile.mkdtemp(prefix="xnav-bench-joint-"))
    scn = scenario_from_tables(scenario_tables(args.hours, args.gravity_degree), "bench")
    t = time.perf_counter()
    run_scenario(scn, folder, progress=False)
    print(f"simulated {args.hours} h of LE into {folder} in {time.perf_counter() - t:.1f} s")
    el = scn.elements_km_deg
    cfg = config_from_tables({
        "inputs": {"events": [str(folder / "le_evt.fits")], "par": str(folder / "pulsar.par")},
        "prior": {"epoch": PAPER_EPOCH, "a_km": el[0] + 0.04, "e": el[1], "i_deg": el[2],
                  "raan_deg": el[3], "argp_deg": el[4], "M_deg": el[5]},
        "force_model": {"gravity_degree": args.gravity_degree}}, "bench")
    prep = prepare(cfg)
    prep.reference = prep.family(prep.prior[None, :])[0]
    insts = prep.instruments()          # phases the photons once with the prior
    n = prep.times[0].size
    print(f"{n:.3e} events; statistic of the grid: {cfg.statistic.describe()}")
    # warm-up (JIT) of both paths on a small problem is excluded from the figures
    grid = Grid.paper()
    t = time.perf_counter()
    trajs = []
    for k in range(6):
        _, els = candidates_for(prep.prior, grid, k)
        trajs.append(prep.family(els))
    t_prop = time.perf_counter() - t
    t = time.perf_counter()
    eng = insts[0].build([tr for tt in trajs for tr in (tt[0], tt[-1])])
    t_build = time.perf_counter() - t
    eng.evaluate(trajs[0][:2])
    t = time.perf_counter()
    for tt in trajs:
        eng.evaluate(tt)
    t_eval = time.perf_counter() - t
    t_grid = t_prop + t_build + t_eval
    print(f"grid pass (126 candidates): propagate {t_prop:.1f} s + build {t_build:.1f} s + "
          f"evaluate {t_eval:.1f} s = {t_grid:.1f} s")

    geo = prep.geometry()
    ps = est.PhotonSet(prep.times[0], prep.phases[0], prep.reference, geo.u, geo.frequency,
                       prep.mjdref, "LE")
    stat = est.JointStatistic("z2", n_harmonics=args.harmonics)
    t = time.perf_counter()
    cs = est.compress(ps, stat)
    t_comp = time.perf_counter() - t
    prob = est.JointProblem([cs], stat, prep.mjdref, prep.t0, force=prep.force)
    t = time.perf_counter()
    res = est.joint_fit(prob, prep.prior)
    t_fit = time.perf_counter() - t
    print(f"joint fit ({stat.describe()}): compress {t_comp:.1f} s + fit {t_fit:.1f} s "
          f"({res.nit} iterations, {prob.nprop} STM propagations): {res.message}")
    print(f"RATIO joint fit / one grid pass = {(t_comp + t_fit) / t_grid:.2f}")
    truth = np.array([el[0] * 1e3, el[1], *np.radians(el[2:])])
    print("joint error / sigma:", np.round((res.x - truth) / res.sigma, 2).tolist())
    print("joint weak axis (m):", round(res.weak_axis()["sigma_m"], 1))
    import dataclasses

    from xnav.joint import covariance as cv
    from xnav.joint import crlb
    from xnav.orbit.elements import Elements

    # The bound at the truth and at the estimate: with one pulsar and no prior the weak
    # axis is hundreds of km, where the orbit is no longer linear in the elements, so
    # the information's directions differ between the two points; the like-for-like
    # efficiency compares the fit's covariance with the bound at the same orbit.
    for label, el_km_deg in (("truth", scn.elements_km_deg),
                             ("estimate", Elements.from_array(res.x).to_km_deg())):
        b = crlb.bound_for_scenarios(dataclasses.replace(scn, elements_km_deg=tuple(el_km_deg)))
        lam = cv.whitened_eigenvalues(res.covariance, b.element_covariance)
        print(f"CRLB at the {label}: weak axis {b.weak_axis()['sigma_m']:.1f} m; efficiency "
              f"(joint / bound, sigma ratio per principal axis) {np.round(np.sqrt(lam), 3).tolist()}")
    return 0


def campaign(args) -> int:
    from xnav.joint import campaign as cp
    from xnav.joint import covariance as cv
    from xnav.joint import crlb
    from xnav.simulate.scenario import scenario_from_tables

    tables = scenario_tables(args.hours, args.gravity_degree)
    out = Path(args.out or tempfile.mkdtemp(prefix="xnav-campaign-"))
    settings = cp.default_settings()
    settings.update(prior_position_m=args.prior_position_m,
                    prior_velocity_m_s=args.prior_velocity_m_s, n_harmonics=args.harmonics,
                    first_span_h=args.first_span_h)
    t = time.perf_counter()
    cp.run_campaign(tables, "bench", range(1, args.seeds + 1), out, settings,
                    scheduler=args.scheduler, workers=args.workers, progress=False,
                    log=lambda m: print(m))
    wall = time.perf_counter() - t
    res = [r for r in cp.load_results(out) if r["seed"] <= args.seeds]
    s = cp.summarise(res)
    print(f"campaign: {len(res)} seeds of {args.hours} h LE in {wall:.0f} s wall "
          f"({args.workers} workers) -> {out}")
    print(cp.format_summary(s))
    scn = scenario_from_tables(tables, "bench")
    prior = crlb.isotropic_state_covariance(args.prior_position_m, args.prior_velocity_m_s)
    b = crlb.bound_for_scenarios(scn, prior_state_covariance=prior)
    ok = [r for r in res if r["success"]]
    err = np.array([r["state_error"] for r in ok])
    ax, vec = crlb.principal_axes(b.state_covariance[:3, :3])
    proj = err[:, :3] @ vec
    sd = proj.std(axis=0, ddof=1)
    n = len(ok)
    rel = 1.0 / math.sqrt(2 * (n - 1))
    print(f"CRLB (with the same prior) position axes (m): {np.round(ax, 2).tolist()}")
    print(f"Monte-Carlo scatter along them (m):           {np.round(sd, 2).tolist()}  "
          f"(each +-{100 * rel:.0f} % from {n} seeds)")
    print(f"scatter / bound per axis: {np.round(sd / ax, 3).tolist()}")
    quoted = np.mean([np.asarray(r["state_covariance"]) for r in ok], axis=0)
    lam = cv.whitened_eigenvalues(quoted, b.state_covariance)
    print(f"efficiency: quoted covariance / bound, whitened eigenvalues (variance ratios): "
          f"{np.round(lam, 3).tolist()} -> sigma ratios {np.round(np.sqrt(lam), 3).tolist()}")
    return 0


def efficiency(args) -> int:
    """Per seed of a finished campaign: the quoted state covariance against the bound at the
    seed's own estimate (same orbit, same prior), sigma ratio on each principal axis.

    The mean quoted covariance against the bound at the truth mixes points: when the
    weak axis is km-sized the orbit's thin directions (a, and e with argp at e = 0.002)
    bend between the truth and each estimate, and a covariance at one point projected
    on the thin axis of another picks up the weak axis' variance. Like for like is the
    bound at the same orbit.
    """
    import dataclasses
    import json

    from xnav.joint import covariance as cv
    from xnav.joint import crlb
    from xnav.orbit.elements import Elements
    from xnav.simulate.scenario import scenario_from_tables

    scn = scenario_from_tables(scenario_tables(args.hours, args.gravity_degree), "bench")
    prior = crlb.isotropic_state_covariance(args.prior_position_m, args.prior_velocity_m_s)
    files = sorted(Path(args.out).glob("seed_*.json"))
    ratios = []
    for f in files:
        r = json.loads(f.read_text())
        if not r.get("success"):
            continue
        el = Elements.from_array(np.asarray(r["elements_estimate"])[:6]).to_km_deg()
        b = crlb.bound_for_scenarios(dataclasses.replace(scn, elements_km_deg=tuple(el)),
                                     prior_state_covariance=prior)
        lam = cv.whitened_eigenvalues(np.asarray(r["state_covariance"]), b.state_covariance)
        ratios.append(np.sqrt(lam))
        print(f"seed {r['seed']}: quoted / bound at the estimate, sigma ratio per principal axis "
              f"{np.round(np.sqrt(lam), 3).tolist()}", flush=True)
        if len(ratios) >= args.seeds:
            break
    ratios = np.array(ratios)
    print(f"{len(ratios)} seeds: sigma ratios min {ratios.min():.3f}, max {ratios.max():.3f}, "
          f"mean per axis {np.round(ratios.mean(axis=0), 3).tolist()}")
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    a = sub.add_parser("timing")
    a.add_argument("--hours", type=float, default=12.0)
    a.add_argument("--gravity-degree", type=int, default=70)
    a.add_argument("--harmonics", type=int, default=8)
    c = sub.add_parser("campaign")
    c.add_argument("--hours", type=float, default=6.0)
    c.add_argument("--seeds", type=int, default=20)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--scheduler")
    c.add_argument("--out")
    c.add_argument("--gravity-degree", type=int, default=8)
    c.add_argument("--harmonics", type=int, default=8)
    c.add_argument("--prior-position-m", type=float, default=1000.0)
    c.add_argument("--prior-velocity-m-s", type=float, default=1.0)
    c.add_argument("--first-span-h", type=float, default=6.0)
    e = sub.add_parser("efficiency")
    e.add_argument("--out", required=True, help="a finished campaign folder")
    e.add_argument("--hours", type=float, default=6.0)
    e.add_argument("--seeds", type=int, default=10, help="how many seeds (default 10)")
    e.add_argument("--gravity-degree", type=int, default=8)
    e.add_argument("--prior-position-m", type=float, default=1000.0)
    e.add_argument("--prior-velocity-m-s", type=float, default=1.0)
    args = p.parse_args(argv)
    return {"timing": timing, "campaign": campaign, "efficiency": efficiency}[args.what](args)


if __name__ == "__main__":
    sys.exit(main())
