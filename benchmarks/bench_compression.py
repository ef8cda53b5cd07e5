"""Benchmark: the streamed compression's hot path, stage by stage, per photon.

The path every streamed observation takes (POLAR's month, campaigns, `xnav navigate
--joint` on an event file): the photons of a time range are simulated (background and
the angle-dependent pulsed rate), phased with the reference orbit (per-chunk Chebyshev
series of the barycentric correction and the pulsar model: ``ChunkPhase``) and reduced
to per-chunk moments (``xnav.joint.compression._moments``). This times each stage on
POLAR's rates (``benchmarks/polar_month.toml``, ~4000 counts/s) over ``--hours`` at the
middle of the month's observation (the whole month is built: what scales with the
observation's length is part of the cost), then the whole ``compress_part`` on the same range, and compares the
moment kernel with its definition evaluated by numpy (``exp(2 pi i m phi)`` per
harmonic, ``np.add.reduceat`` per chunk) on the same photons: the ratio and the largest
difference. One core (NUMBA_NUM_THREADS=1 unless set).

    python benchmarks/bench_compression.py [--hours 2] [--harmonics 16] [--span-hours H] [--whole-only]

``--whole-only`` times only ``compress_part`` (an API every version has: run it at an
older commit for the before/after figure in docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tomllib
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent


def _best(f, repeat=3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def _numpy_moments(phase, t, tc, off, m_max):
    """The definition, harmonic by harmonic with numpy (the reference)."""
    frac = phase - np.floor(phase)
    nchunk = off.size - 1
    d = t - np.repeat(tc, np.diff(off))
    starts = off[:-1]
    s = np.zeros((nchunk, 3, m_max), complex)
    e = np.zeros((nchunk, 2 * m_max), complex)
    for m in range(1, 2 * m_max + 1):
        z = np.exp(2j * np.pi * m * frac)
        e[:, m - 1] = np.add.reduceat(z, starts)
        if m <= m_max:
            s[:, 0, m - 1] = e[:, m - 1]
            s[:, 1, m - 1] = np.add.reduceat(z * d, starts)
            s[:, 2, m - 1] = np.add.reduceat(z * d * d, starts)
    return s, e


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--harmonics", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--span-hours", type=float, default=None,
                    help="shorten the observation itself to this many hours (default: the "
                         "month, whose per-call costs, e.g. its rate track, are the real ones)")
    ap.add_argument("--whole-only", action="store_true")
    args = ap.parse_args(argv)

    from xnav.joint import campaign as cp
    from xnav.joint import distributed as dist
    from xnav.time import format_epoch, parse_epoch

    tables = tomllib.loads((HERE / "polar_month.toml").read_text())
    if args.span_hours:
        mjd, sec = parse_epoch(tables["orbit"]["epoch"], "UTC")
        tables["simulation"]["start"] = format_epoch(mjd, sec - args.span_hours * 1800.0)
        tables["simulation"]["end"] = format_epoch(mjd, sec + args.span_hours * 1800.0)
    settings = cp.default_settings()
    settings.update(n_harmonics=args.harmonics, first_span_h=0)
    tic = time.perf_counter()
    obs = dist.build_observation(tables, "benchmarks/polar_month.toml")
    build_s = time.perf_counter() - tic
    ref = obs.truth                     # the phasing reference: any nearby orbit costs the same
    allc = obs.chunks["POLAR"]
    mid = 0.5 * (obs.t0 + obs.t1)
    chunks = allc[(allc[:, 0] >= mid - args.hours * 1800.0) & (allc[:, 0] < mid + args.hours * 1800.0)]
    lo, hi = float(chunks[0, 0]), float(chunks[-1, 1]) + 1.0
    import numba

    print(f"POLAR, {args.hours:g} h of a {(obs.t1 - obs.t0) / 86400:.3g}-day observation "
          f"(built in {build_s:.0f} s), {args.harmonics} harmonics, "
          f"{numba.get_num_threads()} numba thread(s)")

    # warm-up (numba compilation and caches) on the first chunk alone
    dist.compress_part(obs, args.seed, lo, float(chunks[1, 0]), ref, settings)
    t_whole, res = _best(lambda: dist.compress_part(obs, args.seed, lo, hi, ref, settings), 2)
    n = int(sum(res["n_events"].values()))
    print(f"compress_part (simulate + phase + moments): {n:.4g} photons, {t_whole:.2f} s, "
          f"{t_whole / n * 1e9:.1f} ns a photon")
    if args.whole_only:
        return 0

    from xnav.joint.compression import _UNIT, _moments
    from xnav.simulate import photons

    t_sim, times = _best(lambda: np.concatenate(
        [t for t, _ in dist.part_photons(obs, args.seed, 0, lo, hi)]), 2)
    chain = photons.PhaseChain.from_orbit(ref, dist._model(obs.par_text), dist._ephemeris(),
                                          obs.mjdref)
    rchunks, rcoef, _, _ = chain.fit_refined(chunks)
    phase_of = dist.ChunkPhase(rchunks, rcoef)
    t_phase, ph = _best(lambda: phase_of(times))
    chunk_s = float(settings["chunk_s"])
    ids = np.floor((times - times[0]) / chunk_s).astype(np.int64)
    off = np.concatenate([[0], np.nonzero(np.diff(ids))[0] + 1, [times.size]]).astype(np.int64)
    tc = 0.5 * (times[off[:-1]] + times[off[1:] - 1])
    m = args.harmonics
    t_mom, (s, e) = _best(lambda: _moments(ph, times, tc, _UNIT, off, m))
    k = min(off.size - 1, max(1, int(off.size * 2e6 / times.size)))   # ~2e6 photons
    sub = int(off[k])
    t_ref, (s0, e0) = _best(lambda: _numpy_moments(ph[:sub], times[:sub], tc[:k], off[:k + 1], m), 1)
    diff = max(np.abs(s[:k] - s0).max() / np.abs(s0).max(), np.abs(e[:k] - e0).max() / np.abs(e0).max())
    nt = times.size
    print(f"  simulate (background + pulsed, sorted): {t_sim / nt * 1e9:6.1f} ns a photon")
    print(f"  phase (ChunkPhase, {rcoef.shape[1]} Chebyshev terms): {t_phase / nt * 1e9:6.1f} ns a photon")
    print(f"  moments (_moments, p <= 2 to {m}, p = 0 to {2 * m}): {t_mom / nt * 1e9:6.1f} ns a photon")
    print(f"  numpy reference on {sub:.3g} photons: {t_ref / sub * 1e9:6.1f} ns a photon; "
          f"ratio {t_ref / sub / (t_mom / nt):.1f}x; largest difference {diff:.1e} of the "
          "largest moment")
    return 0


if __name__ == "__main__":
    sys.exit(main())
