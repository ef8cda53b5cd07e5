"""benchmarks/polar_month_table.py: a month campaign's seed table from known seed files."""

from __future__ import annotations

import json
import math

import numpy as np

from conftest import benchmark_module


T = benchmark_module("polar_month_table")


def _seed(seed, err, sig_pos, chi2_frame, success=True):
    truth = [6.7e6, 0.0, 0.0, 0.0, 7.7e3, 0.0]
    cov = np.diag(list(np.square(sig_pos)) + [16.0, 9.0, 144.0])
    return {"seed": seed, "success": success, "nit": 4, "n_events": {"POLAR": 6.0e9},
            "truth_state": truth, "prior_state": (np.array(truth) + [3e4, 4e4, 0, 0, 0, 0]).tolist(),
            "prior_covariance": np.diag([1e8] * 3 + [100.0] * 3).tolist(),
            "estimate_state": (np.array(truth) + err).tolist(), "kappa": {"POLAR": 1.0},
            "state_error": err, "state_covariance": cov.tolist(),
            "chi2_state": float(np.sum(np.square(err) / np.diag(cov))),
            "chi2_position": float(np.sum(np.square(err[:3]) / np.diag(cov)[:3])),
            "chi2_elements": 2.0, "chi2_orbit_frame": chi2_frame, "likelihood_ratio": chi2_frame,
            "weak_axis": {"sigma_m": max(sig_pos), "angle_to_pulsar_deg": {"J0534+2200": 40.0}},
            "wall_s": 600.0}


def test_seed_row_takes_the_files_errors_axes_and_sigmas():
    w = T.seed_row(_seed(3, [3000.0, 4000.0, 0.0, 3.0, 0.0, 4.0], [2000.0, 8000.0, 3000.0], 1.5))
    assert w["seed"] == 3 and w["photons"] == 6.0e9
    assert math.isclose(w["prior_km"], 50.0) and math.isclose(w["error_km"], 5.0)
    np.testing.assert_allclose(w["axes_km"], [8.0, 3.0, 2.0])  # largest first
    assert math.isclose(w["v_error"], 5.0) and math.isclose(w["v_sigma"], 13.0)
    assert w["weak_angle_deg"] == 40.0 and w["chi2_frame"] == 1.5


def test_table_counts_the_seeds_inside_20_km_and_the_coverage(tmp_path, capsys):
    small = [1000.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    big = [25000.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for s, (err, c) in enumerate([(small, 1.0), (small, 30.0), (big, 9.0)], start=1):
        (tmp_path / f"seed_{s:05d}.json").write_text(
            json.dumps(_seed(s, err, [2000.0, 8000.0, 3000.0], c)))
    (tmp_path / "seed_00004.json").write_text(json.dumps(
        {"seed": 4, "success": False, "status": -1, "message": "failed: OSError: disk"}))
    assert T.main([str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert "seed 4 left out: failed: OSError: disk" in err
    assert "2 of 3 within the paper's 20 km" in out
    assert "largest 25.00 km" in out
    frame = next(line for line in out.splitlines() if line.startswith("| orbit frame"))
    # chi2(6) quantiles 7.04 / 12.85 / 20.06: 1.0 inside all, 9.0 inside 2 and 3, 30 in none
    assert frame == "| orbit frame, 6-d (quoted form) | 33 % | 67 % | 67 % |"


def test_missing_folder_is_refused_with_its_name(tmp_path, capsys):
    assert T.main([str(tmp_path / "nothere")]) == 2
    assert "nothere: no such folder" in capsys.readouterr().err
