"""``xnav navigate --joint``: the joint estimate on event files, end to end, with a prior
given or taken from ``xnav fit-orbit`` output; bad options refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

ELEMENTS = dict(a_km=6922.8781, e=0.00181017, i_deg=42.9715, raan_deg=207.0229,
                argp_deg=116.9049, M_deg=22.5215)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A 44-minute simulated LE observation (events, orbit, par, truth) by xnav simulate."""
    from xnav.cli.simulate import main

    out = tmp_path_factory.mktemp("simj")
    assert main(["-o", str(out), "--instrument", "LE", "--start", "2017-09-05T07:15:00",
                 "--end", "2017-09-05T07:59:00", "--no-progress", "-q"]) == 0
    prior = dict(ELEMENTS, a_km=ELEMENTS["a_km"] + 0.3)      # 300 m off in a
    lines = ["[inputs]", f'events = ["{out / "le_evt.fits"}"]', f'par = "{out / "pulsar.par"}"',
             "[prior]", 'epoch = "2017-09-05T07:59:00"'] + [f"{k} = {v}" for k, v in prior.items()]
    (out / "nav.toml").write_text("\n".join(lines) + "\n")
    return out


def _truth_state():
    from xnav.orbit.elements import Elements, elements_to_state

    r, v = elements_to_state(Elements.from_km_deg(*ELEMENTS.values()))
    return np.concatenate([r, v])


def test_joint_with_a_given_prior_and_clock_drift(sim, tmp_path):
    from xnav.cli.navigate import main

    out = tmp_path / "joint.json"
    rc = main([str(sim / "nav.toml"), "--joint", "--prior-sigma", "1000,1", "--clock-drift",
               "-o", str(out), "--no-progress"])
    res = json.loads(out.read_text())
    assert rc == 0 and res["success"], res["message"]
    for key in ("elements", "element_sigma", "element_covariance", "state_t0", "nuisance",
                "stages", "input_sha256", "prior", "n_events", "epoch_t0", "kappa"):
        assert key in res, key
    assert res["parameters"][-1] == "clock_drift"
    assert res["state_t0"]["weak_axis"]["sigma_m"] > 0
    # the truth inside the quoted 6-d covariance (chi-square, 6 dof: P(> 22.46) = 0.001)
    err = np.array(res["state_t0"]["r_m"] + res["state_t0"]["v_m_s"]) - _truth_state()
    cov = np.array(res["state_t0"]["covariance"])
    assert float(err @ np.linalg.solve(cov, err)) < 22.46
    # no drift was simulated
    d = res["nuisance"]["clock_drift"]
    assert abs(d["value"]) < 4 * d["sigma"]


def test_joint_with_the_prior_from_fit_orbit(sim, tmp_path):
    from xnav.cli.fit_orbit import main as fit_main
    from xnav.cli.navigate import main

    fit = tmp_path / "fit.json"
    assert fit_main([str(sim / "orbit.fits"), "--fit-span", "40m", "--json", "-o", str(fit)]) == 0
    f = json.loads(fit.read_text())
    assert f["covariance"]["params"][:6] == ["x", "y", "z", "vx", "vy", "vz"]
    assert "force_model" in f
    out = tmp_path / "joint.json"
    rc = main([str(sim / "nav.toml"), "--joint", "--prior-fit", str(fit), "--prior-floor",
               "200,0.2", "-o", str(out), "--no-progress"])
    res = json.loads(out.read_text())
    assert rc == 0 and res["success"]
    assert res["prior"]["source"] == str(fit) and res["prior"]["propagated_s"] > 2000
    # the simulated orbit is the fit's truth: the prior (floor 200 m) is centred on it to
    # metres, and the estimate stays within its covariance
    err = np.array(res["state_t0"]["r_m"] + res["state_t0"]["v_m_s"]) - _truth_state()
    cov = np.array(res["state_t0"]["covariance"])
    assert float(err @ np.linalg.solve(cov, err)) < 22.46
    assert np.max(np.sqrt(np.diag(cov[:3, :3]))) <= 200.0 + 1e-6


@pytest.mark.parametrize("extra,match", [
    (["--prior-fit", "missing.json"], "no such file"),
    (["--prior-inflate", "2"], "apply to --prior-fit only"),
    (["--prior-sigma", "1,2,3"], "give two numbers"),
    (["--prior-sigma=-1,2"], "positive"),
    (["--harmonics", "0"], "expected 1..64"),
])
def test_bad_joint_options_are_refused_in_one_line(sim, tmp_path, extra, match):
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "xnav", "navigate", str(sim / "nav.toml"),
                        "--joint", "-o", str(out), *extra], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and match in p.stderr, p.stderr
    assert not out.exists()
