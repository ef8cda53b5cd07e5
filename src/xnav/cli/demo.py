"""``xnav demo``: the whole navigation chain on an embedded default, printed against the truth.

Default: simulate (``xnav.simulate``) an Insight-HXMT LE observation of the Crab on the
paper's orbit (the last 12 hours before the paper's epoch 2017-09-05T07:59 UTC), start
from a prior off by known amounts inside the grid, navigate with the SEPO scans and the
fast engine, and print the paper's Table 4 layout against the truth. To finish in about
two minutes on two cores it uses a shorter span (12 h instead of 5 days), the paper's
grid ranges with twice its steps, 4 bootstrap replicates and at most 2 Gauss-Seidel
passes (all stated on screen). ``--full`` runs the paper's 5 days, grid and 10
replicates (tens of minutes).

``--rxte`` runs the first version of the demo: it folds the real RXTE PSR B1509-58 data
with the photon timing chain (event and orbit readers, barycentric correction,
par-file phase, folding statistics). The RXTE files are looked for in ``shared/data/rxte_b1509`` beside the repository. The folder is looked for, in order, in (event and orbit readers, barycentric correction,
par-file phase, folding statistics) on the RXTE PCA observation kept in
``shared/data/rxte_b1509`` beside the repository. The folder is looked for, in order, in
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

from xnav.cli.common import command, parser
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
PAPER_EPOCH = "2017-09-05T07:59:00"


def navigation_demo(args) -> int:
    import math
    import tempfile
    import time

    import numpy as np

    from xnav.report.sepo_table import table
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.result import build_result
    from xnav.simulate.scenario import Scenario, run_scenario
    from xnav.simulate import instruments as instr_mod

    try:
        off = [float(x) for x in args.offset.split(",")]
        assert len(off) == 6
    except (ValueError, AssertionError):
        raise XnavError(f"--offset {args.offset!r}: give six numbers a_m,e,i_deg,raan_deg,"
                        "argp_deg,M_deg") from None
    full = args.full
    start = "2017-08-31T10:00:00" if full else (args.start or "2017-09-04T20:00:00")
    elements = (6922.8781, 0.00181017, 42.9715, 207.0229, 116.9049, 22.5215)
    grid_steps = 1.0 if full else 2.0
    boot = 10 if full else 4
    iters = (4 if full else 2) if args.passes is None else args.passes
    print(f"xnav demo: Insight-HXMT LE, Crab, {start} to {PAPER_EPOCH} UTC on the paper's "
          f"orbit ({'the paper' + chr(39) + 's 5 days' if full else 'a 12 h span, not the paper' + chr(39) + 's 5 days: --full for those'})")
    print(f"  grid: the paper's Table 3 ranges, steps x{grid_steps:g}; {boot} bootstrap "
          f"replicates; " + (f"at most {iters} Gauss-Seidel passes" if iters else
                                  "one pass at the prior (the paper's method)") + "; chi2 with 50 bins; seed {args.seed}")
    print(f"  prior = truth + (a {off[0]:g} m, e {off[1]:g}, i {off[2]:g} deg, raan {off[3]:g} deg, "
          f"argp {off[4]:g} deg, M {off[5]:g} deg)")
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="xnav-demo-") as tmp:
        scn = Scenario(instruments=[instr_mod.get_instrument("LE")], start=start,
                       end="2017-09-05T08:00:00", epoch=PAPER_EPOCH, elements_km_deg=elements,
                       seed=args.seed)
        t = time.perf_counter()
        summary = run_scenario(scn, tmp, progress=False)
        print(f"  simulated in {time.perf_counter() - t:.0f} s")
        prior = dict(a_km=elements[0] + off[0] / 1e3, e=elements[1] + off[1],
                     i_deg=elements[2] + off[2], raan_deg=elements[3] + off[3],
                     argp_deg=elements[4] + off[4], M_deg=elements[5] + off[5])
        lo = {"a_m": (-200, 200, 20), "e": (-0.0018, 0.0182, 0.001), "i_deg": (-0.5, 0.5, 0.05),
              "raan_deg": (-1, 1, 0.1), "argp_deg": (-1, 1, 0.1), "M_deg": (-1, 1, 0.1)}
        grid = {k: [v[0], v[1], v[2] * grid_steps] for k, v in lo.items()}
        cfg = config_from_tables({
            "inputs": {"events": [str(Path(tmp) / "le_evt.fits")], "par": str(Path(tmp) / "pulsar.par")},
            "prior": {"epoch": PAPER_EPOCH, **prior}, "grid": grid,
            "navigation": {"bootstrap": boot, "max_iterations": iters, "seed": args.seed}},
            "demo")
        prep = prepare(cfg)
        print(f"  {prep.times[0].size} LE events; navigating ...")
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
        result = build_result(outcome, settings=cfg.settings(), hashes=prep.hashes,
                              mjdref=prep.mjdref, t0=prep.t0, truth=truth)
        print(f"  navigated in {time.perf_counter() - t:.0f} s (total {time.perf_counter() - t_all:.0f} s); "
              f"engine: {outcome.engine_info}")
        print()
        print(table(result, against="truth"))
        print("  paper (LE, 5 days) 3-sigma errors: a 11.75 m, e 1.03e-3, i 0.02, raan 0.06, "
              "argp 0.09, M 0.09 deg")
        print("  bootstrap spread of the fitted optima (1 sigma): " + ", ".join(
            f"{k} {v:.3g}" for k, v in result.get("combined_bootstrap_sigma", {}).items()))
    return 0


@command("demo")
def main(argv=None):
    p = parser("demo", "simulate an Insight-HXMT LE Crab observation and navigate it (SEPO)")
    p.add_argument("--full", action="store_true", help="the paper's 5 days, grid and 10 replicates")
    p.add_argument("--offset", default=DEFAULT_OFFSET, metavar="a_m,e,i,raan,argp,M",
                   help=f"prior minus truth (m, -, deg x4; default {DEFAULT_OFFSET})")
    p.add_argument("--start", help="start of the simulated span (UTC; default 12 h before the epoch)")
    p.add_argument("--passes", type=int, metavar="N",
                   help="Gauss-Seidel passes (0: the paper's single pass at the prior)")
    p.add_argument("--seed", type=int, default=1, help="simulation and bootstrap seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--rxte", action="store_true",
                   help="instead: fold the real RXTE PSR B1509-58 data (the first demo)")
    p.add_argument("--nbins", type=int, default=20, help="profile bins for --rxte (default 20)")
    args = p.parse_args(argv)
    if args.rxte:
        return rxte_fold(args)
    return navigation_demo(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
