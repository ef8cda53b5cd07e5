"""The default scenario's good time on the propagated paper orbit, checked independently.

The paper's orbit (70x70 gravity, Sun, Moon) over 2017-08-31T10:00 - 2017-09-05T08:00
UTC, the Crab, elevation >= 12 deg, 100 km atmosphere, Fermi-LAT SAA polygon: the
geometric good time is 233.0 ks of the 424.8 ks span, the figure the instrument
presets' screening factors are computed from (xnav.simulate.instruments). The paper's
screened exposures (LE 120, ME 190, HE 180 ks) are lower: they include its cut-off
rigidity, bright-Earth and manual high-background cuts, which xnav models by the
per-instrument screening factor (0.515, 0.815, 0.773).

The GTIs are checked at sampled times with astropy (GCRS -> ITRS -> WGS84 sub-satellite
point), matplotlib's polygon test and a ray-sphere line-of-sight test, none of which
the simulator uses.
"""

from __future__ import annotations

import numpy as np
import pytest

from xnav.constants import R_EARTH_EQ_M
from xnav.simulate import geometry
from xnav.simulate.instruments import DEFAULT_GEOMETRIC_EXPOSURE_S, get_instrument
from xnav.simulate.scenario import Scenario, true_orbit

pytestmark = pytest.mark.validation


@pytest.mark.slow
def test_default_geometry_exposure_and_independent_gti_check():
    import astropy.units as u
    from astropy.coordinates import GCRS, ITRS, CartesianRepresentation
    from astropy.time import Time
    from matplotlib.path import Path

    from xnav.time import configure_astropy_offline

    scn = Scenario()
    mjdref, t0, t1, te = scn.times()
    traj = true_orbit(scn, mjdref, t0, t1, te)
    ra, dec = np.radians(83.6332208), np.radians(22.0144611)  # the paper's RA/Dec
    n = np.array([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])
    good = geometry.good_time_intervals(traj, n, t0, t1)
    # 0.5 ks: the figure is quoted to 0.1 ks; the margin allows a force-model update
    # (drag on) moving the passes by seconds
    assert good.exposure == pytest.approx(DEFAULT_GEOMETRIC_EXPOSURE_S, abs=500.0)
    for name, paper in (("LE", 120e3), ("ME", 190e3), ("HE", 180e3)):
        f = get_instrument(name).screening_factor
        g = geometry.screen_gtis(good.gti, f)
        assert np.sum(g[:, 1] - g[:, 0]) == pytest.approx(paper, rel=0.005)

    configure_astropy_offline()
    t = np.random.default_rng(5).uniform(t0, t1, 600)
    r, _ = traj.interpolate(t)
    obstime = Time(mjdref + t / 86400.0, format="mjd", scale="tt")
    loc = GCRS(CartesianRepresentation(r.T * u.m), obstime=obstime).transform_to(
        ITRS(obstime=obstime)).earth_location
    in_saa = Path(geometry.FERMI_LAT_SAA_LONLAT_DEG).contains_points(
        np.column_stack([(loc.lon.deg + 180) % 360 - 180, loc.lat.deg]))
    s_close = -r @ n
    occulted = (s_close > 0) & (np.linalg.norm(r + s_close[:, None] * n, axis=1)
                                < R_EARTH_EQ_M + 100e3)

    def inside(iv, margin):
        k = np.clip(np.searchsorted(iv[:, 0], t, side="right") - 1, 0, len(iv) - 1)
        return (t >= iv[k, 0] + margin) & (t <= iv[k, 1] - margin)

    # 2 s from the edges (7.6 km/s: 15 km on the ground, far above the 1e-4 deg
    # agreement of the two Earth-orientation chains)
    in_gti = inside(good.gti, 2.0)
    assert in_gti.sum() > 200
    assert not np.any(in_gti & (in_saa | occulted))
    assert np.all(in_saa[inside(good.saa, 2.0)])
    assert np.all(geometry.elevation_above_limb(r[in_gti], n) >= np.radians(12.0))
