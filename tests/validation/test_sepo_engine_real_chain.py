"""The fast engine against the naive photon-level path on the real chain: events from
xnav.simulate (Insight-HXMT LE, the paper's orbit), candidates propagated by
xnav.orbit.propagator (70x70 gravity, Sun, Moon), photons corrected by
xnav.timing.barycentric (DE421) and phased by the par file's TimingModel.

Tolerance 1e-6 relative: the engine's contract (analytic chunk bound). The naive path
recomputes the whole barycentric correction per candidate, so it also checks that the
orbit-dependent part the engine uses, r . (n/c + v_E/c^2), is the whole orbit
dependence of the correction to that level (Shapiro's is ~1e-11 s).
"""

import pytest

pytestmark = pytest.mark.validation


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    from xnav.cli.simulate import main
    from xnav.sepo.config import config_from_tables
    from xnav.sepo.pipeline import prepare

    out = tmp_path_factory.mktemp("simreal")
    assert main(["-o", str(out), "--instrument", "LE", "--start", "2017-09-05T06:20:00",
                 "--end", "2017-09-05T07:59:00", "--no-progress", "-q"]) == 0
    cfg = config_from_tables({
        "inputs": {"events": [str(out / "le_evt.fits")], "par": str(out / "pulsar.par")},
        "prior": {"a_km": 6922.9181, "e": 0.00181017, "i_deg": 42.9715, "raan_deg": 207.0229,
                  "argp_deg": 116.9049, "M_deg": 22.5215}}, "test")
    prep = prepare(cfg)
    prep.reference = prep.family(prep.prior[None, :])[0]
    return prep


@pytest.mark.parametrize("kind", ["chi2", "htest"])
def test_engine_matches_naive_on_real_chain(prepared, kind):
    import numpy as np

    from xnav.sepo.engine import SignificanceEngine
    from xnav.sepo.naive import naive_statistics
    from xnav.sepo.scan import Grid, candidates_for
    from xnav.sepo.statistics import Statistic

    prep = prepared
    stat = Statistic(kind, 50)
    grid = Grid.paper()
    els = np.concatenate([candidates_for(prep.prior, grid, k)[1][[0, -1]] for k in (0, 3, 5)])
    trajs = prep.family(els)
    t = prep.times[0]
    assert t.size > 100_000
    phase = prep.reference_phases(t)
    eng = SignificanceEngine.build(t, phase, prep.geometry(), prep.reference, stat,
                                   edge_candidates=trajs)
    fast = eng.evaluate(trajs + [prep.reference])
    slow = naive_statistics(t, trajs + [prep.reference], prep.correct, prep.phase_of, stat)
    np.testing.assert_allclose(fast, slow, rtol=1e-6, atol=0)
    assert np.ptp(slow) > 1e-4 * slow.max()  # the candidates do differ
