"""Prior from xnav fit-orbit output: the state and covariance moved to the navigation
epoch by the STM agree with a Monte Carlo of full propagations; bad files are refused."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from xnav.errors import XnavError
from xnav.joint import covariance as cv
from xnav.joint.prior import prior_from_fit
from xnav.orbit.elements import Elements, elements_to_state
from xnav.orbit.propagator import ForceModel, propagate, propagate_batch

MJDREF = 58000
T_FIT = 1000.0
FORCE = ForceModel(gravity_degree=8)


def fit_json(P0):
    r, v = elements_to_state(Elements.from_km_deg(6922.8781, 0.00181, 42.97, 207.02, 116.9, 22.52))
    return {"state_gcrs": {"mjdref_tt": MJDREF, "t_tt_s": T_FIT, "r_m": r.tolist(),
                           "v_m_s": v.tolist()},
            "covariance": {"params": ["x", "y", "z", "vx", "vy", "vz"], "matrix": P0.tolist()},
            "force_model": dataclasses.asdict(FORCE)}


def test_prior_matches_monte_carlo_of_propagations(tmp_path):
    # a correlated 6x6 covariance of 1 m / 1 mm/s: the orbit is linear over it to ~1e-7
    # (the spread is ~50 m after 3 h, its curvature ~(50 m)^2 / 7000 km); at 20 m / 2 cm/s
    # the 0.1 m of curvature already shows in the thin directions of the whitened test
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6))
    s = np.array([1.0] * 3 + [1e-3] * 3)
    P0 = (A @ A.T / 6 + np.eye(6)) * np.outer(s, s)
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(fit_json(P0)))
    epoch = T_FIT + 3 * 3600.0
    prior, rep = prior_from_fit(path, MJDREF, epoch)
    d = fit_json(P0)["state_gcrs"]
    res = propagate(np.array(d["r_m"]), np.array(d["v_m_s"]), MJDREF, T_FIT, epoch, force=FORCE)
    # the mean: the same propagation (quintic sampling at a node: exact)
    np.testing.assert_allclose(prior.state[:3], res.trajectory.r[-1], atol=1e-6)
    x0 = np.concatenate([d["r_m"], d["v_m_s"]])
    draws = x0 + rng.multivariate_normal(np.zeros(6), P0, 400)
    b = propagate_batch(draws, MJDREF, T_FIT, epoch, force=FORCE)
    mc = np.cov(b.y[:, -1, :].T)
    lam = cv.whitened_eigenvalues(mc, prior.covariance)
    # 400 draws: each whitened variance ratio scatters by ~sqrt(2/400) = 7 %; the extreme
    # eigenvalues of a 6x6 sample covariance spread wider (Marchenko-Pastur: 1 +- 2 sqrt(6/400))
    assert 0.7 < lam.min() and lam.max() < 1.35, lam
    assert rep["propagated_s"] == pytest.approx(3 * 3600.0)


def test_inflate_and_floor(tmp_path):
    P0 = np.diag([4.0] * 3 + [1e-4] * 3)
    prior, _ = prior_from_fit(fit_json(P0), MJDREF, T_FIT, inflate=3.0,
                              floor_position_m=10.0, floor_velocity_m_s=0.1)
    np.testing.assert_allclose(np.diag(prior.covariance),
                               [9 * 4 + 100] * 3 + [9e-4 + 0.01] * 3, rtol=1e-12)


def test_bad_fit_files_are_refused(tmp_path):
    P0 = np.eye(6)
    d = fit_json(P0)
    del d["covariance"]
    with pytest.raises(XnavError, match="covariance"):
        prior_from_fit(d, MJDREF, T_FIT)
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(XnavError, match="not JSON"):
        prior_from_fit(p, MJDREF, T_FIT)
    with pytest.raises(XnavError, match="no such file"):
        prior_from_fit(tmp_path / "missing.json", MJDREF, T_FIT)
    d = fit_json(P0)
    d["covariance"]["matrix"] = np.eye(5).tolist()
    with pytest.raises(XnavError, match="square matrix"):
        prior_from_fit(d, MJDREF, T_FIT)
