"""Benchmark of ``xnav simulate``: the paper's 5-day Insight-HXMT/LE Crab observation.

    python benchmarks/bench_simulate.py [--out DIR] [--span-hours H] [--instrument LE]
    python benchmarks/bench_simulate.py --section22

Default mode: runs the full default scenario (2017-08-31T10:00 - 2017-09-05T08:00 UTC,
~1.6e8 LE events) end to end through :func:`xnav.simulate.scenario.run_scenario`
(propagation, good time, photons, streaming FITS), and prints the wall time of each
stage, the event rate and the process's peak resident memory. Then, on a 2e6-photon
sample of the same observation, it times the two hot steps against references in the
same run:

* inverting the barycentric correction: the simulator's per-chunk Chebyshev series of
  the phase vs per-photon Newton iteration on the timing chain's grid interpolant
  (:func:`xnav.timing.barycentric.tdb_to_spacecraft`), and the difference between them;
* writing the events: the streaming writer vs astropy's ``BinTableHDU.writeto``.

``--section22``: the paper's Section 2.2 effect at full size: HE over the 5 days,
orbits with the true and a 200 m larger semi-major axis (70x70 gravity, Sun, Moon),
every photon folded with both (64 bins), chi-square of each; also for the last 2 days.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def full_run(args):
    from xnav.simulate.instruments import get_instrument
    from xnav.simulate.scenario import Scenario, run_scenario

    scn = Scenario(instruments=[get_instrument(args.instrument)], seed=1)
    if args.span_hours:
        from xnav.time import format_epoch, parse_epoch
        m, s = parse_epoch(scn.end)
        scn.start = format_epoch(m, s - args.span_hours * 3600.0)[:19]
    out = Path(args.out or tempfile.mkdtemp(prefix="xnav-bench-"))
    rss0 = peak_rss_mb()
    tic = time.perf_counter()
    stages = {}
    last = [tic]

    def log(msg):
        now = time.perf_counter()
        print(f"  [{now - tic:7.1f} s] {msg}", flush=True)
        stages[msg.split(":")[0]] = now - last[0]
        last[0] = now

    truth = run_scenario(scn, out, progress=sys.stderr.isatty(), log=log)
    wall = time.perf_counter() - tic
    d = truth["summary"]["instruments"][args.instrument]
    size = (out / d["file"]).stat().st_size
    print(f"\nfull run ({scn.start} - {scn.end} UTC, {args.instrument}):")
    print(f"  events             {d['n_events']:.4g} ({d['n_pulsed']:.4g} pulsed) in "
          f"{d['n_chunks']} chunks, exposure {d['exposure_s'] / 1e3:.1f} ks")
    print(f"  wall time          {wall:.1f} s end to end "
          f"(photons + FITS {d['generation_s']:.1f} s: "
          f"{d['n_events'] / d['generation_s'] / 1e6:.2f} M events/s)")
    print(f"  peak RSS           {peak_rss_mb():.0f} MB (before the run {rss0:.0f} MB)")
    print(f"  event file         {size / 1e9:.2f} GB at {out / d['file']}")
    print(f"  max phase-series fit error {d['max_phase_fit_error_s'] * 1e12:.1f} ps")
    return out, truth


def reference_comparison(out, truth, n_target=2_000_000):
    """Time the simulator's inversion and writer against references on a sample."""
    from astropy.io import fits

    from xnav.io.orbits import read_orbit
    from xnav.io.par import read_par
    from xnav.simulate.fitsstream import StreamingTableWriter
    from xnav.simulate.instruments import get_instrument
    from xnav.simulate.photons import NoiseModel, PhaseChain, PhotonStream
    from xnav.simulate.templates import get_template
    from xnav.solar_system import Ephemeris
    from xnav.timing.barycentric import spacecraft_to_tdb, tdb_to_spacecraft

    mjdref = truth["mjdref"]
    traj = read_orbit(out / "orbit.fits")
    model = read_par(out / "pulsar.par")
    eph = Ephemeris()
    name = next(iter(truth["summary"]["instruments"]))
    gti = np.asarray(truth["summary"]["instruments"][name]["gti_tt_s"])
    inst = replace(get_instrument(name), background_rate_cps=0.0)
    chain = PhaseChain.from_orbit(traj, model, eph, mjdref)
    stream = PhotonStream(mjdref, gti, inst, get_template("crab"), chain, NoiseModel())
    keep = max(1, int(len(stream.chunks) * inst.pulsed_rate_cps * 100 / n_target))
    stream.chunks = stream.chunks[::keep]
    tic = time.perf_counter()
    res = list(stream.generate(np.random.default_rng(2), keep_phase=True))
    t_sim = time.perf_counter() - tic
    t_sc = np.concatenate([r["pulsed_time"] for r in res])
    # the barycentric arrival times of those photons, by the timing chain
    t_tdb = spacecraft_to_tdb(t_sc, mjdref, traj, model, eph)
    tic = time.perf_counter()
    t_back = tdb_to_spacecraft(t_tdb, mjdref, traj, model, eph)
    t_ref = time.perf_counter() - tic
    diff = np.abs(t_back - t_sc)
    print(f"\nbarycentric inversion, {t_sc.size:.3g} pulsed photons:")
    print(f"  xnav simulate (chunk Chebyshev series, phases drawn + inverted) {t_sim:.2f} s")
    print(f"  reference: tdb_to_spacecraft (per-photon Newton on the grid)     {t_ref:.2f} s "
          f"(inversion only)")
    print(f"  ratio reference / simulate   {t_ref / t_sim:.2f}")
    print(f"  |difference| max {diff.max() * 1e9:.3f} ns, rms {np.sqrt(np.mean(diff**2)) * 1e9:.3f} ns")

    n = 20_000_000
    rng = np.random.default_rng(3)
    cols = {"TIME": np.sort(rng.random(n) * 4e5), "PI": rng.integers(0, 1536, n).astype(np.int16),
            "DET_ID": rng.integers(0, 96, n).astype(np.int16)}
    with tempfile.TemporaryDirectory() as tmp:
        p1, p2 = Path(tmp) / "a.fits", Path(tmp) / "b.fits"
        tic = time.perf_counter()
        with open(p1, "wb") as fh:
            w = StreamingTableWriter(fh)
            w.begin_table("EVENTS", np.dtype([("TIME", ">f8"), ("PI", ">i2"), ("DET_ID", ">i2")]))
            for k in range(0, n, 133_000):
                w.write_rows({c: v[k:k + 133_000] for c, v in cols.items()})
            w.end_table()
        t_stream = time.perf_counter() - tic
        tic = time.perf_counter()
        hdu = fits.BinTableHDU.from_columns([
            fits.Column("TIME", "D", array=cols["TIME"]), fits.Column("PI", "I", array=cols["PI"]),
            fits.Column("DET_ID", "I", array=cols["DET_ID"])], name="EVENTS")
        fits.HDUList([fits.PrimaryHDU(), hdu]).writeto(p2)
        t_astropy = time.perf_counter() - tic
        same = np.array_equal(fits.getdata(p1, "EVENTS")["TIME"], fits.getdata(p2, "EVENTS")["TIME"])
    print(f"\nwriting {n:.2g} events (12 bytes each):")
    print(f"  streaming writer {t_stream:.2f} s, astropy BinTableHDU.writeto {t_astropy:.2f} s "
          f"(needs the whole table in memory); ratio astropy / streaming "
          f"{t_astropy / t_stream:.2f}; identical TIME columns: {same}")


def section22(args):
    from xnav.io.par import read_par
    from xnav.simulate import analysis, geometry, photons
    from xnav.simulate.instruments import get_instrument
    from xnav.simulate.scenario import Scenario, format_par, true_orbit
    from xnav.simulate.templates import get_template
    from xnav.solar_system import Ephemeris

    tic = time.perf_counter()
    scn = Scenario(instruments=[get_instrument("HE")])
    mjdref, t0, t1, te = scn.times()
    ob0 = true_orbit(scn, mjdref, t0, t1, te)
    el = list(scn.elements_km_deg)
    el[0] += 0.2
    ob1 = true_orbit(replace(scn, elements_km_deg=tuple(el)), mjdref, t0, t1, te)
    sep = analysis.max_separation(ob0, ob1, np.array([te - 86400.0, te - 2 * 86400.0, t0]))
    print(f"orbits propagated in {time.perf_counter() - tic:.1f} s; |r1 - r0| 1, 2 days and "
          f"5 days before the epoch: {sep[0] / 1e3:.1f}, {sep[1] / 1e3:.1f}, {sep[2] / 1e3:.1f} km")
    with tempfile.TemporaryDirectory() as tmp:
        par = Path(tmp) / "crab.par"
        par.write_text(format_par(scn.par))
        model = read_par(par)
    eph = Ephemeris()
    n = model.direction(mjdref, np.array([0.5 * (t0 + t1)])).reshape(3)
    inst = scn.instruments[0]
    gti_all = geometry.screen_gtis(geometry.good_time_intervals(ob0, n, t0, t1).gti,
                                   inst.screening_factor)
    for label, lo in (("5 days", t0), ("last 2 days", te - 2 * 86400.0)):
        gti = geometry.intersect_intervals(gti_all, np.array([[lo, t1]]))
        chain = photons.PhaseChain.from_orbit(ob0, model, eph, mjdref)
        stream = photons.PhotonStream(mjdref, gti, inst, get_template(args.template), chain,
                                      photons.NoiseModel())
        tic = time.perf_counter()
        r = analysis.fold_stream(stream, np.random.default_rng(1), [ob0, ob1], model, eph,
                                 nbins=64)
        c0, c1 = r["chi2"]
        q = inst.pulsed_rate_cps ** 2 * r["exposure_s"] / (inst.pulsed_rate_cps + inst.background_rate_cps)
        print(f"HE {label}: {r['n_events']:.4g} events, {r['exposure_s'] / 1e3:.1f} ks, "
              f"chi2(64 bins) true orbit {c0:.4g}, a+200 m {c1:.4g}: drop {100 * (1 - c1 / c0):.2f} % "
              f"(paper 0.89 %); chi2 / (S^2 T/(S+B)) = {c0 / q:.2f}  "
              f"[{time.perf_counter() - tic:.0f} s, peak RSS {peak_rss_mb():.0f} MB]")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", help="output folder for the full run (default: a temp folder, kept)")
    p.add_argument("--span-hours", type=float, help="simulate only the last H hours")
    p.add_argument("--instrument", default="LE")
    p.add_argument("--template", default="crab")
    p.add_argument("--section22", action="store_true")
    p.add_argument("--no-reference", action="store_true")
    args = p.parse_args(argv)
    print(f"machine: {os.cpu_count()} CPUs; numpy {np.__version__}")
    if args.section22:
        section22(args)
        return 0
    out, truth = full_run(args)
    if not args.no_reference:
        reference_comparison(out, truth)
    return 0


if __name__ == "__main__":
    sys.exit(main())
