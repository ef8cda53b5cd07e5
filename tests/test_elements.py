"""Keplerian/equinoctial elements <-> state, the Kepler solver and the analytic Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from xnav.constants import GM_EARTH_M3_S2, R_EARTH_EQ_M
from xnav.errors import XnavError
from xnav.orbit.elements import (
    PAPER_ELEMENTS_2017_09_05,
    Elements,
    element_difference,
    EquinoctialElements,
    elements_to_equinoctial_many,
    elements_to_state,
    elements_to_state_many,
    equinoctial_to_elements_many,
    equinoctial_to_state,
    equinoctial_to_state_many,
    jacobian_elements_to_state,
    jacobian_elements_to_state_many,
    jacobian_state_to_elements,
    solve_kepler,
    state_to_elements,
    state_to_elements_many,
    state_to_equinoctial,
    state_to_equinoctial_many,
)

# float64 spacing: one ulp of |r| is 0.9 nm at 7000 km and 7.5 nm at GEO, so a round
# trip through ~20 rounded operations (angles reduced to [0, 2 pi), Kepler's equation,
# two rotations) cannot close to 1e-9 m at these radii. The tolerance is 1e-14 |r|
# (~45 ulp: 0.07 um at LEO, 0.4 um at GEO), i.e. float64 noise, far below any physics.
REL_ROUNDTRIP = 1e-14
REL_EQUINOCTIAL = 3e-14  # see test_round_trip_equinoctial

perigee_margin = R_EARTH_EQ_M + 100e3


@st.composite
def orbits(draw):
    """LEO to GEO, e in [0, 0.9), perigee above 100 km, all angles."""
    a = draw(st.floats(6_600e3, 42_500e3))
    emax = min(0.9, 1.0 - perigee_margin / a)
    e = draw(st.floats(0.0, max(emax, 0.0), exclude_max=True)) if emax > 0 else 0.0
    inc = draw(st.floats(0.0, np.pi))
    raan, argp, M = (draw(st.floats(-10.0, 10.0)) for _ in range(3))
    return np.array([a, e, inc, raan, argp, M])


def test_paper_elements_are_the_papers_numbers():
    a, e, i, raan, argp, M = PAPER_ELEMENTS_2017_09_05.to_km_deg()
    assert (a, e) == pytest.approx((6922.8781, 0.00181017), rel=1e-15)
    assert (i, raan, argp, M) == pytest.approx((42.9715, 207.0229, 116.9049, 22.5215), rel=1e-14)
    r, v = elements_to_state(PAPER_ELEMENTS_2017_09_05)
    # vis-viva: independent check of the speed at this radius
    rn = np.linalg.norm(r)
    assert np.dot(v, v) == pytest.approx(GM_EARTH_M3_S2 * (2 / rn - 1 / 6922.8781e3), rel=1e-13)
    # the angular momentum is tilted by i and its node is at raan
    h = np.cross(r, v)
    assert np.degrees(np.arccos(h[2] / np.linalg.norm(h))) == pytest.approx(42.9715, abs=1e-10)
    assert np.degrees(np.arctan2(h[0], -h[1])) % 360 == pytest.approx(207.0229, abs=1e-10)


@settings(max_examples=300, deadline=None)
@given(orbits())
def test_round_trip_state(el):
    r, v = elements_to_state_many(el[None])
    el2 = state_to_elements_many(r, v)
    r2, v2 = elements_to_state_many(el2)
    assert np.linalg.norm(r2 - r) <= REL_ROUNDTRIP * np.linalg.norm(r)
    assert np.linalg.norm(v2 - v) <= REL_ROUNDTRIP * np.linalg.norm(v)
    # the well-defined elements come back (a to float noise, e absolute)
    assert el2[0, 0] == pytest.approx(el[0], rel=1e-12)
    assert el2[0, 1] == pytest.approx(el[1], abs=1e-12)


@settings(max_examples=150, deadline=None)
@given(orbits())
def test_round_trip_equinoctial(el):
    # h, k = tan(i/2) (cos, sin) raan diverge at i = 180 deg (the retrograde singularity
    # of these elements) and the float64 round trip degrades towards it: capped at
    # 170 deg, 20,000 random orbits at 150-170 deg gave at most 1e-14 |r|, so the bound
    # here is 3e-14 |r| (REL_EQUINOCTIAL), still float64 noise
    el = el.copy()
    el[2] = min(el[2], np.radians(170.0))
    r, v = elements_to_state_many(el[None])
    q = state_to_equinoctial_many(r, v)
    r2, v2 = equinoctial_to_state_many(q)
    assert np.linalg.norm(r2 - r) <= REL_EQUINOCTIAL * np.linalg.norm(r)
    assert np.linalg.norm(v2 - v) <= REL_EQUINOCTIAL * np.linalg.norm(v)
    q2 = elements_to_equinoctial_many(el[None])
    r3, v3 = equinoctial_to_state_many(q2)
    assert np.linalg.norm(r3 - r) <= REL_EQUINOCTIAL * np.linalg.norm(r)
    assert np.linalg.norm(v3 - v) <= REL_EQUINOCTIAL * np.linalg.norm(v)
    r4, v4 = elements_to_state_many(equinoctial_to_elements_many(q2))
    assert np.linalg.norm(r4 - r) <= REL_EQUINOCTIAL * np.linalg.norm(r)
    assert np.linalg.norm(v4 - v) <= REL_EQUINOCTIAL * np.linalg.norm(v)


def test_scalar_equinoctial_helpers():
    r, v = elements_to_state(PAPER_ELEMENTS_2017_09_05)
    q = state_to_equinoctial(r, v)
    assert isinstance(q, EquinoctialElements)
    assert q.a == pytest.approx(PAPER_ELEMENTS_2017_09_05.a, rel=1e-13)
    e = PAPER_ELEMENTS_2017_09_05
    # f + i g = e exp(i (argp + raan)), h + i k = tan(i/2) exp(i raan)
    assert np.hypot(q.f, q.g) == pytest.approx(e.e, rel=1e-10)
    assert np.hypot(q.h, q.k) == pytest.approx(np.tan(e.i / 2), rel=1e-13)
    assert np.arctan2(q.k, q.h) % (2 * np.pi) == pytest.approx(e.raan, abs=1e-13)
    r2, v2 = equinoctial_to_state(q)
    assert np.linalg.norm(r2 - r) <= REL_ROUNDTRIP * np.linalg.norm(r)


def test_circular_and_equatorial_states_round_trip():
    # e = 0 and i = 0 exactly: the Keplerian angles are conventions, the state is exact
    for el in ([7000e3, 0.0, 0.0, 1.0, 2.0, 3.0], [7000e3, 0.0, 0.5, 1.0, 2.0, 3.0],
               [7000e3, 0.01, 0.0, 1.0, 2.0, 3.0]):
        r, v = elements_to_state_many(np.array([el]))
        r2, v2 = elements_to_state_many(state_to_elements_many(r, v))
        assert np.linalg.norm(r2 - r) <= REL_ROUNDTRIP * 7000e3
        q = state_to_equinoctial_many(r, v)
        r3, v3 = equinoctial_to_state_many(q)
        assert np.linalg.norm(r3 - r) <= REL_ROUNDTRIP * 7000e3


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 0.999999), st.floats(-50.0, 50.0))
def test_kepler_solver_residual(e, M):
    E = solve_kepler(np.array([M]), e)[0]
    # residual of Kepler's equation at the float64 floor of |M| (a few ulp)
    assert abs(E - e * np.sin(E) - M) <= 8 * np.spacing(max(abs(M), np.pi))


def test_kepler_solver_hard_cases():
    e = np.full(7, 0.999999)
    M = np.array([0.0, 1e-12, -1e-12, 1e-6, np.pi, -np.pi, 3.14159])
    E = solve_kepler(M, e)
    assert np.all(np.abs(E - e * np.sin(E) - M) <= 8 * np.spacing(np.pi))
    with pytest.raises(XnavError, match="0 <= e < 1"):
        solve_kepler(np.array([1.0]), 1.0)


def test_jacobian_against_central_differences():
    rng = np.random.default_rng(3)
    els = [PAPER_ELEMENTS_2017_09_05.as_array(), np.array([26_560e3, 0.7, 1.1, 4.0, 5.0, 0.3]),
           np.array([42_164e3, 0.1, 0.05, 0.7, 2.0, 6.0])]
    for _ in range(5):
        els.append(np.array([rng.uniform(6.8e6, 4.2e7), rng.uniform(0.001, 0.1),
                             rng.uniform(0.1, 3.0), *rng.uniform(0, 2 * np.pi, 3)]))
    for x in els:
        J = jacobian_elements_to_state(x)
        # steps: 1 m in a, 1e-6 in e and the angles. Truncation ~ h^2 f'''/6 (1e-12 rel);
        # rounding ~ eps |r| / h ~ 1e-9 m/m: the tolerance 1e-7 of the column norm
        steps = [1.0, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6]
        for j, h in enumerate(steps):
            d = np.zeros(6)
            d[j] = h
            rp, vp = elements_to_state(x + d)
            rm, vm = elements_to_state(x - d)
            col = np.concatenate([(rp - rm), (vp - vm)]) / (2 * h)
            scale_r = np.linalg.norm(J[:3, j]) + 1e-300
            scale_v = np.linalg.norm(J[3:, j]) + 1e-300
            assert np.linalg.norm(col[:3] - J[:3, j]) <= 1e-7 * scale_r, (x, j)
            assert np.linalg.norm(col[3:] - J[3:, j]) <= 1e-7 * scale_v, (x, j)
        Jinv = jacobian_state_to_elements(x)
        # identity in scaled units (a in units of a): the condition number is ~1/e, so
        # 1e-10 leaves room for e = 0.0018 (the paper's orbit gives 2e-13)
        D = np.diag([x[0], 1, 1, 1, 1, 1])
        assert np.abs(np.linalg.inv(D) @ Jinv @ J @ D - np.eye(6)).max() < 1e-10


def test_vectorised_equals_scalar():
    rng = np.random.default_rng(7)
    el = np.column_stack([rng.uniform(6.8e6, 4e7, 50), rng.uniform(0, 0.5, 50),
                          rng.uniform(0, np.pi, 50), rng.uniform(0, 6.28, (50, 3))])
    r, v = elements_to_state_many(el)
    J = jacobian_elements_to_state_many(el)
    for k in (0, 17, 49):
        rk, vk = elements_to_state(Elements.from_array(el[k]))
        assert np.array_equal(rk, r[k]) and np.array_equal(vk, v[k])
        assert np.array_equal(jacobian_elements_to_state(el[k]), J[k])
    out = state_to_elements_many(r, v)
    assert out.shape == (50, 6)
    assert state_to_elements(r[3], v[3]).a == pytest.approx(el[3, 0], rel=1e-12)


def test_km_deg_round_trip():
    el = Elements.from_km_deg(7000.0, 0.01, 98.0, 10.0, 20.0, 30.0)
    assert el.to_km_deg() == pytest.approx((7000.0, 0.01, 98.0, 10.0, 20.0, 30.0), rel=1e-15)
    assert np.array_equal(Elements.from_array(el.as_array()).as_array(), el.as_array())


@pytest.mark.parametrize("bad, match", [
    ((7000e3, 1.0, 0.1, 0, 0, 0), "eccentricity"),
    ((7000e3, -0.1, 0.1, 0, 0, 0), "eccentricity"),
    ((600e3, 0.0, 0.1, 0, 0, 0), "below the Earth's surface"),
    ((7000e3, 0.0, np.nan, 0, 0, 0), "NaN"),
    ((7000e3, 0.0, 4.0, 0, 0, 0), "inclination"),
])
def test_invalid_elements_refused(bad, match):
    with pytest.raises(XnavError, match=match):
        Elements(*bad)
    with pytest.raises(XnavError, match=match):
        elements_to_state_many(np.array([bad]))


def test_invalid_states_refused():
    r = np.array([7000e3, 0, 0])
    with pytest.raises(XnavError, match="parallel"):
        state_to_elements(r, np.array([100.0, 0, 0]))
    with pytest.raises(XnavError, match="escape"):
        state_to_elements(r, np.array([0, 11_000.0, 0]))
    with pytest.raises(XnavError, match="NaN"):
        state_to_elements(r, np.array([0, np.nan, 0]))
    with pytest.raises(XnavError, match="below the Earth"):
        state_to_elements(np.array([3000e3, 0, 0]), np.array([0, 5000.0, 0]))
    with pytest.raises(XnavError, match="singular"):
        jacobian_state_to_elements(np.array([7000e3, 0.0, 0.5, 0, 0, 0]))


# ------------------------------------------------------------------ against Orekit



@pytest.mark.validation
def test_against_orekit_keplerian_orbit(orekit):
    """Orekit's KeplerianOrbit: state, elements back from the state, both Jacobians."""
    from org.hipparchus.geometry.euclidean.threed import Vector3D
    from org.orekit.frames import FramesFactory
    from org.orekit.orbits import KeplerianOrbit, PositionAngleType
    from org.orekit.time import AbsoluteDate
    from org.orekit.utils import PVCoordinates

    import jpype
    mu = GM_EARTH_M3_S2
    frame = FramesFactory.getGCRF()
    rng = np.random.default_rng(21)
    els = [PAPER_ELEMENTS_2017_09_05.as_array()]
    for _ in range(12):
        a = rng.uniform(6.8e6, 4.2e7)
        els.append(np.array([a, rng.uniform(0.001, min(0.85, 1 - 6.5e6 / a)),
                             rng.uniform(0.05, 3.0), *rng.uniform(0, 2 * np.pi, 3)]))
    swap = [0, 1, 2, 4, 3, 5]  # Orekit orders (a, e, i, argp, raan, M)
    for x in els:
        o = KeplerianOrbit(float(x[0]), float(x[1]), float(x[2]), float(x[4]), float(x[3]),
                           float(x[5]), PositionAngleType.MEAN, frame, AbsoluteDate.J2000_EPOCH,
                           mu)
        pv = o.getPVCoordinates()
        p, w = pv.getPosition(), pv.getVelocity()
        r_o = np.array([p.getX(), p.getY(), p.getZ()])
        v_o = np.array([w.getX(), w.getY(), w.getZ()])
        r, v = elements_to_state(x)
        # two independent float64 implementations: a few ulp of |r|, |v|
        assert np.linalg.norm(r - r_o) <= 1e-14 * np.linalg.norm(r)
        assert np.linalg.norm(v - v_o) <= 1e-14 * np.linalg.norm(v)
        back = KeplerianOrbit(PVCoordinates(Vector3D(*map(float, r)), Vector3D(*map(float, v))),
                              frame, AbsoluteDate.J2000_EPOCH, mu)
        mine = state_to_elements_many(r[None], v[None])[0]
        assert mine[0] == pytest.approx(back.getA(), rel=1e-13)
        assert mine[1] == pytest.approx(back.getE(), abs=1e-13)
        ang = np.array([back.getI(), back.getRightAscensionOfAscendingNode(),
                        back.getPerigeeArgument(), back.getMeanAnomaly()])
        dang = (mine[2:] - ang + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(dang).max() < 1e-11  # rad; e >= 0.001 keeps argp well defined
        jac = jpype.JArray(jpype.JArray(jpype.JDouble))([[0.0] * 6 for _ in range(6)])
        o.getJacobianWrtParameters(PositionAngleType.MEAN, jac)
        J_o = np.array([list(row) for row in jac])
        J = jacobian_elements_to_state(x)[:, swap]
        # column by column, relative to the column's size (measured <= 2e-13)
        rel = np.abs(J - J_o).max(axis=0) / np.abs(J_o).max(axis=0)
        assert rel.max() < 1e-11, rel
        o.getJacobianWrtCartesian(PositionAngleType.MEAN, jac)
        Ji_o = np.array([list(row) for row in jac])
        Ji = jacobian_state_to_elements(x)[swap, :]
        # row by row; xnav inverts the 6x6 numerically (condition ~1/e): measured <= 2e-11
        rel = np.abs(Ji - Ji_o).max(axis=1) / np.abs(Ji_o).max(axis=1)
        assert rel.max() < 1e-9, rel


def test_element_difference_wraps_the_angles():
    """An estimate at M = 2 pi - 0.18 of a truth at M = 0 (POLAR's month scenario starts at
    M = 0) is 0.18 rad off, not 6.1: the chi-square of the truth in the element covariance
    (xnav campaign's ``chi2_elements``) was 4.9e8 on such a seed."""
    truth = np.array([6771e3, 7e-4, 0.747, 2.0944, 0.5236, 0.0])
    est = np.array([6771011.4, 5e-4, 0.7466, 2.0943, 0.7045, 2 * np.pi - 0.181])
    d = element_difference(est, truth)
    np.testing.assert_allclose(d, [11.4, -2e-4, -4e-4, -1e-4, 0.1809, -0.181], atol=1e-9)
    # many at once, and a and e are never wrapped
    dd = element_difference(np.vstack([est, truth]), np.vstack([truth, est]))
    np.testing.assert_allclose(dd[0], d)
    np.testing.assert_allclose(dd[1], -d, atol=1e-12)
    assert element_difference([7e6, 0.5, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0])[0] == 7e6
