"""The paper's Section 2.2 effect, as a thinned analogue of the 5-day HE simulation.

The paper: with HE over five days, an orbit whose semi-major axis is 200 m off drifts
more than 50 km from the true one after 2 days, and folding with it lowers the
profile's chi-square by about 1 % (1.237e6 to 1.226e6). Here: the two orbits propagated
back from the paper's epoch (gravity to degree 8: the drift is the Keplerian
``-3/2 n da/a`` along-track effect, which the higher harmonics change by < 1 %), HE
photons over the paper's span, one 100-s chunk in 40 (the same time coverage, 1/40 of
the photons, 5e6 events), folded with both orbits.

The full-size run (70x70 gravity, every photon, 2e8 events) is
``python benchmarks/bench_simulate.py --section22``; its figures are in
docs/benchmarks.md. Our drop is larger than the paper's (about 3 % against 0.9 %): the
relative loss grows with the profile's sharpness, and our Crab template (1-10 keV-like
peaks of HWHM 0.012-0.03 cycles) is sharper than the profile behind the paper's
figure, whose chi-square per unit of S^2 T / (S + B) is also several times lower than
ours (see the benchmark). The test therefore asserts the physics (drift > 50 km, a
drop of order a percent: 0.5-6 %), not the paper's exact figure.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from xnav.simulate import analysis, geometry, photons
from xnav.simulate.instruments import get_instrument
from xnav.simulate.scenario import Scenario, format_par, true_orbit
from xnav.simulate.templates import get_template

pytestmark = pytest.mark.validation


def test_200m_semi_major_axis_error_drifts_50km_and_lowers_the_significance(tmp_path):
    from xnav.io.par import read_par
    from xnav.solar_system import Ephemeris

    scn = Scenario(instruments=[get_instrument("HE")], force_model={"gravity_degree": 8})
    mjdref, t0, t1, te = scn.times()
    ob0 = true_orbit(scn, mjdref, t0, t1, te)
    el = list(scn.elements_km_deg)
    el[0] += 0.2  # km
    ob1 = true_orbit(replace(scn, elements_km_deg=tuple(el)), mjdref, t0, t1, te)
    sep = analysis.max_separation(ob0, ob1, np.array([te - 2 * 86400.0, t0]))
    # 3/2 * n * (200 m / a) * 2 days * a = 57 km (two-body); the paper: "more than 50 km"
    assert 50e3 < sep[0] < 65e3
    assert sep[1] > 2 * sep[0]  # the drift keeps growing, linearly, over the 5 days

    par = tmp_path / "crab.par"
    par.write_text(format_par(scn.par))
    model = read_par(par)
    eph = Ephemeris()
    n = model.direction(mjdref, np.array([0.5 * (t0 + t1)])).reshape(3)
    inst = scn.instruments[0]
    gti = geometry.screen_gtis(geometry.good_time_intervals(ob0, n, t0, t1).gti,
                               inst.screening_factor)
    chain = photons.PhaseChain.from_orbit(ob0, model, eph, mjdref)
    stream = photons.PhotonStream(mjdref, gti, inst, get_template("crab"), chain,
                                  photons.NoiseModel())
    res = analysis.fold_stream(stream, np.random.default_rng(1), [ob0, ob1], model, eph,
                               nbins=64, every=40)
    chi0, chi1 = res["chi2"]
    drop = 1.0 - chi1 / chi0
    # The statistical scatter of the drop is small: both folds use the same photons, and
    # the pulsed signal's chi-square (2.7e5) dwarfs its noise (~sqrt(4 * 2.7e5) = 1e3,
    # 0.4 %, mostly common to both)
    assert chi0 > 1e5
    assert 0.005 < drop < 0.06
