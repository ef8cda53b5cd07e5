"""Two-body (Keplerian) orbits: element <-> state conversion and analytic propagation.

The navigator's production orbits come from :mod:`xnav.orbit.propagator` (70x70 gravity,
drag, SRP). This module is the navigator's own exact two-body model, used (1) for the
element -> state Jacobian at t0 when :mod:`xnav.orbit.elements` is not installed, and
(2) by :mod:`xnav.sepo.synthetic` to build fast, exactly known scenarios for the unit
tests of the engine and the scan (a two-body orbit is a real orbit, only a simpler one).
Elements are ``(a [m], e, i, raan, argp, M)`` with angles in radians.
"""

from __future__ import annotations

import numpy as np

from xnav.constants import GM_EARTH_M3_S2
from xnav.errors import XnavError
from xnav.trajectory import Trajectory


def solve_kepler(M: np.ndarray, e: float) -> np.ndarray:
    """Eccentric anomaly E from mean anomaly M (Newton, to 1e-15 rad)."""
    M = np.asarray(M, dtype=np.float64)
    E = M + e * np.sin(M)
    for _ in range(50):
        dE = (E - e * np.sin(E) - M) / (1.0 - e * np.cos(E))
        E = E - dE
        if np.all(np.abs(dE) < 1e-15):
            break
    return E


def elements_to_state(el, gm: float = GM_EARTH_M3_S2):
    """Position (m) and velocity (m/s) from elements (a, e, i, raan, argp, M)."""
    a, e, inc, raan, argp, M = (float(x) for x in el)
    if a <= 0 or not (0.0 <= e < 1.0):
        raise XnavError(f"elements a={a} m, e={e}: need a > 0 and 0 <= e < 1 (elliptic orbit)")
    E = float(solve_kepler(np.array([M]), e)[0])
    cE, sE = np.cos(E), np.sin(E)
    b = a * np.sqrt(1.0 - e * e)
    x, y = a * (cE - e), b * sE
    n = np.sqrt(gm / a ** 3)
    edot = n / (1.0 - e * cE)
    vx, vy = -a * sE * edot, b * cE * edot
    R = _rotation(inc, raan, argp)
    return R @ np.array([x, y, 0.0]), R @ np.array([vx, vy, 0.0])


def _rotation(inc, raan, argp):
    cO, sO = np.cos(raan), np.sin(raan)
    cw, sw = np.cos(argp), np.sin(argp)
    ci, si = np.cos(inc), np.sin(inc)
    return np.array([
        [cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si],
        [sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si],
        [sw * si, cw * si, ci],
    ])


def jacobian_elements_to_state(el, gm: float = GM_EARTH_M3_S2) -> np.ndarray:
    """d(r, v)/d(a, e, i, raan, argp, M), 6x6, by central differences (relative 1e-7).

    Step sizes: 1e-7 of a, 1e-7 in e and the angles; the truncation error is O(step^2)
    relative (1e-14), the rounding error ~1e-16 * |r| / step ~ 1e-9 relative.
    """
    el = np.asarray(el, dtype=np.float64)
    steps = np.array([1e-7 * el[0], 1e-7, 1e-7, 1e-7, 1e-7, 1e-7])
    J = np.empty((6, 6))
    for k in range(6):
        ep, em = el.copy(), el.copy()
        ep[k] += steps[k]
        em[k] -= steps[k]
        rp, vp = elements_to_state(ep, gm)
        rm, vm = elements_to_state(em, gm)
        J[:, k] = np.concatenate([rp - rm, vp - vm]) / (2 * steps[k])
    return J


def propagate_kepler(el, mjdref: int, t0: float, t_start: float, t_stop: float,
                     step: float = 30.0, gm: float = GM_EARTH_M3_S2, source: str = "kepler") -> Trajectory:
    """Two-body trajectory sampled every ``step`` s over [t_start, t_stop], elements at t0."""
    a, e, inc, raan, argp, M0 = (float(x) for x in el)
    n_s = max(int(np.ceil((t_stop - t_start) / step)), 1)
    t = np.linspace(t_start, t_stop, n_s + 1)
    n = np.sqrt(gm / a ** 3)
    M = M0 + n * (t - t0)
    E = solve_kepler(M, e)
    cE, sE = np.cos(E), np.sin(E)
    b = a * np.sqrt(1.0 - e * e)
    pos = np.stack([a * (cE - e), b * sE, np.zeros_like(E)], axis=1)
    edot = n / (1.0 - e * cE)
    vel = np.stack([-a * sE * edot, b * cE * edot, np.zeros_like(E)], axis=1)
    R = _rotation(inc, raan, argp)
    return Trajectory(mjdref, t, pos @ R.T, vel @ R.T, source=source)
