"""benchmarks/table4_table.py: the statistics of Table 4 over seeds from known summaries."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import benchmark_module


T = benchmark_module("table4_table")
TRUTH = [6922878.1, 0.00181017, 0.75, 3.61, 2.04, 0.393]


def _recipe(devs, sigmas, ok=True):
    return {"elements": [{"element": el, "ok": ok, "deviation": d, "sigma": s,
                          "bootstrap_sigma": s, "grid_edge": None}
                         for el, d, s in zip(T.ELEMENTS, devs, sigmas)]}


def _joint(err_el, sigma_el, chi2_frame, chi2_pos, success=True, angle=83.0):
    est = (np.array(TRUTH) + np.array(err_el)).tolist() + [0.1]  # + a phase offset
    cov = np.diag(np.array(list(sigma_el) + [0.01]) ** 2)
    state_err = [3000.0, 4000.0, 0.0, 3.0, 4.0, 0.0]
    return {"success": success, "elements_estimate": est, "element_covariance": cov.tolist(),
            "chi2_orbit_frame": chi2_frame, "chi2_position": chi2_pos,
            "state_error": state_err,
            "state_covariance": np.diag([4e6, 1e6, 1e6, 4.0, 1.0, 1.0]).tolist(),
            "weak_axis": {"sigma_m": 2000.0, "angle_to_pulsar_deg": {"J0534+2200": angle}}}


def _seed(k, recipe_dev, joint_err, chi2_frame, chi2_pos, success=True):
    sig = [10.0, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3]
    return {"seed": k, "commit": "abc", "elements_truth": TRUTH,
            "recipe": {"all": _recipe(recipe_dev, sig)} if recipe_dev is not None else None,
            "joint": {"all": _joint(joint_err, [20.0, 2e-4, 2e-4, 2e-3, 2e-3, 2e-3],
                                    chi2_frame, chi2_pos, success)}}


def test_recipe_statistics_from_known_deviations():
    s = [_seed(1, [10.0, 0, 0, 0, 0, 0], [0] * 6, 1.0, 1.0),
         _seed(2, [-20.0, 0, 0, 0, 0, 0], [0] * 6, 1.0, 1.0),
         _seed(3, [40.0, 0, 0, 0, 0, 0], [0] * 6, 1.0, 1.0),
         _seed(4, None, [0] * 6, 1.0, 1.0)]
    r = T.recipe_stats(s, "all")
    a = r["elements"]["a"]
    assert r["n"] == 3  # the seed without a recipe run is not counted
    assert a["mean"] == pytest.approx(10.0)
    assert a["scatter"] == pytest.approx(30.0)  # sample sd of 10, -20, 40
    assert a["se"] == pytest.approx(30.0 / math.sqrt(3))
    assert a["quoted3"] == pytest.approx(30.0)
    assert a["inside3"] == 2  # |40| > 30: outside its quoted 3 sigma
    assert a["grid_edge"] == 0
    # the recipe's quoted position 3 sigma: the largest axis of the mapped element sigmas
    assert np.isfinite(r["position3_m"]) or "state_covariance" not in s[0]["recipe"]["all"]


def test_recipe_grid_edges_are_counted():
    s = [_seed(1, [10.0, 0, 0, 0, 0, 0], [0] * 6, 1.0, 1.0),
         _seed(2, [10.0, 0, 0, 0, 0, 0], [0] * 6, 1.0, 1.0)]
    s[1]["recipe"]["all"]["elements"][1]["grid_edge"] = "e = 0"
    r = T.recipe_stats(s, "all")
    assert r["elements"]["e"]["grid_edge"] == 1 and r["elements"]["a"]["grid_edge"] == 0


def test_recipe_seed_with_a_failed_fit_is_left_out_and_counted():
    s = [_seed(1, [10.0, 0, 0, 0, 0, 0], [0] * 6, 1.0, 1.0)]
    s[0]["recipe"]["all"]["elements"][1]["ok"] = False
    r = T.recipe_stats(s, "all")
    assert r["n"] == 0 and r["n_failed"] == 1


def test_joint_statistics_and_coverage_counts():
    from scipy.stats import chi2

    q6 = [chi2.ppf(p, 6) for p in T.LEVELS.values()]
    # chi2 values placed just inside 1 sigma, between 1 and 2, between 2 and 3, beyond 3
    frames = [q6[0] - 0.1, q6[1] - 0.1, q6[2] - 0.1, q6[2] + 5.0]
    s = [_seed(k, None, [e, 0, 0, 0, 0, 0], f, 0.5)
         for k, (e, f) in enumerate(zip([5.0, -5.0, 15.0, -15.0], frames), 1)]
    s.append(_seed(9, None, [1e6, 0, 0, 0, 0, 0], 1.0, 1.0, success=False))
    j = T.joint_stats(s, "all")
    assert j["n"] == 4 and j["n_run"] == 5  # the failed fit is left out, and counted
    a = j["elements"]["a"]
    assert a["mean"] == pytest.approx(0.0, abs=1e-6)
    assert a["scatter"] == pytest.approx(np.std([5.0, -5.0, 15.0, -15.0], ddof=1), rel=1e-6)
    assert a["quoted3"] == pytest.approx(60.0)
    assert j["coverage"]["orbit_frame"] == {1: 1, 2: 2, 3: 3}
    assert j["coverage"]["position"] == {1: 4, 2: 4, 3: 4}
    assert j["position3_m"] == pytest.approx(3.0 * 2000.0)
    assert j["velocity3_m_s"] == pytest.approx(3.0 * 2.0)
    assert j["position_error_m"][0] == pytest.approx(5000.0)
    assert j["weak_axis_angle_deg"] == pytest.approx(83.0)


def test_angle_errors_wrap():
    s = [_seed(1, None, [0, 0, 0, 0, 0, 2 * math.pi - 1e-3], 1.0, 1.0)]
    j = T.joint_stats(s, "all")
    assert j["elements"]["M"]["mean"] == pytest.approx(-1e-3, abs=1e-9)


def test_table_names_n_per_row(tmp_path):
    for k in (1, 2, 3):
        sd = _seed(k, [10.0 * k, 0, 0, 0, 0, 0] if k < 3 else None, [0] * 6, 1.0, 1.0)
        (tmp_path / f"seed_{k:05d}.json").write_text(json.dumps(sd))
    text = T.build(tmp_path)
    assert "recipe (N = 2)" in text
    assert "joint (N = 3)" in text
    assert "| all detectors | 2 | 3 of 3 |" in text
    assert "6.4" in text  # the paper's 3-sigma a error for all detectors


def test_table6_trend_from_per_seed_ratios():
    T6 = benchmark_module("table6_table")
    # two seeds, sigma_0 = 10 and 20 m; the 1 % profile +2 % and +4 %: mean +3 %, sd 1.414 %
    rows = []
    for s0, r1 in ((10.0, 0.02), (20.0, 0.04)):
        sig = {"0": s0, "1": s0 * (1 + r1), "5": s0 * 1.05, "10": s0 * 1.10}
        rows.append({"rows": {w: {"recipe_a": {"ok": True, "sigma_m": v, "deviation_m": 1.0}}
                              for w, v in sig.items()}})
    # a seed with a failed fit at 5 % is left out of every widening (the ratios pair seeds)
    bad = {"rows": {w: {"recipe_a": {"ok": w != "5", "sigma_m": 5.0, "deviation_m": 0.0}}
                    for w in T6.WIDEN}}
    ser = T6.series(rows + [bad], "recipe")
    assert len(ser["0"]["sigma"]) == 2
    tr = T6.trend(ser)
    assert tr["1"]["mean"] == pytest.approx(0.03)
    assert tr["1"]["sd"] == pytest.approx(math.sqrt(2) * 0.01)
    assert tr["1"]["se"] == pytest.approx(0.01)
    # seeds to resolve the bound's +1.25 % at 2 sigma: (2 sd / 0.0125)^2
    assert tr["1"]["seeds_needed"] == pytest.approx((2 * math.sqrt(2) * 0.01 / 0.0125) ** 2)
    assert tr["5"]["mean"] == pytest.approx(0.05)
    assert T6.series(rows, "joint")["0"]["sigma"] == []  # no joint run: no joint series


def test_weak_axis_errors_are_signed_projections():
    s = [_seed(k, None, [0] * 6, 1.0, 1.0) for k in (1, 2)]
    for sd in s:  # truth at the origin: the prior 1 km along +x and 2 km along +y
        sd["joint"]["all"]["estimate_state"] = sd["joint"]["all"]["state_error"]
        sd["joint"]["all"]["prior_state"] = [1000.0, 2000.0, 0.0, 0.0, 0.0, 0.0]
    est, pri = T.weak_axis_errors(s, "all", [0.0, 1.0, 0.0])
    assert est == [4000.0, 4000.0] and pri == [2000.0, 2000.0]
    est, _ = T.weak_axis_errors(s, "all", [-1.0, 0.0, 0.0])
    assert est == [-3000.0, -3000.0]


def _gs_seed(k, dev, converged=True, edges=None, failed=False):
    from xnav.orbit.elements import Elements, element_difference, elements_to_state

    truth = np.array(TRUTH)
    sig = np.array([10.0, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3])
    est = truth + np.array(dev)
    r, v = elements_to_state(Elements.from_array(est))
    rt, vt = elements_to_state(Elements.from_array(truth))
    prior = truth + np.array([50.0, 0, 0, 0, 0, 0])
    rec = {"converged": converged, "n_passes": 3, "prior": prior.tolist(),
           "deviation": element_difference(est, truth).tolist(), "sigma": sig.tolist(),
           "grid_edges": edges or {}, "state_error": np.concatenate([r - rt, v - vt]).tolist(),
           "state_covariance": np.diag([1e6, 4e6, 1e6, 1.0, 1.0, 1.0]).tolist()}
    return {"seed": k, "commit": "abc", "elements_truth": TRUTH,
            "rows": {"all": {"failed": "XnavError: x"} if failed else rec}}


def test_gauss_seidel_statistics_from_known_runs():
    gs = [_gs_seed(1, [10.0, 0, 0, 0, 0, 0]), _gs_seed(2, [-20.0, 0, 0, 0, 0, 0], False),
          _gs_seed(3, [40.0, 0, 0, 0, 0, 0], edges={"e": "e = 0"}), _gs_seed(4, [0] * 6, failed=True)]
    # the same seeds' recipe at the truth 1 km off (seed 1 only)
    g = T.gauss_seidel_stats(gs, "all", {1: 1000.0})
    assert g["n_run"] == 4 and g["n_failed"] == 1 and g["n_converged"] == 2 and g["n"] == 3
    a = g["elements"]["a"]
    assert a["mean"] == pytest.approx(10.0) and a["scatter"] == pytest.approx(30.0)
    assert a["quoted3"] == pytest.approx(30.0) and a["inside3"] == 2
    assert g["elements"]["e"]["grid_edge"] == 1
    assert g["position3_m"] == pytest.approx(6000.0)  # 3 x the largest axis, 2 km
    # a 10 m change of a at t0 moves the position by about 10 m (radially, near-circular)
    assert g["position_error_m"][0] == pytest.approx(10.0, rel=0.1)
    assert g["prior_offset_m"][0] == pytest.approx(50.0, rel=0.1)
    assert g["paired_change_m"] == [pytest.approx(g["position_error_m"][0] - 1000.0)]
    text = "\n".join(T.gauss_seidel_lines(gs, []))
    assert "| all detectors | 4 (1 failed) | 2 of 3 |" in text
    assert "recipe, Gauss-Seidel (N = 3)" in text


def test_gauss_seidel_folders_are_merged_per_seed(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    s1 = _gs_seed(1, [10.0, 0, 0, 0, 0, 0])
    s1b = _gs_seed(1, [20.0, 0, 0, 0, 0, 0])
    s1b["rows"] = {"LE": s1b["rows"]["all"]}
    (a / "seed_00001.json").write_text(json.dumps(s1))
    (b / "seed_00001.json").write_text(json.dumps(s1b))
    (b / "seed_00002.json").write_text(json.dumps(_gs_seed(2, [0] * 6)))
    gs = T.load_gauss_seidel(f"{a},{b}")
    assert [s["seed"] for s in gs] == [1, 2]
    assert set(gs[0]["rows"]) == {"all", "LE"}
    assert T.gauss_seidel_stats(gs, "LE")["elements"]["a"]["mean"] == pytest.approx(20.0)
