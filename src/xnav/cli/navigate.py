"""``xnav navigate CONFIG.toml``: determine the orbit from pulsar photons (SEPO).

Reads the configuration (see :mod:`xnav.sepo.config`), checks every input before any
work, runs the paper's scans with the fast engine, writes the JSON result (``-o``) and
the plots (``--plots DIR``), and prints the table in the layout of the paper's Table 4.

``--joint`` runs the joint estimate of all six elements instead
(:mod:`xnav.joint.navigate`): same inputs, a Gaussian prior from ``--prior-sigma`` or
from ``xnav fit-orbit`` output (``--prior-fit``), optional clock drift, and the
covariance of the state at t0 with its weak axis.
"""

from __future__ import annotations

import sys

from xnav.cli.common import atomic_output, command, parser, sigma_pair


EXIT_STATUS = """exit status:
  0    the answer converged (the recipe: every Gaussian fit succeeded and the passes
       converged; --joint: the Newton decrement fell below the tolerance)
  1    the work ran but did not converge: the result is still written (-o, --report),
       and its message says which criterion failed and how far from it the fit ended
       (e.g. "not converged in 50 iterations: still 0.3 sigma from the maximum")
  2    a user's mistake (bad file, option or configuration): one line on stderr,
       nothing written
  130  interrupted (SIGINT), 143 terminated (SIGTERM): nothing half-written

progress: stage and iteration lines go to stderr (statistic, Newton decrement,
elapsed time); --no-progress hides only the progress bar."""


def build_parser():
    p = parser("navigate", "determine the orbit from pulsar photons (SEPO grid search)")
    p.epilog = EXIT_STATUS
    import argparse

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("config", help="navigation TOML file")
    p.add_argument("--events", nargs="+", metavar="FILE", help="event files (override [inputs] events)")
    p.add_argument("--prior", metavar="ORBIT|a_km,e,i,raan,argp,M",
                   help="prior orbit: an orbit file, or six elements (km, deg)")
    p.add_argument("--par", metavar="FILE", help="pulsar .par (override [inputs] par)")
    p.add_argument("--statistic", choices=["chi2", "z2", "htest"], help="significance statistic")
    p.add_argument("--bootstrap", type=int, metavar="B", help="bootstrap replicates")
    p.add_argument("-o", "--output", metavar="RESULT.json", help="write the JSON result here")
    p.add_argument("--plots", metavar="DIR", help="write the scan and profile plots here")
    p.add_argument("--report", metavar="REPORT.html",
                   help="write the self-contained HTML report here (as xnav report does)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (the stage lines are still printed)")
    j = p.add_argument_group("joint estimate (--joint)")
    j.add_argument("--joint", action="store_true",
                   help="fit all six elements at once (xnav.joint) instead of the paper's scans")
    j.add_argument("--harmonics", type=int, default=16, help="Z^2_n harmonics (default 16)")
    j.add_argument("--first-span-h", type=float, default=None, metavar="H",
                   help="staged fit: first span +-H h about the epoch, doubled up to all "
                        "photons (default: from the prior's semi-major-axis uncertainty, "
                        "the span over which its along-track drift stays in the pulse's peak, "
                        "10 min to 6 h; 0: all photons at once)")
    j.add_argument("--prior-sigma", metavar="POS_M,VEL_M_S",
                   help="Gaussian prior on the state at t0 about the prior orbit, per axis")
    j.add_argument("--prior-fit", metavar="FIT.json",
                   help="prior covariance from xnav fit-orbit --json -o FIT.json, moved to t0")
    j.add_argument("--prior-inflate", type=float, default=1.0, metavar="K",
                   help="multiply the --prior-fit sigmas by K (force-model error; default 1)")
    j.add_argument("--prior-floor", metavar="POS_M,VEL_M_S", default=None,
                   help="add this isotropic sigma to the --prior-fit covariance")
    j.add_argument("--shared-offset", action="store_true",
                   help="event lists of one pulsar share one template and phase offset")
    j.add_argument("--clock-drift", action="store_true",
                   help="fit a clock-rate error (s/s) as a nuisance")
    return p


def _joint(args, cfg, prep) -> int:
    from pathlib import Path

    from xnav.joint.navigate import JointSettings, format_result, navigate_joint

    st = JointSettings(harmonics=args.harmonics, first_span_h=args.first_span_h,
                       shared_offset=args.shared_offset, clock_drift=args.clock_drift,
                       bootstrap=int(args.bootstrap or 0), seed=cfg.seed,
                       prior_sigma=None if args.prior_sigma is None
                       else sigma_pair(args.prior_sigma, "--prior-sigma"),
                       prior_fit=args.prior_fit, prior_inflate=args.prior_inflate,
                       prior_floor=(0.0, 0.0) if args.prior_floor is None
                       else sigma_pair(args.prior_floor, "--prior-floor", allow_zero=True))
    out = navigate_joint(prep, st, log=lambda m: print(m, file=sys.stderr, flush=True))
    if args.output:
        from xnav.sepo.result import dumps

        with atomic_output(args.output) as tmp:
            Path(tmp).write_text(dumps(out))
    if args.report:
        from xnav.report.html import write_report

        write_report(out, args.report)
    print(format_result(out))
    return 0 if out["success"] else 1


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

    out = {}
    for label, el in (("prior orbit", outcome.prior), ("solution", outcome.estimate)):
        traj = prep.reference if label == "prior orbit" else prep.family(el[None, :])[0]
        out[label] = np.zeros(n_bins, dtype=np.int64)
        for t in prep.time_blocks(0):  # block by block: no per-photon array of the whole set
            ph = prep.phase_of(prep.correct(traj, t))
            out[label] += np.bincount(bin_index(ph, n_bins), minlength=n_bins)
    return out


@command("navigate")
def main(argv=None):
    from pathlib import Path

    from xnav.report.sepo_table import table
    from xnav.sepo.config import apply_overrides, load_config
    from xnav.sepo.pipeline import prepare
    from xnav.sepo.result import build_result, dumps

    args = build_parser().parse_args(argv)
    from xnav.cruise.scenario import is_cruise_file

    if is_cruise_file(args.config):  # a [cruise] configuration (issue 14): the joint estimate
        from xnav.cruise import commands

        return commands.navigate(args)
    cfg = apply_overrides(load_config(args.config), events=args.events, prior=args.prior,
                          par=args.par, statistic=args.statistic, bootstrap=args.bootstrap)
    if args.output:
        out_dir = Path(args.output).parent
        if str(out_dir) and not Path(out_dir).is_dir():
            from xnav.errors import XnavError
            raise XnavError(f"-o {args.output}: the folder {out_dir} does not exist")
    if args.report:
        from xnav.report.html import check_output

        check_output(args.report, "--report")
    if args.joint:
        from xnav.errors import XnavError

        if args.plots:
            raise XnavError("--plots: the scan plots belong to the paper's recipe, not --joint")
        if args.prior_fit is not None and not Path(args.prior_fit).is_file():
            raise XnavError(f"--prior-fit {args.prior_fit}: no such file")
        # streamed from the files (bounded memory) unless the bootstrap needs the photons
        return _joint(args, cfg, prepare(cfg, streaming=not args.bootstrap))
    prep = prepare(cfg, streaming=True)  # every check before any work; times read in blocks
    bar, update = progress_bar(not args.no_progress, "SEPO candidates")
    try:
        outcome = prep.run(progress=update)
    finally:
        if bar is not None:
            bar.close()
    from xnav.sepo.result import report_keys

    result = build_result(outcome, settings=cfg.settings(), hashes=prep.hashes,
                          mjdref=prep.mjdref, t0=prep.t0,
                          extra=report_keys(prep, {"prior orbit": outcome.prior,
                                                   "solution": outcome.estimate}))
    if cfg.batch == "interpolated":  # how the interpolated candidates' checks went
        result["candidates_batch"] = prep.batch_stats.as_dict()
    if args.output:
        with atomic_output(args.output) as tmp:
            Path(tmp).write_text(dumps(result))
    if args.plots:
        from xnav.report.sepo_plots import write_plots

        write_plots(result, args.plots, profiles_for(prep, outcome, cfg.statistic.n_bins))
    if args.report:
        from xnav.report.html import write_report

        write_report(result, args.report)
    print(table(result))
    fits_ok = outcome.final is not None and all(r.fit.ok for r in outcome.final.scans["combined"])
    # exit 1: a fit failed, or the iteration did not converge (0 iterations: the paper's
    # single pass, nothing to converge)
    return 0 if fits_ok and (outcome.converged or cfg.max_iterations == 0) else 1
