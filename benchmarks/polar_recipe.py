"""The paper's recipe (xnav.sepo) on one POLAR month seed: the streamed photons written
to an event file once, then the recipe as the paper ran it.

    PYTHONPATH=src NUMBA_NUM_THREADS=1 nice -n 10 python benchmarks/polar_recipe.py \
        SCENARIO OUTDIR [--seed S] [--background-scale K] [--bootstrap B] [--passes P] \
        [--batch exact|variational] [--hours H]

The recipe reads event files and keeps every photon's phase (8 bytes a photon in its
engine): a full-rate month (6.33e9 photons) would be 51 GB of engine words and an 76 GB
event file, beyond this machine; at the information-equivalent rates of section 3
(``--background-scale K``: background / K, the pulse that keeps the phase information)
a month is 1.6e8 (K = 40) or 1.6e7 (K = 400) photons. The photons are those of the
streamed campaign's seed (xnav.joint.distributed.part_photons: the same chunk streams),
written to OUTDIR/polar_evt.fits with the GTIs, and pulsar.par beside it.

The recipe: the six scans about the true elements, each element free with the other
five held (``max_iterations = 0``, the paper's own setting; ``--passes P`` > 0 runs the
Gauss-Seidel passes from the seed's prior instead), the paper's grids, ``--bootstrap``
replicates. Prints and writes OUTDIR/recipe.json: each element's error and quoted
1-sigma, the position and velocity error at t0 with the quoted state covariance (the six
sigmas independent), the wall and CPU time of the write and of the recipe.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np


def write_events(obs, seed: int, outdir: Path) -> dict:
    """The seed's photons (every part, time order) to polar_evt.fits through the
    simulator's own cards and streaming FITS writer; the GTIs as the simulator writes them."""
    from xnav.io.atomic import atomic_output
    from xnav.joint import distributed as dist
    from xnav.simulate import photons
    from xnav.simulate.fitsstream import StreamingTableWriter
    from xnav.simulate.scenario import _events_cards

    inst = obs.instruments[0]
    gti = obs.gti[inst.name]
    model = dist._model(obs.par_text)
    (outdir / "pulsar.par").write_text(obs.par_text)
    path = outdir / f"{inst.name.lower()}_evt.fits"
    exposure = float(np.sum(gti[:, 1] - gti[:, 0]))
    gti_rec = photons.recorded_gti(gti, photons.NoiseModel())
    dtype = np.dtype([("TIME", ">f8"), ("PI", ">i2"), ("DET_ID", ">i2")])
    n = n_pu = 0
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        cards = _events_cards(obs.scenario, inst, obs.mjdref, gti_rec, model, exposure)
        w = StreamingTableWriter(fh, cards)
        w.begin_table("EVENTS", dtype, cards, units={"TIME": "s", "PI": "chan"})
        for t, k in dist.part_photons(obs, seed, 0, obs.t0 - 1.0, obs.t1 + 1.0):
            z = np.zeros(t.size, dtype=np.int16)
            w.write_rows({"TIME": t, "PI": z, "DET_ID": z})
            n += t.size
            n_pu += k
        w.end_table()
        gcards = {k: v for k, v in cards.items()
                  if k in ("TELESCOP", "INSTRUME", "MJDREFI", "MJDREFF", "TIMESYS",
                           "TIMEREF", "TIMEUNIT", "TIMEZERO", "TSTART", "TSTOP")}
        w.begin_table("GTI", np.dtype([("START", ">f8"), ("STOP", ">f8")]), gcards,
                      units={"START": "s", "STOP": "s"})
        w.write_rows({"START": gti_rec[:, 0], "STOP": gti_rec[:, 1]})
        w.end_table()
    return {"file": str(path), "n_events": n, "n_pulsed": n_pu,
            "bytes": path.stat().st_size}


def main():
    sys.path.insert(0, str(Path(__file__).parent))
    from polar_month import equivalent_rates

    from xnav.joint import distributed as dist
    from xnav.joint.campaign import default_settings
    from xnav.orbit.elements import (Elements, elements_to_state, jacobian_elements_to_state,
                                     state_to_elements)
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.scan import DISPLAY, ELEMENTS

    ap = argparse.ArgumentParser()
    ap.add_argument("scenario")
    ap.add_argument("outdir")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--background-scale", type=float, default=400.0)
    ap.add_argument("--bootstrap", type=int, default=6)
    ap.add_argument("--passes", type=int, default=0)
    ap.add_argument("--batch", default="exact")
    ap.add_argument("--prior", type=float, nargs=6, default=(50.0, 1e-3, 0.3, 0.3, 30.0, 0.02))
    ap.add_argument("--hours", type=float, default=None,
                    help="keep +-H/2 hours about the epoch only (a check of the script)")
    args = ap.parse_args()
    out = Path(args.outdir)
    out.mkdir(parents=True, exist_ok=True)
    tables = tomllib.loads(Path(args.scenario).read_text())
    if args.hours:
        from xnav.time import format_epoch, parse_epoch

        mjd, sec = parse_epoch(tables["orbit"]["epoch"], "UTC")
        tables["simulation"]["start"] = format_epoch(mjd, sec - args.hours * 1800.0)
        tables["simulation"]["end"] = format_epoch(mjd, sec + args.hours * 1800.0)
    s_new, b_new = equivalent_rates(args.background_scale)
    tables.setdefault("instrument", {})["POLAR"] = {
        "base": "POLAR", "pulsed_rate_cps": s_new, "background_rate_cps": b_new}
    say = lambda m: print(m, file=sys.stderr, flush=True)
    obs = dist.build_observation(tables, args.scenario, log=say)
    settings = default_settings()
    settings["prior_elements_sigma"] = dict(zip(
        ("a_m", "e", "i_deg", "raan_deg", "argp_deg", "u_deg"), args.prior))
    truth_el, _, prior_state, _ = dist.draw_prior(obs, args.seed, settings)
    tic, cpu = time.perf_counter(), time.process_time()
    ev = write_events(obs, args.seed, out)
    ev.update(wall_s=time.perf_counter() - tic, cpu_s=time.process_time() - cpu)
    say(f"events: {ev['n_events']:.4g} photons ({ev['bytes'] / 1e9:.2f} GB) in {ev['wall_s']:.0f} s")
    truth = truth_el.as_array()
    start = truth if args.passes == 0 else state_to_elements(prior_state[:3],
                                                             prior_state[3:]).as_array()
    el = dict(zip(("a_km", "e", "i_deg", "raan_deg", "argp_deg", "M_deg"),
                  (start[0] / 1e3, start[1], *np.degrees(start[2:]))))
    cfg = config_from_tables({
        "inputs": {"events": [ev["file"]], "par": str(out / "pulsar.par")},
        "prior": {"epoch": tables["orbit"]["epoch"], **el},
        "force_model": dict(obs.scenario.force_model),
        "propagation": {"batch": args.batch},
        "navigation": {"bootstrap": args.bootstrap, "max_iterations": args.passes,
                       "seed": args.seed}}, "polar_recipe")
    tic, cpu = time.perf_counter(), time.process_time()
    res = prepare(cfg).run()
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    err = np.asarray(res.estimate) - truth
    sig = np.asarray(res.sigma)
    rows = {n: {"error": float(err[k] * DISPLAY[n][1]), "sigma": float(sig[k] * DISPLAY[n][1]),
                "unit": DISPLAY[n][0]} for k, n in enumerate(ELEMENTS)}
    # the answer at t0 against the truth, and the recipe's quoted state covariance with the
    # six sigmas taken as independent (as the paper quotes them; table4_seeds.recipe_rows)
    e_est = Elements.from_array(np.asarray(res.estimate, dtype=np.float64))
    r_est, v_est = elements_to_state(e_est)
    r_tru, v_tru = elements_to_state(truth_el)
    jac = jacobian_elements_to_state(e_est)
    cov = jac @ np.diag(sig ** 2) @ jac.T
    pos_err = float(np.linalg.norm(r_est - r_tru))
    vel_err = float(np.linalg.norm(v_est - v_tru))
    axis = float(np.sqrt(np.max(np.linalg.eigvalsh(cov[:3, :3]))))
    rec = {"seed": args.seed, "background_scale": args.background_scale, "events": ev,
           "passes": args.passes, "bootstrap": args.bootstrap, "converged": bool(res.converged),
           "message": res.message, "elements": rows, "recipe_wall_s": wall,
           "recipe_cpu_s": cpu, "position_error_m": pos_err, "velocity_error_m_s": vel_err,
           "state_covariance": cov.tolist(), "position_sigma_largest_axis_m": axis}
    (out / "recipe.json").write_text(json.dumps(rec, indent=1, default=float))
    for n, r in rows.items():
        print(f"{n:>5}: error {r['error']:+.4g} {r['unit']}, quoted 1-sigma {r['sigma']:.4g}, "
              f"3-sigma {3 * r['sigma']:.4g}  ({abs(r['error']) / r['sigma'] if r['sigma'] > 0 else math.inf:.2f} sigma)")
    print(f"at t0: {pos_err / 1e3:.2f} km, {vel_err:.2f} m/s from the truth; quoted position "
          f"1-sigma (largest axis, the elements independent) {axis / 1e3:.2f} km")
    print(f"{res.message}; recipe {wall:.0f} s wall, {cpu:.0f} s CPU")


if __name__ == "__main__":
    main()
