"""The recipe's candidates: exact batch against the interpolated one (xnav.sepo.candidates).

For each of the six scans of the paper's Table 3 grid about the paper's orbit (its
epoch and elements), the 5-day span of Table 4 and the paper's full force model (70x70,
Sun, Moon, NRLMSISE-00 drag, SRP, RKF7(8) at 60 s): every candidate propagated exactly
(``propagate_batch``, the recipe's default) and interpolated from the Chebyshev nodes
(``interpolated_states``). Prints per scan the largest position and velocity difference
over the span and over the candidates, the light-time it makes along the Crab, and the
wall time of each, with the ratio.

    python benchmarks/bench_candidates.py [--hours 118] [--nodes 7] [--scans a,e,i,raan,argp,M]
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial

import numpy as np

ELEMENTS = ("a", "e", "i", "raan", "argp", "M")
EPOCH = "2017-09-05T07:59:00"
PAPER_KM_DEG = (6922.8781, 0.00181017, 42.9715, 207.0229, 116.9049, 22.5215)
FORCE = {"gravity_degree": 70, "sun": True, "moon": True, "drag": True, "srp": True,
         "cd": 2.2, "cr": 1.3, "area_m2": 12.0, "mass_kg": 2500.0}
CRAB_RA_DEC_DEG = (83.633218, 22.014464)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=118.0, help="span ending at the epoch")
    ap.add_argument("--nodes", type=int, default=7)
    ap.add_argument("--scans", default=",".join(ELEMENTS))
    args = ap.parse_args(argv)
    from xnav.orbit.elements import Elements, elements_to_state_many
    from xnav.orbit.propagator import ForceModel, propagate_batch
    from xnav.sepo.candidates import BatchStats, interpolated_states
    from xnav.sepo.scan import Grid, candidates_for
    from xnav.time import parse_epoch

    mjdref, t0 = parse_epoch(EPOCH)  # TT seconds since the day's start
    force = ForceModel(**FORCE)
    centre = Elements.from_km_deg(*PAPER_KM_DEG).as_array()
    grid = Grid.paper()
    ra, dec = np.radians(CRAB_RA_DEC_DEG)
    n_crab = np.array([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])

    def propagate(e, ref):
        r, v = elements_to_state_many(np.atleast_2d(e))
        st = np.concatenate([r, v], axis=1)
        b = propagate_batch(st, mjdref, t0, t0 - args.hours * 3600.0, force=force, reference=ref)
        return b.t, b.y

    print(f"{args.hours:g} h, the paper's force model, {args.nodes} nodes + 1 check a scan")
    print("| scan | candidates | max position difference (m) | max velocity difference (m/s) "
          "| light time along the Crab, max (ps) | exact (s) | interpolated (s) | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    tot_e = tot_i = 0.0
    for k, el in enumerate(ELEMENTS):
        if el not in args.scans.split(","):
            continue
        _, els = candidates_for(centre, grid, k)
        r0, v0 = elements_to_state_many(els[:1])
        # the density ratio along the first candidate's path, as the recipe's batches take it
        prop = partial(propagate, ref=np.concatenate([r0[0], v0[0]]))
        tic = time.perf_counter()
        _, y_exact = prop(els)
        t_exact = time.perf_counter() - tic
        stats = BatchStats()
        tic = time.perf_counter()
        _, y_int = interpolated_states(els, prop, stats, n_nodes=args.nodes)
        t_int = time.perf_counter() - tic
        dr = np.linalg.norm(y_int[:, :, :3] - y_exact[:, :, :3], axis=2)
        dv = np.linalg.norm(y_int[:, :, 3:] - y_exact[:, :, 3:], axis=2)
        lt = np.abs((y_int[:, :, :3] - y_exact[:, :, :3]) @ n_crab) / 299792458.0
        tot_e += t_exact
        tot_i += t_int
        note = "" if stats.interpolated else " (check failed: exact)"
        print(f"| {el}{note} | {els.shape[0]} | {dr.max():.3g} | {dv.max():.3g} | "
              f"{lt.max() * 1e12:.3g} | {t_exact:.1f} | {t_int:.1f} | {t_exact / t_int:.2f} |",
              flush=True)
    print(f"all scans: exact {tot_e:.1f} s, interpolated {tot_i:.1f} s, ratio {tot_e / tot_i:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
