"""``xnav phase``: add a PULSE_PHASE column to an event file (like PINT's photonphase).

    xnav phase EVENTS --orbit ORBIT --par PAR [--ephem BSP] [--absphase] [--max-gap S] -o OUT

The events (inside their GTIs) are corrected to the SSB with
:func:`xnav.timing.barycentric.spacecraft_to_tdb` and their spin phase is evaluated
with the par file's timing model; the output is a copy of the input with the
``PULSE_PHASE`` column (fraction of a cycle in [0, 1)) added. ``--absphase`` refers the
phases to the TZR arrival time of the par file instead of PEPOCH.

This module also holds :func:`timing_chain`, the steps that ``xnav barycenter`` and
``xnav fold`` share (read, check coverage, correct, phase).
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from xnav.cli.common import command, parser
from xnav.errors import XnavError
from xnav.timing.barycentric import DEFAULT_GRID_STEP_S


@dataclass
class ChainResult:
    """What the timing chain produced: the event list, TDB times, phases and the grid."""

    events: object  # xnav.io.events.EventList (TT, inside GTIs)
    model: object  # xnav.timing.pulsar.TimingModel
    trajectory: object
    ephemeris: object
    t_tdb: np.ndarray  # s since events.mjdref, TDB
    phase_int: np.ndarray | None
    phase_frac: np.ndarray | None
    grid: object | None  # CorrectionGrid

    @property
    def error_bound_ns(self) -> float:
        return float(self.grid.error_bound_s * 1e9) if self.grid is not None else 0.0


def add_chain_arguments(p, *, phases: bool = True) -> None:
    p.add_argument("events", help="OGIP event file with on-board (TIMEREF=LOCAL, TT) times")
    p.add_argument("--orbit", required=True, help="orbit file (FPorbit, NICER .orb, FT2, "
                   "HXMT orbit FITS, SP3, CCSDS OEM) covering the events")
    p.add_argument("--par", required=True, help="pulsar ephemeris (TEMPO/TEMPO2 .par)")
    p.add_argument("--ephem", default=None, metavar="BSP",
                   help="JPL ephemeris .bsp (default: DE421 from skyfield-data)")
    p.add_argument("--max-gap", type=float, default=600.0, metavar="S",
                   help="refuse events inside an orbit gap longer than S seconds (default 600)")
    p.add_argument("--grid-step", type=float, default=DEFAULT_GRID_STEP_S, metavar="S",
                   help=f"step of the correction grid, s (default {DEFAULT_GRID_STEP_S:g}: "
                        "interpolation error < 0.02 ns in LEO)")
    p.add_argument("--planets", action="store_true",
                   help="add the planets' Shapiro delays (Jupiter, Saturn, Venus, Uranus, Neptune)")
    if phases:
        p.add_argument("--absphase", action="store_true",
                       help="refer phases to the par file's TZR arrival time (TZRMJD)")


def read_model(path, name: str):
    """Read a par file; its warnings (unmodelled parameters) become one stderr line each."""
    from xnav.io.par import read_par

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = read_par(path)
    for w in caught:
        print(f"xnav {name}: warning: {w.message}", file=sys.stderr)
    return model


def timing_chain(args, name: str, *, phases: bool = True, absolute: bool = False) -> ChainResult:
    """Read events, orbit, par and ephemeris; correct the events to TDB; phase them."""
    from xnav.io.events import read_events
    from xnav.io.orbits import read_orbit
    from xnav.solar_system import Ephemeris
    from xnav.timing.barycentric import spacecraft_to_tdb

    if not args.max_gap > 0:
        raise XnavError(f"--max-gap {args.max_gap}: must be a positive number of seconds")
    if not args.grid_step > 0:
        raise XnavError(f"--grid-step {args.grid_step}: must be a positive number of seconds")
    events = read_events(args.events, require_local=True)
    trajectory = read_orbit(args.orbit, max_gap=args.max_gap)
    model = read_model(args.par, name)
    if len(events) == 0:
        raise XnavError(f"{args.events}: no events inside the good time intervals; "
                        "check the GTI table or the event selection")
    ephemeris = Ephemeris(args.ephem)
    # planets' Shapiro delays: --planets, or PLANET_SHAPIRO Y in the par file if the reader
    # keeps it in the model's meta
    planets = bool(args.planets) or str(model.meta.get("PLANET_SHAPIRO", "N")).upper() in (
        "Y", "1", "T", "TRUE")
    args.planets = planets
    t_tdb, grid = spacecraft_to_tdb(events, None, trajectory, model, ephemeris,
                                    grid_step=args.grid_step, max_gap=args.max_gap,
                                    planets=planets, return_grid=True)
    n = frac = None
    if phases:
        if not model.covers(events.mjdref, t_tdb):
            print(f"xnav {name}: warning: {args.par}: the events lie outside the ephemeris "
                  "validity range START-FINISH; phases may drift", file=sys.stderr)
        n, frac = model.phase(events.mjdref, t_tdb, absolute=absolute)
    return ChainResult(events, model, trajectory, ephemeris, t_tdb, n, frac, grid)


def provenance(args, chain: ChainResult) -> dict:
    """Header keywords recording how the file was made."""
    return {
        "XNAVPAR": (Path(args.par).name[:40], "pulsar ephemeris"),
        "XNAVORB": (Path(args.orbit).name[:40], "orbit file"),
        "PLEPHEM": (str(chain.ephemeris.name).upper()[:40], "JPL ephemeris"),
        "XNAVBND": (round(chain.error_bound_ns, 6), "[ns] interpolation error bound"),
    }


@command("phase")
def main(argv=None):
    p = parser("phase", "Add a PULSE_PHASE column (fraction in [0, 1)) to an event file.")
    add_chain_arguments(p)
    p.add_argument("-o", "--output", required=True, help="output event file (FITS)")
    args = p.parse_args(argv)
    from xnav.io.events import write_events

    chain = timing_chain(args, "phase", absolute=args.absphase)
    header = provenance(args, chain)
    header["XNAVABSP"] = (bool(args.absphase), "phase referred to TZR")
    write_events(args.output, chain.events, template=args.events,
                 extra_columns={"PULSE_PHASE": chain.phase_frac}, header_updates=header)
    print(f"xnav phase: {len(chain.events)} events phased with {chain.model.name} "
          f"-> {args.output}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
