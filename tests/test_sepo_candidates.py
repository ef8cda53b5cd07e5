"""The recipe's candidates by interpolation in the scanned element (xnav.sepo.candidates):
the weights, the line detection, and the interpolated orbits against the exact batch."""

from __future__ import annotations

import numpy as np
import pytest

from xnav.orbit.elements import Elements, elements_to_state_many
from xnav.orbit.propagator import ForceModel, propagate_batch
from xnav.sepo.candidates import (BatchStats, affine_line, chebyshev_nodes,
                                  interpolated_states, lagrange_weights, scan_line)
from xnav.sepo.scan import Grid, candidates_for
from xnav.time import parse_epoch

PAPER = Elements.from_km_deg(6922.8781, 0.00181017, 42.9715, 207.0229, 116.9049, 22.5215)


def test_lagrange_weights_reproduce_polynomials_of_the_nodes_degree():
    nodes = chebyshev_nodes(-2.0, 3.0, 5)
    assert np.all(np.diff(nodes) > 0) and nodes[0] > -2.0 and nodes[-1] < 3.0
    x = np.linspace(-2.0, 3.0, 41)
    W = lagrange_weights(nodes, x)
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-14)
    p = np.poly1d([0.3, -1.0, 2.0, 0.5, -4.0])  # degree 4 = 5 nodes - 1: exact
    np.testing.assert_allclose(W @ p(nodes), p(x), rtol=0, atol=1e-12)
    # at a node the weights pick that node
    np.testing.assert_array_equal(lagrange_weights(nodes, nodes[2:3])[0], np.eye(5)[2])


def test_scan_line_finds_the_scanned_element_and_refuses_others():
    centre = PAPER.as_array()
    grid = Grid.paper()
    for k in range(6):
        _, els = candidates_for(centre, grid, k)
        kk, x = scan_line(els)
        assert kk == k
        np.testing.assert_allclose(x, els[:, k])
    _, els = candidates_for(centre, grid, 3)
    els[1, 0] += 1.0  # two elements vary: not a line
    assert scan_line(els) is None
    # the mirror-mode e scan writes e < 0 as (|e|, argp + pi, M - pi): not one line
    _, els = candidates_for(centre, Grid(grid.lo, grid.hi, grid.step, e_mode="mirror"), 1)
    assert scan_line(els) is None


#: a pass's move of the Gauss-Seidel walk (SI elements): the a, e, argp, M and RAAN steps of
#: a 5-day LE pass (docs/paper-reproduction.md section 6), and the pattern move's line
MOVE = np.array([-4.0, -4e-4, 1e-6, 1e-5, 3e-5, -2e-5])


def _pattern_line():
    from xnav.sepo.scan import PATTERN_T

    return PAPER.as_array()[None, :] + PATTERN_T[:, None] * MOVE[None, :]


def test_affine_line_finds_a_pattern_line_and_refuses_others():
    els = _pattern_line()
    assert scan_line(els) is None  # five elements vary
    base, direction, u = affine_line(els)
    span = np.ptp(els, axis=0)
    off = np.abs(base[None, :] + u[:, None] * direction[None, :] - els)
    assert np.max(off[:, span > 0] / span[span > 0]) < 1e-11  # to rounding of each range
    assert np.all(off[:, span == 0] == 0.0)
    bent = els.copy()
    bent[7, 4] += 1e-6  # one candidate off the line by 1e-6 rad (7 m along track)
    assert affine_line(bent) is None
    # angles across 2 pi stay one line (unwrapped)
    wrap = els.copy()
    wrap[:, 5] = np.mod(wrap[:, 5] - PAPER.as_array()[5] + 1e-4, 2 * np.pi)
    assert affine_line(wrap) is not None


def _propagate(force, hours):
    mjdref, t0 = parse_epoch("2017-09-05T07:59:00")

    def propagate(e):
        r, v = elements_to_state_many(np.atleast_2d(e))
        st = np.concatenate([r, v], axis=1)
        b = propagate_batch(st, mjdref, t0, t0 - hours * 3600.0, force=force, reference=propagate.ref)
        return b.t, b.y
    return propagate


def _interpolated_and_exact(els):
    """``els`` over 3 h with a 20x20 field, Sun, Moon and drag: (stats, interpolated states,
    exact states), the two on the same time grid."""
    force = ForceModel(gravity_degree=20, sun=True, moon=True, drag=True, srp=False, cd=2.2,
                       area_m2=12.0, mass_kg=2500.0)
    propagate = _propagate(force, 3.0)
    r, v = elements_to_state_many(els[:1])
    propagate.ref = np.concatenate([r[0], v[0]])
    stats = BatchStats()
    t, y = interpolated_states(els, propagate, stats)
    te, ye = propagate(els)
    np.testing.assert_array_equal(t, te)
    return stats, y, ye


@pytest.mark.parametrize("k", [0, 1, 5])
def test_interpolated_candidates_match_the_exact_batch(k):
    """The a, e and M scans of the paper's grid over 3 h with a 20x20 field, Sun, Moon and
    drag: every interpolated candidate within 1 cm (33 ps of light time) of its exact
    propagation, 8 propagations instead of 21. (The polynomial's own error, r theta^7 /
    (7! 2^6), is ~1e-9 m here; what is left, ~3 mm on the e scan, whose perigee heights
    span +-140 km, is the drag's density, piecewise exponential in height between the
    Harris-Priester table's nodes: not smooth, so not a polynomial.)"""
    _, els = candidates_for(PAPER.as_array(), Grid.paper(), k)
    stats, y, ye = _interpolated_and_exact(els)
    assert stats.interpolated == 1 and stats.exact_fallback == 0
    assert stats.propagations == 8 and stats.candidates == els.shape[0]
    assert np.max(np.linalg.norm(y[:, :, :3] - ye[:, :, :3], axis=2)) < 1e-2
    assert np.max(np.linalg.norm(y[:, :, 3:] - ye[:, :, 3:], axis=2)) < 1e-5
    assert stats.max_check_error_m < 1e-2


def test_a_failed_check_propagates_the_scan_exactly():
    force = ForceModel(gravity_degree=8)
    _, els = candidates_for(PAPER.as_array(), Grid.paper(), 5)
    propagate = _propagate(force, 1.0)
    propagate.ref = None
    stats = BatchStats()
    _, y = interpolated_states(els, propagate, stats, tol_m=1e-15)
    _, ye = propagate(els)
    np.testing.assert_array_equal(y, ye)  # the exact batch itself
    assert stats.exact_fallback == 1 and stats.interpolated == 0
    assert stats.propagations == 8 + els.shape[0]
    assert stats.failures[0]["element"] == 5 and stats.failures[0]["check_error_m"] > 1e-15


def test_interpolated_pattern_line_matches_the_exact_batch():
    """A pattern move's 21 candidates (five elements moving together) over 3 h with a 20x20
    field, Sun, Moon and drag: interpolated along the line within 1 cm of exact, 8
    propagations."""
    stats, y, ye = _interpolated_and_exact(_pattern_line())
    assert stats.interpolated == 1 and stats.not_a_line == 0 and stats.propagations == 8
    assert np.max(np.linalg.norm(y[:, :, :3] - ye[:, :, :3], axis=2)) < 1e-2
