"""Batch least-squares orbit determination from position fixes.

What it does
------------
:func:`fit_orbit` estimates the GCRS state at an epoch ``t0`` (and optionally the drag
and radiation-pressure coefficients Cd, Cr) that best reproduces a series of position
fixes (a :class:`~xnav.trajectory.Trajectory` read from an SP3, FPorbit, ... file) under
the high-fidelity force model of :mod:`xnav.orbit.propagator`:

* Gauss-Newton with Levenberg-Marquardt damping on scaled columns; the partials
  d r(t_k) / d (x0, Cd, Cr) come from the propagator's variational equations (STM and
  sensitivities), linearly interpolated between its 60 s nodes when a fix falls between
  them (that only changes the convergence rate, never the solution: the residuals use
  the propagated orbit itself, quintic Hermite between nodes);
* weights 1/sigma^2 per fix (a scalar sigma or one per fix);
* outlier rejection: fixes whose 3-D residual exceeds ``outlier_k`` times the 3-D rms
  are dropped and the fit repeated (re-admitted if they later fall inside), capped;
* iterations capped: the result says whether it converged, in how many iterations,
  and why it stopped (like scipy's ``OptimizeResult``).

The covariance is the formal (H^T W H)^-1 for the sigmas given; ``covariance_scaled``
multiplies it by the reduced chi-square (use it when the sigmas are only nominal).

Why it is hand-written: the partials come from xnav's own propagator (its STM), which
no generic least-squares package can call efficiently; the solver itself is ten lines
of numpy (scaled normal equations, Cholesky with an SVD fallback).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from xnav.errors import XnavError
from xnav.orbit.propagator import ForceModel, PropagationResult, propagate
from xnav.trajectory import Trajectory

MIN_FIXES = 4
# relative cost increase treated as no change: the propagation's own float64 noise
COST_NOISE = 1e-9


@dataclass
class OrbitFit:
    """The fitted orbit and what the fit did.

    ``r0``, ``v0``: GCRS state (m, m/s) at ``t0`` (TT s since ``mjdref``); ``params``
    the names of the estimated parameters in the order of ``covariance``.
    ``rms_m``: 3-D position rms over the fixes used, sqrt(mean |r_fix - r_model|^2).
    """

    mjdref: int
    t0: float
    r0: np.ndarray
    v0: np.ndarray
    force: ForceModel
    params: tuple[str, ...]
    covariance: np.ndarray
    rms_m: float
    chi2_reduced: float
    t: np.ndarray
    residuals: np.ndarray
    used: np.ndarray
    iterations: int
    converged: bool
    message: str
    history: list = field(default_factory=list)

    @property
    def state(self) -> np.ndarray:
        return np.concatenate([self.r0, self.v0])

    @property
    def covariance_scaled(self) -> np.ndarray:
        return self.covariance * max(self.chi2_reduced, 0.0)

    @property
    def sigmas(self) -> dict:
        """1-sigma of each parameter from ``covariance_scaled`` (m, m/s, dimensionless)."""
        return dict(zip(self.params, np.sqrt(np.diag(self.covariance_scaled))))

    @property
    def n_used(self) -> int:
        return int(self.used.sum())

    def propagate(self, t_end: float, step: float = 60.0, stm: bool = False) -> PropagationResult:
        """Propagate the fitted state (with the fitted Cd, Cr) from ``t0`` to ``t_end``."""
        return propagate(self.r0, self.v0, self.mjdref, self.t0, t_end, step=step,
                         force=self.force, stm=stm)


def _interp_nodes(tn: np.ndarray, arr: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of node values ``arr`` (N, ...) at times ``t`` (exact at nodes)."""
    i = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, tn.size - 2)
    w = (t - tn[i]) / (tn[i + 1] - tn[i])
    w = w.reshape((-1,) + (1,) * (arr.ndim - 1))
    out = (1.0 - w) * arr[i] + w * arr[i + 1]
    exact = np.isclose(t, tn[i], rtol=0, atol=1e-9)
    out[exact] = arr[i[exact]]
    return out


def _model(r0, v0, mjdref, t0, t_last, tfix, force, step, fit_cd, fit_cr):
    """Propagate with the STM; positions at the fixes and their partials (N, 3, p)."""
    res = propagate(r0, v0, mjdref, t0, t_last, step=step, force=force, stm=True)
    tn = res.trajectory.t
    r_model, _ = res.sample(tfix)
    phi = _interp_nodes(tn, res.stm[:, :3, :], tfix)  # (N, 3, 6)
    cols = [phi]
    if fit_cd or fit_cr:
        sens = _interp_nodes(tn, res.sensitivity[:, :3, :], tfix)  # (N, 3, 2)
        if fit_cd:
            cols.append(sens[:, :, 0:1])
        if fit_cr:
            cols.append(sens[:, :, 1:2])
    return r_model, np.concatenate(cols, axis=2)


def _solve(H, res, w, lam):
    """Damped normal equations on unit-norm columns: returns the step and (H^T W H)^-1."""
    scale = np.sqrt(np.einsum("ij,i,ij->j", H, w, H))
    scale[scale == 0] = 1.0
    Hs = H / scale
    N = Hs.T @ (w[:, None] * Hs)
    b = Hs.T @ (w * res)
    Nd = N + lam * np.diag(np.diag(N))
    try:
        L = np.linalg.cholesky(Nd)
        ds = np.linalg.solve(L.T, np.linalg.solve(L, b))
    except np.linalg.LinAlgError:
        ds = np.linalg.lstsq(Nd, b, rcond=None)[0]
    try:
        cov_s = np.linalg.inv(N)
    except np.linalg.LinAlgError:
        cov_s = np.linalg.pinv(N)
    return ds / scale, cov_s / np.outer(scale, scale)


def fit_orbit(fixes: Trajectory, t_start: float | None = None, t_stop: float | None = None, *,
              force: ForceModel = ForceModel(), fit_cd: bool = False, fit_cr: bool = False,
              sigma_m: float | np.ndarray = 1.0, step: float = 60.0, max_iter: int = 12,
              tol_m: float = 1e-3, outlier_k: float = 5.0, max_outlier_rounds: int = 3,
              initial: tuple[np.ndarray, np.ndarray] | None = None) -> OrbitFit:
    """Fit the state at ``t_start`` (and Cd, Cr if asked) to the fixes in [t_start, t_stop].

    Times are TT seconds since ``fixes.mjdref``; defaults are the first and last fix.
    ``initial`` (r, v) defaults to the fixes' own state at ``t_start`` (their velocity or
    their Hermite interpolant). Converged means the last Gauss-Newton step moved every
    fitted position by less than ``tol_m``. ``fit_cd``/``fit_cr`` need drag/SRP switched
    on in ``force`` with an area and a mass (only the products Cd A/m, Cr A/m are
    determined).
    """
    t_all = fixes.t
    t_start = float(t_all[0] if t_start is None else t_start)
    t_stop = float(t_all[-1] if t_stop is None else t_stop)
    if t_stop <= t_start:
        raise XnavError(f"{fixes.source}: fit span must be positive (start {t_start} s, stop "
                        f"{t_stop} s TT since MJD {fixes.mjdref})")
    if t_start < t_all[0] or t_start > t_all[-1]:
        raise XnavError(f"{fixes.source}: fit start is outside the fixes ({fixes.describe_range()})")
    sel = (t_all >= t_start) & (t_all <= t_stop)
    nfix = int(sel.sum())
    if nfix < MIN_FIXES:
        raise XnavError(f"{fixes.source}: only {nfix} position fixes between the fit start and "
                        f"stop; need at least {MIN_FIXES}: lengthen the fit span")
    if fit_cd and not force.drag:
        raise XnavError("fit_cd needs drag switched on in the force model")
    if fit_cr and not force.srp:
        raise XnavError("fit_cr needs solar radiation pressure switched on in the force model")
    tfix = t_all[sel]
    rfix = fixes.r[sel]
    sigma = np.broadcast_to(np.asarray(sigma_m, dtype=np.float64), t_all.shape)[sel]
    if not np.all(np.isfinite(sigma) & (sigma > 0)):
        raise XnavError("position fix sigmas must be positive numbers (m)")
    w = np.repeat(1.0 / sigma**2, 3)
    if initial is None:
        r0, v0 = fixes.interpolate(np.array([t_start]))
        r0, v0 = r0[0], v0[0]
    else:
        r0 = np.asarray(initial[0], dtype=np.float64).reshape(3)
        v0 = np.asarray(initial[1], dtype=np.float64).reshape(3)
    names = ["x", "y", "z", "vx", "vy", "vz"] + (["cd"] if fit_cd else []) + \
        (["cr"] if fit_cr else [])
    p = len(names)
    t_last = float(tfix[-1])
    fm = force

    def evaluate(r0, v0, fm):
        rm, H = _model(r0, v0, fixes.mjdref, t_start, t_last, tfix, fm, step, fit_cd, fit_cr)
        return rfix - rm, H

    res3, H3 = evaluate(r0, v0, fm)
    used = np.ones(nfix, dtype=bool)
    lam = 0.0
    history = []
    converged = False
    message = f"not converged in {max_iter} iterations"
    it = 0
    outlier_rounds = 0
    cov = np.full((p, p), np.nan)

    def cost(res3, used):
        return float(np.sum((res3[used] / sigma[used, None]) ** 2))

    def stepped(dx, fm):
        fm_new = fm
        if fit_cd or fit_cr:
            k = 6
            cd, cr = fm.cd, fm.cr
            if fit_cd:
                cd = fm.cd + dx[k]
                k += 1
            if fit_cr:
                cr = fm.cr + dx[k]
            fm_new = replace(fm, cd=max(cd, 0.0), cr=max(cr, 0.0))
        return r0 + dx[:3], v0 + dx[3:6], fm_new

    current = cost(res3, used)
    while it < max_iter:
        it += 1
        m3 = np.repeat(used, 3)
        H = H3.reshape(-1, p)
        res = res3.ravel()
        dx, cov = _solve(H[m3], res[m3], w[m3], lam)
        move = float(np.max(np.linalg.norm((H @ dx).reshape(-1, 3)[used], axis=1)))
        if move >= tol_m:
            # LM: take the step if it lowers the cost (to within the ~1e-11 relative noise
            # of the propagation), else damp more and retry
            for _ in range(8):
                r_new, v_new, fm_new = stepped(dx, fm)
                res3_new, H3_new = evaluate(r_new, v_new, fm_new)
                new = cost(res3_new, used)
                if new <= current * (1.0 + COST_NOISE) or not np.isfinite(current):
                    break
                lam = max(1e-4, 10.0 * lam)
                dx, cov = _solve(H[m3], res[m3], w[m3], lam)
            else:
                message = ("Levenberg-Marquardt could not lower the cost: the fixes and the "
                           "force model disagree (check the frame, time scale or force model)")
                break
            lam = lam / 10.0 if lam > 1e-4 else 0.0
        else:
            r_new, v_new, fm_new = stepped(dx, fm)
            res3_new, H3_new = evaluate(r_new, v_new, fm_new)
            new = cost(res3_new, used)
        r0, v0, fm, res3, H3, current = r_new, v_new, fm_new, res3_new, H3_new, new
        rms = float(np.sqrt(np.mean(np.sum(res3[used] ** 2, axis=1))))
        history.append({"iteration": it, "rms_m": rms, "step_m": move,
                        "n_used": int(used.sum()), "damping": lam})
        if move < tol_m:
            # converged on this set of fixes: reject outliers, go on if the set changes
            norm = np.linalg.norm(res3, axis=1)
            new_used = norm <= outlier_k * rms
            if np.array_equal(new_used, used) or outlier_rounds >= max_outlier_rounds:
                converged = True
                message = f"converged: the last step moved the fitted positions by {move:.2e} m"
                break
            if new_used.sum() < MIN_FIXES:
                converged = True
                message = "converged; outlier rejection would leave too few fixes, skipped"
                break
            used = new_used
            outlier_rounds += 1
            lam = 0.0
            current = cost(res3, used)
    m3 = np.repeat(used, 3)
    _, cov = _solve(H3.reshape(-1, p)[m3], res3.ravel()[m3], w[m3], 0.0)
    rms = float(np.sqrt(np.mean(np.sum(res3[used] ** 2, axis=1))))
    dof = max(3 * int(used.sum()) - p, 1)
    return OrbitFit(mjdref=fixes.mjdref, t0=t_start, r0=r0, v0=v0, force=fm,
                    params=tuple(names), covariance=cov, rms_m=rms,
                    chi2_reduced=cost(res3, used) / dof, t=tfix, residuals=res3, used=used,
                    iterations=it, converged=converged, message=message, history=history)


def prediction_errors(fit: OrbitFit, fixes: Trajectory, t_start: float, t_stop: float,
                      step: float = 60.0) -> tuple[np.ndarray, np.ndarray, PropagationResult]:
    """3-D position error |r_model - r_fix| (m) at the fixes in [t_start, t_stop].

    One propagation from the fit epoch to ``t_stop`` (TT s since ``fixes.mjdref``, which
    must be the fit's). Returns the fix times, the errors and the propagation.
    """
    if fixes.mjdref != fit.mjdref:
        raise XnavError("prediction_errors: the fixes and the fit use different MJD references")
    sel = (fixes.t >= t_start) & (fixes.t <= t_stop)
    if not sel.any():
        raise XnavError(f"{fixes.source}: no fixes in the prediction span; the file covers "
                        f"{fixes.describe_range()}")
    res = fit.propagate(float(fixes.t[sel][-1]), step=step)
    rm, _ = res.sample(fixes.t[sel])
    return fixes.t[sel], np.linalg.norm(rm - fixes.r[sel], axis=1), res
