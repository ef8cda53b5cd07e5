"""The joint estimate's covariance against a bootstrap of the photons and against the
Cramer-Rao bound (two pulsars, 3 hours, real propagator, exactly known truth)."""

from __future__ import annotations

import numpy as np
import pytest

from xnav.joint import covariance as cv
from xnav.joint import crlb
from xnav.joint import estimate as est
from xnav.joint import synthetic as syn
from xnav.orbit.propagator import ForceModel
from xnav.simulate.templates import get_template

MJDREF = 58000
EPOCH = 20000.0
T_LO = EPOCH - 3 * 3600.0
FORCE = ForceModel(gravity_degree=4)


@pytest.fixture(scope="module")
def fitted():
    truth = syn.PAPER_ELEMENTS
    ref = truth + np.array([150.0, 2e-5, 2e-5, -2e-5, 1e-4, -1e-4])
    p_true = crlb.orbit_partials(truth, MJDREF, EPOCH, T_LO - 60, EPOCH + 60, FORCE)
    p_ref = crlb.orbit_partials(ref, MJDREF, EPOCH, T_LO - 60, EPOCH + 60, FORCE)
    tmpl = get_template("b1821-24")
    gti = np.array([[T_LO, T_LO + 3000.0], [T_LO + 5800.0, T_LO + 8800.0]])
    srcs = [syn.Source("A", syn.unit_vector(*syn.CRAB_RADEC_DEG), 300.0, 40.0, 40.0, tmpl, gti),
            syn.Source("B", syn.unit_vector(*syn.B1821_RADEC_DEG), 327.4, 40.0, 40.0, tmpl, gti)]
    rng = np.random.default_rng(5)
    sets = [syn.draw_photons(s, p_true, p_ref, MJDREF, rng)[0] for s in srcs]
    stat = est.JointStatistic("z2", n_harmonics=8)
    prob = est.JointProblem([est.compress(s, stat) for s in sets], stat, MJDREF, EPOCH,
                            force=FORCE)
    res = est.joint_fit(prob, ref)
    assert res.success, res.message
    return prob, res, srcs, p_true


@pytest.mark.slow
def test_sandwich_covariance_matches_the_photon_bootstrap(fitted):
    prob, res, _, _ = fitted
    boot = cv.bootstrap(prob, res, 60, np.random.default_rng(2))
    lam_s = cv.whitened_eigenvalues(boot["covariance"], res.covariance)
    lam_c = cv.whitened_eigenvalues(boot["covariance"], res.covariance_curvature)
    # The mean whitened eigenvalue tr(C^-1 C_boot)/6 of a 60-replicate sample covariance
    # scatters by sqrt(2 / (6 * 60)) = 0.075 about 1 when C is right: 0.25 is 3.3 sigma.
    assert abs(lam_s.mean() - 1.0) < 0.25, lam_s
    # This pulse is strong and narrow (kappa ~ 1.35): the curvature of S/2 alone would
    # understate the scatter by ~35 % in variance, which the bootstrap must see.
    assert lam_c.mean() > 1.1, lam_c
    assert all(k > 1.2 for k in res.kappa.values())


def test_efficiency_against_the_cramer_rao_bound(fitted):
    _, res, srcs, p_true = fitted
    fim, noff = syn.fisher_of_sources(srcs, p_true)
    bound = crlb.marginal_bound(fim, noff).covariance
    lam = cv.whitened_eigenvalues(res.covariance, bound)
    # No unbiased estimator beats the bound: every axis >= 1 (the sandwich is computed
    # from ~5e5 photons: its own relative noise is ~1/sqrt(SNR) < 2 %). Z^2_8 of a
    # narrow two-peak pulse drops harmonics above 8: measured ~1.15-1.25 here; the
    # issue's target is within 1.5 on every principal axis.
    assert lam.min() > 0.97, lam
    assert lam.max() < 1.5, lam


def test_clock_drift_efficiency_against_the_bound(fitted):
    """With a clock-rate nuisance the fit's covariance (elements and drift) stays within
    the same efficiency of the bound that marginalises the same nuisance."""
    prob, res, srcs, p_true = fitted
    drift = est.JointProblem(prob.sets, prob.stat, MJDREF, EPOCH, force=FORCE, clock_drift=True)
    r7 = est.joint_fit(drift, res.x)
    assert r7.success, r7.message
    fim, nn = syn.fisher_of_sources(srcs, p_true, clock_drift=True)
    assert nn == 3
    full = np.linalg.inv(fim)
    # parameters of the fit: elements then drift; of the bound: offsets, drift, elements
    order = [3, 4, 5, 6, 7, 8, 2]
    bound = full[np.ix_(order, order)]
    lam = cv.whitened_eigenvalues(r7.covariance, bound)
    assert lam.min() > 0.97 and lam.max() < 1.5, lam
    # the drift costs information: the elements' bound grows (or stays) on every axis
    b6 = crlb.marginal_bound(syn.fisher_of_sources(srcs, p_true)[0], 2).covariance
    # (a rank-one loss: five ratios are 1 to the conditioning of the whitening, ~1e-8)
    assert cv.whitened_eigenvalues(bound[:6, :6], b6).min() > 1.0 - 1e-6
