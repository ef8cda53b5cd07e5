"""Folding and periodicity statistics: analytic cases, null distributions, PINT."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from scipy.special import log_ndtr

from xnav import profile as pr


def pulsed(rng, n_bkg=4000, n_src=600, width=0.04):
    ph = np.concatenate([rng.uniform(size=n_bkg), (0.3 + width * rng.standard_normal(n_src)) % 1.0])
    return ph


def test_fold_counts_and_bin_edges():
    ph = np.array([0.0, 0.0999, 0.1, 0.55, 0.999999999, np.nextafter(1.0, 0)])
    c = pr.fold(ph, 10)
    np.testing.assert_array_equal(c, [2, 1, 0, 0, 0, 1, 0, 0, 0, 2])
    w = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(pr.fold(ph, 10, w), [3, 3, 0, 0, 0, 4, 0, 0, 0, 11])


def test_fold_wraps_phases_outside_unit_interval():
    # -0.25 -> 0.75, 1.25 -> 0.25, 2.0 -> 0, -1e-17 -> 1 - 1e-17 rounds to 1.0 -> 0
    np.testing.assert_array_equal(pr.fold([-0.25, 1.25, 2.0, -1e-17], 4), [2, 1, 0, 1])


def test_chi2_equation_1_by_hand_and_vectorised():
    p = np.array([10.0, 20.0, 30.0, 40.0])
    assert pr.chi2_profile(p) == pytest.approx((225 + 25 + 25 + 225) / 25.0)
    many = np.random.default_rng(0).poisson(50, size=(7, 3, 16)).astype(float)
    loop = np.array([[pr.chi2_profile(many[i, j]) for j in range(3)] for i in range(7)])
    np.testing.assert_allclose(pr.chi2_profile(many), loop, rtol=1e-14)
    assert pr.chi2_profile(np.zeros(8)) == 0.0


def test_weighted_chi2_reduces_to_eq_1_for_unit_weights():
    rng = np.random.default_rng(1)
    ph = pulsed(rng)
    a = pr.chi2_fold(ph, 20)
    b = pr.chi2_fold(ph, 20, np.ones_like(ph))
    assert a == pytest.approx(b, rel=1e-13)


def test_delta_profile_gives_z2_of_2nN():
    ph = np.full(1000, 0.123)
    z = pr.z2n(ph, 20)
    np.testing.assert_allclose(z, 2 * np.arange(1, 21) * 1000, rtol=1e-12)
    h, m = pr.htest(ph)
    assert m == 20 and h == pytest.approx(2 * 20 * 1000 - 4 * 20 + 4, rel=1e-12)


def test_z2_against_direct_sums_across_block_boundaries():
    rng = np.random.default_rng(3)
    ph = pulsed(rng, n_bkg=100_003)  # not a multiple of the block size
    w = rng.uniform(size=ph.size)
    k = np.arange(1, 21)[:, None]
    c = (w * np.cos(2 * np.pi * k * ph)).sum(axis=1)
    s = (w * np.sin(2 * np.pi * k * ph)).sum(axis=1)
    np.testing.assert_allclose(pr.z2n(ph, 20, w), 2 / (w @ w) * np.cumsum(c**2 + s**2), rtol=1e-10)
    cc, ss = pr.trig_moments(ph, 20, w)
    np.testing.assert_allclose(cc, c, rtol=0, atol=1e-8 * np.abs(w).sum())


def test_against_pint_eventstats():
    es = pytest.importorskip("pint.eventstats")

    rng = np.random.default_rng(7)
    ph = pulsed(rng)
    w = rng.uniform(size=ph.size)
    np.testing.assert_allclose(pr.z2n(ph, 20), es.z2m(ph, 20), rtol=1e-11)
    np.testing.assert_allclose(pr.z2n(ph, 20, w), es.z2mw(ph, w, 20), rtol=1e-11)
    assert pr.htest(ph)[0] == pytest.approx(es.hm(ph), rel=1e-11)
    assert pr.htest(ph, w)[0] == pytest.approx(es.hmw(ph, w), rel=1e-11)
    assert pr.htest(ph)[1] == es.best_m(ph, m=20)
    # de Jager & Busching 2010 tail, and PINT's sigma of it
    h = pr.htest(ph)[0]
    assert pr.log_fap_htest(h) == pytest.approx(math.log(es.sf_h20_dj2010(h)), rel=1e-12)
    assert pr.sigma_from_log_p(pr.log_fap_htest(h)) == pytest.approx(
        es.sig2sigma(pr.log_fap_htest(h), logprob=True), rel=1e-9)


def test_uniform_phases_follow_the_null_distributions():
    # 400 independent uniform data sets: Z^2_2 ~ chi2(4), eq. 1 with 16 bins ~ chi2(15).
    # A KS test at p > 1e-4 is loose (it does not flake) but real: a factor-2
    # normalisation error, or the weighted variance wrong, gives p < 1e-30.
    rng = np.random.default_rng(2024)
    z = []
    c = []
    cw = []
    h = []
    for _ in range(400):
        ph = rng.uniform(size=2000)
        w = rng.uniform(0.2, 1.0, size=2000)
        z20 = pr.z2n(ph, 20)
        z.append(z20[1])
        h.append(pr.htest_from_z2(z20)[0])
        c.append(pr.chi2_fold(ph, 16))
        cw.append(pr.chi2_fold(ph, 16, w))
    # H-test tail, de Jager & Busching 2010: P(H > 4) = exp(-1.6) = 0.20; binomial sd
    # over 400 sets is 0.02: 0.06 allows 3 sd (the calibration itself is ~5 % here)
    assert abs(np.mean(np.array(h) > 4.0) - math.exp(pr.log_fap_htest(4.0))) < 0.06
    assert stats.kstest(z, stats.chi2(4).cdf).pvalue > 1e-4
    assert stats.kstest(c, stats.chi2(15).cdf).pvalue > 1e-4
    assert stats.kstest(cw, stats.chi2(15).cdf).pvalue > 1e-4
    # and the same check does reject a mis-normalised statistic
    assert stats.kstest(np.array(z) * 2, stats.chi2(4).cdf).pvalue < 1e-10


def test_log_fap_chi2_far_below_double_underflow():
    mpmath = pytest.importorskip("mpmath")  # arbitrary precision: the reference
    for x, k in [(10.0, 99), (1000.0, 99), (1e4, 99), (1e6, 40), (3e3, 2000)]:
        want = float(mpmath.log(mpmath.gammainc(k / 2, x / 2, regularized=True)))
        assert pr.log_fap_chi2(x, k) == pytest.approx(want, rel=1e-10, abs=1e-12)
    out = pr.log_fap_chi2(np.array([1e2, 1e7]), np.array([19, 19]))
    assert out.shape == (2,) and np.all(np.isfinite(out))
    assert pr.log_fap_z2(20.0, 2) == pytest.approx(stats.chi2.logsf(20.0, 4), rel=1e-12)


def test_sigma_from_log_p():
    assert pr.sigma_from_log_p(math.log(0.31731050786291415)) == pytest.approx(1.0, rel=1e-10)
    assert pr.sigma_from_log_p(math.log(0.15865525393145707), two_sided=False) == pytest.approx(1.0, rel=1e-10)
    assert pr.sigma_from_log_p(math.log(1e-300)) == pytest.approx(stats.norm.isf(0.5e-300), rel=1e-10)
    for lp in (-1e4, -1e6, -1e300):  # p = e^-1e300: no float holds it
        s = pr.sigma_from_log_p(lp, two_sided=False)
        assert log_ndtr(-s) == pytest.approx(lp, rel=1e-10)
    assert pr.sigma_from_log_p(0.0) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        pr.sigma_from_log_p(0.1)


def test_non_finite_phases_are_refused():
    with pytest.raises(ValueError, match="finite"):
        pr.fold([0.1, np.nan], 10)
    with pytest.raises(ValueError, match="finite"):
        pr.z2n([0.1, np.inf], 2)
