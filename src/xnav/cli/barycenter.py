"""``xnav barycenter``: correct event times to the Solar System Barycentre (like barycorr).

    xnav barycenter EVENTS --orbit ORBIT --par PAR [--ephem BSP] -o OUT

Writes a copy of the event file whose TIME column holds TDB times at the SSB
(TIMESYS = TDB, TIMEREF = SOLARSYSTEM), the GTIs converted the same way; the par file
supplies the pulsar direction (with proper motion). As with HEASoft's barycorr the
file keeps its own MJDREF, so TIME values of ~5e8 s are stored to float64's ~60 ns
step, like the input's.
"""

from __future__ import annotations

import sys

import numpy as np

from xnav.cli.common import command, parser
from xnav.cli.phase import add_chain_arguments, provenance, timing_chain
from xnav.errors import XnavError


def barycentred_gti(chain, max_gap: float, grid_step: float, planets: bool) -> np.ndarray:
    """The GTIs, clipped to the orbit's coverage, converted to TDB at the SSB."""
    from xnav.io.events import merge_gti
    from xnav.timing.barycentric import spacecraft_to_tdb

    ev, traj = chain.events, chain.trajectory
    gti = merge_gti(ev.gti)
    lo = traj.start + (traj.mjdref - ev.mjdref) * 86400.0
    hi = traj.stop + (traj.mjdref - ev.mjdref) * 86400.0
    gti = np.column_stack([np.clip(gti[:, 0], lo, hi), np.clip(gti[:, 1], lo, hi)])
    gti = gti[gti[:, 1] > gti[:, 0]]
    if gti.size == 0:
        raise XnavError(f"{ev.source}: no GTI overlaps the orbit coverage")
    flat = gti.ravel()
    order = np.argsort(flat, kind="stable")
    out = np.empty_like(flat)
    out[order] = spacecraft_to_tdb(flat[order], ev.mjdref, traj, chain.model, chain.ephemeris,
                                   grid_step=grid_step, max_gap=max_gap, planets=planets)
    return out.reshape(-1, 2)


@command("barycenter")
def main(argv=None):
    p = parser("barycenter", "Correct event times to the Solar System Barycentre (TDB).")
    add_chain_arguments(p, phases=False)
    p.add_argument("-o", "--output", required=True, help="output event file (FITS)")
    args = p.parse_args(argv)
    from xnav.io.events import write_events

    chain = timing_chain(args, "barycenter", phases=False)
    gti = barycentred_gti(chain, args.max_gap, args.grid_step, args.planets)
    m = chain.model
    header = provenance(args, chain)
    header["RA_NOM"] = (float(np.degrees(m.ra)), "[deg] RA of the correction")
    header["DEC_NOM"] = (float(np.degrees(m.dec)), "[deg] Dec of the correction")
    write_events(args.output, chain.events, template=args.events, time=chain.t_tdb,
                 timesys="TDB", timeref="SOLARSYSTEM", gti=gti, header_updates=header)
    print(f"xnav barycenter: {len(chain.events)} events corrected to the SSB (TDB) "
          f"-> {args.output}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
