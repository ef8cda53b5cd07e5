"""TimingModel: exact spin phase, glitches, frequency, direction, absolute phase."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from xnav.errors import XnavError
from xnav.timing.pulsar import (
    DM_CONST_S_MHZ2,
    Glitch,
    PhaseReference,
    TimingModel,
    mas_per_year_to_rad_per_s,
)

# A Crab-like model with double-double parameters (values from the 2017 HXMT ephemeris)
CRAB = TimingModel(
    name="test", ra=1.459, dec=0.384,
    f=(29.639428375264070, -3.687220788052334e-10, 3.6863953841258221e-20, -9.5979396e-27),
    f_lo=(8.1e-16, 2.0e-26, -1.0e-36, 0.0),
    pepoch=(57979, 36801.404196), pepoch_lo=3.3e-12,
)


def exact_phase(model: TimingModel, mjdref: int, t: float) -> Fraction:
    dt = (Fraction((mjdref - model.pepoch[0]) * 86400) + Fraction(t)
          - Fraction(model.pepoch[1]) - Fraction(model.pepoch_lo))
    lo = model.f_lo or (0.0,) * len(model.f)
    return sum((Fraction(a) + Fraction(b)) * dt ** (k + 1) / math.factorial(k + 1)
               for k, (a, b) in enumerate(zip(model.f, lo)))


def test_phase_is_exact_to_1e_12_cycles_at_1e10_cycles():
    # Rational arithmetic is the reference. 1e-12 cycles: the double-double evaluation
    # carries ~32 digits, so at 1e10 cycles its error is ~1e-16 cycles; 1e-12 leaves
    # room for the final rounding of the fraction and is 1000x below the 1e-9 budget.
    rng = np.random.default_rng(42)
    days = rng.integers(-4000, 4000, 120) + CRAB.pepoch[0]
    secs = rng.uniform(0.0, 86400.0, days.size)
    worst = 0.0
    for d, s in zip(days, secs):
        n, f = CRAB.phase(int(d), np.array([s]))
        assert n[0] == math.floor(n[0]) and 0.0 <= f[0] < 1.0
        err = abs(float(Fraction(float(n[0])) + Fraction(float(f[0])) - exact_phase(CRAB, int(d), s)))
        worst = max(worst, err)
    assert worst < 1e-12
    # the test really reaches ~1e10 cycles
    assert abs(float(exact_phase(CRAB, int(days.min()), 0.0))) > 5e9


def test_plain_float64_would_fail_the_same_check():
    # the same series in float64 misses by ~1e-6 cycles: the check above is meaningful
    d, s = CRAB.pepoch[0] + 3650, 1234.5
    dt = (d - CRAB.pepoch[0]) * 86400.0 + s - CRAB.pepoch[1]
    naive = sum(f * dt ** (k + 1) / math.factorial(k + 1) for k, f in enumerate(CRAB.f))
    assert abs(float(Fraction(naive) - exact_phase(CRAB, d, s))) > 1e-8


def test_phase_independent_of_reference_day():
    t = np.linspace(0.0, 86400.0, 1001)
    n1, f1 = CRAB.phase(58000, t)
    n2, f2 = CRAB.phase(57999, t + 86400.0)
    d = (n1 - n2) + (f1 - f2)
    # t + 86400 is rounded to half an ulp of 1.7e5 s, 1.5e-11 s, i.e. 4.3e-10 cycles at 30 Hz
    assert np.max(np.abs(d)) < 1e-9


def test_phase_shapes_and_scalar():
    n, f = CRAB.phase(58000, 10.0)
    assert np.shape(n) == () and np.shape(f) == ()
    n, f = CRAB.phase(58000, np.zeros((3, 4)))
    assert n.shape == (3, 4) and f.shape == (3, 4)


def test_f0_only_model_is_f0_dt():
    m = TimingModel(name="x", ra=0.0, dec=0.0, f=(1.25,), pepoch=(50000, 0.0))
    n, f = m.phase(50001, np.array([0.0, 0.4, 1.0]))
    np.testing.assert_array_equal(n, [108000.0, 108000.0, 108001.0])
    np.testing.assert_allclose(f, [0.0, 0.5, 0.25], atol=1e-12)


def test_frequency_is_the_derivative_of_phase():
    g = Glitch(epoch=(58000, 500.0), ph=0.3, f0=1e-6, f1=-1e-13, f2=1e-20, f0d=2e-7, td=3e5)
    m = TimingModel(name="x", ra=0.0, dec=0.0, f=CRAB.f, f_lo=CRAB.f_lo,
                    pepoch=CRAB.pepoch, glitches=(g,))
    t = np.array([1e3, 5e4, 8e5])
    h = 0.5
    n1, f1 = m.phase(58000, t - h)
    n2, f2 = m.phase(58000, t + h)
    numeric = ((n2 - n1) + (f2 - f1)) / (2 * h)
    # phase errors ~1e-11 cycles over 1 s, and the F2 h^2/6 term ~1e-21 Hz: 1e-10 Hz
    np.testing.assert_allclose(m.frequency(58000, t), numeric, rtol=0, atol=1e-10)


def test_glitch_phase_follows_the_tempo2_formula():
    g = Glitch(epoch=(58000, 0.0), ph=0.25, f0=3e-7, f1=-2e-14, f2=0.0, f0d=1e-7, td=86400.0)
    base = TimingModel(name="x", ra=0.0, dec=0.0, f=(10.0, -1e-11), pepoch=(57990, 0.0))
    glitched = TimingModel(name="x", ra=0.0, dec=0.0, f=(10.0, -1e-11), pepoch=(57990, 0.0),
                           glitches=(g,))
    t = np.array([-10.0, 1e4, 2e5, 1e6])
    n0, f0 = base.phase(58000, t)
    n1, f1 = glitched.phase(58000, t)
    got = (n1 - n0) + (f1 - f0)
    dt = np.maximum(t, 0.0)
    want = np.where(t > 0, 0.25 + 3e-7 * dt - 1e-14 * dt**2 + 1e-7 * 86400 * (1 - np.exp(-dt / 86400)), 0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_direction_without_and_with_proper_motion():
    m = TimingModel(name="x", ra=1.2, dec=-0.4, f=(1.0,), pepoch=(55000, 0.0))
    u = m.direction(55000, 0.0)
    np.testing.assert_allclose(u, [math.cos(-0.4) * math.cos(1.2), math.cos(-0.4) * math.sin(1.2),
                                   math.sin(-0.4)], atol=1e-15)
    assert m.direction(55000, np.zeros(5)).shape == (5, 3)
    mu = mas_per_year_to_rad_per_s(100.0)  # 100 mas/yr east and 50 north
    p = TimingModel(name="x", ra=1.2, dec=-0.4, pmra=mu, pmdec=mu / 2, f=(1.0,),
                    pepoch=(55000, 0.0), posepoch=(55000, 0.0))
    yr = 365.25 * 86400.0
    v = p.direction(55000, np.array([0.0, 10 * yr]))
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-15)
    sep = math.atan2(np.linalg.norm(np.cross(v[0], v[1])), float(v[0] @ v[1]))
    expect = math.hypot(1000.0, 500.0) * math.pi / 180 / 3600e3  # mas -> rad over 10 yr
    # tangent-plane motion: atan(mu dt) = mu dt - (mu dt)^3/3, 5e-17 rad here
    assert abs(sep - expect) < 1e-15


def test_absolute_phase_is_zero_at_the_tzr():
    tzr = PhaseReference(epoch=(58046, 78416.87), site="@", freq_mhz=math.inf)
    m = TimingModel(name="x", ra=0.0, dec=0.0, f=CRAB.f, f_lo=CRAB.f_lo, pepoch=CRAB.pepoch,
                    pepoch_lo=CRAB.pepoch_lo, tzr=tzr)
    quarter = 0.25 / m.frequency(58046, np.array([78416.87]))[0]
    n, f = m.phase(58046, np.array([78416.87, 78416.87 + quarter]), absolute=True)
    assert n[0] in (0.0, -1.0) and min(f[0], 1 - f[0]) < 1e-9
    assert abs(f[1] - 0.25) < 1e-9  # a quarter of a period later


def test_radio_tzr_is_moved_to_infinite_frequency():
    tzr = PhaseReference(epoch=(55304, 36249.8), site="bat", freq_mhz=1372.284, dm=252.5)
    m = TimingModel(name="x", ra=0.0, dec=0.0, f=(6.597, -6.65e-11), pepoch=(55308, 0.0), tzr=tzr)
    delay = DM_CONST_S_MHZ2 * 252.5 / 1372.284**2
    assert 0.55 < delay < 0.56
    n, f = m.phase(55304, np.array([36249.8 - delay]), absolute=True)
    assert n[0] in (0.0, -1.0) and min(f[0], 1 - f[0]) < 1e-9


def test_absolute_phase_refused_without_barycentric_tzr():
    m = TimingModel(name="x", ra=0.0, dec=0.0, f=(1.0,), pepoch=(55000, 0.0), source="a.par")
    with pytest.raises(XnavError, match="TZRMJD"):
        m.phase(55000, 0.0, absolute=True)
    m2 = TimingModel(name="x", ra=0.0, dec=0.0, f=(1.0,), pepoch=(55000, 0.0), source="a.par",
                     tzr=PhaseReference(epoch=(55000, 0.0), site="pks"))
    with pytest.raises(XnavError, match="a.par.*TZRSITE 'pks'"):
        m2.phase(55000, 0.0, absolute=True)


def test_covers():
    m = TimingModel(name="x", ra=0.0, dec=0.0, f=(1.0,), pepoch=(55000, 0.0),
                    start=(55000, 0.0), finish=(55010, 0.0))
    assert m.covers(55001, np.array([0.0, 1e5]))
    assert not m.covers(55009, np.array([0.0, 2e5]))


def test_nan_time_gives_nan_phase_not_garbage():
    n, f = CRAB.phase(58000, np.array([np.nan, 1.0]))
    assert np.isnan(n[0]) and np.isnan(f[0]) and np.isfinite(f[1])
