"""``xnav fit-orbit``: fit an orbit to position fixes, then predict it and measure the error.

    xnav fit-orbit FIXES [--fit-span 1d] [--predict 5d] [--start ISO|MJDx] [--json]
                   [--degree 70] [--drag nrlmsise00|harris-priester|none] [--no-srp]
                   [--no-sun] [--no-moon] [--area-to-mass 0.01] [--cd 2.2] [--cr 1.5]
                   [--no-fit-cd] [--no-fit-cr] [--sigma 1.0] [--outlier-k 5] [-o FIT.json]

FIXES is any orbit file :func:`xnav.io.orbits.read_orbit` reads (SP3, FPorbit, NICER
.orb, FT2, HXMT, OEM). The state at the start of the file (or ``--start``) and, by
default, Cd and Cr are fitted by batch least squares to the fixes of the fit span; the
fitted orbit is then propagated over the prediction span and compared with the fixes
there. Durations take a unit: ``90s``, ``30m``, ``6h``, ``1d`` (plain numbers are s).

With drag or SRP fitted only Cd*A/m and Cr*A/m are determined, so ``--area-to-mass``
(m^2/kg) only sets the scale of the printed Cd, Cr (0.01 m^2/kg is a typical LEO value).

``--json`` prints (and ``-o`` writes) one JSON object: ``fit_rms_m`` (3-D rms of the fit
residuals), ``max_pos_err_m`` (over every fix of the prediction span), ``pos_err_m``
(the 3-D error at each whole hour after the end of the fit span, ``pos_err_hours``;
taken at the fix at that time, or from the fixes' Hermite interpolant where no fix lies
within 1 ms), the fitted state, Cd, Cr, their 1-sigma, the iterations and whether the
fit converged. Exit status 0, 1 if the fit did not converge, 2 for bad input.
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys

import numpy as np

from xnav.cli.common import atomic_output, command, parser
from xnav.errors import XnavError

_UNITS = {"s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}


def parse_duration(text: str, what: str) -> float:
    """'90s', '30m', '6h', '1.5d' or a plain number of seconds -> seconds."""
    m = re.fullmatch(r"\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*(s|m|min|h|d)?\s*", text)
    if not m:
        raise XnavError(f"{what} {text!r}: expected a duration such as 90s, 30m, 6h or 1d")
    return float(m.group(1)) * _UNITS[m.group(2) or "s"]


def build_parser():
    p = parser("fit-orbit", "fit an orbit to position fixes and predict it")
    p.add_argument("fixes", help="orbit file with the position fixes (SP3, FPorbit, OEM, ...)")
    p.add_argument("--fit-span", default="1d", help="length of the fit span (default 1d)")
    p.add_argument("--predict", default="0s",
                   help="length of the prediction after the fit span (default 0: fit only)")
    p.add_argument("--start", default=None,
                   help="start of the fit span, ISO UTC or MJD<number> (default: first fix)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("-o", "--output", default=None, help="also write the JSON to this file")
    p.add_argument("--degree", type=int, default=70, help="gravity degree and order (70)")
    p.add_argument("--drag", default="nrlmsise00",
                   choices=["nrlmsise00", "harris-priester", "none"], help="drag model")
    p.add_argument("--no-srp", action="store_true", help="switch solar radiation pressure off")
    p.add_argument("--no-sun", action="store_true", help="switch the Sun's attraction off")
    p.add_argument("--no-moon", action="store_true", help="switch the Moon's attraction off")
    p.add_argument("--area-to-mass", type=float, default=0.01,
                   help="area-to-mass ratio, m^2/kg (default 0.01)")
    p.add_argument("--cd", type=float, default=2.2, help="drag coefficient (start value)")
    p.add_argument("--cr", type=float, default=1.5, help="radiation coefficient (start value)")
    p.add_argument("--no-fit-cd", action="store_true", help="keep Cd fixed")
    p.add_argument("--no-fit-cr", action="store_true", help="keep Cr fixed")
    p.add_argument("--sigma", type=float, default=1.0,
                   help="position fix 1-sigma per axis, m (default 1)")
    p.add_argument("--outlier-k", type=float, default=5.0,
                   help="reject fixes with 3-D residual above K x rms (default 5)")
    p.add_argument("--step", type=float, default=60.0, help="integration step, s (default 60)")
    p.add_argument("--max-iter", type=int, default=12, help="iteration cap (default 12)")
    return p


def _hourly_errors(fit, fixes, t_end_fit, t_end, res):
    """3-D error at each whole hour after the fit span (fix there, else its interpolant)."""
    hours = np.arange(1, int(np.floor((t_end - t_end_fit) / 3600.0 + 1e-9)) + 1)
    t_h = t_end_fit + 3600.0 * hours
    t_h = t_h[t_h <= fixes.t[-1]]
    hours = hours[: t_h.size]
    if t_h.size == 0:
        return [], []
    rm, _ = res.sample(t_h)
    k = np.clip(np.searchsorted(fixes.t, t_h), 0, fixes.t.size - 1)
    k2 = np.clip(k - 1, 0, fixes.t.size - 1)
    k = np.where(np.abs(fixes.t[k2] - t_h) < np.abs(fixes.t[k] - t_h), k2, k)
    at_fix = np.abs(fixes.t[k] - t_h) < 1e-3
    rf = fixes.r[k].copy()
    if not at_fix.all():
        ri, _ = fixes.interpolate(t_h[~at_fix])
        rf[~at_fix] = ri
    err = np.linalg.norm(rm - rf, axis=1)
    return [int(h) for h in hours], [float(e) for e in err]


@command("fit-orbit")
def main(argv=None):
    args = build_parser().parse_args(argv)
    from xnav.io.orbits import read_orbit
    from xnav.orbit.fit import fit_orbit, prediction_errors
    from xnav.orbit.propagator import ForceModel
    from xnav.time import format_epoch, parse_epoch, rebase

    fit_span = parse_duration(args.fit_span, "--fit-span")
    predict = parse_duration(args.predict, "--predict")
    if fit_span <= 0:
        raise XnavError(f"--fit-span {args.fit_span!r} must be positive")
    if predict < 0:
        raise XnavError(f"--predict {args.predict!r} must not be negative")
    if not (np.isfinite(args.area_to_mass) and args.area_to_mass > 0):
        raise XnavError(f"--area-to-mass {args.area_to_mass} must be a positive number (m^2/kg)")
    if not (np.isfinite(args.sigma) and args.sigma > 0):
        raise XnavError(f"--sigma {args.sigma} must be a positive number (m)")
    if args.degree < 0:
        raise XnavError(f"--degree {args.degree} must be >= 0")
    fixes = read_orbit(args.fixes)
    if args.start is None:
        t_start = float(fixes.t[0])
    else:
        mjd, sec = parse_epoch(args.start)
        t_start = float(rebase(sec, mjd, fixes.mjdref))
    t_stop = t_start + fit_span
    if t_stop > fixes.t[-1] + 1e-6:
        raise XnavError(f"{args.fixes}: the fit span ends after the last fix; the file covers "
                        f"{fixes.describe_range()}: shorten --fit-span or move --start")
    drag = args.drag != "none"
    srp = not args.no_srp
    force = ForceModel(gravity_degree=args.degree, sun=not args.no_sun, moon=not args.no_moon,
                       drag=drag, drag_model=args.drag if drag else "nrlmsise00", srp=srp,
                       cd=args.cd, cr=args.cr, area_m2=args.area_to_mass if (drag or srp) else None,
                       mass_kg=1.0 if (drag or srp) else None)
    fit = fit_orbit(fixes, t_start, t_stop, force=force, fit_cd=drag and not args.no_fit_cd,
                    fit_cr=srp and not args.no_fit_cr, sigma_m=args.sigma, step=args.step,
                    max_iter=args.max_iter, outlier_k=args.outlier_k)
    out = {
        "fixes": str(args.fixes),
        "fit_start_utc": format_epoch(fixes.mjdref, t_start),
        "fit_span_s": fit_span,
        "n_fixes_fit": int(fit.t.size),
        "n_fixes_used": fit.n_used,
        "n_rejected": int(fit.t.size - fit.n_used),
        "iterations": fit.iterations,
        "converged": fit.converged,
        "message": fit.message,
        "fit_rms_m": fit.rms_m,
        "force_terms": fit.force.terms(),
        "state_gcrs": {"epoch_utc": format_epoch(fixes.mjdref, t_start),
                       "mjdref_tt": fixes.mjdref, "t_tt_s": t_start,
                       "r_m": [float(x) for x in fit.r0], "v_m_s": [float(x) for x in fit.v0]},
        "cd": fit.force.cd if "cd" in fit.params else None,
        "cr": fit.force.cr if "cr" in fit.params else None,
        "area_to_mass_m2_kg": args.area_to_mass,
        "sigma": {k: float(v) for k, v in fit.sigmas.items()},
        # for xnav.joint.prior.prior_from_fit: the scaled formal covariance of the fitted
        # parameters (m, m/s, dimensionless) at state_gcrs, and the force model to move it
        "covariance": {"params": list(fit.params),
                       "matrix": np.asarray(fit.covariance_scaled, float).tolist()},
        "force_model": dataclasses.asdict(fit.force),
    }
    if predict > 0:
        t_end = min(t_stop + predict, float(fixes.t[-1]))
        if t_end <= t_stop:
            raise XnavError(f"{args.fixes}: no fixes after the fit span to compare the prediction "
                            f"with; the file covers {fixes.describe_range()}")
        tt, err, res = prediction_errors(fit, fixes, t_stop, t_end, step=args.step)
        hours, herr = _hourly_errors(fit, fixes, t_stop, t_end, res)
        out.update({"predict_span_s": float(t_end - t_stop),
                    "predict_requested_s": predict,
                    "n_fixes_predict": int(tt.size),
                    "max_pos_err_m": float(err.max()),
                    "rms_pos_err_m": float(np.sqrt(np.mean(err**2))),
                    "pos_err_hours": hours, "pos_err_m": herr})
    text = json.dumps(out, indent=1)
    if args.output:
        with atomic_output(args.output) as tmp:
            tmp.write_text(text + "\n")
    if args.json:
        print(text)
    else:
        print(f"fit of {out['fixes']}: {out['n_fixes_used']}/{out['n_fixes_fit']} fixes, "
              f"{fit.iterations} iterations, {'converged' if fit.converged else 'NOT converged'}"
              f", rms {fit.rms_m:.3f} m")
        if out.get("cd") is not None:
            print(f"  Cd = {out['cd']:.4f} +- {out['sigma']['cd']:.4f} (A/m {args.area_to_mass})")
        if out.get("cr") is not None:
            print(f"  Cr = {out['cr']:.4f} +- {out['sigma']['cr']:.4f}")
        if predict > 0:
            print(f"  prediction over {out['predict_span_s'] / 3600:.2f} h: max error "
                  f"{out['max_pos_err_m']:.2f} m")
            for h, e in zip(out["pos_err_hours"], out["pos_err_m"]):
                if h <= 6 or h % 6 == 0:
                    print(f"    +{h:4d} h  {e:12.2f} m")
    if not fit.converged:
        print(f"xnav fit-orbit: warning: {fit.message}", file=sys.stderr)
        return 1
    return 0
