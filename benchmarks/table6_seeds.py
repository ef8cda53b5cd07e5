"""The paper's Table 6 at 5 days over seeds (issue 11, item 3), with common random numbers.

Per seed, for the B1821-24-like profile widened by 0, 1, 5 and 10 % (the paper's appendix:
the Crab's position and period, the LE rates 130 / 1200 counts/s, 118 h ending at the
paper's epoch, the scenario's default force model in truth and fit, as section 5's bound):

1. ``run_scenario`` with the **same simulation seed** for the four widenings: the same
   good time, the same Poisson counts, and the same uniforms through each profile's inverse
   CDF (``xnav.simulate.photons.simulate_chunk``), so the four observations differ only by
   the pulse shape and the per-seed differences of the errors are resolved with few seeds;
2. the recipe's semi-major-axis scan as the paper ran it (the other five at the truth,
   ``max_iterations = 0``, the paper's grid +-200 m in 20 m, ``--bootstrap`` Poisson
   replicates; ``scan_a`` below, from ``benchmarks/sepo_appendix.py``): deviation, quoted sigma (W/2)/SNR_f,
   bootstrap spread, FWHM;
3. the joint estimate (``--joint``) from the offset prior, the same prior draw for the four
   widenings (``benchmarks/table4_seeds.joint_rows``: Z^2_16, staged, the prior as a
   Gaussian term): the error in a and its quoted sigma;

one JSON per seed in ``OUT/seed_NNNNN.json``; resumable; ``--stop-at HH:MM`` (UTC).
``--joint-only`` adds step 3 to seeds whose summary has the recipe but not the joint
estimate (the same simulation seed: the same photons), merged into their summary.

    PYTHONPATH=/tmp/t4src/src nice -n 10 python benchmarks/table6_seeds.py --seeds 1-10 \\
        --out benchmarks/results/table6 --work /tmp/t6work --commit HASH [--joint | --joint-only]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from table4_seeds import END, EPOCH, START, PeakRSS, parse_seeds  # noqa: E402

WIDEN = (0.0, 1.0, 5.0, 10.0)
#: the paper's grid for a (Table 3): +-200 m in steps of 20 m
A_HALF_M, A_STEP_M = 200.0, 20.0


def tables(seed: int, widen: float, hours: float = 118.0) -> dict:
    from xnav.time import format_epoch, parse_epoch

    day, sec = parse_epoch(END)
    start = START if hours == 118.0 else format_epoch(day, sec - hours * 3600.0)
    return {"simulation": {"start": start, "end": END, "instruments": ["LE"], "seed": int(seed),
                           "template": "b1821-24", "template_widen_percent": float(widen)},
            "orbit": {"epoch": EPOCH}}


def scan_a(folder, truth: np.ndarray, half_m: float, step_m: float, bootstrap: int, seed: int):
    """The paper's a scan at the truth, the other five held: (ElementResult, photons).

    ``benchmarks/sepo_appendix.scan_a`` with two changes for 5 days: the events streamed
    (``prepare(streaming=True)``), and the reference orbit propagated 1 s beyond the
    recipe's span (see ``benchmarks/table4_seeds.recipe_rows``: the geometry table's ends
    coincide with the orbit's and can round outside it)."""
    import math

    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.scan import candidates_for, errors_from_scan

    folder = Path(folder)
    cfg = config_from_tables({
        "inputs": {"events": [str(folder / "le_evt.fits")], "par": str(folder / "pulsar.par")},
        "prior": {"epoch": EPOCH, "a_km": truth[0] / 1e3, "e": truth[1],
                  "i_deg": math.degrees(truth[2]), "raan_deg": math.degrees(truth[3]),
                  "argp_deg": math.degrees(truth[4]), "M_deg": math.degrees(truth[5])},
        "grid": {"a_m": [-half_m, half_m, step_m]},
        "navigation": {"bootstrap": max(bootstrap, 2), "max_iterations": 0, "seed": seed}},
        "table6")
    prep = prepare(cfg, log=None, streaming=True)
    span = (prep.t_start, prep.t_stop)
    prep.t_start, prep.t_stop = span[0] - 1.0, span[1] + 1.0
    prep.reference = prep.family(prep.prior[None, :])[0]
    prep.t_start, prep.t_stop = span
    inst = prep.instruments()[0]
    dev, els = candidates_for(prep.prior, cfg.grid, 0)
    trajs = prep.family(els)
    eng = inst.build([trajs[0], trajs[-1]])
    values = eng.evaluate(trajs)
    rng = np.random.default_rng(seed)
    boot = np.empty((bootstrap, len(trajs)))
    for b in range(bootstrap):
        boot[b] = eng.resampled(rng).evaluate(trajs)
    return errors_from_scan("a", prep.prior[0], dev, values, boot), inst.n_photons


@contextmanager
def simulated(seed: int, widen: float, args):
    """One widening's simulated 5-day LE file (the seed's random numbers), in a folder of
    ``args.work`` removed afterwards: ``(folder, scenario, truth, truth elements, sim_s)``."""
    from xnav.orbit.elements import Elements
    from xnav.simulate.scenario import run_scenario, scenario_from_tables

    scn = scenario_from_tables(tables(seed, widen, args.hours), "table6")
    scn.seed = int(seed)
    folder = Path(tempfile.mkdtemp(prefix=f"seed_{seed:05d}.w{widen:g}.", dir=args.work))
    try:
        t = time.perf_counter()
        truth = run_scenario(scn, folder, progress=False)
        sim_s = time.perf_counter() - t
        yield folder, scn, truth, Elements.from_km_deg(*scn.elements_km_deg).as_array(), sim_s
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def joint_a(folder, scn, truth, truth_el, seed, settings, work) -> dict:
    """The joint estimate's a error and quoted sigma on one simulated file."""
    from table4_seeds import joint_rows

    j = joint_rows(folder, scn, truth, seed, settings, Path(work),
                   instruments=("LE",), rows={"LE": ("LE",)})["LE"]
    return {"success": bool(j["success"]), "error_m": float(j["elements_estimate"][0] - truth_el[0]),
            "sigma_m": float(np.sqrt(j["element_covariance"][0][0])),
            "chi2_orbit_frame": j["chi2_orbit_frame"], "chi2_position": j["chi2_position"],
            "fit_s": j["fit_s"], "message": j["message"]}


def add_joint(seed: int, args, settings: dict, rss: PeakRSS) -> None:
    """``--joint-only``: the joint rows added to a seed's existing recipe summary."""
    from xnav.io.atomic import atomic_output
    from xnav.io.jsonable import plain

    out = Path(args.out) / f"seed_{seed:05d}.json"
    summ = json.loads(out.read_text())
    t_all = time.perf_counter()
    rss.reset()
    for w in WIDEN:
        row = summ["rows"][f"{w:g}"]
        if "joint_a" in row:
            continue
        with simulated(seed, w, args) as (folder, scn, truth, truth_el, sim_s):
            row["joint_a"] = joint_a(folder, scn, truth, truth_el, seed, settings, args.work)
            row["joint_simulate_s"] = sim_s
        j = row["joint_a"]
        print(f"seed {seed} widen {w:g} %: joint a err {j['error_m']:.2f} m, sigma "
              f"{j['sigma_m']:.2f} m ({j['message']}); sim {sim_s:.0f} s, fit {j['fit_s']:.0f} s",
              flush=True)
    summ["settings"] = settings
    summ["joint_commit"] = args.commit
    summ["joint_wall_s"] = time.perf_counter() - t_all
    summ["peak_rss_gb"] = max(summ.get("peak_rss_gb") or 0.0, rss.peak / 1e9)
    with atomic_output(out) as tmp:
        Path(tmp).write_text(json.dumps(plain(summ), indent=1))


def one_seed(seed: int, args, settings: dict, rss: PeakRSS) -> dict:
    from xnav.io.atomic import atomic_output
    from xnav.io.jsonable import plain

    t_all = time.perf_counter()
    rss.reset()
    rows = {}
    for w in WIDEN:
        with simulated(seed, w, args) as (folder, scn, truth, truth_el, sim_s):
            t = time.perf_counter()
            res, n_ph = scan_a(folder, truth_el, A_HALF_M, A_STEP_M, args.bootstrap, seed)
            scan_s = time.perf_counter() - t
            row = {"n_events": int(n_ph), "simulate_s": sim_s, "scan_s": scan_s,
                   "recipe_a": {"ok": bool(res.fit.ok),
                                "deviation_m": float(res.optimum) if res.fit.ok else None,
                                "sigma_m": float(res.sigma),
                                "bootstrap_sigma_m": float(res.bootstrap_sigma),
                                "fwhm_m": float(res.fit.fwhm) if res.fit.ok else None,
                                "snr_filtered": float(res.snr_filtered),
                                "grid_edge": res.grid_edge,
                                "chi2_max": float(np.max(res.values))}}
            if args.joint:
                row["joint_a"] = joint_a(folder, scn, truth, truth_el, seed, settings, args.work)
        rows[f"{w:g}"] = row
        ra = row["recipe_a"]
        print(f"seed {seed} widen {w:g} %: a dev {ra['deviation_m']} m, sigma "
              f"{ra['sigma_m']:.3f} m, boot {ra['bootstrap_sigma_m']:.3f} m; sim {sim_s:.0f} s, "
              f"scan {scan_s:.0f} s" + (f"; joint a err {row['joint_a']['error_m']:.2f} m, "
                                         f"sigma {row['joint_a']['sigma_m']:.2f} m"
                                         if args.joint else ""), flush=True)
    summ = {"seed": int(seed), "commit": args.commit, "scenario": tables(seed, 0.0, args.hours),
            "widen_percent": list(WIDEN), "bootstrap": args.bootstrap,
            "a_grid_m": [-A_HALF_M, A_HALF_M, A_STEP_M], "settings": settings if args.joint else None,
            "rows": rows, "wall_s": time.perf_counter() - t_all, "peak_rss_gb": rss.peak / 1e9}
    out = Path(args.out) / f"seed_{seed:05d}.json"
    with atomic_output(out) as tmp:
        Path(tmp).write_text(json.dumps(plain(summ), indent=1))
    print(f"seed {seed}: done in {summ['wall_s']:.0f} s, peak RSS {summ['peak_rss_gb']:.2f} GB",
          flush=True)
    return summ


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", required=True)
    ap.add_argument("--bootstrap", type=int, default=20)
    ap.add_argument("--hours", type=float, default=118.0,
                    help="span ending at the paper's epoch (118: the paper's 5 days)")
    ap.add_argument("--joint", action="store_true", help="also the joint estimate per widening")
    ap.add_argument("--joint-only", action="store_true",
                    help="add the joint estimate to seeds that have the recipe's summary")
    ap.add_argument("--prior-position-m", type=float, default=10000.0)
    ap.add_argument("--prior-velocity-m-s", type=float, default=10.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--work", default=tempfile.gettempdir())
    ap.add_argument("--commit", default="unknown")
    ap.add_argument("--stop-at")
    args = ap.parse_args(argv)
    from xnav.joint.campaign import default_settings

    settings = default_settings()
    settings.update(prior_position_m=args.prior_position_m,
                    prior_velocity_m_s=args.prior_velocity_m_s, statistic="z2",
                    n_harmonics=16, first_span_h=None)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    Path(args.work).mkdir(parents=True, exist_ok=True)
    rss = PeakRSS()
    stop = None
    if args.stop_at:
        h, m = (int(x) for x in args.stop_at.split(":"))
        stop = _dt.datetime.now(_dt.timezone.utc).replace(hour=h, minute=m, second=0,
                                                          microsecond=0)
    for seed in parse_seeds(args.seeds):
        path = Path(args.out) / f"seed_{seed:05d}.json"
        if args.joint_only:
            if not path.exists() or all("joint_a" in r for r in
                                        json.loads(path.read_text())["rows"].values()):
                continue
        elif path.exists():
            continue
        if stop is not None and _dt.datetime.now(_dt.timezone.utc) >= stop:
            print(f"--stop-at {args.stop_at} reached: seed {seed} and later not started",
                  flush=True)
            break
        if args.joint_only:
            add_joint(seed, args, settings, rss)
        else:
            one_seed(seed, args, settings, rss)
    return 0


if __name__ == "__main__":
    sys.exit(main())
