"""Cramer-Rao bound of a scenario: partials against full propagations, exposure weights,
the weak direction and what removes it (a second pulsar, a prior), the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from xnav.joint import crlb
from xnav.orbit.elements import Elements, elements_to_state
from xnav.orbit.propagator import ForceModel, propagate
from xnav.simulate.scenario import scenario_from_tables

# A 6-hour slice of the paper's Crab observation ending at the paper's epoch; degree-8
# gravity keeps it fast (J2 and the low harmonics, which break the rotation symmetry
# about the line of sight, are in).
SHORT = {
    "simulation": {"start": "2017-09-05T02:00:00", "end": "2017-09-05T08:00:00",
                   "instruments": ["LE"]},
    "orbit": {"epoch": "2017-09-05T07:59:00", "force_model": {"gravity_degree": 8}},
}


@pytest.fixture(scope="module")
def crab_short():
    return scenario_from_tables(SHORT, "short crab scenario")


@pytest.fixture(scope="module")
def partials(crab_short):
    return crlb.scenario_partials(crab_short)


def test_exposure_weights_are_exact_interval_overlaps():
    rng = np.random.default_rng(3)
    edges = np.sort(rng.uniform(0, 5000, 40)).reshape(-1, 2)
    t = np.arange(-120.0, 5200.0, 60.0)
    w = crlb.exposure_weights(t, edges, 60.0)
    lo, hi = t - 30.0, t + 30.0
    ref = np.clip(np.minimum(hi[:, None], edges[None, :, 1])
                  - np.maximum(lo[:, None], edges[None, :, 0]), 0, None).sum(axis=1)
    # both are sums of a few differences of numbers < 1e4 s: float64 agrees to ~1e-12 s
    np.testing.assert_allclose(w, ref, atol=1e-9)
    assert w.sum() == pytest.approx(np.sum(edges[:, 1] - edges[:, 0]))


def test_stm_partials_match_finite_differences_of_full_propagations(partials):
    """d tau / d element from the STM against central differences of propagations.

    Steps move the spacecraft by ~10 m at t0 (1e-6 in e and the angles is 7 m): delay
    changes of ~30 ns. Central differences cancel the second-order term; the third-order
    term is ~(10 m)^3 / a^2 ~ 2e-11 m, and the fixed-step integration error of two
    neighbouring orbits cancels in their difference to far below a millimetre. So the
    linear prediction must agree with the propagated delay change to 1 ps (0.3 mm of
    light travel), 3e-5 of the effect; any error in the STM, the element Jacobian or
    their product shows up at the 1e-3..1 level.
    """
    force = ForceModel(gravity_degree=8)
    n_hat = np.array([0.10280744601926077, 0.9213713452183369, 0.3748405971256972])
    g = crlb.delay_partials(n_hat, partials.dr_dtheta)
    el0 = partials.elements
    steps = np.array([10.0, 1.5e-6, 1.5e-6, 1.5e-6, 1.5e-6, 1.5e-6])
    t_lo, t_hi = partials.t[0], partials.t[-1]
    worst = 0.0
    for k in range(6):
        taus = []
        for sgn in (1, -1):
            el = el0.copy()
            el[k] += sgn * steps[k]
            r0, v0 = elements_to_state(Elements.from_array(el))
            back = propagate(r0, v0, partials.mjdref, partials.epoch, t_lo, step=60.0,
                             force=force).trajectory
            fwd = propagate(r0, v0, partials.mjdref, partials.epoch, t_hi, step=60.0,
                            force=force).trajectory
            t = np.concatenate([back.t, fwd.t[1:]])
            r = np.concatenate([back.r, fwd.r[1:]])
            np.testing.assert_array_equal(t, partials.t)
            taus.append(crlb.delay_of_orbit(r, n_hat))
        fd = taus[0] - taus[1]
        lin = 2 * steps[k] * g[:, k]
        assert np.max(np.abs(fd)) > 1e-9  # the step does move the delay (> 1 ns)
        worst = max(worst, float(np.max(np.abs(fd - lin))))
    assert worst < 1e-12, f"STM partials differ from propagations by {worst:.3g} s"


def test_joint_bound_never_below_one_at_a_time_and_weak_axis_is_across_the_pulsar(crab_short):
    b = crlb.bound_for_scenarios(crab_short)
    assert np.all(b.element_sigma >= b.one_at_a_time * (1 - 1e-9))
    w = b.weak_axis()
    # One pulsar fixes the delay along its line of sight: the weak axis of the position
    # is (nearly) perpendicular to it. 6 hours: the perturbations have not yet turned it.
    assert w["angle_to_pulsar_deg"]["J0534+2200"] > 80.0
    # ...and it is the largest axis: >> the axis nearest the pulsar direction
    axes = crlb.axes_report(b.state_covariance[:3, :3], [b.pulsars[0].direction], ["c"], "m")
    along = min(axes, key=lambda a: a["angle_to_pulsar_deg"]["c"])
    assert w["sigma_m"] > 10 * along["sigma_m"]


def test_second_pulsar_and_prior_shrink_the_weak_axis(crab_short):
    second = scenario_from_tables(crlb.B1821_24_NICER_TABLES, "B1821-24 at NICER rates")
    alone = crlb.bound_for_scenarios(crab_short)
    both = crlb.bound_for_scenarios(crab_short, [second])
    w1, w2 = alone.weak_axis()["sigma_m"], both.weak_axis()["sigma_m"]
    # Information only adds; a second line of sight at 130 deg from the Crab constrains
    # the Crab's weak direction directly: the weak axis must shrink by a large factor.
    assert w2 < w1 / 5, (w1, w2)
    assert both.n_nuisance == 2  # one phase offset per pulsar
    # A Gaussian prior of 1 km per axis: the weak axis cannot exceed the prior.
    prior = crlb.isotropic_state_covariance(1000.0, 1.0)
    with_prior = crlb.bound_for_scenarios(crab_short, prior_state_covariance=prior)
    assert with_prior.weak_axis()["sigma_m"] < 1000.0
    # A prior far weaker than the photons: the photon-only answer comes back (1 %).
    weak = crlb.isotropic_state_covariance(1e9, 1e6)
    with_weak = crlb.bound_for_scenarios(crab_short, prior_state_covariance=weak)
    assert with_weak.weak_axis()["sigma_m"] == pytest.approx(w1, rel=1e-2)


def test_separate_offsets_per_instrument_lose_information(crab_short):
    two = scenario_from_tables({**SHORT, "simulation": {**SHORT["simulation"],
                                                        "instruments": ["LE", "HE"]}}, "LE+HE")
    shared = crlb.bound_for_scenarios(two, shared_offset=True)
    separate = crlb.bound_for_scenarios(two, shared_offset=False)
    assert shared.n_nuisance == 1 and separate.n_nuisance == 2
    # a nuisance more can only widen the bound
    assert np.all(separate.element_sigma >= shared.element_sigma * (1 - 1e-9))


def test_cli_writes_json_and_refuses_bad_input(tmp_path, capsys):
    from xnav.cli.crlb import main

    scn = tmp_path / "scn.toml"
    scn.write_text('[simulation]\nstart = "2017-09-05T02:00:00"\nend = "2017-09-05T08:00:00"\n'
                   '[orbit]\nepoch = "2017-09-05T07:59:00"\n[orbit.force_model]\n'
                   'gravity_degree = 8\n')
    out = tmp_path / "bound.json"
    assert main([str(scn), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "weak axis" in text and "one-at-a-time" in text
    rep = json.loads(out.read_text())
    ref = crlb.bound_for_scenarios(scenario_from_tables(SHORT, "x"))
    np.testing.assert_allclose(rep["elements"]["joint_sigma"], ref.element_sigma, rtol=1e-9)
    assert rep["state_t0"]["weak_axis"]["sigma_m"] == pytest.approx(ref.weak_axis()["sigma_m"])
    # bad input: one line, exit status 2, no output
    bad = tmp_path / "bad.json"
    assert main([str(tmp_path / "missing.toml"), "-o", str(bad)]) == 2
    assert main([str(scn), "--prior-position-m", "100", "-o", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not found" in err and "go together" in err
    assert not bad.exists()


def test_marginal_bound_and_prior_information_on_known_cases():
    from xnav.fisher import (
        cramer_rao,
        fisher_matrix,
        gaussian_prior_information,
        marginal_bound,
    )

    rng = np.random.default_rng(2)
    g = rng.normal(size=(200, 3)) * 1e-6
    fim = fisher_matrix(g, np.ones(200), 30.0, 5.0)
    a, b = cramer_rao(fim), marginal_bound(fim, 1)
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-10)
    np.testing.assert_allclose(b.one_at_a_time, a.one_at_a_time, rtol=1e-12)
    # two nuisances = marginalising the first two parameters of the inverse
    full = np.linalg.inv(fim)
    np.testing.assert_allclose(marginal_bound(fim, 2).covariance, full[2:, 2:], rtol=1e-8)
    # a prior on y = J theta adds J^T C^-1 J; for J = identity, C^-1
    C = np.diag([4.0, 9.0, 1.0]) + 0.5
    np.testing.assert_allclose(gaussian_prior_information(np.eye(3), C), np.linalg.inv(C),
                               rtol=1e-12)
    with pytest.raises(ValueError):
        gaussian_prior_information(np.eye(3), np.diag([1.0, 0.0, 1.0]))
