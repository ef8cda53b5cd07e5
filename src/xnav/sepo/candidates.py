"""A scan's candidate orbits from a few exact propagations: polynomial interpolation in the
scanned element.

The recipe scans one element at a time: the 21 candidates of a scan differ from each other
in one element only, by up to the grid's half-width (a +-200 m, e 0.02, i +-0.5 deg, the
angles +-1 deg). Each candidate's fixed-step RKF7(8) solution is a smooth function of that
element (no adaptive step, the same force model and tables for all) but for two ragged
parts of the force model (below), so its states on the common time grid are interpolated by
a polynomial of low degree through a few candidates propagated exactly at the Chebyshev
nodes of the scanned range. Over the paper's 5 days with its full force model every
candidate of the paper's six scans is within 8.5 cm of its exact propagation, but on the e
scan, within 1.47 m (4 ns of light time; ``benchmarks/bench_candidates.py``,
docs/benchmarks.md):

* a candidate's offset along the scan is, over 5 days, at most a rotation of ~1-2 deg of
  arc (a: 3/2 n t da/a ~ 0.02 rad at the grid's edge; M, argp, RAAN, i: their own +-1 deg)
  plus smooth changes of shape (e), so the interpolation error of degree n - 1 is of order
  ``r theta^n / (n! 2^(n-1))``: ~1e-6 m for n = 5, theta = 0.035 rad;
* what is not smooth: the solar radiation pressure's shadow function, sampled by the
  fixed 60 s steps, makes each candidate's integrated SRP impulse a slightly ragged
  function of the element, and the drag's local density (Harris-Priester, piecewise
  exponential in height between its table's nodes) is not smooth in the e scan, whose
  perigee heights span +-140 km. Measured over the paper's 5 days with its full force
  model: on the M scan the check candidate errs by 5.5 cm with 5 nodes, 6 mm with 7 and
  1.2 cm with 9 (without SRP 1.1 mm, 45 um and 7 um: the rest is ragged, not polynomial),
  on the e scan by 0.60 m with 7 nodes; so 7 nodes are the default and the check's
  tolerance is a light-time one, 1 m (``DEFAULT_TOL_M``);
* **checked on every scan**: besides the nodes, the candidate where the nodal polynomial
  (the interpolation error's factor) is largest is propagated exactly too, and when its
  interpolated position differs from the exact one by more than ``tol_m`` anywhere on the
  span the whole scan is propagated exactly instead (counted in :class:`BatchStats`). The
  check bounds the polynomial's error, not the ragged part's, which can be larger on
  another candidate (the e scan above: 0.60 m on the check, 1.47 m at most).

So a scan costs ``n_nodes + 1`` propagations instead of one per candidate (8 instead of
21 with the default 7 nodes), every candidate keeps the full force model through the nodes
(unlike ``"variational"``, :mod:`xnav.orbit.batch`, which linearises the field beyond J2
about the centre and errs by tenths of a sigma at 5 days), and the error is measured, not
assumed. Written here (no library interpolates a family of ODE solutions in a parameter):
barycentric Lagrange weights on Chebyshev points of the first kind are a few lines of numpy
(Berrut and Trefethen, SIAM Review 46, 501, 2004).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

#: interpolation nodes per scan (polynomial degree + 1)
DEFAULT_NODES = 7
#: the largest position difference (m) allowed between the checked candidate's
#: interpolated and exact orbits: 1 m, 3.3 ns of light time, 1e-7 of the Crab's period and
#: 2e-6 of the fastest navigation pulsar's (B1937+21, 1.56 ms): below the engine's own
#: 1e-6 relative tolerance, and 2.5e-4 of a 0.1 deg step along the orbit (12 km)
DEFAULT_TOL_M = 1.0
_ANGLES = (2, 3, 4, 5)


@dataclass
class BatchStats:
    """How the interpolated batches went: scans interpolated, scans propagated exactly
    because the check failed (or the candidates were not one element line), the largest
    check error (m), and the propagations done against those an exact batch would do."""

    interpolated: int = 0
    exact_fallback: int = 0
    not_a_line: int = 0
    max_check_error_m: float = 0.0
    propagations: int = 0
    candidates: int = 0
    failures: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"interpolated": self.interpolated, "exact_fallback": self.exact_fallback,
                "not_a_line": self.not_a_line, "max_check_error_m": self.max_check_error_m,
                "propagations": self.propagations, "candidates": self.candidates,
                "failures": list(self.failures[:10])}


def _unwrapped(els: np.ndarray, min_rows: int) -> np.ndarray | None:
    """The candidates ``els`` (K, 6) as float columns with the angles unwrapped; None when
    they are not a (K, 6) array of at least ``min_rows`` rows."""
    els = np.asarray(els, dtype=np.float64)
    if els.ndim != 2 or els.shape[0] < min_rows:
        return None
    cols = els.copy()
    for j in _ANGLES:
        cols[:, j] = np.unwrap(cols[:, j])
    return cols


def scan_line(els: np.ndarray) -> tuple[int, np.ndarray] | None:
    """``(k, x)`` when the candidates ``els`` (K, 6) differ in element ``k`` only (angles
    unwrapped), ``x`` their values of it; None otherwise."""
    cols = _unwrapped(els, 2)
    if cols is None:
        return None
    varies = [j for j in range(6) if np.ptp(cols[:, j]) > 0.0]
    if len(varies) != 1:
        return None
    k = varies[0]
    return k, cols[:, k]


def affine_line(els: np.ndarray, rtol: float = 1e-9):
    """``(base, direction, u)`` when the candidates ``els`` (K, 6) lie on one straight line
    in the elements (angles unwrapped), ``els[j] = base + u[j] direction`` to ``rtol`` of
    each element's range (a pattern move's line, :mod:`xnav.sepo.scan`); None otherwise."""
    cols = _unwrapped(els, 3)
    if cols is None:
        return None
    span = np.ptp(cols, axis=0)
    if not np.any(span > 0.0):
        return None
    scale = np.where(span > 0.0, span, 1.0)
    z = (cols - cols[0]) / scale
    far = int(np.argmax(np.sum(z * z, axis=1)))
    d = z[far]
    u = z @ d / float(d @ d)
    if np.max(np.abs(z - u[:, None] * d[None, :])) > rtol:
        return None
    return cols[0], d * scale, u


def chebyshev_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """The ``n`` Chebyshev points of the first kind on [lo, hi], ascending."""
    j = np.arange(n)
    return 0.5 * (lo + hi) - 0.5 * (hi - lo) * np.cos((2 * j + 1) * math.pi / (2 * n))


def lagrange_weights(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(len(x), len(nodes)): row i gives the interpolant at ``x[i]`` as a weighted sum of
    the values at ``nodes`` (barycentric form; exact at a node)."""
    nodes = np.asarray(nodes, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    w = np.array([1.0 / np.prod(nodes[j] - np.delete(nodes, j)) for j in range(nodes.size)])
    d = x[:, None] - nodes[None, :]
    hit = d == 0.0
    d[hit] = 1.0
    t = w[None, :] / d
    out = t / t.sum(axis=1, keepdims=True)
    rows = np.any(hit, axis=1)
    out[rows] = hit[rows].astype(np.float64)
    return out


def interpolated_states(els: np.ndarray, propagate: Callable, stats: BatchStats, *,
                        n_nodes: int = DEFAULT_NODES, tol_m: float = DEFAULT_TOL_M):
    """The states (K, N, 6) of the candidates ``els`` (K, 6) on the common time grid.

    ``propagate(elements (M, 6)) -> (t (N,), y (M, N, 6))``: exact propagation. When the
    candidates lie on one element line (or on one straight line in the elements,
    :func:`affine_line`; ``failures`` then name element -1) and are more than
    ``n_nodes + 1``, only the Chebyshev nodes and the check candidate are propagated
    (module docstring); otherwise, or when the check fails, all of them. Returns
    ``(t, y)``."""
    els = np.asarray(els, dtype=np.float64)
    K = els.shape[0]
    stats.candidates += K
    line = scan_line(els) if K > n_nodes + 1 else None
    tilted = affine_line(els) if K > n_nodes + 1 and line is None else None
    if line is None and tilted is None:
        if K > n_nodes + 1:
            stats.not_a_line += 1
        stats.propagations += K
        return propagate(els)
    if line is not None:  # one element varies: the nodes are values of it
        k, x = line
        nodes = chebyshev_nodes(float(x.min()), float(x.max()), n_nodes)
        node_els = np.repeat(els[:1], n_nodes + 1, axis=0)
        node_els[:n_nodes, k] = nodes
    else:  # a straight line in the elements (a pattern move): nodes along it
        base, direction, x = tilted
        k = -1
        nodes = chebyshev_nodes(float(x.min()), float(x.max()), n_nodes)
        node_els = np.empty((n_nodes + 1, 6))
        node_els[:n_nodes] = base[None, :] + nodes[:, None] * direction[None, :]
    W = lagrange_weights(nodes, x)
    omega = np.abs(np.prod(x[:, None] - nodes[None, :], axis=1))
    check = int(np.argmax(omega))
    node_els[n_nodes] = els[check]
    t, y_nodes = propagate(node_els)
    stats.propagations += n_nodes + 1
    y = np.einsum("kn,nts->kts", W, y_nodes[:n_nodes])
    err = float(np.max(np.linalg.norm(y[check, :, :3] - y_nodes[n_nodes, :, :3], axis=1)))
    stats.max_check_error_m = max(stats.max_check_error_m, err)
    if not err <= tol_m:
        stats.exact_fallback += 1
        stats.failures.append({"element": int(k), "check_error_m": err})
        stats.propagations += K
        return propagate(els)
    y[check] = y_nodes[n_nodes]  # the exactly propagated one as it is
    stats.interpolated += 1
    return t, y
