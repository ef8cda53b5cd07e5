"""How many Gauss-Seidel passes would the recipe need? The quadratic model, checked on
the measured Z^2 walks.

Near its maximum a shift-invariant statistic (Z^2) is a quadratic form in the six
elements, ``-(x - x_hat)^T H (x - x_hat) / 2``, whose shape is the information matrix:
``H`` = the inverse of the joint Cramer-Rao covariance (``benchmarks/table4_bound.py``,
the phase offset profiled out as Z^2 does, no prior as the recipe has none). One
Gauss-Seidel pass (each element in turn, a, e, i, RAAN, argp, M, moved to the optimum of
its scan with the others held) maps the centre's offset from the maximum ``d`` to ``G d``
with ``G = -(D + L)^-1 U`` (``H = L + D + U``). So:

* the passes converge geometrically at the rate of ``G``'s largest eigenvalue ``rho``
  (its eigenvector: the combination of elements that crawls);
* the moves of successive passes obey ``m_{k+1} = G m_k`` whatever ``x_hat`` is (it
  cancels in the differences): the check of the model against a measured walk
  (``benchmarks/table4_gauss_seidel.py --statistic z2:16``), with no need to know where
  the statistic's maximum is;
* the measured moves decomposed into ``G``'s modes (amplitudes fitted to the moves of
  passes 2 on, the rates from ``G``) and each mode's share of the move carried forward:
  the passes until the recipe's criterion holds (every element's one-at-a-time optimum,
  i.e. its next move, within 0.1 of its one-at-a-time sigma).

What it leaves out: the grid's half-widths (a move larger than the scan's range is cut at
it; the script prints the largest measured move against them), e >= 0, and the
statistic's departure from a quadratic tens of km from its maximum (the check of
``m_{k+1} = G m_k`` on the measured moves says how good the model is there).

    python benchmarks/gs_quadratic_model.py --bound benchmarks/results/table4/bound_LE.json \\
        --walk benchmarks/results/gs_walk/z2/seed_00001.json --row LE [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

NAMES = ("a", "e", "i", "raan", "argp", "M")
#: The paper's Table 3 half-widths (SI): the most one scan can move an element.
HALF_WIDTH = np.array([200.0, 0.01, math.radians(0.5), math.radians(1.0), math.radians(1.0),
                       math.radians(1.0)])
#: The recipe's convergence criterion: optima within this many sigma of the centre.
CRITERION_SIGMA = 0.1


def gauss_seidel_matrix(H: np.ndarray) -> np.ndarray:
    """``G`` with ``d_after_pass = G d_before`` for exact one-at-a-time line maxima."""
    L = np.tril(H)            # D + L
    U = np.triu(H, 1)
    return -np.linalg.solve(L, U)


def position_jacobian(truth: np.ndarray) -> np.ndarray:
    from xnav.orbit.elements import jacobian_elements_to_state_many

    return jacobian_elements_to_state_many(np.asarray(truth, float)[None, :])[0][:3]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bound", required=True, help="table4_bound.py JSON (no prior)")
    ap.add_argument("--walk", required=True, help="table4_gauss_seidel.py seed JSON (Z^2)")
    ap.add_argument("--row", required=True)
    ap.add_argument("--json", help="write the model's figures here")
    args = ap.parse_args(argv)

    bound = json.loads(Path(args.bound).read_text())
    if bound.get("prior_state_covariance") is not None:
        print(f"{args.bound}: a bound with a prior; the recipe has none (use the no-prior one)",
              file=sys.stderr)
        return 2
    C = np.asarray(bound["elements"]["covariance"], float)
    H = np.linalg.inv(C)
    walk = json.loads(Path(args.walk).read_text())
    stat = walk.get("statistic") or {}
    if stat.get("kind") != "z2":
        print(f"{args.walk}: statistic {stat or 'chi2'}: the model is for a shift-invariant "
              "statistic (Z^2); the binned chi-square prefers a shifted peak (paper-reproduction "
              "section 6)", file=sys.stderr)
        return 2
    if args.row not in walk.get("rows", {}):
        print(f"{args.walk}: no row {args.row!r} (rows: {', '.join(walk.get('rows', {}))})",
              file=sys.stderr)
        return 2
    row = walk["rows"][args.row]
    truth = np.asarray(walk["elements_truth"], float)
    Jr = position_jacobian(truth)
    sig1 = 1.0 / np.sqrt(np.diag(H))       # one-at-a-time sigma (offset profiled)

    G = gauss_seidel_matrix(H)
    w, V = np.linalg.eig(G)
    order = np.argsort(-np.abs(w))
    w, V = w[order], V[:, order]
    rho = float(np.abs(w[0]))
    print(f"{args.row}: Gauss-Seidel rate rho = {rho:.7f} per pass; the modes of G (the shape "
          "in one-at-a-time sigmas, largest = 1):")
    modes = []
    for j in range(6):
        if abs(w[j]) < 1e-12:
            continue
        shape = np.real(V[:, j]) / sig1
        shape /= shape[np.argmax(np.abs(shape))]
        per10 = math.log(10) / -math.log(abs(w[j])) if abs(w[j]) < 1 else math.inf
        modes.append({"eigenvalue": complex(w[j]).real, "abs": float(abs(w[j])),
                      "passes_per_factor_10": per10,
                      "shape_sigma_units": dict(zip(NAMES, map(float, shape)))})
        print(f"  |lambda| {abs(w[j]):.7f}: {per10:12.0f} passes per factor 10; "
              + ", ".join(f"{n} {v:+.3f}" for n, v in zip(NAMES, shape)))

    centres = [np.asarray(p["centre"], float) for p in row["passes"]]
    moves = [centres[j + 1] - centres[j] for j in range(len(centres) - 1)]
    print(f"  the measured walk: {len(centres)} pass centres, {len(moves)} moves between them "
          "(the answer, from a bootstrap pass, is not a pass's move)")
    print("  pass | measured move: km at t0, largest element in sigmas | model G m_prev: km, "
          "sigmas | |measured - model| / |measured| (km at t0)")
    check = []
    for j in range(1, len(moves)):
        pred = G @ moves[j - 1]
        mk = np.linalg.norm(Jr @ moves[j]) / 1e3
        pk = np.linalg.norm(Jr @ pred) / 1e3
        rel = float(np.linalg.norm(Jr @ (moves[j] - pred)) / max(np.linalg.norm(Jr @ moves[j]), 1e-9))
        ms, ps = float(np.max(np.abs(moves[j] / sig1))), float(np.max(np.abs(pred / sig1)))
        check.append({"pass": j + 1, "measured_km": mk, "model_km": pk, "measured_max_sigma": ms,
                      "model_max_sigma": ps, "relative_difference": rel})
        print(f"  {j + 1:4d} | {mk:8.3f} km, {ms:8.2f} | {pk:8.3f} km, {ps:8.2f} | {rel:.3f}")

    # the modes' amplitudes from the measured moves (passes 2 on: the first move starts at
    # the prior, tens of km out), in one-at-a-time sigmas; then each mode's share of the
    # move extrapolated at its rate: the pass from which it stays below the criterion
    use = [m / sig1 for m in moves[1:]]
    Vs = V / sig1[:, None]
    A = np.vstack([Vs @ np.diag(w ** k) for k in range(len(use))])
    y = np.concatenate(use).astype(complex)
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    fit_rel = float(np.linalg.norm(A @ c - y) / np.linalg.norm(y))
    k_last = len(use) - 1                     # the exponent of the last measured move
    per_mode = []
    print(f"  the measured moves of passes 2-{len(moves)} as modes of G (residual "
          f"{fit_rel:.3f} of the moves, in sigmas); each mode's part of the last move and "
          f"the passes until it is below {CRITERION_SIGMA} sigma:")
    n_all = 0
    for j in range(6):
        if abs(w[j]) < 1e-12:
            continue
        part = float(np.max(np.abs(np.real(Vs[:, j] * c[j] * w[j] ** k_last))))
        if part <= CRITERION_SIGMA:
            more = 0
        elif abs(w[j]) >= 1.0:
            more = math.inf
        else:
            more = math.ceil(math.log(CRITERION_SIGMA / part) / math.log(abs(w[j])))
        n_all = max(n_all, more)
        per_mode.append({"abs_eigenvalue": float(abs(w[j])), "last_move_sigma": part,
                         "passes_more": more})
        print(f"    |lambda| {abs(w[j]):.7f}: {part:10.3f} sigma at pass {len(moves)}; "
              f"{more} more passes")
    cut = max(float(np.max(np.abs(m) / HALF_WIDTH)) for m in moves)
    print(f"  the largest measured move is {cut:.3f} of the grid's half-width (the model does "
          "not cut moves at the grid)")
    print(f"  the recipe's criterion (every move < {CRITERION_SIGMA} sigma) would hold after "
          f"{n_all} more passes ({len(moves) + n_all} in all), if the statistic stayed this "
          "quadratic and the grid did not cut the moves")
    out = {"row": args.row, "bound": args.bound, "walk": args.walk, "rho": rho, "modes": modes,
           "check": check, "mode_fit_residual": fit_rel, "per_mode": per_mode,
           "largest_move_over_half_width": cut, "passes_more_to_criterion": n_all, "passes_in_all_to_criterion": len(moves) + n_all}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
