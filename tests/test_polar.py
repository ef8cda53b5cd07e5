"""POLAR: the preset, the incident-angle response, and one observation's compression
split over Dask workers (the same answer on 1 and 2 workers)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from xnav.errors import XnavError

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "benchmarks" / "polar_month.toml"

pytest.importorskip("xraydb", reason="the POLAR response takes its attenuation from xraydb")


def _tables(hours=1.0, start="2016-11-16T11:30:00"):
    from xnav.time import format_epoch, parse_epoch

    t = tomllib.loads(SCENARIO.read_text())
    mjd, sec = parse_epoch(start, "UTC")
    t["simulation"]["start"] = start
    t["simulation"]["end"] = format_epoch(mjd, sec + hours * 3600.0)
    t["orbit"]["epoch"] = format_epoch(mjd, sec + hours * 1800.0)
    return t


@pytest.fixture(scope="module")
def small_obs():
    """Three orbits of POLAR (several occultations to cut parts at), with the background
    at 200 counts/s instead of 4000 to keep the test fast (the same code path)."""
    import dataclasses

    from xnav.joint.distributed import build_observation

    obs = build_observation(_tables(3.2), "polar-test")
    obs.scenario.instruments = [dataclasses.replace(i, background_rate_cps=200.0)
                                for i in obs.scenario.instruments]
    return obs


# ------------------------------------------------------------------ preset
def test_polar_preset_and_hxmt_presets_unchanged():
    from xnav.simulate.instruments import get_instrument

    p = get_instrument("polar")
    assert p.band_kev == (50.0, 500.0) and p.background_rate_cps == 4000.0
    # 200 cm^2 x 0.15 x Kirsch's 9.7 E^-2.1 integrated over 50-500 keV, by quadrature
    # (independent of the closed form in the preset): 3.29 counts/s to the rounding
    from scipy.integrate import quad

    flux = 0.15 * quad(lambda e: 9.7 * e ** -2.1, 50.0, 500.0)[0]
    assert p.pulsed_rate_cps == pytest.approx(200.0 * flux, abs=0.006)
    assert p.elevation_min_deg == 0.0 and len(p.det_ids) == 1600
    le = get_instrument("LE")
    assert (le.pulsed_rate_cps, le.background_rate_cps, le.band_kev) == (130.0, 1200.0, (1.0, 10.0))


# ------------------------------------------------------------------ response
def test_projected_area_is_the_azimuth_average_of_the_box_faces():
    """The closed form against a direct average over azimuth of the faces' projections."""
    from xnav.simulate.response import AngleResponse

    r = AngleResponse()
    L, H = r.side_cm, r.height_cm
    phi = np.linspace(0.0, 2 * math.pi, 20001)[:-1]
    for deg in (0.0, 20.0, 45.0, 80.0, 95.0, 105.0):
        th = math.radians(deg)
        d = np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi),
                      np.full_like(phi, np.cos(th))], 1)
        top = L * L * np.maximum(d[:, 2], 0.0)     # the top face only (the bottom is blocked)
        sides = L * H * (np.abs(d[:, 0]) + np.abs(d[:, 1]))
        assert r.projected_area_cm2(th) == pytest.approx(np.mean(top + sides), rel=1e-6)
    assert r.projected_area_cm2(math.radians(111.0)) == 0.0


def test_attenuation_against_nist_xcom_and_spectral_hardening():
    from xnav.simulate.response import AngleResponse, _attenuation

    # NIST XCOM, aluminium at 100 keV: mu/rho = 0.1704 cm^2/g (total with coherent);
    # 1 % covers the tables' differences (Elam vs XCOM)
    _, mu_al = _attenuation("C9H10", 1.023, (100.0,))
    assert mu_al[0] / 2.699 == pytest.approx(0.1704, rel=0.01)
    r = AngleResponse()
    th = np.radians([0.0, 45.0, 90.0, 105.0])
    w = r.band_rates(th)
    share = w / w.sum(axis=1, keepdims=True)
    assert np.all(np.diff(share[:, 0]) < 0)      # fewer 50-85 keV photons at larger angles
    assert np.all(np.diff(share[:, -1]) > 0)     # more 250-500 keV ones
    assert r.mean_area_cm2([0.0])[0] == pytest.approx(200.0, rel=1e-9)
    # the mixed profile: P2/P1 rises with the angle (harder spectrum, stronger P2)
    x = (np.arange(r.profile(0.0).size) + 0.5) / r.profile(0.0).size

    def p2p1(p):
        return p[(x > 0.25) & (x < 0.55)].max() / p[np.minimum(x, 1 - x) < 0.1].max()

    ratios = [p2p1(r.profile(t)) for t in th]
    assert np.all(np.diff(ratios) > 0)
    with pytest.raises(XnavError, match="no effective area"):
        r.profile(math.radians(120.0))


def test_pulsed_counts_follow_the_angle_dependent_rate(small_obs):
    """Thinning: the pulsed photons of a stretch of good time number S0 int R(t) dt."""
    from xnav.joint.distributed import _ephemeris, _model
    from xnav.simulate import photons
    from xnav.simulate.response import simulate_pulsed

    obs = small_obs
    chain = photons.PhaseChain.from_orbit(obs.truth, _model(obs.par_text), _ephemeris(),
                                          obs.mjdref)
    ch = obs.chunks["POLAR"]
    rch, coef, _, f = chain.fit_refined(ch)
    s0 = 50.0   # a higher rate than POLAR's, for a tight count (same code path)
    rng = np.random.default_rng(5)
    n = 0
    expect = 0.0
    for k in range(len(rch)):
        a, b = rch[k]
        t = simulate_pulsed(rng, a, b, coef[k], float(f[k]), s0, obs.track,
                            obs.templates["POLAR"])
        assert np.all((t >= a) & (t < b)) and np.all(np.diff(t) >= 0)
        n += t.size
        tt = np.linspace(a, b, 201)
        expect += s0 * np.trapezoid(sum(obs.track.at(tt, j)
                                        for j in range(obs.track.rates.shape[1])), tt)
    assert abs(n - expect) < 5 * math.sqrt(expect)        # Poisson, 5 sigma


def test_good_time_honours_the_earth_and_the_field_of_view(small_obs):
    from xnav.simulate.response import zenith_angle

    obs = small_obs
    g = obs.gti["POLAR"]
    assert g.size
    t = np.concatenate([np.linspace(a, b, 50) for a, b in g])
    r = obs.truth.interpolate(t)[0]
    th = np.degrees(zenith_angle(r, obs.direction))
    # the Earth's limb (a sphere of the equatorial radius, as xnav.simulate.geometry) with
    # 100 km of atmosphere, from each position: ~107 deg from the zenith at 390 km;
    # 0.01 deg: the GTI edges' refinement (5 ms, 0.0003 deg at 0.065 deg/s)
    limb = 90.0 + np.degrees(np.arccos((6378.137e3 + 100e3) / np.linalg.norm(r, axis=1)))
    assert np.all(th <= limb + 0.01) and limb.max() < obs.response.theta_max_deg
    assert th.max() > limb.max() - 1.0      # the occultation, not the field, ends the GTIs


# ------------------------------------------------------------------ the Dask split
def _settings():
    from xnav.joint.campaign import default_settings

    s = default_settings()
    s["n_harmonics"] = 8
    return s


def test_reference_phase_series_equals_the_barycentric_chain(small_obs):
    """The per-chunk Chebyshev reference phase against spacecraft_to_tdb + the model."""
    from xnav.joint import distributed as D
    from xnav.joint.campaign import _reference_phase
    from xnav.simulate import photons

    obs = small_obs
    s = _settings()
    _, _, prior, _ = D.draw_prior(obs, 2, s)
    ref = D.reference_orbit(obs, prior, s)
    model = D._model(obs.par_text)
    ch = obs.chunks["POLAR"][:20]
    rch, rcoef, _, _ = photons.PhaseChain.from_orbit(ref, model, D._ephemeris(),
                                                     obs.mjdref).fit_refined(ch)
    t = np.sort(np.concatenate([np.random.default_rng(1).uniform(a, b, 200) for a, b in ch]))
    mine = D.ChunkPhase(rch, rcoef)(t)
    exact = _reference_phase(t, mjdref=obs.mjdref, traj=ref, model=model, eph=D._ephemeris())
    d = (mine - exact + 0.5) % 1.0 - 0.5
    # 1e-9 cycles = 34 ps at 29.6 Hz: the series' 10 ps check plus the grid
    # interpolation of spacecraft_to_tdb (measured: 1.2e-10 cycles, 4 ps, over 3.2 h)
    assert np.max(np.abs(d)) < 1e-9


def _worker_malloc_env():
    import os

    return {k: os.environ.get(k) for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")}


def test_split_compression_is_the_same_on_one_and_two_workers(small_obs, monkeypatch):
    from dask.distributed import Client

    from xnav.joint import distributed as D
    from xnav.joint import estimate as est
    from xnav.joint.campaign import WORKER_MALLOC_ENV, local_cluster

    obs = small_obs
    s = _settings()
    _, _, prior, c_prior = D.draw_prior(obs, 4, s)
    ref = D.reference_orbit(obs, prior, s)
    bounds = obs.part_bounds(3, s["chunk_s"])
    assert bounds.size == 4
    for b in bounds[1:-1]:       # each cut in a gap of the good time, no GTI cut
        assert not np.any((obs.gti["POLAR"][:, 0] < b) & (obs.gti["POLAR"][:, 1] > b))
    one = D.compress_observation(obs, 4, ref, s, n_parts=1)
    said = []
    # the workers' allocator: glibc's thresholds set (not Dask's 64 kB trim alone), and a
    # variable the user set in the environment kept
    for k in WORKER_MALLOC_ENV:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "262144")
    with local_cluster(2) as cluster, Client(cluster) as client:
        envs = client.run(_worker_malloc_env)
        two = D.compress_observation(obs, 4, ref, s, n_parts=3, client=client, log=said.append)
    assert len(envs) == 2
    for env in envs.values():
        assert env == {"MALLOC_MMAP_THRESHOLD_": WORKER_MALLOC_ENV["MALLOC_MMAP_THRESHOLD_"],
                       "MALLOC_TRIM_THRESHOLD_": "262144"}
    assert two["parts"] == 3 and one["n_events"] == two["n_events"]
    # progress: one line as each part finishes, the last one saying all three are done
    assert len(said) == 3 and all(m.startswith("seed 4: part ") for m in said)
    assert "3 of 3 done" in said[-1] and "to go" in said[0]
    # more parts than the good time has gaps to cut at: fewer parts, and it says so
    said = []
    many = D.compress_observation(obs, 4, ref, s, n_parts=500, log=said.append)
    assert many["parts"] < 500 and f"{many['parts']} part(s), not the 500 asked for" in said[0]
    assert many["n_events"] == one["n_events"]
    a, b = one["sets"][0], two["sets"][0]
    assert a.t_centre.size == b.t_centre.size > 100
    for k in ("t_centre", "h", "counts", "tau_ref", "fu"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    # the moments: the same photons in the same chunks, the same order: equal to rounding
    np.testing.assert_allclose(b.moments, a.moments, rtol=0, atol=1e-9 * np.abs(a.moments).max())
    stat = est.JointStatistic("z2", s["n_harmonics"], 50)
    prob = [est.JointProblem([x], stat, obs.mjdref, obs.te, prior=est.Prior(prior, c_prior))
            for x in (a, b)]
    from xnav.orbit.elements import state_to_elements

    el0 = state_to_elements(prior[:3], prior[3:]).as_array()
    v = [p.evaluate(p.internal(el0)).value for p in prob]
    assert v[0] == pytest.approx(v[1], rel=1e-12, abs=1e-9)


def test_merge_refuses_overlapping_parts(small_obs):
    from xnav.joint import distributed as D

    obs = small_obs
    s = _settings()
    _, _, prior, _ = D.draw_prior(obs, 4, s)
    ref = D.reference_orbit(obs, prior, s)
    lo, hi = obs.t0 - 1.0, obs.t1 + 1.0
    part = D.compress_part(obs, 4, lo, hi, ref, s)["sets"]["POLAR"]
    with pytest.raises(XnavError, match="overlap"):
        D.merge_sets([part, part])


def test_element_prior_and_bad_response_tables(tmp_path, capsys):
    from xnav.cli import main
    from xnav.joint.distributed import prior_element_covariance, response_from_table

    c = prior_element_covariance({"a_m": 50.0, "e": 5e-4, "i_deg": 0.1, "raan_deg": 0.1,
                                  "argp_deg": 10.0, "u_deg": 0.02})
    # argp + M (the argument of latitude) keeps its own 0.02 deg
    v = np.array([0, 0, 0, 0, 1.0, 1.0])
    assert math.degrees(math.sqrt(v @ c @ v)) == pytest.approx(0.02, rel=1e-9)
    with pytest.raises(XnavError, match="unknown key"):
        response_from_table({"model": "polar", "thetamax": 3}, "x.toml")
    with pytest.raises(XnavError, match="only \"polar\""):
        response_from_table({"model": "fermi"}, "x.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.read_text().replace('model = "polar"', 'model = "polar"\nfoo = 1'))
    assert main(["campaign", str(bad), "--seeds", "1", "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "foo" in err[0] and "[response]" in err[0]
    assert not (tmp_path / "o").exists()


def test_campaign_split_parts_runs_a_seed_and_reports_progress(tmp_path):
    """`xnav campaign SCENARIO --split-parts 2` (the streamed mode a month needs), on 3.2 h
    of POLAR at its full 4000 counts/s: the seed's result and summary are written, and
    stderr says as each part is compressed and when the fit starts."""
    import json
    import subprocess
    import sys

    text = SCENARIO.read_text()
    for key, value in (("start", "2016-11-16T10:24:00"), ("end", "2016-11-16T13:36:00"),
                       ("epoch", "2016-11-16T12:00:00")):
        text = "\n".join(f'{key} = "{value}"' if line.startswith(f"{key} = ") else line
                         for line in text.splitlines())
    text = text.replace("gravity_degree = 20", "gravity_degree = 8")
    scn = tmp_path / "polar_short.toml"
    scn.write_text(text + "\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "xnav", "campaign", str(scn), "--seeds", "1",
                           "--split-parts", "2", "--workers", "1", "-o", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    parts = [m for m in proc.stderr.splitlines() if m.startswith("seed 1: part ")]
    assert len(parts) == 2 and "2 of 2 done" in parts[-1], proc.stderr[-2000:]
    assert "photons compressed in" in proc.stderr and "the joint fit on all of them" in proc.stderr
    res = json.loads((out / "seed_00001.json").read_text())
    assert res["streamed"]["parts"] == 2
    assert sum(res["n_events"].values()) > 2.0e7  # 4000 counts/s over the good time of 3.2 h
    assert (out / "summary.json").exists()



def test_rate_track_at_equals_interpolation_on_the_whole_track():
    """RateTrack.at interpolates on the samples that bracket its points only (a month's
    track is 2.7e5 samples): the same values, bit for bit, as on the whole grid, inside,
    on samples, at and beyond both ends."""
    from xnav.simulate.response import RateTrack

    rng = np.random.default_rng(11)
    t = np.linspace(100.0, 10100.0, 1001)
    rates = rng.uniform(0.0, 5.0, (t.size, 3))
    track = RateTrack(t, np.zeros(t.size), rates)
    cases = [np.sort(rng.uniform(2000.0, 2100.0, 500)),        # a 100-s chunk
             np.sort(rng.uniform(2000.0, 2005.0, 7)),          # inside one interval
             t[10:20].copy(),                                  # on the samples
             np.array([t[0], t[-1]]), np.array([50.0, 60.0]), np.array([20000.0]),
             np.sort(rng.uniform(0.0, 11000.0, 300)), np.zeros(0)]
    for q in cases:
        for k in range(3):
            want = np.interp(q, t, rates[:, k])
            assert np.array_equal(track.at(q, k), want)
