"""The fast engine against the photon-level (naive) path on a small toy scenario.

Tolerance: 1e-6 relative, the contract of xnav.sepo.engine (its analytic chunking
bound is chosen for it). The candidates are the grid's extreme orbits (the largest
delay differences), evaluated around a reference offset from them.
"""


import numpy as np
import pytest

from xnav.sepo.engine import (SignificanceEngine, choose_half_length, relative_error_bound)
from xnav.sepo.naive import naive_phases, naive_statistics
from xnav.sepo.scan import Grid, candidates_for
from xnav.sepo.statistics import Statistic, from_phases
from xnav.sepo.synthetic import make_scenario


@pytest.fixture(scope="module")
def toy():
    sc = make_scenario(seed=5, span_s=3 * 3600.0, rate_bkg=20.0, rate_pulsed=5.0)
    ref_el = sc.truth.copy()
    ref_el[0] += 30.0
    ref = sc.trajectory(ref_el)
    grid = Grid.paper()
    cands = []
    for k in (0, 2, 5):  # a, i, M: the largest delay drifts of the grid
        _, els = candidates_for(ref_el, grid, k)
        cands += [els[0], els[len(els) // 2 + 1], els[-1]]
    trajs = sc.trajectories(cands) + [ref]
    phase = naive_phases(sc.t, ref, sc.correct, sc.phase_of)
    return sc, ref, trajs, phase


@pytest.mark.parametrize("stat", [Statistic("chi2", 50), Statistic("z2", n_harmonics=2),
                                  Statistic("htest")], ids=["chi2", "z2", "htest"])
def test_engine_matches_naive(toy, stat):
    sc, ref, trajs, phase = toy
    assert sc.t.size > 100_000
    eng = SignificanceEngine.build(sc.t, phase, sc.geometry(), ref, stat, edge_candidates=trajs)
    assert eng.info.bound <= 1e-6
    fast = eng.evaluate(trajs)
    slow = naive_statistics(sc.t, trajs, sc.correct, sc.phase_of, stat)
    np.testing.assert_allclose(fast, slow, rtol=1e-6, atol=0)
    # the candidates differ: the agreement is not that of a constant
    assert np.ptp(slow) > 1e-3 * np.max(slow)


def test_engine_bootstrap_weights_match_naive(toy):
    sc, ref, trajs, phase = toy
    stat = Statistic("chi2", 32)
    eng = SignificanceEngine.build(sc.t, phase, sc.geometry(), ref, stat, edge_candidates=trajs)
    w = np.random.default_rng(3).poisson(1.0, sc.t.size).astype(np.uint8)
    fast = eng.with_weights(w).evaluate(trajs[:6])
    slow = naive_statistics(sc.t, trajs[:6], sc.correct, sc.phase_of, stat, weights=w.astype(float))
    np.testing.assert_allclose(fast, slow, rtol=1e-6, atol=0)
    assert not np.allclose(fast, eng.evaluate(trajs[:6]), rtol=1e-4)


@pytest.mark.parametrize("stat", [Statistic("chi2", 50), Statistic("z2", n_harmonics=2)],
                         ids=["chi2", "z2"])
def test_candidates_models_made_in_blocks_of_chunks(toy, stat, monkeypatch):
    """The candidates' per-chunk models are made a block of chunks at a time (so that a
    month's millions of chunks times 126 candidates are never held at once): with blocks
    of 7 chunks (the block edges falling inside the bootstrap pass's photon blocks too)
    the same histograms to the count, the same bootstrap replicates, and the Fourier
    statistic to rounding, as with all chunks in one block."""
    import xnav.sepo.engine as E
    sc, ref, trajs, phase = toy
    eng = SignificanceEngine.build(sc.t, phase, sc.geometry(), ref, stat, edge_candidates=trajs)
    assert eng.t_centre.size > 50
    one = eng.evaluate(trajs)
    rep_one = eng.evaluate_replicates(trajs, [np.random.default_rng(s) for s in (1, 2)],
                                      block=5000)
    hist_one = eng.histograms(trajs) if stat.kind == "chi2" else eng.harmonic_sums(trajs)
    monkeypatch.setattr(E, "COEFFICIENT_BLOCK_BYTES", 24 * len(trajs) * 7)
    blocks = list(E._CoefficientBlocks(eng, trajs).blocks())
    assert len(blocks) == -(-eng.t_centre.size // 7)
    rep = eng.evaluate_replicates(trajs, [np.random.default_rng(s) for s in (1, 2)],
                                  block=5000)
    if stat.kind == "chi2":
        np.testing.assert_array_equal(eng.histograms(trajs), hist_one)
        np.testing.assert_array_equal(eng.evaluate(trajs), one)
        np.testing.assert_array_equal(rep[0], rep_one[0])
        np.testing.assert_array_equal(rep[1], rep_one[1])
    else:
        np.testing.assert_allclose(eng.harmonic_sums(trajs), hist_one, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(eng.evaluate(trajs), one, rtol=1e-12)
        np.testing.assert_allclose(rep[1], rep_one[1], rtol=1e-12)


def test_statistics_agree_with_profile_module():
    """The navigator's own statistics are those of xnav.profile (same definitions)."""
    profile = pytest.importorskip("xnav.profile")
    rng = np.random.default_rng(2)
    ph = np.concatenate([rng.uniform(size=5000), rng.normal(0.3, 0.03, 2000) % 1.0])
    assert from_phases(Statistic("z2", n_harmonics=3), ph) == pytest.approx(
        float(profile.z2n(ph, 3)[-1]), rel=1e-10)
    assert from_phases(Statistic("chi2", 40), ph) == pytest.approx(profile.chi2_fold(ph, 40), rel=1e-12)


def test_chunk_length_follows_bound():
    stat = Statistic("z2", n_harmonics=2)
    sums = np.array([1e4, 5e3])
    args = dict(total=1e6, value=2e2, sums=sums)
    d = (1e-5, 2e-8, 4e-11)
    h, b = choose_half_length(stat, *d, **args)
    assert b <= 1e-6
    # the next rung up violates it: the length is chosen by the bound, not by hand
    assert relative_error_bound(stat, h * 1.25, *d, **args) > 1e-6
    # larger orbit deviations (faster delay drift) force shorter chunks
    h2, _ = choose_half_length(stat, *(10 * x for x in d), **args)
    assert h2 < h
