"""The scan's Gaussian fit and error recipe on synthetic scans with a known answer, and
inject-and-recover on the toy scenario (two-body orbit, exact photons)."""

import math

import numpy as np
import pytest

from xnav.sepo.engine import SignificanceEngine
from xnav.sepo.naive import naive_phases
from xnav.sepo.scan import (ELEMENTS, FWHM_PER_SIGMA, Grid, InstrumentInput, errors_from_scan,
                            fit_gaussian, navigate, snr_filtered)
from xnav.sepo.statistics import Statistic
from xnav.sepo.synthetic import make_scenario


def test_gaussian_fit_known_curve():
    x = np.linspace(-200, 200, 21)
    y = 4.2e5 + 300.0 * np.exp(-0.5 * ((x - 37.0) / 80.0) ** 2)
    f = fit_gaussian(x, y)
    assert f.ok
    # noise-free: the fit reproduces the parameters to the solver's precision
    assert f.centre == pytest.approx(37.0, abs=1e-3)
    assert f.sigma == pytest.approx(80.0, rel=1e-5)
    assert f.amplitude == pytest.approx(300.0, rel=1e-5)
    assert f.fwhm == pytest.approx(FWHM_PER_SIGMA * 80.0, rel=1e-5)


def test_gaussian_fit_flags_optimum_outside_range():
    x = np.linspace(-200, 200, 21)
    y = 1.0 + np.exp(-0.5 * ((x - 500.0) / 150.0) ** 2)
    assert not fit_gaussian(x, y).ok


def test_error_recipe_on_synthetic_bootstrap():
    rng = np.random.default_rng(4)
    x = np.linspace(-1.0, 1.0, 21)
    amp, width, noise = 500.0, 0.4, 20.0
    y = 1e6 + amp * np.exp(-0.5 * ((x - 0.1) / width) ** 2)
    B = 200
    common = rng.normal(0, 5000.0, (B, 1))  # a common level per replicate: must not count
    boot = y[None, :] + common + rng.normal(0, noise, (B, x.size))
    r = errors_from_scan("M", 0.0, x, y, boot)
    # the recipe's scan noise is the per-point scatter with each replicate's mean removed:
    # expectation noise * sqrt(1 - 1/K); 200 x 21 draws give ~1.1 % precision -> 5 %
    assert r.noise == pytest.approx(noise * math.sqrt(1 - 1 / x.size), rel=0.05)
    assert r.snr == pytest.approx(amp / r.noise, rel=1e-9)
    assert r.snr_filtered == pytest.approx(1000 * r.snr / (1000 + r.snr), rel=1e-12)
    assert r.sigma == pytest.approx(0.5 * FWHM_PER_SIGMA * width / r.snr_filtered, rel=1e-3)
    assert snr_filtered(1e9) < 1000.0 and snr_filtered(10.0) == pytest.approx(9.90099, rel=1e-5)
    # the replicates' own optima scatter: the direct bootstrap error is finite and positive
    assert 0 < r.bootstrap_sigma < 0.5


def test_grid_refuses_prior_outside():
    g = Grid.paper()
    g.lo[0] = 20.0  # [20, 200] m does not contain deviation 0
    with pytest.raises(Exception, match="does not contain the prior"):
        g.validate(np.array([6.9e6, 0.0018, 0.7, 3.6, 2.0, 0.4]))


@pytest.fixture(scope="module")
def toy():
    sc = make_scenario(seed=11, span_s=8 * 3600.0, rate_bkg=30.0, rate_pulsed=20.0)
    g = Grid.paper()
    g.step *= 2.0  # 11 points per element: enough for a Gaussian fit, half the cost
    return sc, g


def _navigate(sc, g, prior, **kw):
    ref = sc.trajectory(prior)
    phase = naive_phases(sc.t, ref, sc.correct, sc.phase_of)
    stat = Statistic("chi2", 32)
    inst = InstrumentInput("toy", lambda edges: SignificanceEngine.build(
        sc.t, phase, sc.geometry(), ref, stat, edge_candidates=edges), sc.t.size)
    return navigate([inst], sc.trajectories, prior, g, **kw)


@pytest.mark.parametrize("k, offset", [(5, math.radians(0.3)), (3, math.radians(-0.2))],
                         ids=["M+0.3deg", "raan-0.2deg"])
def test_inject_and_recover(toy, k, offset):
    """The paper's experiment: the prior is off in one element, the scan of that element
    (the other five fixed) recovers the truth within the quoted error. "Quoted": 3 x the
    larger of the paper's recipe sigma and the bootstrap spread of the fitted optima
    (the recipe alone is often too small, see docs); an honest 3-sigma test fails by
    chance ~0.3 % of the time."""
    sc, g = toy
    prior = sc.truth.copy()
    prior[k] += offset
    out = _navigate(sc, g, prior, bootstrap=6, max_iterations=0, seed=2)
    row = out.final.scans["combined"][k]
    assert row.fit.ok
    err = out.estimate[k] - sc.truth[k]
    quoted = max(out.sigma[k], row.bootstrap_sigma)
    assert np.isfinite(quoted) and quoted > 0
    assert abs(err) < 3 * quoted, (ELEMENTS[k], err, out.sigma[k], row.bootstrap_sigma)
    # the offset was many sigma: the recovery is not that of a flat scan
    assert abs(offset) > 5 * quoted


def test_instruments_combine_by_summing(toy):
    """Two instruments (the toy photons split in two): the combined scan is the sum of
    theirs (the paper's "all detectors"), each gets its own estimate and errors."""
    sc, g = toy
    prior = sc.truth.copy()
    ref = sc.trajectory(prior)
    phase = naive_phases(sc.t, ref, sc.correct, sc.phase_of)
    stat = Statistic("chi2", 32)
    halves = [slice(0, None, 2), slice(1, None, 2)]
    insts = [InstrumentInput(name, lambda edges, s=s: SignificanceEngine.build(
        sc.t[s], phase[s], sc.geometry(), ref, stat, edge_candidates=edges), sc.t[s].size)
        for name, s in zip(("LE", "ME"), halves)]
    coarse = Grid(g.lo, g.hi, 2.0 * g.step)  # 6 points per element: the sum is what is tested
    out = navigate(insts, sc.trajectories, prior, coarse, bootstrap=2, max_iterations=0, seed=3)
    sc_ = out.final.scans
    assert set(out.per_instrument) == {"LE", "ME"}
    for k in range(6):
        np.testing.assert_allclose(sc_["combined"][k].values,
                                   sc_["LE"][k].values + sc_["ME"][k].values, rtol=1e-12)
        np.testing.assert_allclose(sc_["combined"][k].boot_values,
                                   sc_["LE"][k].boot_values + sc_["ME"][k].boot_values, rtol=1e-12)
    assert not np.allclose(sc_["LE"][5].values, sc_["ME"][5].values)
