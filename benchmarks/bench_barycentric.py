"""Benchmark: barycentric correction + spin phase of 10^7 photons, side by side with PINT.

    python benchmarks/bench_barycentric.py [--n 10000000] [--n-pint 10000]

Uses the real RXTE orbit (FPorbit_Day6223, 60 s samples, 34 h) and the PSR B1509-58
ephemeris from ../shared/data/rxte_b1509 (or $XNAV_SHARED_DATA). Photon times are
uniform over 24 h of the orbit (sorted, as event files are). xnav runs on one core
(NUMBA_NUM_THREADS=1); the figures are photons per second end to end for
(A) ``spacecraft_phases`` (coverage check, exact chain on the knots, Hermite kernels for
TDB and phase) and (B) ``spacecraft_to_tdb`` + ``TimingModel.phase`` per photon. PINT 1.1.8 (offline: DE421 from skyfield-data, no BIPM, no GPS
clock) does the same for a subset of photons: ``get_TOAs_array`` (TDB and positions)
+ ``model.phase``. Both are timed in the same run, best of ``--repeat`` runs for xnav,
one run for PINT; the script also checks that both agree on the subset.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _data():
    from pathlib import Path

    here = Path(__file__).resolve().parents[1]
    for base in (os.environ.get("XNAV_SHARED_DATA"), here / ".." / "shared" / "data",
                 Path.cwd() / ".." / "shared" / "data"):
        if base and (Path(base) / "rxte_b1509" / "FPorbit_Day6223").is_file():
            return Path(base).resolve() / "rxte_b1509"
    sys.exit("bench_barycentric: needs ../shared/data/rxte_b1509 (or $XNAV_SHARED_DATA)")


def _best(func, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = func()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run_xnav(t, mjdref, traj, model, eph, repeat):
    """Two paths, each timed end to end (best of ``repeat``):
    A: spacecraft_phases (grid TDB + grid phase, the production fast path);
    B: spacecraft_to_tdb + model.phase at every photon's TDB (the exact spin model)."""
    from xnav.timing.barycentric import spacecraft_phases, spacecraft_to_tdb

    # warm-up (numba compilation or cache load), not timed
    spacecraft_phases(t[:1000], mjdref, traj, model, eph)
    model.phase(mjdref, t[:1000])
    ta, (tb, n, frac) = _best(lambda: spacecraft_phases(t, mjdref, traj, model, eph), repeat)
    tc, tb2 = _best(lambda: spacecraft_to_tdb(t, mjdref, traj, model, eph), repeat)
    tp, _ = _best(lambda: model.phase(mjdref, tb2), repeat)
    return tb, frac, ta, tc, tp


def run_pint(t, mjdref, orbit_path, par_path):
    from astropy.time import Time
    from astropy.utils import iers

    iers.conf.auto_download = False
    iers.conf.auto_max_age = None
    import astropy.units as u
    import pint.logging
    import pint.solar_system_ephemerides as sse
    import skyfield_data

    pint.logging.setup("ERROR")
    sse.load_kernel("de421", path=os.path.join(skyfield_data.get_skyfield_data_path(), "de421.bsp"))
    from pint.models import get_model
    from pint.observatory.satellite_obs import get_satellite_observatory
    from pint.toa import get_TOAs_array

    get_satellite_observatory("xte", str(orbit_path), overwrite=True, apply_gps2utc=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = get_model(str(par_path))
    day = np.floor(t / 86400.0)
    times = Time(mjdref + day, (t - day * 86400.0) / 86400.0, format="mjd", scale="tt")
    t0 = time.perf_counter()
    ts = get_TOAs_array(times, obs="xte", ephem="DE421", include_bipm=False,
                        errors=1 * u.us, freqs=np.inf * u.MHz)
    ph = model.phase(ts, abs_phase=False)
    t1 = time.perf_counter()
    tdbld = np.asarray(ts.table["tdbld"], dtype=np.longdouble)
    tb = ((tdbld - mjdref) * 86400 - model.delay(ts).value).astype(np.float64)
    return tb, np.asarray(ph.frac.value, dtype=float) % 1.0, t1 - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--n-pint", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    from xnav.io.orbits import read_orbit
    from xnav.io.par import read_par
    from xnav.solar_system import Ephemeris

    d = _data()
    traj = read_orbit(d / "FPorbit_Day6223")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = read_par(d / "J1513-5908_PKS_alldata_white.par")
    eph = Ephemeris()
    rng = np.random.default_rng(2011)
    t = np.sort(rng.uniform(traj.t[0] + 60.0, traj.t[0] + 60.0 + 86400.0, args.n))

    tb, frac, ta, tcorr, tphase = run_xnav(t, traj.mjdref, traj, model, eph, args.repeat)
    rate = args.n / ta
    rate_b = args.n / (tcorr + tphase)
    sub = np.sort(rng.choice(t, args.n_pint, replace=False))
    tb_p, frac_p, tpint = run_pint(sub, traj.mjdref, d / "FPorbit_Day6223",
                                   d / "J1513-5908_PKS_alldata_white.par")
    rate_p = args.n_pint / tpint
    from xnav.timing.barycentric import spacecraft_to_tdb

    tb_sub = spacecraft_to_tdb(sub, traj.mjdref, traj, model, eph)
    dmax = np.abs(tb_sub - tb_p).max()

    print(f"machine: {os.cpu_count()} cores visible, xnav on 1 thread (NUMBA_NUM_THREADS="
          f"{os.environ['NUMBA_NUM_THREADS']})")
    print(f"xnav A {args.n:>9d} photons: {ta:.3f} s (grid TDB + grid phase) -> "
          f"{rate:.3e} photons/s")
    print(f"xnav B {args.n:>9d} photons: {tcorr + tphase:.3f} s (grid TDB {tcorr:.3f} s + "
          f"per-photon phase {tphase:.3f} s) -> {rate_b:.3e} photons/s")
    print(f"PINT   {args.n_pint:>9d} photons: {tpint:.3f} s (get_TOAs_array + phase) -> "
          f"{rate_p:.3e} photons/s")
    print(f"ratio xnav/PINT: A {rate / rate_p:.0f}x, B {rate_b / rate_p:.0f}x   "
          f"(floor 1e7 photons/s: A {'met' if rate >= 1e7 else 'NOT met'}, "
          f"B {'met' if rate_b >= 1e7 else 'NOT met'})")
    try:
        load = os.getloadavg()[0]
        print(f"load average during the run: {load:.1f} on {os.cpu_count()} cores")
    except OSError:  # pragma: no cover
        pass
    print(f"check: max |xnav - PINT| barycentric TDB on the PINT subset = {dmax * 1e9:.3f} ns")
    return 0


if __name__ == "__main__":
    sys.exit(main())
