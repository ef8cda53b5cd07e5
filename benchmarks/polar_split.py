"""The Dask split of one observation's compression: wall time on 1 and 2 workers, and
the answer's equality.

    PYTHONPATH=src nice -n 10 python benchmarks/polar_split.py [HOURS] [PARTS]

HOURS (default 2) of POLAR (4000 counts/s of background, the angle response) about the
epoch of benchmarks/polar_month.toml, compressed (simulate + phase with a prior orbit +
moments, Z^2_16) in PARTS (default 4) time ranges on a LocalCluster of 1 worker, then
of 2 (``xnav.joint.campaign.local_cluster``, as campaigns use); the cluster's start is
not timed. Prints the wall times, photons per second and
the largest difference of the merged moments and of the statistic at the prior.
"""

import os
import sys
import time
import tomllib
from pathlib import Path

import numpy as np


def _warm():
    from xnav.joint import distributed as D

    D._ephemeris()


def main():
    from dask.distributed import Client

    from xnav.joint import distributed as D
    from xnav.joint import estimate as est
    from xnav.joint.campaign import default_settings, local_cluster
    from xnav.orbit.elements import state_to_elements
    from xnav.time import format_epoch, parse_epoch

    hours = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
    parts = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    tables = tomllib.loads(Path("benchmarks/polar_month.toml").read_text())
    mjd, sec = parse_epoch(tables["orbit"]["epoch"], "UTC")
    tables["simulation"]["start"] = format_epoch(mjd, sec - hours * 1800.0)
    tables["simulation"]["end"] = format_epoch(mjd, sec + hours * 1800.0)
    obs = D.build_observation(tables, "polar-split")
    s = default_settings()
    _, _, prior, c_prior = D.draw_prior(obs, 1, s)
    ref = D.reference_orbit(obs, prior, s)
    out = {}
    for workers in (1, 2):
        with local_cluster(workers) as cl, Client(cl) as client:
            client.run(_warm)   # workers warm (imports, ephemeris, numba cache)
            tic = time.perf_counter()
            out[workers] = D.compress_observation(obs, 1, ref, s, n_parts=parts, client=client)
            out[workers]["wall"] = time.perf_counter() - tic
    n = sum(out[1]["n_events"].values())
    a, b = out[1]["sets"][0], out[2]["sets"][0]
    stat = est.JointStatistic("z2", s["n_harmonics"], 50)
    el0 = state_to_elements(prior[:3], prior[3:]).as_array()
    v = []
    for x in (a, b):
        p = est.JointProblem([x], stat, obs.mjdref, obs.te, prior=est.Prior(prior, c_prior))
        v.append(p.evaluate(p.internal(el0)).value)
    print(f"{hours:g} h, {n:.4g} photons, {a.t_centre.size} chunks, {out[1]['parts']} parts; "
          f"load average {os.getloadavg()[0]:.1f}")
    for w in (1, 2):
        print(f"{w} worker(s): {out[w]['wall']:.1f} s wall, {n / out[w]['wall'] / 1e6:.2f} "
              f"Mphotons/s; parts {', '.join(f'{x:.1f}' for x in out[w]['part_wall_s'])} s")
    print(f"max |moments 2 - 1| / max |moments|: "
          f"{np.max(np.abs(b.moments - a.moments)) / np.max(np.abs(a.moments)):.3g}; "
          f"statistic at the prior: {v[0]:.12g} vs {v[1]:.12g}")


if __name__ == "__main__":
    main()
