"""Simulated photons phased by PINT: the simulator's barycentric phases, independently.

The simulator maps each pulsed photon's intended barycentric phase back to a spacecraft
TT time through xnav's timing chain. Here PINT 1.1.8 (its own TDB, observatory
positions from a spline of the orbit file, DE421, Roemer/Shapiro/Einstein, spin-down
phase) computes the phase of those spacecraft times from the written orbit FITS (read
as an FPorbit-style file, extension ORBIT, GCRS m and m/s) and the written par file.

Tolerance 10 ns of phase (0.3 microcycles): the requirement of the timing chain; PINT
and xnav's chain agree to 0.3-2.3 ns on real RXTE/NICER data
(tests/validation/test_barycentric_pint.py), PINT's longdouble-day times step by
~0.5 ns, and the simulator's own inversion closes to < 0.1 ns. Measured: 0.19 ns max.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

pytestmark = pytest.mark.validation

pint = pytest.importorskip("pint")


def test_pint_phases_of_simulated_photons_are_the_intended_ones(tmp_path):
    import astropy.units as u
    from astropy.time import Time
    from astropy.utils import iers

    iers.conf.auto_download = False
    iers.conf.auto_max_age = None
    import pint.logging
    import pint.solar_system_ephemerides as sse
    import skyfield_data
    from pint.models import get_model
    from pint.observatory.satellite_obs import get_satellite_observatory
    from pint.toa import get_TOAs_array

    from xnav.io.orbits import write_orbit_fits
    from xnav.io.par import read_par
    from xnav.orbit.elements import PAPER_ELEMENTS_2017_09_05, elements_to_state
    from xnav.orbit.propagator import ForceModel, propagate
    from xnav.simulate.instruments import get_instrument
    from xnav.simulate.photons import NoiseModel, PhaseChain, PhotonStream
    from xnav.simulate.scenario import PAPER_CRAB_PAR, format_par
    from xnav.simulate.templates import get_template
    from xnav.solar_system import Ephemeris
    from xnav.time import parse_epoch
    from xnav.trajectory import Trajectory

    pint.logging.setup("ERROR")
    sse.load_kernel("de421", path=os.path.join(skyfield_data.get_skyfield_data_path(),
                                                "de421.bsp"))
    mjdref, te = parse_epoch("2017-09-05T07:59:00")
    r0, v0 = elements_to_state(PAPER_ELEMENTS_2017_09_05)
    res = propagate(r0, v0, mjdref, te, te - 3 * 3600.0, force=ForceModel(gravity_degree=8))
    ts = np.arange(te - 3 * 3600.0, te, 10.0)
    r, v = res.sample(ts)
    traj = Trajectory(mjdref, ts, r, v, source="propagated test orbit")
    orbit = tmp_path / "orbit.fits"
    write_orbit_fits(orbit, traj)
    par = tmp_path / "crab.par"
    par.write_text(format_par(PAPER_CRAB_PAR))
    model = read_par(par)

    a = te - 2 * 3600.0
    inst = get_instrument("LE")
    from dataclasses import replace
    inst = replace(inst, background_rate_cps=0.0)
    chain = PhaseChain.from_orbit(traj, model, Ephemeris(), mjdref)
    stream = PhotonStream(mjdref, np.array([[a, a + 3000.0]]), inst, get_template("crab"),
                          chain, NoiseModel())
    out = list(stream.generate(np.random.default_rng(4), keep_phase=True))
    t = np.concatenate([o["pulsed_time"] for o in out])
    phi = np.concatenate([o["pulsed_phase"] for o in out])
    pick = np.random.default_rng(0).choice(t.size, 3000, replace=False)
    t, phi = t[pick], phi[pick]

    get_satellite_observatory("nicer", str(orbit), overwrite=True, apply_gps2utc=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pmodel = get_model(str(par))
    day = np.floor(t / 86400.0)
    times = Time(mjdref + day, (t - day * 86400.0) / 86400.0, format="mjd", scale="tt")
    toas = get_TOAs_array(times, obs="nicer", ephem="DE421", include_bipm=False,
                          errors=1 * u.us, freqs=np.inf * u.MHz)
    frac = np.asarray(pmodel.phase(toas, abs_phase=False).frac.value, dtype=np.float64)
    d = (frac - np.mod(phi, 1.0) + 0.5) % 1.0 - 0.5
    err_ns = np.abs(d) / model.f0 * 1e9
    print(f"max |PINT - intended| phase = {err_ns.max():.3f} ns (mean {np.mean(d) / model.f0 * 1e9:.3f} ns)")
    assert err_ns.max() < 10.0
