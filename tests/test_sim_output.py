"""Outputs of the simulator: the streaming FITS writer and ``xnav simulate`` end to end."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from astropy.io import fits

from xnav.cli.simulate import main
from xnav.io.events import read_events
from xnav.simulate.fitsstream import StreamingTableWriter


def test_streaming_writer_reads_back_with_astropy(tmp_path):
    p = tmp_path / "t.fits"
    rng = np.random.default_rng(0)
    dtype = np.dtype([("TIME", ">f8"), ("PI", ">i2"), ("DET_ID", ">i2")])
    parts = []
    with open(p, "wb") as fh:
        w = StreamingTableWriter(fh, {"TELESCOP": "HXMT"})
        w.begin_table("EVENTS", dtype, {"TIMESYS": "TT", "MJDREFI": 58000, "MJDREFF": 0.0},
                      units={"TIME": "s"})
        for n in (0, 7, 1000, 3):
            part = {"TIME": np.sort(rng.random(n)) * 100, "PI": rng.integers(0, 1000, n),
                    "DET_ID": rng.integers(0, 90, n)}
            parts.append(part)
            w.write_rows(part)
        assert w.end_table() == 1010
        w.begin_table("GTI", np.dtype([("START", ">f8"), ("STOP", ">f8")]))
        w.write_rows({"START": np.array([0.0]), "STOP": np.array([100.0])})
        w.end_table()
    assert p.stat().st_size % 2880 == 0
    with fits.open(p, checksum=False) as h:
        h.verify("exception")
        ev = h["EVENTS"]
        assert ev.header["NAXIS2"] == 1010 and ev.header["TIMESYS"] == "TT"
        np.testing.assert_array_equal(ev.data["TIME"],
                                      np.concatenate([q["TIME"] for q in parts]))
        np.testing.assert_array_equal(ev.data["PI"], np.concatenate([q["PI"] for q in parts]))
        assert ev.columns["TIME"].unit == "s"
        assert h["GTI"].data["STOP"][0] == 100.0


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    rc = main(["--instrument", "LE,HE", "--start", "2017-09-05T06:30:00",
               "--end", "2017-09-05T08:00:00", "--seed", "7", "-o", str(out), "-q",
               "--no-progress"])
    assert rc == 0
    return out


def test_simulate_writes_every_file(simulated):
    for name in ("le_evt.fits", "he_evt.fits", "orbit.fits", "pulsar.par", "truth.json"):
        assert (simulated / name).is_file()
    truth = json.loads((simulated / "truth.json").read_text())
    assert truth["true_elements"]["a_m"] == pytest.approx(6922878.1)
    assert truth["scenario"]["simulation"]["seed"] == 7
    assert "F0" in (simulated / "pulsar.par").read_text()


def test_event_files_are_hxmt_style_and_read_back(simulated):
    truth = json.loads((simulated / "truth.json").read_text())
    for inst in ("LE", "HE"):
        path = simulated / f"{inst.lower()}_evt.fits"
        with fits.open(path) as h:
            hd = h["EVENTS"].header
            assert (hd["TIMESYS"], hd["TIMEREF"], hd["INSTRUME"]) == ("TT", "LOCAL", inst)
            assert hd["MJDREFI"] == truth["mjdref"] and hd["MJDREFF"] == 0.0
            assert set(h["EVENTS"].columns.names) == {"TIME", "PI", "DET_ID"}
            assert "GTI" in h
        ev = read_events(path)
        d = truth["summary"]["instruments"][inst]
        assert len(ev) == d["n_events"]
        np.testing.assert_allclose(ev.gti, np.asarray(d["gti_tt_s"]), atol=1e-9)
        assert ev.exposure == pytest.approx(d["exposure_s"])
        assert np.all(np.diff(ev.t) >= 0)
        assert d["n_pulsed"] > 0 and d["max_phase_fit_error_s"] < 1e-10


def test_orbit_file_is_the_truth(simulated):
    from xnav.io.orbits import read_orbit
    from xnav.orbit.elements import state_to_elements

    truth = json.loads((simulated / "truth.json").read_text())
    traj = read_orbit(simulated / "orbit.fits")
    te = truth["true_elements"]["epoch_tt_s"]
    r, v = traj.interpolate(np.array([te]), mjdref=truth["mjdref"])
    el = state_to_elements(r[0], v[0])
    # the written orbit passes through the paper's elements at the epoch: 1 mm is the
    # Hermite resampling (0.3 mm at 10 s) plus float64 of positions (1e-9 m)
    assert el.a == pytest.approx(6922878.1, abs=1e-3)
    assert el.e == pytest.approx(0.00181017, abs=1e-9)


def test_truth_json_reproduces_the_run(simulated, tmp_path):
    rc = main(["--scenario", str(simulated / "truth.json"), "-o", str(tmp_path), "-q",
               "--no-progress"])
    assert rc == 0
    for name in ("le_evt.fits", "he_evt.fits"):
        a = fits.getdata(simulated / name, "EVENTS")
        b = fits.getdata(tmp_path / name, "EVENTS")
        assert hashlib.sha256(a.tobytes()).digest() == hashlib.sha256(b.tobytes()).digest()


@pytest.mark.parametrize("argv,match", [
    (["--instrument", "XE"], "unknown instrument 'XE'"),
    (["--start", "2017-02-30T00:00:00"], "simulation.start"),
    (["--start", "2017-09-05T08:00:00", "--end", "2017-09-05T07:00:00"], "not after start"),
    (["--template", "vela"], "unknown template"),
])
def test_bad_input_exits_2_with_one_line_and_no_files(tmp_path, capsys, argv, match):
    out = tmp_path / "o"
    assert main(argv + ["-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_bad_scenario_file_is_refused(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("[simulation]\nsead = 3\n")
    assert main(["--scenario", str(p), "-o", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "s.toml" in err and "sead" in err


def test_scenario_file_with_user_instrument_noise_and_screening(tmp_path):
    scn = tmp_path / "s.toml"
    scn.write_text("""
[simulation]
start = "2017-09-05T07:00:00"
end = "2017-09-05T08:00:00"
seed = 3
instruments = ["FAINT"]
template = "sinusoid"
apply_screening_factor = false

[instrument.FAINT]
base = "HE"
pulsed_rate_cps = 20.0
background_rate_cps = 100.0

[screening]
elevation_min_deg = 5.0
saa_margin_after_s = 120.0

[noise]
clock_offset_s = 2e-3
red_rms_s = 1e-5
""")
    out = tmp_path / "o"
    assert main(["--scenario", str(scn), "-o", str(out), "-q", "--no-progress"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    d = truth["summary"]["instruments"]["FAINT"]
    assert d["screening_factor"] == 1.0
    assert d["exposure_s"] == pytest.approx(truth["summary"]["geometry"]["geometric_exposure_s"])
    assert truth["scenario"]["noise"]["clock_offset_s"] == 2e-3
    assert truth["scenario"]["instrument"]["FAINT"]["pulsed_rate_cps"] == 20.0
    assert truth["template"]["name"] == "sinusoid"
    ev = read_events(out / "faint_evt.fits")
    # the clock offset moves the recorded GTIs and events together
    np.testing.assert_allclose(ev.gti, np.asarray(d["gti_tt_s"]) + 2e-3, atol=1e-9)
    assert len(ev) == d["n_events"] > 0
    assert ev.exposure == pytest.approx(d["exposure_s"])
    # counts: Poisson around (20 + 100) counts/s over the good time (4 sigma)
    assert abs(len(ev) - 120.0 * d["exposure_s"]) < 4 * np.sqrt(120.0 * d["exposure_s"])


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--instrument" in out and "--scenario" in out and "--template" in out


def test_an_orbit_file_gives_the_same_events_as_the_propagated_truth(simulated, tmp_path):
    # the orbit FITS holds the truth's samples exactly (float64), so simulating on it
    # instead of propagating gives bit-identical events
    scn = tmp_path / "s.toml"
    scn.write_text(f"""
[simulation]
start = "2017-09-05T06:30:00"
end = "2017-09-05T08:00:00"
seed = 7
instruments = ["LE"]
[orbit]
file = "{simulated / 'orbit.fits'}"
""")
    assert main(["--scenario", str(scn), "-o", str(tmp_path / "o"), "-q", "--no-progress"]) == 0
    a = fits.getdata(simulated / "le_evt.fits", "EVENTS")
    b = fits.getdata(tmp_path / "o" / "le_evt.fits", "EVENTS")
    np.testing.assert_array_equal(a["TIME"], b["TIME"])
    # and a span the orbit file does not cover is refused before any events are made
    assert main(["--scenario", str(scn), "--start", "2017-09-04T00:00:00",
                 "-o", str(tmp_path / "p"), "-q"]) == 2
    assert not (tmp_path / "p").exists()
