"""The scan's Gaussian fit and error recipe on synthetic scans with a known answer, and
inject-and-recover on the toy scenario (two-body orbit, exact photons)."""

import math

import numpy as np
import pytest

from xnav.sepo.engine import SignificanceEngine
from xnav.sepo.naive import naive_phases
from xnav.sepo.scan import (
    ELEMENTS,
    FWHM_PER_SIGMA,
    Grid,
    InstrumentInput,
    candidates_for,
    errors_from_scan,
    fit_gaussian,
    navigate,
    snr_filtered,
)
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
    # the bootstrap pass is one fused pass per engine (evaluate_replicates); its
    # replicates are those of the per-replicate loop it replaces: for each replicate,
    # each instrument's Poisson(1) multiplicities from the next uniforms of the rng
    trajs = [sc.trajectories(candidates_for(prior, coarse, k)[1]) for k in range(6)]
    edges = [t for tt in trajs for t in (tt[0], tt[-1])]
    engines = [inst.build(edges) for inst in insts]
    rng = np.random.default_rng(3)
    for b in range(2):
        for inst, eng in zip(insts, engines):
            e_b = eng.resampled(rng)
            for k in range(6):
                np.testing.assert_array_equal(sc_[inst.name][k].boot_values[b],
                                              e_b.evaluate(trajs[k]))
    # engines beyond the memory budget are built for each use and freed: same answer
    lean = navigate(insts, sc.trajectories, prior, coarse, bootstrap=2, max_iterations=0,
                    seed=3, engine_memory=0)
    assert not any(d["resident"] for d in lean.engine_info.values())
    assert all(d["resident"] for d in out.engine_info.values())
    for name in ("LE", "ME", "combined"):
        for k in range(6):
            np.testing.assert_array_equal(lean.final.scans[name][k].values, sc_[name][k].values)
            np.testing.assert_array_equal(lean.final.scans[name][k].boot_values,
                                          sc_[name][k].boot_values)


# ---------------------------------------------------------------- the e grid and e = 0
TRUE_E = 0.00181017  # the paper's (and the toy's) eccentricity


def test_e_grid_contains_the_allowed_values_around_the_prior():
    """The paper's e range -0.0018..+0.0182 about its e = 0.0018 is the absolute 0..0.02.
    Shifted to a prior e = 0.0048 (the old behaviour) it starts at 0.003 and leaves the
    true 0.0018 outside; clipped (the default) it is 0..0.02 again; mirrored it is the
    prior +- 0.01, through e = 0 (the same orbits as |e|, argp + pi, M - pi)."""
    g = Grid.paper()
    assert g.e_mode == "clip"
    old = Grid(g.lo, g.hi, g.step, e_mode="shift").e_values(0.0048)
    assert old[0] == pytest.approx(0.003) and old[0] > TRUE_E
    clip = g.e_values(0.0048)
    np.testing.assert_allclose(clip[[0, -1]], [0.0, 0.02], atol=1e-15)
    assert clip.size == 21 and clip[0] <= TRUE_E <= clip[-1]
    # the paper's own prior: the clipped grid is the paper's absolute 0..0.02
    np.testing.assert_allclose(g.e_values(TRUE_E)[[0, -1]], [0.0, 0.02], atol=1e-15)
    # away from the boundary the window is centred on the prior
    np.testing.assert_allclose(g.e_values(0.05)[[0, -1]], [0.04, 0.06], atol=1e-15)
    mirror = Grid(g.lo, g.hi, g.step, e_mode="mirror").e_values(0.0048)
    np.testing.assert_allclose(mirror[[0, -1]], [-0.0052, 0.0148], atol=1e-15)
    with pytest.raises(Exception, match="e_mode"):
        Grid(g.lo, g.hi, g.step, e_mode="absolute")


def test_negative_e_is_the_same_orbit_mirrored():
    from xnav.orbit.elements import elements_to_state_many
    from xnav.sepo.scan import canonical

    el = np.array([6922.8781e3, -0.004, 0.75, 3.61, 2.04, 0.39])
    c = canonical(el)
    assert c[1] == pytest.approx(0.004)
    # the Keplerian formulas themselves, evaluated at e < 0, give the state of the
    # canonical orbit: (e, w, M) -> (-e, w + pi, M - pi) is exact (to rounding: 1e-8 m)
    a, e, i, O, w, M = el
    E = M
    for _ in range(50):
        E = M + e * np.sin(E)
    x, y = a * (np.cos(E) - e), a * np.sqrt(1 - e * e) * np.sin(E)
    P = np.array([np.cos(O) * np.cos(w) - np.sin(O) * np.sin(w) * np.cos(i),
                  np.sin(O) * np.cos(w) + np.cos(O) * np.sin(w) * np.cos(i), np.sin(w) * np.sin(i)])
    Q = np.array([-np.cos(O) * np.sin(w) - np.sin(O) * np.cos(w) * np.cos(i),
                  -np.sin(O) * np.sin(w) + np.cos(O) * np.cos(w) * np.cos(i), np.cos(w) * np.sin(i)])
    r, _ = elements_to_state_many(c[None, :])
    np.testing.assert_allclose(r[0], x * P + y * Q, atol=1e-6)


def test_boundary_fit_on_a_known_one_sided_curve():
    """A Gaussian peak 0.002 below e = 0, seen from e = 0 up: the present fit fails
    (optimum outside the range), the boundary fit puts the optimum on the bound and keeps
    the unconstrained centre and width."""
    x = np.linspace(0.0, 0.02, 21) - TRUE_E  # deviations from the prior, grid from e = 0
    mu, s = -TRUE_E - 0.002, 0.006
    y = 5e5 + 800.0 * np.exp(-0.5 * ((x - mu) / s) ** 2)
    assert not fit_gaussian(x, y).ok
    f = fit_gaussian(x, y, lower_bound=-TRUE_E)
    assert f.ok and f.at_boundary
    assert f.centre == -TRUE_E
    assert f.centre_unconstrained == pytest.approx(mu, abs=1e-6)
    assert f.sigma == pytest.approx(s, rel=1e-4)
    # an interior peak is not touched by the bound
    y2 = 5e5 + 800.0 * np.exp(-0.5 * ((x - 0.004) / s) ** 2)
    f2 = fit_gaussian(x, y2, lower_bound=-TRUE_E)
    assert f2.ok and not f2.at_boundary and f2.centre == pytest.approx(0.004, abs=1e-7)


@pytest.fixture(scope="module")
def toy_e():
    """A 2-hour toy on which the present Gaussian fit of e fails (seed 4, found by
    scanning seeds 1-6: the scan from e = 0 decreases, its peak is below e = 0)."""
    sc = make_scenario(seed=4, span_s=2 * 3600.0, rate_bkg=30.0, rate_pulsed=20.0)
    ref = sc.trajectory(sc.truth)
    phase = naive_phases(sc.t, ref, sc.correct, sc.phase_of)
    eng = SignificanceEngine.build(sc.t, phase, sc.geometry(), ref, Statistic("chi2", 32))
    return sc, eng


def _e_scan(sc, eng, prior, grid, n_boot=8, seed=5):
    from xnav.sepo.scan import _e_bound, candidates_for

    dev, els = candidates_for(prior, grid, 1)
    trajs = sc.trajectories(els)
    y = eng.evaluate(trajs)
    rng = np.random.default_rng(seed)
    boot = np.array([eng.with_weights(rng.poisson(1.0, sc.t.size).astype(np.uint8)).evaluate(trajs)
                     for _ in range(n_boot)])
    return dev, y, boot, _e_bound(grid, prior[1])


def test_e_at_the_lower_edge_where_the_present_fit_fails(toy_e):
    sc, eng = toy_e
    prior = sc.truth.copy()
    dev, y, boot, lb = _e_scan(sc, eng, prior, Grid.paper())
    assert lb == pytest.approx(-prior[1])
    assert not fit_gaussian(dev, y).ok  # the present fit: optimum outside the range
    r = errors_from_scan("e", prior[1], dev, y, boot, lb)
    assert r.fit.ok and r.fit.at_boundary and r.grid_edge == "e = 0"
    est = prior[1] + r.optimum
    assert est == 0.0
    # an honest error: the truth (0.0018 above the bound) within 3 sigma of the estimate
    assert np.isfinite(r.sigma) and 0 < r.sigma
    assert abs(est - TRUE_E) < 3 * max(r.sigma, r.bootstrap_sigma)
    assert r.as_dict()["grid_edge"] == "e = 0"
    # the reparametrised scan (through e = 0) fits both flanks: an interior optimum
    g = Grid.paper()
    g.e_mode = "mirror"
    dev_m, y_m, boot_m, lb_m = _e_scan(sc, eng, prior, g)
    assert lb_m is None and dev_m[0] < -prior[1]  # it reaches below e = 0
    rm = errors_from_scan("e", prior[1], dev_m, y_m, boot_m)
    assert rm.fit.ok and not rm.fit.at_boundary and rm.grid_edge is None
    assert abs(rm.optimum) < 3 * max(rm.sigma, rm.bootstrap_sigma)


def test_prior_e_0048_reaches_the_truth(toy_e):
    """A prior with e = 0.0048 (the truth 0.0018): the old shifted grid cannot reach the
    truth; the clipped grid (0..0.02) and the mirrored one (0.0048 +- 0.01) contain it,
    and their estimates cover it within 3 x the quoted error."""
    sc, eng = toy_e
    prior = sc.truth.copy()
    prior[1] = 0.0048
    g = Grid.paper()
    dev, _, _, lb = _e_scan(sc, eng, prior, Grid(g.lo, g.hi, g.step, e_mode="shift"), n_boot=0)
    assert lb is None and prior[1] + dev[0] > TRUE_E  # the truth is below the old grid
    for mode in ("clip", "mirror"):
        gm = Grid(g.lo, g.hi, g.step, e_mode=mode)
        dev, y, boot, lb = _e_scan(sc, eng, prior, gm)
        assert prior[1] + dev[0] <= TRUE_E <= prior[1] + dev[-1]
        r = errors_from_scan("e", prior[1], dev, y, boot, lb)
        assert r.fit.ok, mode
        est = abs(prior[1] + r.optimum)  # mirror: a negative e is the same orbit, |e|
        assert abs(est - TRUE_E) < 3 * max(r.sigma, r.bootstrap_sigma), mode


def test_optimum_on_a_grid_edge_is_reported():
    """A scan whose peak lies beyond the grid's lower end: the row says "lower", the
    outcome collects it (grid_edges) and its message (printed by xnav navigate) names it;
    interior optima are not flagged."""
    from xnav.sepo.scan import PassResult, _outcome

    x = np.linspace(-1.0, 1.0, 21)
    beyond = 1e4 + 50.0 * np.exp(-0.5 * ((x + 1.6) / 0.5) ** 2)
    inside = 1e4 + 50.0 * np.exp(-0.5 * ((x - 0.1) / 0.5) ** 2)
    on_last = 1e4 + 50.0 * np.exp(-0.5 * ((x - 0.97) / 0.5) ** 2)
    assert errors_from_scan("M", 0.0, x, beyond, None).grid_edge == "lower"
    assert errors_from_scan("M", 0.0, x, inside, None).grid_edge is None
    assert errors_from_scan("M", 0.0, x, on_last, None).grid_edge == "upper"
    prior = np.array([6922.8781e3, TRUE_E, 0.75, 3.61, 2.04, 0.39])
    rows = [errors_from_scan(n, prior[k], x, beyond if n == "raan" else inside, None)
            for k, n in enumerate(ELEMENTS)]
    out = _outcome(prior, prior, [], PassResult(prior, {"combined": rows}, np.zeros(6)),
                   False, "single pass at the prior", {})
    assert out.grid_edges == {"raan": "lower"}
    assert "grid edge" in out.message and "raan (lower)" in out.message
    from xnav.sepo.result import build_result

    res = build_result(out, settings={}, hashes={}, mjdref=58000, t0=0.0)
    assert res["grid_edges"] == {"raan": "lower"}
    assert res["passes"][0]["scans"]["combined"][3]["grid_edge"] == "lower"


def test_not_converged_answer_is_from_the_last_centre(toy):
    """When the Gauss-Seidel passes stop without converging, the estimate and its errors
    come from a bootstrap pass at the centre where the last pass ended, not from an earlier
    bootstrap pass the later passes have moved away from (which is what the recipe
    reported before: on a 5-day seed it put the answer 53 km off while the centre had
    walked on)."""
    sc, g = toy
    prior = sc.truth.copy()
    prior[5] += math.radians(0.4)
    prior[3] -= math.radians(0.3)
    prior[0] += 60.0
    out = _navigate(sc, g, prior, bootstrap=2, max_iterations=2, seed=5)
    walking = [p for p in out.passes if len(p.scans) == 1]
    assert len(walking) == 2
    last = walking[-1]
    end = last.centre.copy()
    for k, r in enumerate(last.scans["combined"]):  # the steps the last pass took, in turn
        assert r.fit.ok, r.element
        end[k] += r.optimum
        end[1] = max(end[1], 0.0)
    assert out.passes[-1] is out.final and len(out.final.scans) > 1  # a bootstrap pass
    np.testing.assert_allclose(out.final.centre, end, rtol=0, atol=1e-12)
    comb = out.final.scans["combined"]
    np.testing.assert_allclose(out.estimate, end + np.array([r.optimum for r in comb]),
                               rtol=0, atol=1e-12)
    assert not out.converged and "the bootstrap pass at the last centre" in out.message
