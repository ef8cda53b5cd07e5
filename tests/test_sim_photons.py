"""Photon generation: inject and recover (template, rates, phases at the barycentre).

The spacecraft times the simulator produces are folded back with the timing chain
written by another module (``xnav.timing.barycentric.spacecraft_to_tdb`` and
``exact_tdb``): the round trip closes to < 1 ns, the profile is the template (chi-square
p-values over many seeds uniform), and the rates come back within Poisson errors.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from xnav.simulate.instruments import get_instrument
from xnav.simulate.photons import NoiseModel, PhaseChain, PhotonStream, RedNoise, recorded_gti
from xnav.simulate.scenario import PAPER_CRAB_PAR, format_par
from xnav.simulate.templates import get_template
from xnav.time import parse_epoch
from test_sim_geometry import two_body  # noqa: E402  (tests/ is on sys.path under pytest)

NS = 1e-9


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from xnav.io.par import read_par
    from xnav.solar_system import Ephemeris
    from xnav.timing.barycentric import exact_tdb

    mjdref, te = parse_epoch("2017-09-05T07:59:00")
    # a two-body orbit on the paper's elements (the photon mechanics need a Trajectory,
    # not a particular force model; the end-to-end test of the CLI uses the propagator)
    ts = np.arange(te - 4 * 3600.0, te, 10.0)
    traj = two_body(ts, te)
    traj.mjdref = mjdref
    par = tmp_path_factory.mktemp("par") / "crab.par"
    par.write_text(format_par(PAPER_CRAB_PAR))
    model = read_par(par)
    eph = Ephemeris()

    def to_tdb(t):
        return exact_tdb(t, mjdref, traj, model, eph)

    return {"mjdref": mjdref, "traj": traj, "model": model, "eph": eph, "to_tdb": to_tdb,
            "t_start": te - 4 * 3600.0 + 100.0}


def _stream(setup, gti, inst=None, template="crab", noise=NoiseModel(), red=None, chunk_s=100.0):
    chain = PhaseChain.from_orbit(setup["traj"], setup["model"], setup["eph"], setup["mjdref"],
                                  red=red)
    return PhotonStream(setup["mjdref"], np.asarray(gti, dtype=float),
                        inst or get_instrument("LE"), get_template(template), chain, noise,
                        chunk_s=chunk_s)


def _run(stream, seed, **kw):
    out = list(stream.generate(np.random.default_rng(seed), keep_phase=True, **kw))
    cat = {k: np.concatenate([o[k] for o in out]) for k in ("TIME", "PI", "DET_ID",
                                                            "pulsed_time", "pulsed_phase")}
    cat["n_pulsed"] = sum(o["n_pulsed"] for o in out)
    return cat


def _model_phase(setup, t, exact=False):
    from xnav.timing.barycentric import spacecraft_to_tdb

    if exact:
        tb = setup["to_tdb"](t)
    else:
        tb = spacecraft_to_tdb(t, setup["mjdref"], setup["traj"], setup["model"], setup["eph"])
    n, f = setup["model"].phase(setup["mjdref"], tb)
    return n, f, tb


def _wrap(x):
    return (x + 0.5) % 1.0 - 0.5


def test_round_trip_spacecraft_barycentre_closes_below_1ns(setup):
    a = setup["t_start"]
    res = _run(_stream(setup, [[a, a + 1500.0]]), 11)
    tp, ph = res["pulsed_time"], res["pulsed_phase"]
    assert tp.size > 150_000
    f0 = setup["model"].f0
    _, f, _ = _model_phase(setup, tp)  # the production (grid) path
    err = np.abs(_wrap(f - np.mod(ph, 1.0))) / f0
    # 1 ns is the requirement; the budget is float64 rounding of ~1e4 s times (2 ps) and
    # of TDB seconds (~30 ps), the Chebyshev fit (checked < 0.1 ns) and the grid bound
    assert err.max() < 1 * NS
    # and the timing chain's own inverse maps the barycentric times back to ours
    from xnav.timing.barycentric import spacecraft_to_tdb, tdb_to_spacecraft
    args = (setup["mjdref"], setup["traj"], setup["model"], setup["eph"])
    back = tdb_to_spacecraft(spacecraft_to_tdb(tp, *args), *args)
    assert np.abs(back - tp).max() < 1 * NS
    _, f, _ = _model_phase(setup, tp[:20_000], exact=True)  # the exact chain
    assert np.abs(_wrap(f - np.mod(ph[:20_000], 1.0))).max() / f0 < 0.2 * NS


def test_rates_are_recovered_within_poisson_errors(setup):
    a = setup["t_start"]
    gti = np.array([[a, a + 1200.0], [a + 2000.0, a + 2800.0]])
    inst = get_instrument("HE")
    res = _run(_stream(setup, gti, inst), 5)
    _, f, _ = _model_phase(setup, res["TIME"])
    nb = 50
    h, _ = np.histogram(f, nb, (0, 1))
    fr = get_template("crab").bin_fractions(nb)
    # Poisson maximum likelihood for h_i ~ S T f_i + B T / nb (linear in S, B)
    X = np.column_stack([fr, np.full(nb, 1.0 / nb)])
    coef = np.linalg.lstsq(X / np.sqrt(h)[:, None], h / np.sqrt(h), rcond=None)[0]
    cov = np.linalg.inv((X / h[:, None]).T @ X)
    T = np.sum(gti[:, 1] - gti[:, 0])
    s_hat, b_hat = coef / T
    s_err, b_err = np.sqrt(np.diag(cov)) / T
    # 3.5 sigma: a two-sided 5e-4 chance per rate for a correct simulator; the Doppler
    # modulation of the pulsed rate (1e-4) is far below s_err / S ~ 0.3 %
    assert abs(s_hat - inst.pulsed_rate_cps) < 3.5 * s_err
    assert abs(b_hat - inst.background_rate_cps) < 3.5 * b_err
    assert res["TIME"].size == pytest.approx((inst.pulsed_rate_cps + inst.background_rate_cps) * T,
                                             abs=4 * np.sqrt(1153.2 * T))


def test_folded_profiles_match_the_template_over_many_seeds(setup):
    """Chi-square goodness of fit of the folded profile against the truth, 40 seeds: the
    p-values must be uniform (KS). A phase shift of 0.01 cycles or a 5 % wrong rate
    gives p ~ 0 at these counts (2e4 pulsed photons per seed, 8e5 in all)."""
    a = setup["t_start"]
    gti = np.array([[a, a + 80.0], [a + 3000.0, a + 3080.0]])
    T = 160.0
    inst = get_instrument("LE")
    tpl = get_template("b1821-24")
    nb = 32
    fr = tpl.bin_fractions(nb)
    expect = T * (inst.pulsed_rate_cps * fr + inst.background_rate_cps / nb)
    stream = _stream(setup, gti, inst, "b1821-24")
    pvals = []
    for seed in range(40):
        out = list(stream.generate(np.random.default_rng(1000 + seed)))
        t = np.concatenate([o["TIME"] for o in out])
        _, f, _ = _model_phase(setup, t)
        h, _ = np.histogram(f, nb, (0, 1))
        pvals.append(stats.chi2.sf(np.sum((h - expect) ** 2 / expect), nb))
    # threshold 1e-3: a correct simulator fails this one time in a thousand
    assert stats.kstest(pvals, "uniform").pvalue > 1e-3


def test_reproducible_from_the_seed_whatever_the_threads(setup):
    a = setup["t_start"]
    s = _stream(setup, [[a, a + 700.0]])
    one = _run(s, 3, threads=1, batch=2)
    two = _run(s, 3, threads=2, batch=64)
    np.testing.assert_array_equal(one["TIME"], two["TIME"])
    np.testing.assert_array_equal(one["PI"], two["PI"])
    other = _run(s, 4)
    assert other["TIME"].size != one["TIME"].size or np.any(other["TIME"] != one["TIME"])
    assert np.all(np.diff(one["TIME"]) >= 0)
    assert one["TIME"].min() >= a and one["TIME"].max() < a + 700.0


def test_background_is_uniform_in_spacecraft_time(setup):
    a = setup["t_start"]
    inst = replace(get_instrument("LE"), pulsed_rate_cps=0.0)
    res = _run(_stream(setup, [[a, a + 500.0]], inst), 8)
    assert res["n_pulsed"] == 0
    assert stats.kstest((res["TIME"] - a) / 500.0, "uniform").pvalue > 1e-3


def test_white_noise_jitters_the_pulsed_photons(setup):
    a = setup["t_start"]
    res = _run(_stream(setup, [[a, a + 600.0]], noise=NoiseModel(white_rms_s=20e-6)), 9)
    _, f, _ = _model_phase(setup, res["pulsed_time"])
    resid = _wrap(f - np.mod(res["pulsed_phase"], 1.0)) / setup["model"].f0
    # the sample std of 7.8e4 Gaussian draws is within 1 % of sigma at 3.5 sigma
    assert np.std(resid) == pytest.approx(20e-6, rel=0.015)


def test_red_noise_delays_the_pulse_by_the_drawn_delay(setup):
    a = setup["t_start"]
    red = RedNoise(np.random.default_rng(2), a, a + 3000.0, 1e-4, -4.0, 300.0)
    res = _run(_stream(setup, [[a, a + 3000.0]], red=red), 10)
    _, f, tb = _model_phase(setup, res["pulsed_time"])
    f0 = setup["model"].f0
    # the model phase runs ahead of the photons' phase by F0 * delay(t_TDB)
    resid = _wrap(f - np.mod(res["pulsed_phase"], 1.0)) / f0
    assert np.abs(resid - red(tb)).max() < 1 * NS
    assert np.std(red(tb)) > 5e-5  # the check is not vacuous


def test_clock_offset_and_drift_map_events_and_gtis(setup):
    a = setup["t_start"]
    noise = NoiseModel(clock_offset_s=1e-3, clock_drift=1e-8, clock_epoch_tt_s=a)
    base = _run(_stream(setup, [[a, a + 400.0]]), 12)
    shifted = _run(_stream(setup, [[a, a + 400.0]], noise=noise), 12)
    t = base["TIME"]
    np.testing.assert_allclose(shifted["TIME"] - t, 1e-3 + 1e-8 * (t - a), atol=1e-12)
    g = recorded_gti(np.array([[a, a + 400.0]]), noise)
    assert g[0, 0] == a + 1e-3 and np.all(shifted["TIME"] <= g[0, 1])
