"""Bad navigation configurations are refused before any work, with a clear message."""

import subprocess
import sys
from pathlib import Path

import pytest

from xnav.errors import XnavError
from xnav.sepo.config import apply_overrides, config_from_tables, load_config
from xnav.sepo.pipeline import prepare

ELEMENTS = dict(a_km=6922.8781, e=0.00181017, i_deg=42.9715, raan_deg=207.0229,
                argp_deg=116.9049, M_deg=22.5215)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A 40-minute simulated LE observation (events, orbit, par) by xnav simulate."""
    out = tmp_path_factory.mktemp("sim")
    from xnav.cli.simulate import main

    rc = main(["-o", str(out), "--instrument", "LE", "--start", "2017-09-05T07:15:00",
               "--end", "2017-09-05T07:59:00", "--no-progress", "-q"])
    assert rc == 0
    return out


def _toml(path: Path, inputs: dict, extra: str = "", prior: dict | None = ELEMENTS) -> Path:
    lines = ["[inputs]"]
    for k, v in inputs.items():
        lines.append(f"{k} = {v!r}".replace("'", '"'))
    if prior:
        lines.append("[prior]")
        lines += [f"{k} = {v}" for k, v in prior.items()]
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def _inputs(sim):
    return {"events": [str(sim / "le_evt.fits")], "par": str(sim / "pulsar.par")}


def test_good_configuration_prepares(sim, tmp_path):
    cfg = load_config(_toml(tmp_path / "ok.toml", _inputs(sim)))
    prep = prepare(cfg)
    assert prep.names and prep.times[0].size > 1000
    assert prep.t0 == pytest.approx(prep.t_stop)  # default t0: the end of the data
    assert set(prep.hashes) == {str(sim / "le_evt.fits"), str(sim / "pulsar.par")}


def test_missing_file(sim, tmp_path):
    inp = _inputs(sim)
    inp["events"] = [str(tmp_path / "nope_evt.fits")]
    cfg = load_config(_toml(tmp_path / "c.toml", inp))
    with pytest.raises(XnavError, match="nope_evt.fits not found"):
        prepare(cfg)


def test_grid_without_prior(sim, tmp_path):
    with pytest.raises(XnavError, match=r"\[grid\].*a range .* does not contain the prior"):
        cfg = load_config(_toml(tmp_path / "c.toml", _inputs(sim), "[grid]\na_m = [20, 200, 20]\n"))
        prepare(cfg)


def test_unknown_key_and_statistic(tmp_path):
    with pytest.raises(XnavError, match=r"\[grid\] unknown key\(s\) a_km"):
        config_from_tables({"inputs": {"events": ["x"], "par": "p"}, "grid": {"a_km": [1, 2, 3]}}, "t.toml")
    with pytest.raises(XnavError, match="statistic kind 'xx'"):
        config_from_tables({"inputs": {"events": ["x"], "par": "p"}, "statistic": {"kind": "xx"}}, "t.toml")
    with pytest.raises(XnavError, match="--prior"):
        apply_overrides(config_from_tables({"inputs": {"events": ["x"], "par": "p"}}, "t.toml"),
                        prior="1,2,3")


def test_mismatched_pulsar(sim, tmp_path):
    par = (sim / "pulsar.par").read_text().replace("05:34:31.973", "08:35:20.611").replace(
        "+22:00:52.06", "-45:10:34.87")  # the Vela pulsar's position
    (tmp_path / "vela.par").write_text(par)
    inp = _inputs(sim)
    inp["par"] = str(tmp_path / "vela.par")
    with pytest.raises(XnavError, match="RA_OBJ/DEC_OBJ .* not of that pulsar"):
        prepare(load_config(_toml(tmp_path / "c.toml", inp)))


def test_events_outside_orbit(sim, tmp_path):
    from xnav.io.orbits import read_orbit, write_orbit_fits

    orb = read_orbit(sim / "orbit.fits")
    short = orb.sliced(orb.start, orb.start + 0.6 * (orb.stop - orb.start))
    write_orbit_fits(tmp_path / "short.fits", short)
    inp = _inputs(sim)
    inp["orbit"] = str(tmp_path / "short.fits")
    with pytest.raises(XnavError, match="covers only"):
        prepare(load_config(_toml(tmp_path / "c.toml", inp, prior=None)))


def test_cli_refuses_with_one_line(sim, tmp_path):
    cfg = _toml(tmp_path / "c.toml", _inputs(sim), "[grid]\ni_deg = [0.1, 0.5, 0.05]\n")
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "xnav", "navigate", str(cfg), "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "xnav navigate: error:" in p.stderr
    assert "does not contain the prior" in p.stderr
    assert not out.exists()


def test_navigate_cli_end_to_end(sim, tmp_path):
    """xnav navigate on the 44-minute simulation: JSON result, plots, Table-4 text."""
    import json

    from xnav.cli.navigate import main

    grid = ("[grid]\na_m = [-200, 200, 80]\ne = [-0.0018, 0.0182, 0.004]\n"
            "i_deg = [-0.5, 0.5, 0.2]\nraan_deg = [-1, 1, 0.4]\nargp_deg = [-1, 1, 0.4]\n"
            "M_deg = [-1, 1, 0.4]\n[navigation]\nbootstrap = 2\nmax_iterations = 0\n"
            "[statistic]\nn_bins = 32\n")
    prior = {"epoch": '"2017-09-05T07:59:00"', **ELEMENTS}  # the elements' own epoch
    cfg = _toml(tmp_path / "nav.toml", _inputs(sim), grid, prior=prior)
    out = tmp_path / "result.json"
    rc = main([str(cfg), "-o", str(out), "--plots", str(tmp_path / "plots"), "--no-progress"])
    res = json.loads(out.read_text())
    assert rc in (0, 1)  # 1 only if a Gaussian fit failed on this very short span
    for key in ("estimate", "prior", "deviation_from_prior", "sigma", "sigma3", "state_t0",
                "passes", "settings", "input_sha256", "engine", "per_instrument"):
        assert key in res, key
    scans = res["passes"][-1]["scans"]["combined"]
    assert [s["element"] for s in scans] == ["a", "e", "i", "raan", "argp", "M"]
    assert all(len(s["values"]) == len(s["deviations"]) >= 5 for s in scans)
    assert all(len(s["bootstrap_values"]) == 2 for s in scans)
    import hashlib
    ev = str(sim / "le_evt.fits")
    assert res["input_sha256"][ev] == hashlib.sha256(Path(ev).read_bytes()).hexdigest()
    assert (tmp_path / "plots" / "sepo_scans.png").stat().st_size > 10_000
    assert (tmp_path / "plots" / "sepo_profile.png").stat().st_size > 5_000
    assert res["engine"]["LE"]["bound_relative"] <= 1e-6


def test_grid_e_mode_key(tmp_path):
    """[grid] e_mode picks how the e range sits about the prior e (xnav.sepo.scan.Grid):
    the default clips the paper's 0.02-wide window at e = 0, mirror continues it through
    e = 0, shift adds the deviations to the prior e."""
    base = {"inputs": {"events": ["x"], "par": "p"}}
    cfg = config_from_tables(base, "t.toml")
    assert cfg.grid.e_mode == "clip"
    starts = {}
    for mode in ("clip", "mirror", "shift"):
        cfg = config_from_tables({**base, "grid": {"e_mode": mode}}, "t.toml")
        assert cfg.grid.e_mode == mode
        assert cfg.settings()["grid"]["e"]["mode"] == mode  # recorded in the outputs
        starts[mode] = cfg.grid.e_values(0.0048)[0]
    # the prior e = 0.0048 with the paper's e deviations -0.0018..+0.0182 (width 0.02)
    assert starts["clip"] == 0.0
    assert starts["mirror"] == pytest.approx(0.0048 - 0.01)
    assert starts["shift"] == pytest.approx(0.0048 - 0.0018)
    for bad in ("Clip", "wrap", 1, True):
        with pytest.raises(XnavError, match=r"t\.toml \[grid\] e_mode = .*expected one of 'clip', 'mirror', 'shift'"):
            config_from_tables({**base, "grid": {"e_mode": bad}}, "t.toml")
    # from a TOML file, beside the ranges
    cfg = load_config(_toml(tmp_path / "c.toml", {"events": ["x"], "par": "p"},
                            '[grid]\ne = [-0.0018, 0.0182, 0.001]\ne_mode = "mirror"\n'))
    assert cfg.grid.e_mode == "mirror"


def test_propagation_batch_key(tmp_path):
    """[propagation] batch picks how a scan's candidates are propagated: "exact" by
    default (recorded in the settings), "variational" on request, anything else refused
    naming the file, the key and the choices."""
    base = {"inputs": {"events": ["x"], "par": "p"}}
    cfg = config_from_tables(base, "t.toml")
    assert cfg.batch == "exact" and cfg.settings()["batch"] == "exact"
    for method in ("variational", "interpolated"):
        cfg = config_from_tables({**base, "propagation": {"batch": method}}, "t.toml")
        assert cfg.batch == method and cfg.settings()["batch"] == method
    for bad in ("Exact", "encke", 1, True):
        with pytest.raises(XnavError, match=r"t\.toml \[propagation\] batch = .*expected one "
                                            r"of 'exact', 'variational', 'interpolated'"):
            config_from_tables({**base, "propagation": {"batch": bad}}, "t.toml")


def test_navigation_engine_memory_key(sim, tmp_path):
    """[navigation] engine_memory_gb is the bytes of photon engines the Gauss-Seidel
    passes keep between scans: with room for the file's engine it is kept (resident),
    with less it is rebuilt for each scan; the estimate is the same either way. Bad
    values are refused naming the file and the key."""
    import numpy as np

    grid = ("[grid]\na_m = [-200, 200, 80]\ne = [-0.0018, 0.0182, 0.004]\n"
            "i_deg = [-0.5, 0.5, 0.2]\nraan_deg = [-1, 1, 0.4]\nargp_deg = [-1, 1, 0.4]\n"
            "M_deg = [-1, 1, 0.4]\n[statistic]\nn_bins = 32\n"
            "[navigation]\nbootstrap = 2\nmax_iterations = 1\n")
    prior = {"epoch": '"2017-09-05T07:59:00"', **ELEMENTS}
    res = {}
    for gb in (2.0, 1e-4):
        cfg = load_config(_toml(tmp_path / f"nav_{gb}.toml", _inputs(sim),
                                grid + f"engine_memory_gb = {gb}\n", prior=prior))
        assert cfg.engine_memory_gb == gb and cfg.settings()["engine_memory_gb"] == gb
        res[gb] = prepare(cfg, log=None).run()
    assert res[2.0].engine_info["LE"]["resident"] is True
    assert res[1e-4].engine_info["LE"]["resident"] is False
    np.testing.assert_array_equal(res[2.0].estimate, res[1e-4].estimate)
    base = {"inputs": {"events": ["x"], "par": "p"}}
    assert config_from_tables(base, "t.toml").engine_memory_gb == 2.0
    for bad in (0, -1.0, float("nan"), "lots"):
        with pytest.raises(XnavError, match=r"t\.toml \[navigation\] engine_memory_gb"):
            config_from_tables({**base, "navigation": {"engine_memory_gb": bad}}, "t.toml")


def test_navigation_pattern_moves_key(sim, tmp_path):
    """[navigation] pattern_moves: false by default (the paper's passes), true read from
    the file and passed to the passes (each pass then records its pattern move); anything
    but a boolean is refused naming the file and the key."""
    base = {"inputs": {"events": ["x"], "par": "p"}}
    assert config_from_tables(base, "t.toml").pattern_moves is False
    for bad in (1, "yes", 0.0):
        with pytest.raises(XnavError, match=r"t\.toml \[navigation\] pattern_moves"):
            config_from_tables({**base, "navigation": {"pattern_moves": bad}}, "t.toml")
    prior = {"epoch": '"2017-09-05T07:59:00"', **ELEMENTS}
    extra = ("[statistic]\nkind = \"z2\"\nn_harmonics = 4\n"
             "[navigation]\nbootstrap = 2\nmax_iterations = 1\npattern_moves = true\n")
    cfg = load_config(_toml(tmp_path / "pattern.toml", _inputs(sim), extra, prior=prior))
    assert cfg.pattern_moves is True and cfg.settings()["pattern_moves"] is True
    out = prepare(cfg, log=None).run()
    assert out.passes[0].pattern is not None and len(out.passes[0].pattern["t"]) >= 5


def test_interpolated_batch_gives_the_exact_batch_answer(sim, tmp_path):
    """[propagation] batch = "interpolated" on the 44-minute simulation with the paper's
    grid (21 candidates a scan): 8 propagations a scan instead of 21, every check passed,
    and the recipe's scans, estimate and errors those of the exact batch."""
    import numpy as np

    extra = "[navigation]\nbootstrap = 2\nmax_iterations = 0\n[statistic]\nn_bins = 32\n"
    prior = {"epoch": '"2017-09-05T07:59:00"', **ELEMENTS}
    out = {}
    for method in ("exact", "interpolated"):
        cfg = load_config(_toml(tmp_path / f"{method}.toml", _inputs(sim),
                                extra + f'[propagation]\nbatch = "{method}"\n', prior=prior))
        prep = prepare(cfg, log=None)
        out[method] = (prep.run(), prep.batch_stats)
    (ex, _), (it, st) = out["exact"], out["interpolated"]
    assert st.interpolated == 6 and st.exact_fallback == 0 and st.not_a_line == 0
    assert st.propagations == 6 * 8 and st.candidates == 6 * 21
    assert st.max_check_error_m < 1e-3
    # every candidate's folded significance, and so every scan, fit and bootstrap replicate
    for re_, ri in zip(ex.final.scans["combined"], it.final.scans["combined"]):
        np.testing.assert_allclose(ri.values, re_.values, rtol=1e-9, err_msg=re_.element)
        np.testing.assert_allclose(ri.boot_values, re_.boot_values, rtol=1e-9)
    ok = np.isfinite(ex.sigma)  # 44 minutes: some elements' Gaussian fits fail alike
    np.testing.assert_array_equal(np.isfinite(it.sigma), ok)
    np.testing.assert_allclose(it.estimate[ok], ex.estimate[ok], rtol=1e-12)
    np.testing.assert_allclose(it.sigma[ok], ex.sigma[ok], rtol=1e-6)
