"""Orbit fit and prediction against real precise orbits.

* Sentinel-3A (CNES DORIS precise orbit, SP3, ~815 km, 60 s): fit 1 day, predict 5 days.
* RXTE (FPorbit_Day6223, ~480 km, 60 s, 34 h): fit 6 h, predict the remaining 28 h,
  through the ``xnav fit-orbit`` command.

Force model: EIGEN-6S 70x70, Sun and Moon, NRLMSISE-00 drag (CSSI space weather) and SRP
with Cd and Cr fitted (A/m = 0.01 m^2/kg nominal: only Cd A/m and Cr A/m are determined).
Reference figure: the paper's propagator held 3.5 km over 5 days at 550 km.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from xnav.io.orbits import read_orbit
from xnav.orbit.fit import fit_orbit, prediction_errors
from xnav.orbit.propagator import ForceModel

pytestmark = pytest.mark.validation

FORCE = ForceModel(drag=True, srp=True, area_m2=0.01, mass_kg=1.0)


@pytest.mark.slow
def test_sentinel3a_fit_1d_predict_5d(sp3_file):
    fixes = read_orbit(sp3_file)
    t0 = float(fixes.t[0])
    fit = fit_orbit(fixes, t0, t0 + 86400.0, force=FORCE, fit_cd=True, fit_cr=True)
    assert fit.converged, fit.message
    assert fit.n_used == 1441
    # a DORIS precise orbit is good to a few cm; what is left is the force model's own
    # error over a day (measured 1.48 m rms): 3 m allows for its day-to-day variation
    assert fit.rms_m < 3.0
    t, err, _ = prediction_errors(fit, fixes, t0 + 86400.0, t0 + 6 * 86400.0)
    hours = (t - t[0]) / 3600.0
    at = {h: err[np.argmin(np.abs(hours - h))] for h in (1, 24, 72, 120)}
    # measured: 1.6 m after 1 h, 5.9 m after 1 day, 35 m after 3 days, 142 m after 5 days.
    # Bounds: the along-track error grows ~quadratically with the drag/SRP mismatch; 500 m
    # at 5 days is 3.5x the measured figure and 7x better than the paper's 3.5 km at 550 km
    # (drag is ~10x weaker at 815 km, so a propagator as good as the paper's would pass)
    assert at[1] < 5.0
    assert at[24] < 30.0
    assert err.max() < 500.0
    assert at[1] < at[24] < at[72] < at[120]  # it grows, as a prediction error should


def test_rxte_fit_6h_predict_rest_cli(rxte_orbit, tmp_path, capsys):
    from xnav.cli.fit_orbit import main

    out = tmp_path / "rxte_fit.json"
    rc = main([str(rxte_orbit), "--fit-span", "6h", "--predict", "2d", "--json",
               "--no-fit-cr", "-o", str(out)])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["converged"] and d["n_fixes_fit"] == 361 and d["n_rejected"] == 0
    # FPorbit positions scatter by metres about a smooth orbit (measured 5.2 m rms with
    # this model); 10 m would flag a broken time scale or frame (those cost km)
    assert d["fit_rms_m"] < 10.0
    # the file ends 28 h after the fit span: the prediction stops there
    assert d["predict_span_s"] == pytest.approx(28 * 3600.0, abs=120.0)
    assert d["pos_err_hours"][:3] == [1, 2, 3] and len(d["pos_err_hours"]) == 28
    # measured: 10 m after 1 h, 76 m after 6 h, 246 m after 12 h, 1.04 km max (28 h) at
    # 480 km where drag dominates; 3 km bound = the paper's 5-day figure at 550 km
    assert d["pos_err_m"][0] < 30.0
    assert d["max_pos_err_m"] < 3000.0
    assert d["pos_err_m"][0] < d["pos_err_m"][11] < d["pos_err_m"][-1]
