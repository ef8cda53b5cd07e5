"""Spin phase and folding statistics: xnav against PINT, timed in the same run.

    python benchmarks/bench_pulsar_profile.py [--n 10000000]

Prints photons per second for xnav (N photons) and PINT (a smaller sample, since PINT
is much slower), and the ratio per photon. Spin phase uses the Crab F0..F3 ephemeris
(``../shared/data/crab``) or, if absent, the same numbers typed in; one thread for
phases (the kernel is serial), and both one thread and all threads for Z^2_20.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

import numba
import numpy as np

from xnav import profile
from xnav.timing.pulsar import TimingModel

CRAB_PAR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "crab" / "Crab_ephemeris_2017.par"


def best(func, repeat=3):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        func()
        out.append(time.perf_counter() - t0)
    return min(out)


def crab_model() -> TimingModel:
    if CRAB_PAR.exists():
        from xnav.io.par import read_par

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return read_par(CRAB_PAR)
    return TimingModel(name="crab", ra=1.4596, dec=0.3842,
                       f=(29.6394288, -3.6872e-10, 3.686e-20, -9.598e-27), pepoch=(57979, 36801.4))


def pint_phase_rate(n: int) -> float | None:
    try:
        import pint.logging
        import pint.solar_system_ephemerides as sse
        import pint.toa as toa
        import skyfield_data
        from astropy.time import Time
        from pint.models import get_model
    except ImportError:
        return None
    from xnav.time import configure_astropy_offline

    configure_astropy_offline()
    pint.logging.setup(level="ERROR")
    sse.load_kernel("de421", path=os.path.join(os.path.dirname(skyfield_data.__file__), "data", "de421.bsp"))
    if not CRAB_PAR.exists():
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = get_model(str(CRAB_PAR), allow_tcb=True)
    rng = np.random.default_rng(0)
    tt = Time(np.full(n, 58000.0), rng.uniform(0, 1, n), format="mjd", scale="tdb")
    ts = toa.get_TOAs_array(tt, obs="@", freqs=np.full(n, np.inf), ephem="de421",
                            include_bipm=False, include_gps=False, planets=False)
    dt = best(lambda: m.phase(ts, abs_phase=False), repeat=2)
    return n / dt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--n-pint", type=int, default=10_000)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(1)
    n = a.n
    print(f"cores: {os.cpu_count()}, numba threads: {numba.get_num_threads()}")

    m = crab_model()
    t = rng.uniform(0.0, 86400.0, n)
    m.phase(58000, t[:10])  # compile
    dt = best(lambda: m.phase(58000, t))
    ours = n / dt
    print(f"spin phase F0..F3 double-double: {ours:.3g} phases/s (1 thread, N = {n:.0e})")
    theirs = pint_phase_rate(a.n_pint)
    if theirs:
        print(f"  PINT TimingModel.phase (long double, barycentric TOAs): {theirs:.3g} phases/s"
              f" (N = {a.n_pint:.0e}); ratio xnav/PINT = {ours / theirs:.0f}")

    ph = rng.uniform(size=n)
    profile.z2n(ph[:100], 20)
    nthreads = numba.get_num_threads()
    numba.set_num_threads(1)
    z1 = n / best(lambda: profile.z2n(ph, 20), repeat=2)
    numba.set_num_threads(nthreads)
    zn = n / best(lambda: profile.z2n(ph, 20), repeat=2)
    print(f"Z^2_1..20: {z1:.3g} photons/s on 1 thread, {zn:.3g} on {nthreads}")
    try:
        from pint import eventstats

        npint = min(n, 1_000_000)
        zp = npint / best(lambda: eventstats.z2m(ph[:npint], 20), repeat=2)
        hp = npint / best(lambda: eventstats.hm(ph[:npint]), repeat=2)
        hx = n / best(lambda: profile.htest(ph), repeat=2)
        print(f"  PINT z2m(m=20): {zp:.3g} photons/s; ratio (1 thread) = {z1 / zp:.1f}")
        print(f"  H-test: xnav {hx:.3g}, PINT hm {hp:.3g} photons/s; ratio = {hx / hp:.1f}")
    except ImportError:
        pass

    profile.fold(ph[:10], 100)
    f = n / best(lambda: profile.fold(ph, 100))
    h = n / best(lambda: np.histogram(ph, bins=100, range=(0, 1)))
    print(f"fold 100 bins: {f:.3g} photons/s; numpy.histogram {h:.3g}; ratio = {f / h:.1f}")
    many = rng.poisson(100, size=(100_000, 100)).astype(float)
    c = many.shape[0] / best(lambda: profile.chi2_profile(many))
    print(f"chi2 (eq. 1) of 100-bin profiles: {c:.3g} profiles/s")


if __name__ == "__main__":
    main()
