"""Covariance of the joint estimate: the bootstrap cross-check, and the state at t0.

The analytic covariance (curvature of the log-likelihood that the statistic
approximates, and the sandwich that corrects it for strong pulses) is derived in
:mod:`xnav.joint.estimate` and computed there with the fit. This module checks it
against the photons themselves:

* :func:`bootstrap` resamples every photon with a Poisson(1) multiplicity (the
  bootstrap of a Poisson process: each replicate is another realisation of the same
  rates), recompresses the weighted photons and moves the estimate by one Newton step
  from the full-data solution with the replicate's own gradient and Hessian (no new
  propagation: the orbit is linear in the elements over a few sigma, where the second
  derivative of the orbit changes the step by ~ sigma^2 / scale, and the next Newton
  step of an already quadratic objective is far below the scatter). The scatter of the
  replicates is the bootstrap covariance.
* :func:`state_covariance` maps an element covariance to position/velocity at t0
  (``J P J^T``), and :func:`position_report` gives its principal axes and the weak axis:
  a position error is never quoted without its weak direction.
"""

from __future__ import annotations

import numpy as np

from xnav.joint import crlb
from xnav.joint.estimate import JointProblem, JointResult, _solve_pd


def bootstrap(problem: JointProblem, result: JointResult, n_boot: int,
              rng: np.random.Generator) -> dict:
    """Bootstrap replicates of the estimate; returns ``{"replicates", "covariance"}``.

    Gaussian prior terms (if any) are kept fixed in every replicate; the scatter then
    measures the photons' part only when the prior is weak.
    """
    nodes = problem.node_terms(result.orbit, result.theta)
    m = problem.stat.harmonics
    reps = np.empty((int(n_boot), problem.npar))
    for b in range(int(n_boot)):
        sets = [s.with_weights(_poisson_in_input_order(s, rng), m) for s in problem.sets]
        ev = problem.evaluate(result.theta, nodes=nodes, sets=sets)
        # the step in the fit's coordinates, mapped to the reported ones (elements)
        reps[b] = result.x + result.element_map @ _solve_pd(-ev.hess, ev.grad, 0.0)
    return {"replicates": reps, "covariance": np.cov(reps.T)}


def _poisson_in_input_order(s, rng):
    w = np.empty(s.order.size)
    w[s.order] = rng.poisson(1.0, s.order.size)
    return w


def state_covariance(elements, covariance) -> np.ndarray:
    """GCRS position/velocity covariance at t0 (m, m/s) from an element covariance."""
    from xnav.orbit.elements import Elements, jacobian_elements_to_state

    J = jacobian_elements_to_state(Elements.from_array(elements))
    return J @ np.asarray(covariance, float) @ J.T


def position_report(state_cov, directions=(), names=()) -> dict:
    """Principal axes of position and velocity and the weak axis (see xnav.joint.crlb)."""
    return {"position_axes": crlb.axes_report(state_cov[:3, :3], list(directions), list(names), "m"),
            "velocity_axes": crlb.axes_report(state_cov[3:, 3:], list(directions), list(names), "m_s"),
            "weak_axis": crlb._weak_axis(state_cov, list(directions), list(names))}


def whitened_eigenvalues(cov_test, cov_ref) -> np.ndarray:
    """Eigenvalues of ``L^-1 cov_test L^-T`` with ``cov_ref = L L^T``: all 1 if they agree,
    axis by axis (the efficiency of an estimator against a bound, or a check of a
    covariance against a scatter)."""
    d = np.sqrt(np.diag(cov_ref))
    L = np.linalg.cholesky(cov_ref / np.outer(d, d))
    X = np.linalg.solve(L, (cov_test / np.outer(d, d)))
    X = np.linalg.solve(L, X.T).T
    return np.sort(np.linalg.eigvalsh(0.5 * (X + X.T)))
