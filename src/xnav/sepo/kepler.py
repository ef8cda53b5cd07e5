"""Analytic two-body (Keplerian) trajectories for exactly known test scenarios.

The navigator's production orbits come from :mod:`xnav.orbit.propagator` (70x70 gravity,
drag, SRP). :mod:`xnav.sepo.synthetic` uses this exact two-body motion to build fast
scenarios whose truth is known in closed form, for the unit tests of the engine and the
scan (a two-body orbit is a real orbit, only a simpler one). Element <-> state
conversion is :mod:`xnav.orbit.elements`'s; elements are ``(a [m], e, i, raan, argp, M)``
with angles in radians.
"""

from __future__ import annotations

import numpy as np

from xnav.constants import GM_EARTH_M3_S2
from xnav.orbit.elements import elements_to_state_many
from xnav.trajectory import Trajectory


def propagate_kepler(el, mjdref: int, t0: float, t_start: float, t_stop: float,
                     step: float = 30.0, gm: float = GM_EARTH_M3_S2, source: str = "kepler") -> Trajectory:
    """Two-body trajectory sampled every ``step`` s over [t_start, t_stop], elements at t0."""
    el = np.asarray(el, dtype=np.float64).reshape(6)
    n_s = max(int(np.ceil((t_stop - t_start) / step)), 1)
    t = np.linspace(t_start, t_stop, n_s + 1)
    mean_motion = np.sqrt(gm / el[0] ** 3)
    els = np.tile(el, (t.size, 1))
    els[:, 5] = el[5] + mean_motion * (t - t0)
    r, v = elements_to_state_many(els, gm)
    return Trajectory(mjdref, t, r, v, source=source)
