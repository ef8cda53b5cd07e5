"""The paper's recipe from an offset prior with the Gauss-Seidel passes, over seeds (issue 11,
item 2): Table 4's LE, ME, HE and all-detector rows, one small JSON summary per seed.

Per seed: the same simulated 5-day Insight-HXMT observation as ``table4_seeds.py`` (the
simulator's seed = the seed, so the same photons as that table's recipe at the truth and
joint estimate), then for each row (all detectors on the three files; LE, ME, HE each on
its own file) :mod:`xnav.sepo` as a user runs it: the prior below, the paper's Table 3
grid (e laid out with the default ``clip``), binned chi-square (50 bins; ``--statistic
z2:16`` for the shift-invariant Z^2), at most ``--passes`` Gauss-Seidel passes (each
element moved to its optimum as soon as it is found), ``--bootstrap`` Poisson replicates
in the bootstrap passes, the paper's full force model in every candidate (``--batch
interpolated``, the default here: each scan's candidates from 7 exact propagations at its
Chebyshev nodes and one checked, :mod:`xnav.sepo.candidates`; ``--batch exact``
propagates all 21).

**The prior.** Each element is offset from the truth by a draw from N(0, (h/4)^2), h the
half-width of the paper's grid for that element (a 200 m, e 0.01, i 0.5 deg, RAAN, argp
and M 1 deg): the prior lies inside the grid at 4 sigma, so the grid the paper chose can
reach the truth, and the draw (``numpy`` SeedSequence([seed, 0x65]) ) is the seed's own. e
is clipped at 0. The joint estimate's prior (10 km / 10 m/s per axis) is not used here: its
velocity offsets move a by ~18 km (2 a^2 v dv / mu), 90 times the grid's +-200 m, which
eight passes of 200 m cannot cross.

Recorded per row: whether the passes converged and the recipe's message, every pass's
centre and moves (in units of the recipe's sigma), the estimate's deviation from the truth
(angles wrapped), the quoted sigma, grid edges, the state error at t0 and the quoted
state covariance (the six sigmas independent through the Jacobian, as the paper quotes
them), wall time and the engines' memory; and the recipe's objective along the way (the
summed statistic at each scan's centre and the scan's largest value, then, by a separate
evaluation, at the truth, the prior, every pass's centre and the estimate): whether the
passes climb, and whether where they end scores above the truth. Resumable per row (a
row in the summary is not run again); ``--stop-at HH:MM`` (UTC) starts no new row after
that time.

    PYTHONPATH=/tmp/t4gs/src nice -n 10 python benchmarks/table4_gauss_seidel.py --seeds 1-10 \\
        --out benchmarks/results/table4_gs --work /tmp/t4gswork --commit HASH \\
        [--rows all,LE,HE,ME] [--batch interpolated] [--engine-memory-gb 4] [--stop-at 17:50] \\
        [--statistic chi2 | z2:16] [--pattern]

Tables: ``python benchmarks/table4_table.py benchmarks/results/table4 --gauss-seidel
benchmarks/results/table4_gs``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table4_seeds import EPOCH, FORCE, ROWS, PeakRSS, parse_seeds, scenario_tables  # noqa: E402

#: the paper's Table 3 half-widths (SI: m, -, rad); the prior's offsets are N(0, (h/4)^2)
HALF_WIDTH = np.array([200.0, 0.01, math.radians(0.5), math.radians(1.0), math.radians(1.0),
                       math.radians(1.0)])
KEYS = ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "M_deg")


def prior_elements(truth: np.ndarray, seed: int) -> np.ndarray:
    """The seed's recipe prior (SI elements): the truth plus N(0, (h/4)^2) per element."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x65]))
    prior = np.asarray(truth, float) + rng.normal(0.0, 1.0, 6) * HALF_WIDTH / 4.0
    prior[1] = max(prior[1], 0.0)
    return prior


def statistic_table(spec: str) -> dict:
    """``--statistic``: ``chi2`` (the paper's binned chi-square, 50 bins) or ``z2:N`` (the
    shift-invariant Z^2 with N harmonics), as the ``[statistic]`` table."""
    kind, _, n = spec.partition(":")
    if kind == "chi2" and not n:
        return {"kind": "chi2", "n_bins": 50}
    if kind == "z2" and n.isdigit() and int(n) >= 1:
        return {"kind": "z2", "n_harmonics": int(n)}
    raise ValueError(f"--statistic {spec!r}: expected chi2 or z2:N (N harmonics, e.g. z2:16)")


def _km_deg(el: np.ndarray) -> dict:
    return dict(zip(KEYS, (el[0] / 1e3, el[1], *np.degrees(el[2:]))))


def gauss_seidel_row(folder: Path, names, truth: np.ndarray, prior: np.ndarray, args,
                     seed: int) -> dict:
    """One recipe run from ``prior`` on the files of ``names``."""
    from xnav.orbit.elements import (Elements, element_difference, elements_to_state,
                                     jacobian_elements_to_state)
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare

    t = time.perf_counter()
    cpu = time.process_time()
    cfg = config_from_tables({
        "inputs": {"events": [str(folder / f"{n.lower()}_evt.fits") for n in names],
                   "par": str(folder / "pulsar.par")},
        "prior": {"epoch": EPOCH, **_km_deg(prior)},
        "force_model": dict(FORCE),
        "statistic": statistic_table(args.statistic),
        "propagation": {"batch": args.batch},
        "navigation": {"bootstrap": int(args.bootstrap), "max_iterations": int(args.passes),
                       "seed": int(seed), "engine_memory_gb": float(args.engine_memory_gb),
                       "pattern_moves": bool(args.pattern)}},
        "table4_gauss_seidel")
    prep = prepare(cfg, log=None, streaming=True)
    res = prep.run()
    r_t, v_t = elements_to_state(Elements.from_array(truth))
    truth_state = np.concatenate([r_t, v_t])
    dev = element_difference(res.estimate, truth)
    sig = np.asarray(res.sigma, float)
    out = {"converged": bool(res.converged), "message": res.message,
           "n_passes": len(res.passes), "prior": prior.tolist(),
           "prior_deviation": element_difference(prior, truth).tolist(),
           "estimate": np.asarray(res.estimate, float).tolist(), "deviation": dev.tolist(),
           "sigma": sig.tolist(), "grid_edges": dict(res.grid_edges),
           "passes": [{"centre": np.asarray(p.centre, float).tolist(),
                       "centre_deviation": element_difference(p.centre, truth).tolist(),
                       "moves": np.asarray(p.moves, float).tolist(),
                       "bootstrap": len(p.scans) > 1,  # a bootstrap pass: per instrument too
                       **_scan_values(p.scans["combined"]),
                       "pattern": p.pattern_dict() if hasattr(p, "pattern_dict") else None}
                      for p in res.passes],
           "engine": {k: {kk: v for kk, v in d.items() if not kk.startswith("_")}
                      for k, d in res.engine_info.items()},
           "batch": args.batch, "candidates_batch": prep.batch_stats.as_dict()}
    if np.all(np.isfinite(res.estimate)):
        e = Elements.from_array(np.asarray(res.estimate, float))
        r, v = elements_to_state(e)
        out["state_error"] = (np.concatenate([r, v]) - truth_state).tolist()
        if np.all(np.isfinite(sig)):
            J = jacobian_elements_to_state(e)
            out["state_covariance"] = (J @ np.diag(sig ** 2) @ J.T).tolist()
    out["wall_s"] = time.perf_counter() - t
    out["cpu_s"] = time.process_time() - cpu
    t = time.perf_counter()
    out["objective"] = objective_at(prep, {"truth": truth, "prior": prior,
                                           "estimate": np.asarray(res.estimate, float),
                                           **{f"pass_{k + 1}": np.asarray(p.centre, float)
                                              for k, p in enumerate(res.passes)}})
    out["objective"]["wall_s"] = time.perf_counter() - t
    return out


def _scan_values(rows) -> dict:
    """The recipe's objective (the instruments' summed statistic) met by a pass's scans:
    before each element's scan, at its centre (the grid's zero deviation; None where the
    grid has no such point, the e grid when clipped at e = 0), and the scan's largest
    value. A pass that climbs has each scan's centre value at or above the one before."""
    at_centre, top = [], []
    for r in rows:
        x = np.asarray(r.deviations, float)
        y = np.asarray(r.values, float)
        zero = np.flatnonzero(np.abs(x) <= 1e-12 * max(float(np.max(np.abs(x))), 1e-300))
        at_centre.append(float(y[zero[0]]) if zero.size else None)
        top.append(float(np.nanmax(y)))
    return {"objective_at_scan_centre": at_centre, "objective_scan_max": top}


def objective_at(prep, points: dict) -> dict:
    """The recipe's objective (the statistic summed over the row's instruments, by the
    engines the run builds, to their 1e-6 relative tolerance) at each of ``points``
    (name -> six elements at t0): each orbit propagated exactly with the run's force
    model, one engine per instrument built so that its chunk bound holds for all of them."""
    names = list(points)
    trajs = [prep.family(np.asarray(points[n], float)[None, :])[0] for n in names]
    total = np.zeros(len(trajs))
    for inst in prep.instruments():
        eng = inst.build(trajs)
        total += np.asarray(eng.evaluate(trajs), float)
        del eng
    return {n: float(v) for n, v in zip(names, total)}


def one_seed(seed: int, args, rss: PeakRSS, stop) -> bool:
    """Run the seed's pending rows; False when ``--stop-at`` stopped it."""
    from xnav.io.atomic import atomic_output
    from xnav.io.jsonable import plain
    from xnav.orbit.elements import Elements
    from xnav.simulate.scenario import run_scenario, scenario_from_tables

    out = Path(args.out) / f"seed_{seed:05d}.json"
    summ = json.loads(out.read_text()) if out.exists() else None
    if summ is not None:  # resuming: the same statistic and pass rule, or another folder
        had = (summ.get("statistic", statistic_table("chi2")), bool(summ.get("pattern_moves")))
        if had != (statistic_table(args.statistic), bool(args.pattern)):
            raise SystemExit(f"{out}: made with statistic {had[0]} and pattern moves "
                             f"{had[1]}; this run asks {statistic_table(args.statistic)} and "
                             f"{bool(args.pattern)}: use another --out folder")
    rows = [r for r in args.rows if summ is None or r not in summ["rows"]]
    if not rows:
        return True
    scn = scenario_from_tables(scenario_tables(seed), "table4")
    scn.seed = int(seed)
    truth = Elements.from_km_deg(*scn.elements_km_deg).as_array()
    prior = prior_elements(truth, seed)
    if summ is None:
        summ = {"seed": int(seed), "commit": args.commit, "scenario": scenario_tables(seed),
                "bootstrap": args.bootstrap, "max_passes": args.passes,
                "statistic": statistic_table(args.statistic), "pattern_moves": bool(args.pattern),
                "engine_memory_gb": args.engine_memory_gb, "elements_truth": truth.tolist(),
                "prior": prior.tolist(), "rows": {}, "wall_s": {}}
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=f"gs_{seed:05d}.", dir=work))
    try:
        t = time.perf_counter()
        run_scenario(scn, folder, progress=False)
        summ["wall_s"]["simulate"] = time.perf_counter() - t
        print(f"seed {seed}: simulated in {summ['wall_s']['simulate']:.0f} s", flush=True)
        for row in rows:
            if stop is not None and _dt.datetime.now(_dt.timezone.utc) >= stop:
                print(f"--stop-at reached: seed {seed} row {row} and later not started", flush=True)
                return False
            rss.reset()
            try:
                rec = gauss_seidel_row(folder, ROWS[row], truth, prior, args, seed)
            except Exception as exc:  # noqa: BLE001 -- recorded in the summary, not lost
                rec = {"failed": f"{type(exc).__name__}: {exc}"}
            rec["peak_rss_gb"] = rss.peak / 1e9
            summ["rows"][row] = rec
            err = rec.get("state_error")
            print(f"  seed {seed} {row}: {rec.get('wall_s', 0):.0f} s, {rec.get('n_passes')} "
                  f"passes, |dr| {np.linalg.norm(err[:3]) / 1e3 if err else math.nan:.2f} km "
                  f"({rec.get('message') or rec.get('failed')})", flush=True)
            with atomic_output(out) as tmp:
                Path(tmp).write_text(json.dumps(plain(summ), indent=1))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", required=True, help="e.g. 1-10 or 1,3,5")
    ap.add_argument("--rows", default="all,LE,HE,ME", help="of " + ", ".join(ROWS))
    ap.add_argument("--bootstrap", type=int, default=10)
    ap.add_argument("--passes", type=int, default=8, help="the recipe's max_iterations")
    ap.add_argument("--batch", default="interpolated", choices=("exact", "interpolated"),
                    help="[propagation] batch: how each scan's candidates are propagated")
    ap.add_argument("--engine-memory-gb", type=float, default=4.0,
                    help="[navigation] engine_memory_gb (the three files' engines: 3.4 GB)")
    ap.add_argument("--statistic", default="chi2",
                    help="chi2 (the paper's binned chi-square, 50 bins; the default) or z2:N "
                         "(Z^2 with N harmonics, shift-invariant)")
    ap.add_argument("--pattern", action="store_true",
                    help="[navigation] pattern_moves = true: a scan along each pass's move "
                         "(not the paper's; xnav.sepo.scan)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--work", default=tempfile.gettempdir())
    ap.add_argument("--commit", default="unknown")
    ap.add_argument("--stop-at", help="UTC HH:MM after which no new row starts")
    args = ap.parse_args(argv)
    try:
        statistic_table(args.statistic)
    except ValueError as exc:
        ap.error(str(exc))
    args.rows = [r.strip() for r in args.rows.split(",") if r.strip()]
    bad = [r for r in args.rows if r not in ROWS]
    if bad:
        ap.error(f"--rows: unknown row(s) {', '.join(bad)}; expected {', '.join(ROWS)}")
    stop = None
    if args.stop_at:
        h, m = (int(x) for x in args.stop_at.split(":"))
        stop = _dt.datetime.now(_dt.timezone.utc).replace(hour=h, minute=m, second=0,
                                                          microsecond=0)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    rss = PeakRSS()
    for seed in parse_seeds(args.seeds):
        if not one_seed(seed, args, rss, stop):
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
