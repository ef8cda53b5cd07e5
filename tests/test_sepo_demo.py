"""``xnav demo``: simulate, navigate from an offset prior with the paper's recipe and with
the joint fit, print both against the truth.

The navigation path runs on a 30-minute span (326 s of good time, 4.4e5 LE events) instead
of the demo's 12 h, to keep the test near 15 s; the truth is recomputed here from the
paper's elements, independently of the demo's own bookkeeping.
"""

import math
import re

import numpy as np
import pytest
from scipy.stats import chi2

from xnav.cli import demo
from xnav.orbit.elements import Elements, elements_to_state

# the paper's elements at its epoch 2017-09-05T07:59 UTC (km, -, deg x4), typed in again
PAPER_KM_DEG = (6922.8781, 0.00181017, 42.9715, 207.0229, 116.9049, 22.5215)
SHORT = ["--no-progress", "--start", "2017-09-05T07:30:00", "--passes", "0"]


def _state(km_deg):
    r, v = elements_to_state(Elements.from_km_deg(*km_deg))
    return np.concatenate([r, v])


def _row(out, label, what):
    line = next(ln for ln in out.splitlines() if ln.startswith(label) and what in ln)
    return [float(x) for x in line[32:].split()]


def test_navigation_demo_prints_the_recipe_and_the_joint_estimate(capsys):
    args = demo.build_parser().parse_args(SHORT)
    res = demo.navigation_demo(args)
    out = capsys.readouterr().out
    # the paper's recipe, as before
    assert "prior = truth + (a 40 m" in out and "seed 1" in out and "{args" not in out
    assert "error vs truth" in out and "error (3 sigma)" in out and "error / sigma" in out
    assert "3-sigma state errors at t0" in out and "state error vs truth" in out
    # the joint block, after it, in the same layout
    joint_at = out.index("The joint estimate")
    assert joint_at > out.index("The paper's recipe")
    block = out[joint_at:]
    for needle in ("LE joint      error vs truth", "error (1 sigma)", "error (3 sigma)",
                   "error / sigma", "position principal axes (1 sigma)", "weak axis:",
                   "likelihood ratio", "Cramer-Rao", "photons-only joint fit",
                   "Gaussian prior on the state at t0", "fit with the prior: converged (status 0"):
        assert needle in block, needle

    j = res["joint"]
    assert j["success"] and j["status"] == 0
    sig = np.asarray(j["sigma"])
    assert np.all(np.isfinite(sig)) and np.all(sig > 0)
    assert np.all(np.isfinite(j["state_covariance"]))
    assert all(math.isfinite(a["sigma"]) and a["sigma"] > 0 for a in j["position_axes"])

    # the truth, independently: the paper's elements -> state at t0
    truth_el = Elements.from_km_deg(*PAPER_KM_DEG).as_array()
    truth_state = _state(PAPER_KM_DEG)
    est_state = elements_to_state(Elements.from_array(j["estimate"]))
    est_state = np.concatenate(est_state)
    # 1 mm / 1 um/s: the demo reads the truth back from the simulator's record (km and
    # degrees converted to SI there), which differs from this conversion by rounding
    # only (~1e-9 m); a real bookkeeping error (the prior, or the estimate of another
    # fit, taken for the truth) is tens of km here
    np.testing.assert_allclose(j["state_error"][:3], est_state[:3] - truth_state[:3], rtol=0, atol=1e-3)
    np.testing.assert_allclose(j["state_error"][3:], est_state[3:] - truth_state[3:], rtol=0, atol=1e-6)
    # elements: 1 um in a, 1e-12 (rad) in the others, the same rounding argument
    tol = np.array([1e-6, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12])
    assert np.all(np.abs(np.asarray(j["error"]) - (np.asarray(j["estimate"]) - truth_el)) < tol)
    # the printed table is that difference (4 significant figures on screen)
    printed = _row(block, "LE joint", "error vs truth")
    scale = [1.0, 1e3] + [180 / math.pi] * 4
    expect = (np.asarray(j["estimate"]) - truth_el) * scale
    np.testing.assert_allclose(printed, expect, rtol=1e-3, atol=1e-9)
    dr = float(re.search(r"state error vs truth at t0: \|dr\| = ([0-9.]+) km",
                         block).group(1))
    assert dr == pytest.approx(np.linalg.norm(est_state[:3] - truth_state[:3]) / 1e3, abs=1e-3)
    # the prior the joint fit starts from is the recipe's: truth + the default offsets
    off = (0.040, 0, 0.05, 0, 0, 0.2)
    prior_state = _state(tuple(p + o for p, o in zip(PAPER_KM_DEG, off)))
    np.testing.assert_allclose(j["prior_state"], prior_state, rtol=0, atol=1e-3)
    # 24.5 km and 27 m/s from the truth: inside the 30 km / 30 m/s prior it is told
    assert 20e3 < np.linalg.norm(j["prior_state_error"][:3]) < 30e3
    # the estimate agrees with the truth under its own likelihood: 2 dL below the
    # 99.9 % point of chi2(6) (a wrong phase model or a wrong truth gives thousands)
    assert 0 <= j["likelihood_ratio"] < chi2.ppf(0.999, 6)


@pytest.mark.parametrize("argv, needle", [
    (["--prior-sigma", "0,30"], "--prior-sigma"),
    (["--prior-sigma", "30000"], "--prior-sigma"),
    (["--offset", "40,0,0.05"], "--offset"),
])
def test_demo_refuses_bad_options_in_one_line(argv, needle, capsys):
    assert demo.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "error" in err[0]
