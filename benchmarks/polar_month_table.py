"""The table of a POLAR month campaign's seeds, and their coverage, from its seed files.

    python benchmarks/polar_month_table.py benchmarks/results/polar_month_fullrate

Reads every OUTDIR/seed_NNNNN.json that ``benchmarks/polar_month.py`` (or ``xnav
campaign``) wrote and prints, as Markdown: one row per seed (converged, prior and estimate
errors at t0, the quoted position axes, velocity error against its quoted sigma, the truth's
chi-squares in each quoted form, the seed's wall time), the errors' mean, rms and largest,
and the coverage of each quoted form over the seeds (``xnav.joint.campaign.summarise``).
Nothing is recomputed from photons: the figures are the files'.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from xnav.joint import campaign as cp


def seed_row(r: dict) -> dict:
    """The figures of one seed file (SI in, km and m/s out)."""
    truth = np.asarray(r["truth_state"], float)
    err = np.asarray(r["state_error"], float)
    cov = np.asarray(r["state_covariance"], float)
    prior = np.asarray(r["prior_state"], float)
    axes = np.sqrt(np.clip(np.linalg.eigvalsh(cov[:3, :3]), 0.0, None))[::-1]
    weak = r.get("weak_axis") or {}
    angle = next(iter((weak.get("angle_to_pulsar_deg") or {}).values()), math.nan)
    return {
        "seed": int(r["seed"]), "success": bool(r.get("success")), "nit": r.get("nit"),
        "photons": sum((r.get("n_events") or {}).values()),
        "prior_km": float(np.linalg.norm(prior[:3] - truth[:3])) / 1e3,
        "error_km": float(np.linalg.norm(err[:3])) / 1e3,
        "axes_km": axes / 1e3, "weak_angle_deg": float(angle),
        "v_error": float(np.linalg.norm(err[3:])),
        "v_sigma": float(math.sqrt(np.trace(cov[3:, 3:]))),
        "chi2_frame": float(r.get("chi2_orbit_frame", math.nan)),
        "lr": cp.likelihood_ratio_sandwich(r),   # as the coverage counts it
        "chi2_pos": float(r.get("chi2_position", math.nan)),
        "chi2_el": float(r.get("chi2_elements", math.nan)),
        "wall_s": float(r.get("wall_s", math.nan)),
    }


def markdown(rows: list[dict], summary: dict) -> str:
    out = ["| seed | converged (iterations) | photons | prior error (km) | estimate error (km) "
           "| quoted position 1 sigma, principal axes (km) | weak axis to the Crab (deg) "
           "| velocity error / quoted sqrt-trace (m/s) | chi2 orbit frame (6-d) | LR, photons / kappa (6-d) "
           "| chi2 position (3-d) | chi2 elements (6-d) | wall (s) |",
           "|---" * 13 + "|"]
    for w in rows:
        out.append(
            f"| {w['seed']} | {'yes' if w['success'] else 'NO'} ({w['nit']}) | {w['photons']:.3g} "
            f"| {w['prior_km']:.1f} | {w['error_km']:.2f} "
            f"| {', '.join(f'{x:.2f}' for x in w['axes_km'])} | {w['weak_angle_deg']:.0f} "
            f"| {w['v_error']:.1f} / {w['v_sigma']:.1f} | {w['chi2_frame']:.2f} | {w['lr']:.2f} "
            f"| {w['chi2_pos']:.2f} | {w['chi2_el']:.2f} | {w['wall_s']:.0f} |")
    e = np.array([w["error_km"] for w in rows])
    out += ["", f"position error at t0 over {len(rows)} seeds: mean {e.mean():.2f} km, "
                f"rms {math.sqrt(np.mean(e ** 2)):.2f} km, largest {e.max():.2f} km; "
                f"{int(np.sum(e <= 20.0))} of {len(rows)} within the paper's 20 km"]
    if "coverage" in summary:
        out += ["", "| region | " + " | ".join(f"{k} sigma" for k in summary["coverage"]) + " |",
                "|---" * (1 + len(summary["coverage"])) + "|",
                "| expected | " + " | ".join(f"{100 * c['expected']:.1f} %"
                                           for c in summary["coverage"].values()) + " |"]
        for key, label in (("orbit_frame_6d", "orbit frame, 6-d (quoted form)"),
                           ("likelihood_ratio_6d", "likelihood ratio, 6-d"),
                           ("position_3d", "position at t0, 3-d"),
                           ("elements_6d", "elements, 6-d"),
                           ("state_6d", "Cartesian state, 6-d (linear)")):
            vals = [c.get(key) for c in summary["coverage"].values()]
            if all(v is not None for v in vals):
                out.append(f"| {label} | " + " | ".join(f"{100 * v:.0f} %" for v in vals) + " |")
        b = [c["binomial_sigma"] for c in summary["coverage"].values()]
        out.append("| binomial 1 sigma | " + " | ".join(f"{100 * v:.0f} %" for v in b) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", help="a campaign's output folder (seed_NNNNN.json files)")
    args = ap.parse_args(argv)
    if not Path(args.outdir).is_dir():
        print(f"polar_month_table: {args.outdir}: no such folder", file=sys.stderr)
        return 2
    res = sorted(cp.load_results(args.outdir), key=lambda r: int(r["seed"]))
    failed = [r for r in res if "truth_state" not in r]
    for r in failed:
        print(f"polar_month_table: seed {r['seed']} left out: {r.get('message', 'no result')}",
              file=sys.stderr)
    res = [r for r in res if "truth_state" in r]
    if not res:
        print(f"polar_month_table: {args.outdir}: no seed file with a result", file=sys.stderr)
        return 2
    print(markdown([seed_row(r) for r in res], cp.summarise(res)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
