"""Folding simulated photons as they stream, with several candidate orbits at once.

:func:`fold_stream` generates a :class:`~xnav.simulate.photons.PhotonStream` chunk by
chunk and folds every chunk with each of several trajectories (the true orbit and
wrong ones), accumulating the profiles, so that a 2e8-photon observation is analysed
in bounded memory without writing it. It is how the paper's Section 2.2 effect (a
200 m error in the semi-major axis deforms the profile and lowers its significance) is
measured: ``benchmarks/bench_simulate.py --section22`` for the full 5 days,
``tests/validation/test_sim_section22.py`` for a thinned analogue. Folding and the
chi-square of the paper's eq. (1) are :mod:`xnav.profile`'s.
"""

from __future__ import annotations

import copy

import numpy as np


def fold_stream(stream, rng, trajectories, model, ephemeris, nbins: int = 64, *,
                every: int = 1, batch_events: int = 5_000_000, threads: int = 2) -> dict:
    """Profiles (len(trajectories), nbins) of the stream's photons folded with each orbit.

    ``every`` > 1 keeps one chunk in ``every`` (a thinned, faster analogue with the same
    time coverage). Returns ``{"profiles", "chi2", "n_events", "exposure_s"}``.
    """
    from xnav.profile import chi2_profile, fold
    from xnav.timing.barycentric import spacecraft_to_tdb

    if every > 1:
        stream = copy.copy(stream)  # thin a copy; the caller's stream is untouched
        stream.chunks = stream.chunks[::every]
    hist = np.zeros((len(trajectories), nbins))
    buf, nbuf, total = [], 0, 0

    def flush():
        nonlocal buf, nbuf
        if not buf:
            return
        t = np.concatenate(buf)
        for k, traj in enumerate(trajectories):
            tb = spacecraft_to_tdb(t, stream.mjdref, traj, model, ephemeris)
            _, frac = model.phase(stream.mjdref, tb)
            hist[k] += fold(frac, nbins)
        buf, nbuf = [], 0

    for res in stream.generate(rng, threads=threads):
        buf.append(res["TIME"])
        nbuf += res["TIME"].size
        total += res["TIME"].size
        if nbuf >= batch_events:
            flush()
    flush()
    exposure = float(np.sum(stream.chunks[:, 1] - stream.chunks[:, 0]))
    return {"profiles": hist, "chi2": np.array([chi2_profile(h) for h in hist]),
            "n_events": total, "exposure_s": exposure}


def max_separation(traj_a, traj_b, t: np.ndarray) -> np.ndarray:
    """|r_a - r_b| (m) at TT times ``t`` (both trajectories must cover them)."""
    ra, _ = traj_a.interpolate(t)
    rb, _ = traj_b.interpolate(t)
    return np.linalg.norm(ra - rb, axis=1)
