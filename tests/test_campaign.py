"""Campaigns: coverage arithmetic, one seed through the full chain, and a Dask campaign
killed half-way and resumed without redoing finished seeds."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib

import numpy as np
import pytest

from xnav.joint import campaign as cp

TINY = """
[simulation]
start = "2017-09-05T06:00:00"
end = "2017-09-05T08:00:00"
instruments = ["FAST"]
[orbit]
epoch = "2017-09-05T07:59:00"
[orbit.force_model]
gravity_degree = 4
[instrument.FAST]
base = "LE"
pulsed_rate_cps = 130
background_rate_cps = 150
"""


def test_coverage_of_gaussian_errors_is_the_nominal_one():
    # errors drawn from their own covariance: coverage must be 68.3 / 95.4 / 99.7 %
    rng = np.random.default_rng(4)
    n = 4000
    A = rng.normal(size=(6, 6))
    cov = A @ A.T + np.eye(6)
    L = np.linalg.cholesky(cov)
    res = []
    for k in range(n):
        e = L @ rng.normal(size=6)
        res.append({"success": True, "state_error": e.tolist(), "state_covariance": cov.tolist(),
                    "chi2_state": float(e @ np.linalg.solve(cov, e)),
                    "chi2_position": float(e[:3] @ np.linalg.solve(cov[:3, :3], e[:3]))})
    s = cp.summarise(res)
    for c in s["coverage"].values():
        # binomial 1-sigma of a fraction over 4000 seeds: <= 0.74 %; allow 4 sigma
        tol = 4 * math.sqrt(c["expected"] * (1 - c["expected"]) / n)
        assert abs(c["state_6d"] - c["expected"]) < tol
        assert abs(c["position_3d"] - c["expected"]) < tol
    # and a covariance quoted too small by 2 in sigma is caught
    bad = [{**r, "chi2_state": 4 * r["chi2_state"], "chi2_position": 4 * r["chi2_position"]}
           for r in res]
    assert cp.summarise(bad)["coverage"]["1"]["state_6d"] < 0.3


def test_one_seed_through_the_full_chain(tmp_path):
    tables = tomllib.loads(TINY)
    r = cp.navigate_seed(tables, "tiny", 3, str(tmp_path), cp.default_settings())
    assert r["success"], r["message"]
    assert (tmp_path / "seed_00003.json").is_file()
    # the estimate is better than the prior (the photons carry information), and its
    # error is consistent with its covariance (chi2 with 6 dof: P(> 22.46) = 0.001)
    assert r["chi2_state"] < 22.46
    assert r["n_events"]["FAST"] > 1e5
    q = np.asarray(r["state_covariance"])
    assert np.all(np.diag(q)[:3] < 1000.0 ** 2)  # never worse than the 1 km prior


def test_cli_refuses_bad_input(tmp_path, capsys):
    from xnav.cli.campaign import main

    assert main([str(tmp_path / "none.toml"), "--seeds", "2", "-o", str(tmp_path / "o")]) == 2
    scn = tmp_path / "s.toml"
    scn.write_text(TINY)
    assert main([str(scn), "--seeds", "0", "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not found" in err and "--seeds 0" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_campaign_on_dask_killed_and_resumed(tmp_path):
    scn = tmp_path / "tiny.toml"
    scn.write_text(TINY)
    out = tmp_path / "camp"
    cmd = [sys.executable, "-m", "xnav", "campaign", str(scn), "--seeds", "6", "--workers", "2",
           "-o", str(out), "--no-progress"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if out.is_dir() and len(list(out.glob("seed_*.json"))) >= 1:
                break
            if proc.poll() is not None:
                pytest.fail(f"campaign ended early: {proc.stderr.read().decode()[-2000:]}")
            time.sleep(0.2)
        else:
            pytest.fail("no seed finished in 240 s")
    finally:
        # kill the campaign and its Dask workers (its own process group), mid-run
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    first = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.glob("seed_*.json")}
    assert 1 <= len(first) < 6, "the kill came too late to test a resume"
    done = subprocess.run(cmd, capture_output=True, env=env, timeout=400, check=False)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    assert f"{len(first)} seed(s) already done, {6 - len(first)} to run" in done.stderr.decode()
    files = sorted(out.glob("seed_*.json"))
    assert len(files) == 6
    for name, (mtime, data) in first.items():
        p = out / name
        assert p.stat().st_mtime_ns == mtime and p.read_bytes() == data  # not redone
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_seeds"] == 6
    assert (out / "coverage.png").stat().st_size > 1000
    assert "1 sigma" in done.stdout.decode()


def test_summary_puts_the_one_at_a_time_recipe_beside_the_joint_estimate():
    def seed(c6, z):
        return {"success": True, "state_error": [1.0] * 6, "state_covariance": np.eye(6).tolist(),
                "chi2_state": 1.0, "chi2_position": 1.0,
                "sepo": {"success": True, "chi2_state": c6, "chi2_position": c6 / 2,
                         "element_error_over_sigma": [z] * 6}}
    s = cp.summarise([seed(100.0, 5.0), seed(1.0, 0.5), seed(3.0, 1.5)])
    o = s["one_at_a_time"]
    assert o["n"] == 3
    # chi2(6) quantiles 7.04 / 11.3 / 18.2: two of three seeds inside each ellipsoid
    assert o["coverage"]["1"]["state_6d"] == pytest.approx(2 / 3)
    assert o["coverage"]["1"]["per_element_within_k_sigma"] == pytest.approx([1 / 3] * 6)
    assert o["coverage"]["2"]["per_element_within_k_sigma"] == pytest.approx([2 / 3] * 6)
    assert "one-at-a-time recipe (xnav.sepo), 3 seeds" in cp.format_summary(s)


def test_a_failing_seed_is_recorded_not_fatal(tmp_path):
    bad = tomllib.loads(TINY)
    bad["simulation"]["instruments"] = ["NOSUCH"]  # refused by the simulator
    r = cp.navigate_seed_recorded(bad, "bad", 7, str(tmp_path), cp.default_settings())
    assert r["success"] is False and r["status"] == -1 and "NOSUCH" in r["message"]
    assert cp.finished_seeds(tmp_path) == {7}
    assert cp.summarise(cp.load_results(tmp_path))["n_converged"] == 0


def test_summary_reads_infinite_chi2_written_as_text():
    r = {"success": True, "state_error": [1.0] * 6, "state_covariance": np.eye(6).tolist(),
         "chi2_state": "inf", "chi2_position": "inf",
         "sepo": {"success": False, "chi2_state": "inf", "chi2_position": "inf",
                  "element_error_over_sigma": ["nan"] * 6}}
    s = cp.summarise([r, {**r, "chi2_state": 1.0, "chi2_position": 1.0}])
    assert s["coverage"]["1"]["state_6d"] == 0.5
    assert s["one_at_a_time"]["coverage"]["3"]["state_6d"] == 0.0
