"""Instrument presets and user instruments from TOML."""

from __future__ import annotations

import numpy as np
import pytest

from xnav.errors import XnavError
from xnav.simulate.instruments import (PRESET_NAMES, get_instrument, instruments_from_toml,
                                       pulsed_rate_from_error_ratio)


def test_le_preset_has_the_papers_rates():
    le = get_instrument("le")
    assert (le.pulsed_rate_cps, le.background_rate_cps) == (130.0, 1200.0)


def test_me_he_rates_reproduce_the_papers_error_ratios():
    # sigma ~ 1/sqrt(S^2 T / (S + B)): the presets' S, B and the paper's exposures must
    # give back Table 4's semi-major-axis error ratios (ME/LE 16.44/11.75, HE/LE 7.58/11.75)
    # to the rounding of S to 0.1 counts/s (< 0.2 % in the ratio)
    def q(inst, t):
        s, b = inst.pulsed_rate_cps, inst.background_rate_cps
        return s * s * t / (s + b)

    le, me, he = (get_instrument(n) for n in PRESET_NAMES)
    assert np.sqrt(q(le, 120e3) / q(me, 190e3)) == pytest.approx(16.44 / 11.75, rel=2e-3)
    assert np.sqrt(q(le, 120e3) / q(he, 180e3)) == pytest.approx(7.58 / 11.75, rel=2e-3)
    assert pulsed_rate_from_error_ratio(1.0, 120e3, 1200.0) == pytest.approx(130.0)


def test_screening_factors_give_the_papers_exposures_on_the_default_geometry():
    from xnav.simulate.instruments import DEFAULT_GEOMETRIC_EXPOSURE_S as geo
    for name, paper in (("LE", 120e3), ("ME", 190e3), ("HE", 180e3)):
        assert get_instrument(name).screening_factor * geo == pytest.approx(paper)


def test_pi_and_det_id_sampling_stays_in_range():
    rng = np.random.default_rng(0)
    for name in PRESET_NAMES:
        inst = get_instrument(name)
        pi = inst.sample_pi(rng, 10_000)
        assert pi.min() >= inst.pi_range[0] and pi.max() <= inst.pi_range[1]
        assert set(np.unique(inst.sample_det_id(rng, 10_000))) <= set(inst.det_ids)
        # a power law of index 2.1 puts most photons near the low edge of the band
        e = inst.pi_gain_kev[0] + inst.pi_gain_kev[1] * pi
        assert np.median(e) < np.mean(inst.band_kev)


def test_user_instrument_from_toml(tmp_path):
    p = tmp_path / "inst.toml"
    p.write_text("""
[instrument.LE_faint]
base = "LE"
pulsed_rate_cps = 13.0

[instrument.NICERlike]
pulsed_rate_cps = 60.0
background_rate_cps = 400.0
band_kev = [0.5, 10.0]
det_ids = { first = 0, last = 55 }
pi_range = [0, 1500]
pi_gain_kev = [0.0, 0.01]
telescope = "NICER"
""")
    d = instruments_from_toml(p)
    assert d["LE_faint"].pulsed_rate_cps == 13.0
    assert d["LE_faint"].background_rate_cps == 1200.0
    assert d["NICERlike"].det_ids == tuple(range(56))


@pytest.mark.parametrize("body,match", [
    ('[instrument.X]\nbase = "LE"\npulsed_rate = 1\n', "unknown field"),
    ('[instrument.X]\nbase = "LE"\npulsed_rate_cps = -1\n', "pulsed_rate_cps must be >= 0"),
    ('[instrument.X]\npulsed_rate_cps = 1\n', "missing field"),
    ('[instrument.X]\nbase = "XE"\n', "unknown instrument"),
    ('[instrument.X\n', "not valid TOML"),
])
def test_bad_instrument_files_name_the_file_and_field(tmp_path, body, match):
    p = tmp_path / "bad.toml"
    p.write_text(body)
    with pytest.raises(XnavError, match=match) as exc:
        instruments_from_toml(p)
    assert "bad.toml" in str(exc.value) or "unknown instrument" in str(exc.value)
