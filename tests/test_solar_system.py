"""The JPL ephemeris handle against astropy's jplephem-based reader of the same kernel.

Both read DE421 through jplephem, so they must agree to the rounding of the time
argument: 1 mm in position (the Earth moves 30 km/s: 1 mm is 33 ns of time) and
1e-6 m/s in velocity.
"""

import numpy as np
import pytest

from xnav.errors import XnavError
from xnav.solar_system import Ephemeris, default_kernel_path


@pytest.fixture(scope="module")
def eph():
    return Ephemeris()


@pytest.mark.parametrize("body", ["earth", "sun", "moon", "jupiter", "saturn"])
def test_against_astropy(eph, body):
    import astropy.units as u
    from astropy.coordinates import get_body_barycentric_posvel, solar_system_ephemeris
    from astropy.time import Time

    t = np.array([0.0, 12345.678, 86400.0 * 3.5])
    tdb = Time(np.full(3, 58000.0), t / 86400.0, format="mjd", scale="tdb")
    with solar_system_ephemeris.set(str(default_kernel_path())):
        p, v = get_body_barycentric_posvel(body, tdb)
    r, vel = eph.posvel(body, 58000, t)
    assert np.abs(p.xyz.to_value(u.m).T - r).max() < 1e-3
    assert np.abs(v.xyz.to_value(u.m / u.s).T - vel).max() < 1e-6


def test_velocity_is_derivative_of_position(eph):
    t = np.array([1000.0])
    h = 100.0  # float rounding of 1.5e11 m positions / 2h and the h^2 jerk term: both < 2e-6 m/s
    rp = eph.position("earth", 58000, t + h)
    rm = eph.position("earth", 58000, t - h)
    _, v = eph.posvel("earth", 58000, t)
    assert np.abs((rp - rm) / (2 * h) - v).max() < 1e-5


def test_bad_inputs(eph, tmp_path):
    with pytest.raises(XnavError, match="unknown solar-system body"):
        eph.posvel("vulcan", 58000, 0.0)
    with pytest.raises(XnavError, match="outside the ephemeris coverage"):
        eph.posvel("earth", 99000, 0.0)
    with pytest.raises(XnavError, match="not found"):
        Ephemeris(tmp_path / "missing.bsp")
    bad = tmp_path / "bad.bsp"
    bad.write_bytes(b"not a kernel" * 100)
    with pytest.raises(XnavError, match="not a readable JPL SPK kernel"):
        Ephemeris(bad)
