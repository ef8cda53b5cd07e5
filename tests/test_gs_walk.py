"""The Gauss-Seidel walk's diagnostics (benchmarks/table4_gauss_seidel.py and
benchmarks/gs_walk_cause.py) on a 44-minute simulated LE observation: the objective they
report is the recipe's own, by two independent computations."""

from __future__ import annotations


import numpy as np
import pytest

from conftest import benchmark_module

ELEMENTS = dict(a_km=6922.8781, e=0.00181017, i_deg=42.9715, raan_deg=207.0229,
                argp_deg=116.9049, M_deg=22.5215)


GS = benchmark_module("table4_gauss_seidel")
WC = benchmark_module("gs_walk_cause")


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from xnav.cli.simulate import main

    out = tmp_path_factory.mktemp("sim")
    assert main(["-o", str(out), "--instrument", "LE", "--start", "2017-09-05T07:15:00",
                 "--end", "2017-09-05T07:59:00", "--no-progress", "-q"]) == 0
    return out


def _walk(out, statistic, **navigation):
    from xnav.orbit.elements import Elements
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare

    prior = dict(ELEMENTS, a_km=ELEMENTS["a_km"] + 0.05, M_deg=ELEMENTS["M_deg"] + 0.05)
    cfg = config_from_tables({
        "inputs": {"events": [str(out / "le_evt.fits")], "par": str(out / "pulsar.par")},
        "prior": {"epoch": "2017-09-05T07:59:00", **prior}, "statistic": statistic,
        "propagation": {"batch": "interpolated"},
        "navigation": {"bootstrap": 2, "max_iterations": 2, **navigation}}, "test")
    prep = prepare(cfg, log=None, streaming=True)
    res = prep.run()
    truth = Elements.from_km_deg(*(ELEMENTS[k] for k in ("a_km", "e", "i_deg", "raan_deg",
                                                          "argp_deg", "M_deg"))).as_array()
    return prep, res, truth


@pytest.fixture(scope="module")
def walked(simulated):
    """Two Gauss-Seidel passes of the recipe from a prior 50 m / 0.05 deg off."""
    return _walk(simulated, {"kind": "chi2", "n_bins": 50})


def test_statistic_option():
    assert GS.statistic_table("chi2") == {"kind": "chi2", "n_bins": 50}
    assert GS.statistic_table("z2:16") == {"kind": "z2", "n_harmonics": 16}
    for bad in ("z2", "z2:0", "chi2:50", "htest"):
        with pytest.raises(ValueError, match="expected chi2 or z2:N"):
            GS.statistic_table(bad)


def test_objective_at_the_centres_is_the_scans_own(walked):
    """objective_at (fresh engines, exact orbits) at each pass's centre = the value the
    pass's own scans met at their zero deviation (the run's engines)."""
    prep, res, truth = walked
    centres = {f"pass_{k + 1}": np.asarray(p.centre, float) for k, p in enumerate(res.passes)}
    obj = GS.objective_at(prep, {"truth": truth, **centres})
    for k, p in enumerate(res.passes):
        met = GS._scan_values(p.scans["combined"])["objective_at_scan_centre"]
        assert met[1] is None or p.scans["combined"][1].deviations.min() <= 0
        first = next(v for v in met if v is not None)  # the centre before the pass's first scan
        assert obj[f"pass_{k + 1}"] == pytest.approx(first, rel=2e-6)
        assert all(v is None or v <= top for v, top in
                   zip(met, GS._scan_values(p.scans["combined"])["objective_scan_max"]))


def test_photon_level_chi2_is_the_engine_objective(walked):
    """gs_walk_cause.measure phases every photon with each orbit and folds it: its
    chi-square is the engine's to the engine's 1e-6 tolerance, the truth's phase
    difference is zero, and the constant-shift curve passes through 0 at delta = 0."""
    prep, res, truth = walked
    pts = {"truth": truth, "estimate": np.asarray(res.estimate, float),
           "pass_1": np.asarray(res.passes[0].centre, float)}
    m = WC.measure(prep, pts)
    obj = GS.objective_at(prep, pts)
    for name in pts:
        assert m["orbits"][name]["chi2"] == pytest.approx(obj[name], rel=2e-6)
    assert m["orbits"]["truth"]["phase_mean_cycles"] == 0.0
    assert m["orbits"]["truth"]["phase_sd_cycles"] == 0.0
    cs = m["constant_shift"]
    i0 = cs["delta_bins"].index(0.0)
    assert cs["chi2_minus_truth"][i0] == pytest.approx(0.0, abs=1e-6 * m["chi2_truth"])
    assert cs["best_gain"] >= 0.0 and len(cs["delta_bins"]) == 2 * WC.FINE + 1
    # the prior's orbit (50 m in a, 0.05 deg in M: ~6 km along track, 20 us of light time,
    # 6e-4 of the Crab's cycle) moves the photons' phases by a measurable amount, and by
    # no more than its light time (a fractional-phase wrap would read ~0.03 cycle)
    o = m["orbits"]["pass_1"]
    assert 0.0 < o["phase_sd_cycles"] < 1e-3 and abs(o["phase_mean_cycles"]) < 1e-3, o
    # where two passes of the binned chi-square took it on 44 minutes: a nearly constant
    # phase shift (measured: mean -0.39 bin, sd 0.02 bin), a few tens of km of light time
    o = m["orbits"]["estimate"]
    assert o["phase_sd_cycles"] < 1e-3 and abs(o["phase_mean_cycles"]) < 0.02, o
    assert m["n_photons"] == sum(prep.n_events(k) for k in range(len(prep.names)))


def test_pattern_moves_scan_the_pass_line(simulated):
    """[navigation] pattern_moves: after each pass a scan along its move, with the pass's
    start (t = -1) and end (t = 0) on the line; the next pass starts where the line's
    optimum is, and the record reaches the JSON."""
    prep, res, _ = _walk(simulated, {"kind": "z2", "n_harmonics": 8}, pattern_moves=True)
    walking = [p for p in res.passes if p.pattern is not None]
    assert walking, "no pass made a pattern move"
    assert prep.batch_stats.not_a_line == 0  # the lines were interpolated, not propagated
    for k, p in enumerate(res.passes[:-1]):
        if p.pattern is None:
            continue
        d = p.pattern
        t = np.asarray(d["t"])
        start = GS._scan_values(p.scans["combined"])["objective_at_scan_centre"][0]
        assert d["values"][int(np.argmin(np.abs(t + 1.0)))] == pytest.approx(start, rel=2e-6)
        nxt = np.asarray(res.passes[k + 1].centre)
        end = np.asarray(p.centre) + np.asarray(d["direction"])  # the six scans' centre
        np.testing.assert_allclose(nxt, end + d["step"] * np.asarray(d["direction"]),
                                   rtol=1e-12, atol=1e-15)
        assert t[0] <= d["step"] <= t[-1]
        js = p.pattern_dict()
        assert js["fit"]["centre"] == d["fit"].centre and len(js["values"]) == t.size


def test_an_unconverged_run_says_what_to_try(walked, simulated):
    """Two passes on 44 minutes do not converge; the message then names the binned
    chi-square's shift preference (chi2) or the crawl (z2) and what to try, and only when
    the passes ran out (a failed fit says so without it)."""
    _, res, _ = walked
    assert not res.converged
    assert res.message.startswith("NOT converged") and "not shift-invariant" in res.message
    assert 'kind = "z2"' in res.message and "pattern_moves" in res.message
    _, z2, _ = _walk(simulated, {"kind": "z2", "n_harmonics": 8})
    assert not z2.converged and "shift-invariant" not in z2.message
    assert z2.message.startswith("NOT converged") == ("crawls" in z2.message), z2.message


def test_gauss_seidel_matrix_is_one_pass_of_line_maxima():
    """benchmarks/gs_quadratic_model.py's G: one pass of exact one-at-a-time maxima of a
    quadratic (each element in turn, the others held at their latest values) maps the
    offset d to G d; and the passes' moves obey m_{k+1} = G m_k."""
    qm = benchmark_module("gs_quadratic_model")
    rng = np.random.default_rng(4)
    B = rng.normal(size=(6, 6))
    H = B @ B.T + 0.1 * np.eye(6)
    d0 = rng.normal(size=6)
    d = d0.copy()
    for i in range(6):                  # maximise -d^T H d / 2 over d_i alone
        d[i] -= (H[i] @ d) / H[i, i]
    G = qm.gauss_seidel_matrix(H)
    np.testing.assert_allclose(G @ d0, d, rtol=0, atol=1e-12 * np.abs(d0).max())
    m1, m2 = G @ d0 - d0, G @ (G @ d0) - G @ d0
    np.testing.assert_allclose(G @ m1, m2, rtol=0, atol=1e-12 * np.abs(m1).max())
    assert np.max(np.abs(np.linalg.eigvals(G))) < 1.0      # converges on any SPD H
