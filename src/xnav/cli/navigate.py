"""``xnav navigate CONFIG.toml``: determine the orbit from pulsar photons (SEPO).

Reads the configuration (see :mod:`xnav.sepo.config`), checks every input before any
work, runs the paper's scans with the fast engine, writes the JSON result (``-o``) and
the plots (``--plots DIR``), and prints the table in the layout of the paper's Table 4.
"""

from __future__ import annotations

import sys

from xnav.cli.common import atomic_output, command, parser


def build_parser():
    p = parser("navigate", "determine the orbit from pulsar photons (SEPO grid search)")
    p.add_argument("config", help="navigation TOML file")
    p.add_argument("--events", nargs="+", metavar="FILE", help="event files (override [inputs] events)")
    p.add_argument("--prior", metavar="ORBIT|a_km,e,i,raan,argp,M",
                   help="prior orbit: an orbit file, or six elements (km, deg)")
    p.add_argument("--par", metavar="FILE", help="pulsar .par (override [inputs] par)")
    p.add_argument("--statistic", choices=["chi2", "z2", "htest"], help="significance statistic")
    p.add_argument("--bootstrap", type=int, metavar="B", help="bootstrap replicates")
    p.add_argument("-o", "--output", metavar="RESULT.json", help="write the JSON result here")
    p.add_argument("--plots", metavar="DIR", help="write the scan and profile plots here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def progress_bar(enabled: bool, desc: str):
    """A tqdm bar counting candidate evaluations (None when disabled or not a terminal)."""
    if not enabled or not sys.stderr.isatty():
        return None, lambda n: None
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit="cand", file=sys.stderr)
    return bar, bar.update


def profiles_for(prep, outcome, n_bins: int = 50) -> dict:
    """Profiles folded with the prior and with the solution (first instrument)."""
    import numpy as np

    from xnav.sepo.statistics import bin_index

    t = prep.times[0]
    out = {}
    for label, el in (("prior orbit", outcome.prior), ("solution", outcome.estimate)):
        traj = prep.reference if label == "prior orbit" else prep.family(el[None, :])[0]
        ph = prep.phase_of(prep.correct(traj, t))
        out[label] = np.bincount(bin_index(ph, n_bins), minlength=n_bins)
    return out


@command("navigate")
def main(argv=None):
    from pathlib import Path

    from xnav.report.sepo_table import table
    from xnav.sepo.config import apply_overrides, load_config
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.result import build_result, dumps

    args = build_parser().parse_args(argv)
    cfg = apply_overrides(load_config(args.config), events=args.events, prior=args.prior,
                          par=args.par, statistic=args.statistic, bootstrap=args.bootstrap)
    if args.output:
        out_dir = Path(args.output).parent
        if str(out_dir) and not Path(out_dir).is_dir():
            from xnav.errors import XnavError
            raise XnavError(f"-o {args.output}: the folder {out_dir} does not exist")
    prep = prepare(cfg)  # every check before any work
    bar, update = progress_bar(not args.no_progress, "SEPO candidates")
    try:
        outcome = prep.run(progress=update)
    finally:
        if bar is not None:
            bar.close()
    result = build_result(outcome, settings=cfg.settings(), hashes=prep.hashes,
                          mjdref=prep.mjdref, t0=prep.t0)
    if args.output:
        with atomic_output(args.output) as tmp:
            Path(tmp).write_text(dumps(result))
    if args.plots:
        from xnav.report.sepo_plots import write_plots

        write_plots(result, args.plots, profiles_for(prep, outcome, cfg.statistic.n_bins))
    print(table(result))
    fits_ok = outcome.final is not None and all(r.fit.ok for r in outcome.final.scans["combined"])
    # exit 1: a fit failed, or the iteration did not converge (0 iterations: the paper's
    # single pass, nothing to converge)
    return 0 if fits_ok and (outcome.converged or cfg.max_iterations == 0) else 1
