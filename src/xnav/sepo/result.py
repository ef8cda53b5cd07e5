"""The navigation result: one JSON-able dictionary, and the element -> state errors.

Contents: the prior and the estimate (elements, display units), the deviation from the
prior, 1 and 3 sigma errors per element (combined and per instrument, with the
bootstrap's direct spread as a check), the Cartesian state at t0 and its errors through
the elements -> state Jacobian (elements treated as independent, as the paper does),
every scan (deviations, values, fit, bootstrap replicates), the engine's chunking and
error bound, every setting and the sha256 of each input file.

For the report (``xnav report``), :func:`report_keys` adds the pulse profiles folded with
the prior orbit and with the solution (``profiles``), the pulsar's direction at t0
(``pulsar_direction``) and the provenance of the run (``provenance``); the joint result
(:mod:`xnav.joint.navigate`) carries the same three keys.
"""

from __future__ import annotations

import json
import math

import numpy as np

from xnav.orbit.elements import Elements, elements_to_state, jacobian_elements_to_state
from xnav.sepo.scan import DISPLAY, ELEMENTS

RESULT_VERSION = 1


def display(el) -> dict:
    return {n: float(el[k] * DISPLAY[n][1]) for k, n in enumerate(ELEMENTS)}


def state_and_errors(elements, sigma):
    """State (r m, v m/s) at t0 and its 1-sigma errors and covariance from element errors."""
    el = Elements.from_array(elements)
    r, v = elements_to_state(el)
    J = jacobian_elements_to_state(el)
    # An element whose error is unknown (its fit failed: NaN) makes every state error it
    # feeds unknown too; it is never silently counted as zero.
    s = np.asarray(sigma, dtype=np.float64)
    cov = (J * s ** 2) @ J.T
    return np.asarray(r), np.asarray(v), np.sqrt(np.diag(cov)), cov


def build_result(outcome, *, settings: dict, hashes: dict, mjdref: int, t0: float,
                 truth=None, extra: dict | None = None) -> dict:
    from xnav.time import format_epoch, to_mjd

    r, v, err, cov = state_and_errors(outcome.estimate, outcome.sigma)
    final = getattr(outcome, "final", None)
    out = {
        "xnav_result": "sepo", "version": RESULT_VERSION,
        "converged": bool(outcome.converged), "message": outcome.message,
        # element -> "lower" / "upper" / "e = 0": the final optimum sits on that grid edge
        "grid_edges": dict(getattr(outcome, "grid_edges", None) or {}),
        "epoch_t0": {"utc": format_epoch(mjdref, t0), "mjd_tt": float(to_mjd(mjdref, t0)),
                     "mjdref": int(mjdref), "t_tt_s": float(t0)},
        "units": {n: (DISPLAY[n][0] or "1") for n in ELEMENTS},
        "prior": display(outcome.prior),
        "estimate": display(outcome.estimate),
        "deviation_from_prior": display(outcome.estimate - outcome.prior),
        "sigma": display(outcome.sigma),
        "sigma3": display(3 * np.asarray(outcome.sigma)),
        "per_instrument": {},
        "state_t0": {"r_m": r.tolist(), "v_m_s": v.tolist(),
                     "sigma_r_m": err[:3].tolist(), "sigma_v_m_s": err[3:].tolist(),
                     "sigma3_r_m": (3 * err[:3]).tolist(), "sigma3_v_m_s": (3 * err[3:]).tolist(),
                     "covariance": cov.tolist(), "frame": "GCRS"},
        "engine": outcome.engine_info,
        "passes": [{"centre": display(p.centre),
                    "moves_sigma": [None if not np.isfinite(m) else float(m) for m in p.moves],
                    "scans": {name: [row.as_dict() for row in rows] for name, rows in p.scans.items()},
                    "pattern": p.pattern_dict()}
                   for p in outcome.passes],
        "settings": settings, "input_sha256": hashes,
    }
    for name, (est, sig, bsig) in outcome.per_instrument.items():
        rr, vv, ee, _ = state_and_errors(np.nan_to_num(est), sig)
        out["per_instrument"][name] = {
            "estimate": display(est), "deviation_from_prior": display(est - outcome.prior),
            "sigma": display(sig), "sigma3": display(3 * sig), "bootstrap_sigma": display(bsig),
            "sigma3_r_m": (3 * ee[:3]).tolist(), "sigma3_v_m_s": (3 * ee[3:]).tolist()}
    if final is not None:
        out["combined_bootstrap_sigma"] = display([r.bootstrap_sigma for r in final.scans["combined"]])
    if truth is not None:
        truth = np.asarray(truth, dtype=np.float64)
        rt, vt, _, _ = state_and_errors(truth, np.zeros(6))
        out["truth"] = display(truth)
        out["error_vs_truth"] = display(outcome.estimate - truth)
        out["error_over_sigma"] = {n: float((outcome.estimate[k] - truth[k]) / outcome.sigma[k])
                                   if outcome.sigma[k] > 0 else None for k, n in enumerate(ELEMENTS)}
        out["state_error_vs_truth"] = {"dr_m": (r - rt).tolist(), "dv_m_s": (v - vt).tolist()}
    if extra:
        out.update(extra)
    return out


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


def dumps(result: dict) -> str:
    return json.dumps(_clean(result), indent=1)


def provenance() -> dict:
    """Who made a result: the command line of this process (``sys.argv``, read, never
    changed), the xnav and Python versions, the platform and the time (UTC)."""
    import datetime
    import os
    import platform
    import shlex
    import sys

    from xnav import __version__

    argv = list(sys.argv)
    if argv and os.path.basename(argv[0]) == "xnav":
        argv[0] = "xnav"
    return {"command": shlex.join(argv), "cwd": os.getcwd(), "xnav_version": __version__,
            "python": platform.python_version(), "platform": platform.platform(),
            "created_utc": datetime.datetime.now(datetime.timezone.utc).strftime(
                "%Y-%m-%dT%H:%M:%SZ")}


def fold_profiles(prep, orbits: dict, n_bins: int, known: dict | None = None) -> dict:
    """Pulse profiles (counts in ``n_bins`` phase bins) of every event list of ``prep``
    (:class:`xnav.sepo.pipeline.Prepared`) folded with each orbit of ``orbits`` (label ->
    six elements at t0, SI). The prior orbit reuses ``prep.reference`` and the phases
    already computed on it; an orbit with a non-finite element is left out (and named).
    ``known``: label -> {instrument: counts} already folded (e.g. by the joint estimate
    from its compressed photons), used instead of a pass over the photons."""
    from xnav.sepo.pipeline import BLOCK
    from xnav.sepo.statistics import bin_index

    out = {"n_bins": int(n_bins), "orbits": [], "left_out": {}, "instruments": {}}
    for label, el in orbits.items():
        el = np.asarray(el, dtype=np.float64)
        if not np.all(np.isfinite(el)):
            out["left_out"][label] = "an element is not finite"
            continue
        same_as_prior = prep.reference is not None and np.array_equal(el, prep.prior)
        traj = prep.reference if same_as_prior else prep.family(el[None, :])[0]
        out["orbits"].append(label)
        for k, name in enumerate(prep.names):
            counts = np.zeros(int(n_bins), dtype=np.int64)
            given = (known or {}).get(label, {}).get(name)
            known_prior = prep.reference_profiles.get((name, int(n_bins)))
            if given is not None:
                counts += np.asarray(given, dtype=np.int64)
            elif same_as_prior and k < len(prep.phases):
                counts += np.bincount(bin_index(prep.phases[k], n_bins), minlength=n_bins)
            elif same_as_prior and known_prior is not None:
                counts += np.asarray(known_prior, dtype=np.int64)
            else:
                for tb in prep.time_blocks(k, BLOCK):
                    ph = prep.phase_of(prep.correct(traj, tb))
                    counts += np.bincount(bin_index(ph, n_bins), minlength=n_bins)
            out["instruments"].setdefault(name, {})[label] = counts.tolist()
    return out


def pulsar_direction(prep) -> dict:
    """The pulsar's name and unit direction (ICRS) at t0."""
    d = np.asarray(prep.model.direction(prep.mjdref, np.array([prep.t0])), float).reshape(3)
    return {"name": prep.model.name, "icrs": d.tolist()}


def report_keys(prep, orbits: dict, n_bins: int | None = None, known: dict | None = None) -> dict:
    """The keys the report needs beside the result: ``profiles``, ``pulsar_direction``,
    ``provenance``. ``n_bins``: the statistic's bins (default: the configuration's)."""
    n = int(n_bins if n_bins is not None else getattr(prep.cfg.statistic, "n_bins", 50) or 50)
    return {"profiles": fold_profiles(prep, orbits, n, known), "pulsar_direction": pulsar_direction(prep),
            "provenance": provenance()}
