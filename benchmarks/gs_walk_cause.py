"""Why the recipe's Gauss-Seidel passes walk away from the truth (issue 11, item 2): a
measurement on one seed's photons.

Input: a summary of ``table4_gauss_seidel.py`` (its row's prior, pass centres, estimate and
the truth). The seed's 5-day observation is simulated again (the same scenario and seed,
so the same photons), and for each orbit of the walk (the truth, the prior, the centre at
the start of every pass, the estimate), propagated exactly with the paper's full force
model, every photon of the row's instruments is phased (barycentric correction and the
pulsar's ephemeris, as the recipe's candidates are) to give:

* the recipe's binned chi-square (50 bins) of the fold: the objective the passes climb
  (the same as the summary's ``objective``, computed here from the photon phases without
  the engine's compression);
* the phase the orbit adds to each photon against the truth's orbit (the nearest
  difference of the fractional phases: an orbit tens of km off moves a photon by well
  under half a cycle): mean and standard deviation over the photons, in cycles and in
  bins.

And at the truth's orbit, the chi-square of the same fold with every phase shifted by one
constant ``delta`` (a grid of 81 values over +-1 bin): how much chi-square a pure phase
shift, which the orbit cannot see, is worth. When the walked orbits add a nearly constant
phase (small standard deviation) whose mean is where the shifted truth scores highest,
and their chi-square gain over the truth is about the shift's gain, then the passes climb
the binned chi-square's preference for a peak centred in a bin (section 2c of
docs/paper-reproduction.md), not towards the orbit. A shift-invariant statistic
(``z2``) has no such gain by construction.

Memory: the photons are read and phased a block at a time; per orbit only the 50-bin
histogram, the running sums of the phase differences and a fine 4000-bin histogram (the
truth only) are kept.

    PYTHONPATH=src python benchmarks/gs_walk_cause.py benchmarks/results/table4_gs_le/seed_00001.json \\
        --row LE --work /tmp/gswc --json benchmarks/results/gs_walk_cause/le_seed_00001.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table4_gauss_seidel import _km_deg  # noqa: E402
from table4_seeds import EPOCH, FORCE, ROWS, scenario_tables  # noqa: E402

N_BINS = 50
FINE = 80  # fine bins per recipe bin: the constant shifts step by 1/80 of a bin


def walk_points(row: dict, truth: np.ndarray) -> dict:
    pts = {"truth": truth, "prior": np.asarray(row["prior"], float)}
    for k, p in enumerate(row["passes"]):
        pts[f"pass_{k + 1}"] = np.asarray(p["centre"], float)
    pts["estimate"] = np.asarray(row["estimate"], float)
    return pts


def measure(prep, points: dict) -> dict:
    """Chi-square and phase differences of every orbit in ``points`` (the first: the
    truth), one pass over the photons, a block at a time."""
    from xnav.sepo.statistics import bin_index, chi2_from_hist

    names = list(points)
    trajs = [prep.family(np.asarray(points[n], float)[None, :])[0] for n in names]
    hist = np.zeros((len(names), N_BINS))
    fine = np.zeros(N_BINS * FINE)
    s1 = np.zeros(len(names))
    s2 = np.zeros(len(names))
    count = 0
    for k in range(len(prep.names)):
        for tb in prep.time_blocks(k):
            ph = [prep.phase_of(prep.correct(tr, tb)) for tr in trajs]
            for j, p in enumerate(ph):
                hist[j] += np.bincount(bin_index(p, N_BINS), minlength=N_BINS)
                d = p - ph[0]
                d -= np.round(d)  # fractional phases: the difference is the nearest one
                s1[j] += d.sum()
                s2[j] += (d * d).sum()
            fine += np.bincount(bin_index(ph[0], N_BINS * FINE), minlength=N_BINS * FINE)
            count += tb.size
    mean = s1 / count
    sd = np.sqrt(np.maximum(s2 / count - mean ** 2, 0.0))
    chi2 = chi2_from_hist(hist)
    # the truth's fold with every phase moved by delta = s / (N_BINS FINE) cycle
    shifts = np.arange(-FINE, FINE + 1)
    shifted = np.array([chi2_from_hist(np.roll(fine, s).reshape(N_BINS, FINE).sum(axis=1))
                        for s in shifts])
    best = int(np.argmax(shifted))
    out = {"n_photons": int(count), "chi2_truth": float(chi2[0]), "orbits": {},
           "constant_shift": {"delta_bins": (shifts / FINE).tolist(),
                              "chi2_minus_truth": (shifted - chi2[0]).tolist(),
                              "best_delta_bins": float(shifts[best] / FINE),
                              "best_gain": float(shifted[best] - chi2[0])}}
    for j, n in enumerate(names):
        out["orbits"][n] = {"chi2": float(chi2[j]), "chi2_minus_truth": float(chi2[j] - chi2[0]),
                            "phase_mean_cycles": float(mean[j]), "phase_sd_cycles": float(sd[j]),
                            "phase_mean_bins": float(mean[j] * N_BINS),
                            "phase_sd_bins": float(sd[j] * N_BINS)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("summary", help="a table4_gauss_seidel.py summary (seed_NNNNN.json)")
    ap.add_argument("--row", default="LE", help="of " + ", ".join(ROWS))
    ap.add_argument("--work", default=tempfile.gettempdir())
    ap.add_argument("--json", help="write the measurement here")
    args = ap.parse_args(argv)
    if args.row not in ROWS:
        ap.error(f"--row {args.row!r}: expected one of {', '.join(ROWS)}")
    summ = json.loads(Path(args.summary).read_text())
    if args.row not in summ.get("rows", {}) or "passes" not in summ["rows"][args.row]:
        ap.error(f"{args.summary}: no row {args.row!r} with passes")
    from xnav.io.atomic import atomic_output
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare
    from xnav.simulate.scenario import run_scenario, scenario_from_tables

    seed = int(summ["seed"])
    row = summ["rows"][args.row]
    truth = np.asarray(summ["elements_truth"], float)
    scn = scenario_from_tables(scenario_tables(seed), "gs_walk_cause")
    scn.seed = seed
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=f"gswc_{seed:05d}.", dir=work))
    t = time.perf_counter()
    try:
        run_scenario(scn, folder, progress=False)
        km_deg = _km_deg(np.asarray(row["prior"], float))
        cfg = config_from_tables({
            "inputs": {"events": [str(folder / f"{n.lower()}_evt.fits") for n in ROWS[args.row]],
                       "par": str(folder / "pulsar.par")},
            "prior": {"epoch": EPOCH, **km_deg}, "force_model": dict(FORCE),
            "statistic": {"kind": "chi2", "n_bins": N_BINS}}, "gs_walk_cause")
        prep = prepare(cfg, log=None, streaming=True)
        out = {"summary": str(args.summary), "seed": seed, "row": args.row,
               **measure(prep, walk_points(row, truth))}
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    out["wall_s"] = time.perf_counter() - t
    print(f"seed {seed} {args.row}: {out['n_photons']} photons, chi2 at the truth "
          f"{out['chi2_truth']:.1f}; a constant shift of {out['constant_shift']['best_delta_bins']:+.3f}"
          f" bin gains {out['constant_shift']['best_gain']:+.1f}")
    print(f"{'orbit':>10} {'chi2 - truth':>13} {'phase mean (bin)':>17} {'phase sd (bin)':>15}")
    for n, o in out["orbits"].items():
        print(f"{n:>10} {o['chi2_minus_truth']:>13.1f} {o['phase_mean_bins']:>17.4f} "
              f"{o['phase_sd_bins']:>15.4f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(Path(args.json)) as tmp:
            Path(tmp).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
