"""Batch least-squares orbit fit on synthetic fixes made by the propagator itself.

The truth is a propagated orbit (gravity 8x8 + Harris-Priester drag, no ephemeris: fast);
noise, outliers and start errors are injected with fixed seeds and must be recovered.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from xnav.errors import XnavError
from xnav.orbit.elements import PAPER_ELEMENTS_2017_09_05, elements_to_state
from xnav.orbit.fit import fit_orbit, prediction_errors
from xnav.orbit.propagator import ForceModel, propagate
from xnav.trajectory import Trajectory

MJD = 58000
TRUTH = ForceModel(gravity_degree=8, sun=False, moon=False, drag=True,
                   drag_model="harris-priester", area_m2=0.02, mass_kg=1.0, cd=2.5)
# chi-square 0.999 quantile for 7 degrees of freedom (scipy.stats.chi2.ppf(0.999, 7))
CHI2_7_999 = 24.32


@pytest.fixture(scope="module")
def truth():
    r0, v0 = elements_to_state(PAPER_ELEMENTS_2017_09_05)
    return r0, v0, propagate(r0, v0, MJD, 0.0, 3 * 3600.0, force=TRUTH)


def noisy_fixes(truth, sigma=1.0, seed=1, outliers=()):
    res = truth[2]
    rng = np.random.default_rng(seed)
    r = res.trajectory.r + rng.normal(0.0, sigma, res.trajectory.r.shape)
    for k in outliers:
        r[k] += 1000.0
    return Trajectory(MJD, res.trajectory.t, r, res.trajectory.v, source="synthetic fixes")


def test_recovers_state_and_cd_rejecting_outliers(truth):
    r0, v0, _ = truth
    fixes = noisy_fixes(truth, outliers=(10, 50, 100))
    start = (r0 + np.array([100.0, -50.0, 30.0]), v0 + np.array([0.1, -0.05, 0.02]))
    fit = fit_orbit(fixes, force=replace(TRUTH, cd=2.0), fit_cd=True, initial=start)
    assert fit.converged, fit.message
    assert fit.iterations <= 8
    assert list(np.flatnonzero(~fit.used)) == [10, 50, 100]
    # 3-D rms of N(0, 1 m) per axis is sqrt(3) m less the 7 fitted parameters' share
    assert 1.55 < fit.rms_m < 1.9
    assert fit.chi2_reduced == pytest.approx(1.0, abs=0.15)
    # the truth lies inside the formal covariance: Mahalanobis distance below the 99.9%
    # quantile of chi-square(7) (seeded, so deterministic; measured 8.4)
    d = np.concatenate([fit.r0 - r0, fit.v0 - v0, [fit.force.cd - TRUTH.cd]])
    assert d @ np.linalg.solve(fit.covariance, d) < CHI2_7_999
    assert fit.params == ("x", "y", "z", "vx", "vy", "vz", "cd")
    assert abs(fit.force.cd - 2.5) < 4 * fit.sigmas["cd"]


def test_fixes_between_nodes_noise_free(truth):
    """Fixes at times off the 60 s grid: STM interpolated, positions from the quintic
    Hermite; the fit of noise-free fixes must land on the truth."""
    r0, v0, res = truth
    t = np.arange(17.0, 3 * 3600.0 - 100.0, 90.0)
    r, v = res.sample(t)
    fixes = Trajectory(MJD, t, r, v, source="off-grid fixes")
    r_start, v_start = res.sample(np.array([17.0]))
    start = (r_start[0] + [50.0, 50.0, -50.0], v_start[0] + [0.05, 0.0, 0.0])
    fit = fit_orbit(fixes, force=TRUTH, initial=start)
    assert fit.converged, fit.message
    assert fit.t0 == 17.0
    # the dense-output error of the truth (~1e-5 m, propagator docstring) is all that is left
    assert fit.rms_m < 1e-3
    assert np.linalg.norm(fit.r0 - r_start[0]) < 1e-3


def test_weights_downweight_bad_fixes(truth):
    r0, v0, res = truth
    fixes = noisy_fixes(truth, sigma=0.5, seed=2)
    bad = np.arange(0, fixes.t.size, 2)
    fixes.r[bad] += 40.0  # a 40 m bias on every other fix (not outliers: below 5 x rms)
    sigma = np.full(fixes.t.size, 0.5)
    good = fit_orbit(fixes, force=TRUTH, sigma_m=np.where(np.isin(np.arange(sigma.size), bad),
                                                          1e4, sigma), outlier_k=1e9)
    naive = fit_orbit(fixes, force=TRUTH, sigma_m=sigma, outlier_k=1e9)
    assert good.converged and naive.converged
    err_good = np.linalg.norm(good.r0 - r0)
    err_naive = np.linalg.norm(naive.r0 - r0)
    assert err_good < 1.0 < err_naive


def test_iteration_cap_is_reported(truth):
    r0, v0, _ = truth
    fixes = noisy_fixes(truth)
    fit = fit_orbit(fixes, force=TRUTH, max_iter=1, initial=(r0 + 2e3, v0 + 2.0))
    assert not fit.converged
    assert "not converged in 1 iterations" in fit.message


def test_prediction_errors_grow_from_the_fit(truth):
    r0, v0, res = truth
    fixes = noisy_fixes(truth, sigma=0.3)
    fit = fit_orbit(fixes, 0.0, 3600.0, force=TRUTH)
    t, err, _ = prediction_errors(fit, fixes, 3600.0, 3 * 3600.0)
    assert t[0] == 3600.0 and t[-1] == 3 * 3600.0
    # same model as the truth: the prediction error is the fix noise plus the state
    # error propagated; both are metres at most over 2 h
    assert err.max() < 5.0


def test_bad_input_refused(truth):
    fixes = noisy_fixes(truth)
    with pytest.raises(XnavError, match="at least"):
        fit_orbit(fixes, 0.0, 120.0, force=TRUTH)
    with pytest.raises(XnavError, match="positive"):
        fit_orbit(fixes, 600.0, 600.0, force=TRUTH)
    with pytest.raises(XnavError, match="outside the fixes"):
        fit_orbit(fixes, -1e5, 600.0, force=TRUTH)
    with pytest.raises(XnavError, match="drag"):
        fit_orbit(fixes, force=replace(TRUTH, drag=False), fit_cd=True)
    with pytest.raises(XnavError, match="sigmas"):
        fit_orbit(fixes, force=TRUTH, sigma_m=-1.0)


# --------------------------------------------------------------------------- CLI
CLI_MODEL = ["--degree", "8", "--drag", "harris-priester", "--no-srp", "--no-sun", "--no-moon",
             "--area-to-mass", "0.02"]


@pytest.fixture(scope="module")
def oem_file(tmp_path_factory, truth):
    from xnav.io.orbits import write_oem

    path = tmp_path_factory.mktemp("fit") / "truth.oem"
    write_oem(path, noisy_fixes(truth, sigma=0.5, seed=3))
    return path


def test_cli_json(oem_file, tmp_path, capsys):
    from xnav.cli.fit_orbit import main

    out = tmp_path / "fit.json"
    rc = main([str(oem_file), "--fit-span", "1h", "--predict", "2h", "--json", "--cd", "2.0",
               "-o", str(out)] + CLI_MODEL)
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d == json.loads(out.read_text())
    assert d["converged"] and d["n_fixes_fit"] == 61
    assert 0.6 < d["fit_rms_m"] < 1.1  # 0.5 m per axis: sqrt(3) * 0.5 = 0.87 m
    assert d["pos_err_hours"] == [1, 2]
    assert len(d["pos_err_m"]) == 2 and max(d["pos_err_m"]) <= d["max_pos_err_m"] + 2.0
    # Cd from one hour of 0.5 m fixes is loose (measured 3.03 +- 0.51 against 2.5): the
    # truth must sit within 4 sigma, and the 2-h prediction error is that Cd error's
    # along-track drift (measured 20 m)
    assert abs(d["cd"] - 2.5) < 4 * d["sigma"]["cd"]
    assert d["max_pos_err_m"] < 100.0


@pytest.mark.parametrize("extra, match", [
    (["--fit-span", "1x"], "duration"),
    (["--fit-span", "9h"], "after the last fix"),
    (["--predict=-1h"], "must not be negative"),
    (["--area-to-mass", "0"], "area-to-mass"),
])
def test_cli_bad_input_exits_2(oem_file, tmp_path, capsys, extra, match):
    from xnav.cli.fit_orbit import main

    out = tmp_path / "fit.json"
    rc = main([str(oem_file), "-o", str(out)] + CLI_MODEL + extra)
    assert rc == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not out.exists()


def test_cli_missing_file_exits_2(tmp_path, capsys):
    from xnav.cli.fit_orbit import main

    assert main([str(tmp_path / "none.sp3")]) == 2
    assert "none.sp3" in capsys.readouterr().err
