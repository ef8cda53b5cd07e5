"""The paper's appendix, short version: a narrow pulse gives a sharper SEPO scan of a.

The paper (appendix A): with position, period and rates fixed (the Crab's; LE 130
pulsed + 1200 unpulsed counts/s), the sharper the profile, the narrower the
significance-against-Delta-a curve and the smaller the semi-major-axis error; PSR
B1821-24 (duty cycle 0.16) is best, the sinusoid (0.80) worst. Here both are simulated
on the paper's orbit over the same 3 h (same seed, same exposure) and scanned in a at
the truth with the navigator (``benchmarks/sepo_appendix.py``, whose functions this test
runs), and the narrow profile must give the smaller FWHM and the smaller error.

Why 3 hours and +-40 km, not minutes: the a scan's width comes from the along-track
drift that a wrong a accumulates (~3 pi Delta-a per orbit) against the pulse width
(~0.6 ms for B1821-24's peaks, ~180 km of light travel). Over minutes the curve is
hundreds of km wide and flat inside any grid that keeps the orbit above the
atmosphere; over 3 h (two orbits) the narrow profile's FWHM is ~66 km (measured, seeds
1-3: 65-66 km, sinusoid 107-169 km; 3-sigma errors ~0.4 km against ~5 km).

The full table (four profiles, three widenings, several seeds, 12 h) is
``python benchmarks/sepo_appendix.py``; its figures are in docs/benchmarks.md.
"""

from __future__ import annotations

import pytest

from conftest import benchmark_module

pytestmark = pytest.mark.validation


def _appendix():
    return benchmark_module("sepo_appendix")


def test_narrow_profile_gives_a_sharper_scan_and_a_smaller_a_error():
    app = _appendix()
    hours, seed, bootstrap = 3.0, 1, 4
    half, step = app.default_a_grid(hours)
    assert (half, step) == (40e3, 4e3)
    narrow = app.one_run("b1821-24", hours, seed, half, step, bootstrap)
    broad = app.one_run("sinusoid", hours, seed, half, step, bootstrap)
    # same seed and span: the same exposure, hence counts equal within Poisson noise
    # (5 sqrt(N) ~ 9000 of 3.3e6; measured: 9 apart); only the pulse shape differs
    n = narrow["n_events"]
    assert n > 1e6 and abs(n - broad["n_events"]) < 5 * n ** 0.5
    assert narrow["fit_ok"] and broad["fit_ok"]
    # the duty cycles the comparison is about (the paper's 0.16 and 0.80)
    assert app.duty_cycle("b1821-24") == pytest.approx(0.16, abs=0.005)
    assert app.duty_cycle("sinusoid") == pytest.approx(0.80, abs=0.01)
    # The narrow profile's scan is peaked at the truth (Delta-a = 0): its optimum lies
    # within a tenth of its FWHM (~6.6 km; the recipe's 3 sigma is ~0.4 km), so a sign
    # or epoch error in the delays (which moves or flattens the peak) fails here.
    assert abs(narrow["optimum_m"]) < 0.1 * narrow["fwhm_m"]
    # Sharper scan: measured FWHM ratio 0.39-0.62 over seeds 1-3; 0.8 leaves room for
    # noise in the sinusoid's fit while still failing if the two widths were alike.
    assert narrow["fwhm_m"] < 0.8 * broad["fwhm_m"]
    # Smaller error by the paper's recipe (measured ratio ~0.08-0.1) and by the
    # bootstrap spread of the optima (~0.03); a factor 2 margin on each.
    assert narrow["sigma_m"] < 0.5 * broad["sigma_m"]
    assert narrow["bootstrap_sigma_m"] < 0.5 * broad["bootstrap_sigma_m"]
    # the narrow profile is also the more significant one (chi2 ~12x the sinusoid's)
    assert narrow["chi2_opt"] > 3 * broad["chi2_opt"]
