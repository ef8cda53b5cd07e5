"""Prior orbit information for the joint fit: from ``xnav fit-orbit`` output, or given.

``xnav fit-orbit ... --json -o FIT.json`` writes the fitted GCRS state at the start of
its fit span and, under ``"covariance"``, the scaled formal covariance of every fitted
parameter (x, y, z, vx, vy, vz and Cd, Cr when fitted). :func:`prior_from_fit` moves that
state and covariance to the navigation epoch with the propagator's state transition
matrix and the Cd/Cr sensitivities (linear covariance propagation,
``P(t) = [Phi S] P0 [Phi S]^T``) under the fit's own force model (its ``force_model``, fitted Cd and Cr included), and returns an
:class:`xnav.joint.estimate.Prior`.

The formal covariance of a fit to precise fixes knows nothing of force-model error
(Sentinel-3A: 1.5 m rms fit, 129 m after 5 days of prediction against a formal sigma of
metres), so the caller states how much to trust it: ``inflate`` multiplies every sigma,
and ``floor_position_m`` / ``floor_velocity_m_s`` add an isotropic variance (the
prediction error the user expects at the epoch). Both are reported with the prior.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from xnav.errors import XnavError
from xnav.joint.estimate import Prior

STATE_PARAMS = ("x", "y", "z", "vx", "vy", "vz")


def _load(source) -> tuple[dict, str]:
    if isinstance(source, dict):
        return source, "fit-orbit result"
    path = Path(source)
    try:
        return json.loads(path.read_text()), str(path)
    except FileNotFoundError:
        raise XnavError(f"{path}: no such file (a JSON written by xnav fit-orbit --json -o)") from None
    except json.JSONDecodeError as exc:
        raise XnavError(f"{path}: not JSON ({exc.msg} at line {exc.lineno}): expected the "
                        "output of xnav fit-orbit --json") from None


def prior_from_fit(source, mjdref: int, epoch: float, *, inflate: float = 1.0,
                   floor_position_m: float = 0.0, floor_velocity_m_s: float = 0.0,
                   force=None, step: float = 60.0) -> tuple[Prior, dict]:
    """(Prior at ``epoch`` (TT s since ``mjdref``), a report dict) from fit-orbit output.

    ``force``: the force model to propagate with (default: the fit's own, its
    ``force_model`` with the fitted Cd and Cr).
    """
    from xnav.orbit.propagator import propagate

    data, where = _load(source)
    st = data.get("state_gcrs")
    cov = data.get("covariance")
    if not isinstance(st, dict) or not all(k in st for k in ("mjdref_tt", "t_tt_s", "r_m", "v_m_s")):
        raise XnavError(f"{where}: no 'state_gcrs' with mjdref_tt, t_tt_s, r_m, v_m_s: "
                        "expected the JSON of xnav fit-orbit --json")
    if not isinstance(cov, dict) or "params" not in cov or "matrix" not in cov:
        raise XnavError(f"{where}: no 'covariance' (params, matrix): written by xnav fit-orbit "
                        "from this version on; rerun fit-orbit")
    if not (inflate > 0 and floor_position_m >= 0 and floor_velocity_m_s >= 0):
        raise XnavError(f"prior from {where}: inflate must be positive and floors not negative")
    params = [str(p) for p in cov["params"]]
    P0 = np.asarray(cov["matrix"], float)
    if P0.shape != (len(params), len(params)) or tuple(params[:6]) != STATE_PARAMS:
        raise XnavError(f"{where}: covariance: expected a square matrix over "
                        f"{', '.join(STATE_PARAMS)}[, cd, cr]; got {params} and shape {P0.shape}")
    if not np.all(np.isfinite(P0)) or np.any(np.diag(P0) < 0):
        raise XnavError(f"{where}: covariance has non-finite or negative variances")
    r0 = np.asarray(st["r_m"], float)
    v0 = np.asarray(st["v_m_s"], float)
    m_fit, t_fit = int(st["mjdref_tt"]), float(st["t_tt_s"])
    t_fit_local = t_fit + (m_fit - int(mjdref)) * 86400.0
    if force is None:
        force = _force_from_fit(data, where)
    extra = params[6:]
    if t_fit_local == float(epoch):
        x = np.concatenate([r0, v0])
        M = np.hstack([np.eye(6), np.zeros((6, len(extra)))])
    else:
        res = propagate(r0, v0, int(mjdref), t_fit_local, float(epoch), step=step, force=force,
                        stm=True)
        k = -1 if float(epoch) > t_fit_local else 0
        tr = res.trajectory
        x = np.concatenate([tr.r[k], tr.v[k]])
        cols = [res.stm[k]]
        for name in extra:
            if res.sensitivity is None:
                raise XnavError(f"{where}: {name} was fitted but the propagation gives no "
                                "sensitivity to it")
            cols.append(res.sensitivity[k][:, [("cd", "cr").index(name)]])
        M = np.hstack(cols)
    P = M @ P0 @ M.T * float(inflate) ** 2
    P = P + np.diag([floor_position_m ** 2] * 3 + [floor_velocity_m_s ** 2] * 3)
    if np.any(np.linalg.eigvalsh(0.5 * (P + P.T)) <= 0):
        raise XnavError(f"{where}: the covariance at the epoch is not positive definite (a fit "
                        "to exact fixes has zero scaled covariance): give --prior-floor")
    report = {"source": where, "fit_epoch_tt": {"mjdref": m_fit, "t_s": t_fit},
              "propagated_s": float(epoch) - t_fit_local, "inflate": float(inflate),
              "floor_position_m": float(floor_position_m),
              "floor_velocity_m_s": float(floor_velocity_m_s), "params": params,
              "sigma_position_m": np.sqrt(np.diag(P)[:3]).tolist(),
              "sigma_velocity_m_s": np.sqrt(np.diag(P)[3:]).tolist()}
    return Prior(x, P), report


def _force_from_fit(data: dict, where: str):
    """The fit's ForceModel from its JSON ``force_model`` (the fitted Cd and Cr included)."""
    import dataclasses

    from xnav.orbit.propagator import ForceModel

    fm = data.get("force_model")
    if not isinstance(fm, dict):
        raise XnavError(f"{where}: no 'force_model': written by xnav fit-orbit from this "
                        "version on; rerun fit-orbit or pass the force model")
    known = {f.name for f in dataclasses.fields(ForceModel)}
    force = ForceModel(**{k: v for k, v in fm.items() if k in known})
    force.validate(f"{where}: force_model")
    return force
