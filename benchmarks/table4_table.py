"""Build the paper's Table 4 over seeds (markdown) from the per-seed summaries.

Reads ``DIR/seed_*.json`` (written by ``benchmarks/table4_seeds.py``) and, when present,
the Cramer-Rao bounds ``DIR/bound_<row>.json`` (no prior) and ``DIR/bound_<row>_prior.json``
(the seeds' prior) written by ``xnav crlb SCENARIO --json -o FILE``. For each row (all
detectors, LE, HE, ME) it prints, per element:

* the paper's deviation and 3-sigma error (its Table 4);
* the recipe as the paper ran it (each element scanned about the truth with the other
  five held): mean deviation with its standard error, scatter (sample standard deviation),
  mean quoted 3-sigma, and the fraction of seeds whose deviation lies inside the quoted
  3-sigma error;
* the joint estimate from the offset prior: mean error, scatter, mean quoted 3-sigma;
* the bound, joint and one at a time, 3 sigma;

and one line per row with N, the position and velocity 3-sigma at t0 (the largest
principal axis) beside the paper's 10 km / 10 m/s, the weak axis's angle to the Crab, and
the joint estimate's coverage at 1/2/3 sigma (orbit-frame 6-d chi-square, the form the fit
quotes first, and position 3-d), with the binomial 1-sigma of a coverage at the expected
level over N seeds.

    python benchmarks/table4_table.py benchmarks/results/table4 [-o table.md]
        [--gauss-seidel benchmarks/results/table4_gs]

With ``--gauss-seidel DIR`` it adds the recipe from an offset prior with its Gauss-Seidel
passes (``benchmarks/table4_gauss_seidel.py``): per row the runs, how many converged, the
passes, the position error at t0 against the quoted 3 sigma and against the same seed's
recipe at the truth, and the per-element statistics.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ELEMENTS = ("a", "e", "i", "raan", "argp", "M")
#: display unit and factor from SI (m, 1, rad)
DISPLAY = {"a": ("m", 1.0), "e": ("1e-3", 1e3), "i": ("deg", 180.0 / math.pi),
           "raan": ("deg", 180.0 / math.pi), "argp": ("deg", 180.0 / math.pi),
           "M": ("deg", 180.0 / math.pi)}
ROW_ORDER = ("all", "LE", "HE", "ME")
ROW_LABEL = {"all": "all detectors", "LE": "LE", "ME": "ME", "HE": "HE"}
#: the paper's Table 4 (deviation, 3-sigma error) in display units; columns a, e, i,
#: RAAN, argp, M (its caption: Delta-omega is the RAAN, Delta-Omega the argument of
#: perigee, Delta-w the mean anomaly)
PAPER = {
    "LE": ((7.02, -0.38, 0.01, 0.01, 0.003, 0.003), (11.75, 1.03, 0.02, 0.06, 0.09, 0.09)),
    "ME": ((3.07, -0.11, 0.005, 0.01, 0.007, 0.006), (16.44, 1.28, 0.03, 0.064, 0.11, 0.11)),
    "HE": ((4.89, -0.58, 0.006, 0.009, 0.002, 0.002), (7.58, 0.59, 0.01, 0.03, 0.05, 0.05)),
    "all": ((5.25, -0.50, 0.007, 0.01, 0.002, 0.002), (6.40, 0.52, 0.01, 0.03, 0.04, 0.04)),
}
#: Gaussian probabilities of 1, 2, 3 sigma
LEVELS = {1: 0.682689492, 2: 0.954499736, 3: 0.997300204}


def chi2_quantile(p: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(p, dof))


def wrap(x: np.ndarray) -> np.ndarray:
    """Angle differences into (-pi, pi]."""
    return (np.asarray(x, float) + math.pi) % (2.0 * math.pi) - math.pi


def load(folder) -> list[dict]:
    out = []
    for p in sorted(Path(folder).glob("seed_*.json")):
        out.append(json.loads(p.read_text()))
    return out


def _mean_sd(x: np.ndarray):
    x = np.asarray(x, float)
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(x))
    sd = float(np.std(x, ddof=1)) if n > 1 else math.nan
    return m, sd, sd / math.sqrt(n) if n > 1 else math.nan


def _state_figures(err, cov) -> tuple[float, float, float, float]:
    """A state error (6) and covariance (6x6) at t0: |position error| (m), |velocity
    error| (m/s), and the 3-sigma largest principal axes of position and velocity."""
    err, cov = np.asarray(err, float), np.asarray(cov, float)
    return (float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])),
            3.0 * math.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]))),
            3.0 * math.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]))))


def _element_stats(dev: np.ndarray, sig: np.ndarray, edges: dict) -> dict:
    """Per element over the runs (rows of ``dev``, ``sig``: (N, 6), SI): deviation mean,
    standard error, scatter, mean quoted 3 sigma, runs inside the quoted 3 sigma, and
    ``edges[element]`` (runs whose optimum sits on a grid edge)."""
    out = {}
    for k, el in enumerate(ELEMENTS):
        m, sd, se = _mean_sd(dev[:, k])
        out[el] = {"mean": m, "se": se, "scatter": sd,
                   "quoted3": float(np.mean(3.0 * sig[:, k])) if dev.size else math.nan,
                   "inside3": int(np.sum(np.abs(dev[:, k]) <= 3.0 * sig[:, k])),
                   "grid_edge": edges[el]}
    return out


def recipe_stats(summaries: list[dict], row: str) -> dict:
    """Per element over the seeds whose recipe ran (all six fits ok): deviation mean,
    its standard error, scatter, mean quoted 3 sigma, fraction inside the quoted 3 sigma
    (SI units); the position/velocity 3-sigma at t0 (largest axis of the element sigmas
    mapped to the state as independent) and the position error."""
    dev, sig, pos_err, vel_err, pos3, vel3, n_fail = [], [], [], [], [], [], 0
    edges = {el: 0 for el in ELEMENTS}
    for s in summaries:
        rec = (s.get("recipe") or {}).get(row)
        if not rec:
            continue
        els = rec["elements"]
        if not all(e["ok"] and e["deviation"] is not None and np.isfinite(e["sigma"])
                   for e in els):
            n_fail += 1
            continue
        for e in els:
            edges[e["element"]] += e.get("grid_edge") is not None
        dev.append([e["deviation"] for e in els])
        sig.append([e["sigma"] for e in els])
        if "state_covariance" in rec:
            pe, ve, p3, v3 = _state_figures(rec["state_error"], rec["state_covariance"])
            pos_err.append(pe)
            vel_err.append(ve)
            pos3.append(p3)
            vel3.append(v3)
    dev, sig = np.array(dev, float).reshape(-1, 6), np.array(sig, float).reshape(-1, 6)
    out = {"n": int(dev.shape[0]), "n_failed": n_fail,
           "elements": _element_stats(dev, sig, edges)}
    out["position_error_m"] = pos_err
    out["velocity_error_m_s"] = vel_err
    out["position3_m"] = float(np.mean(pos3)) if pos3 else math.nan
    out["velocity3_m_s"] = float(np.mean(vel3)) if vel3 else math.nan
    return out


def joint_stats(summaries: list[dict], row: str) -> dict:
    """Per element over the converged joint fits: error mean, standard error, scatter,
    mean quoted 3 sigma; coverage counts of the orbit-frame (6-d) and position (3-d)
    chi-squares at 1/2/3 sigma; position/velocity 3 sigma (largest axis) and the weak
    axis's angle to the pulsar."""
    err, sig, frame, pos, perr, verr, pos3, vel3, ang = ([] for _ in range(9))
    n_run = 0
    for s in summaries:
        j = (s.get("joint") or {}).get(row)
        if not j:
            continue
        n_run += 1
        if not j.get("success"):
            continue
        x = np.asarray(j["elements_estimate"], float)[:6]
        t = np.asarray(s["elements_truth"], float)[:6]
        d = x - t
        d[2:] = wrap(d[2:])
        err.append(d)
        sig.append(np.sqrt(np.diag(np.asarray(j["element_covariance"], float))[:6]))
        frame.append(float(j["chi2_orbit_frame"]))
        pos.append(float(j["chi2_position"]))
        pe, ve, p3, v3 = _state_figures(j["state_error"], j["state_covariance"])
        perr.append(pe)
        verr.append(ve)
        pos3.append(p3)
        vel3.append(v3)
        a = (j.get("weak_axis") or {}).get("angle_to_pulsar_deg") or {}
        if a:
            ang.append(float(next(iter(a.values()))))
    err, sig = np.array(err, float).reshape(-1, 6), np.array(sig, float).reshape(-1, 6)
    n = int(err.shape[0])
    out = {"n": n, "n_run": n_run, "elements": {}}
    for k, el in enumerate(ELEMENTS):
        m, sd, se = _mean_sd(err[:, k])
        out["elements"][el] = {"mean": m, "se": se, "scatter": sd,
                               "quoted3": float(np.mean(3.0 * sig[:, k])) if n else math.nan}
    cov = {}
    for name, values, dof in (("orbit_frame", frame, 6), ("position", pos, 3)):
        v = np.asarray(values, float)
        cov[name] = {k: int(np.sum(v <= chi2_quantile(p, dof))) for k, p in LEVELS.items()}
    out["coverage"] = cov
    out["position_error_m"] = perr
    out["velocity_error_m_s"] = verr
    out["position3_m"] = float(np.mean(pos3)) if pos3 else math.nan
    out["velocity3_m_s"] = float(np.mean(vel3)) if vel3 else math.nan
    out["weak_axis_angle_deg"] = float(np.mean(ang)) if ang else math.nan
    return out


def bound_stats(path) -> dict | None:
    p = Path(path)
    if not p.exists():
        return None
    b = json.loads(p.read_text())
    cov = np.asarray(b["state_t0"]["covariance"], float)
    wa = b["state_t0"]["weak_axis"]
    return {"joint3": 3.0 * np.asarray(b["elements"]["joint_sigma"], float),
            "one3": 3.0 * np.asarray(b["elements"]["one_at_a_time_sigma"], float),
            "position3_m": 3.0 * math.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]))),
            "velocity3_m_s": 3.0 * math.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]))),
            "weak_axis_angle_deg": float(next(iter(wa["angle_to_pulsar_deg"].values()))),
            "weak_axis_direction": wa.get("direction")}


def weak_axis_errors(summaries: list[dict], row: str, direction) -> tuple[list, list]:
    """Signed position errors at t0 along ``direction`` (the bound's weak axis, a unit
    vector): the converged joint estimates' and their priors' (m)."""
    w = np.asarray(direction, float)
    est, pri = [], []
    for s in summaries:
        j = (s.get("joint") or {}).get(row)
        if not j or not j.get("success"):
            continue
        err = np.asarray(j["state_error"], float)
        truth = np.asarray(j["estimate_state"], float) - err
        est.append(float(err[:3] @ w))
        pri.append(float((np.asarray(j["prior_state"], float)[:3] - truth[:3]) @ w))
    return est, pri


def _f(x: float, el: str | None = None, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    v = x * (DISPLAY[el][1] if el else 1.0)
    return f"{v:.{digits}g}"


def _cov(k: int, n: int, level: int) -> str:
    if n == 0:
        return "-"
    return f"{100.0 * k / n:.0f}"


def row_block(summaries: list[dict], row: str, folder) -> list[str]:
    r = recipe_stats(summaries, row)
    j = joint_stats(summaries, row)
    b0 = bound_stats(Path(folder) / f"bound_{row}.json")
    bp = bound_stats(Path(folder) / f"bound_{row}_prior.json")
    pdev, p3 = PAPER[row]
    head = "| " + ROW_LABEL[row] + " | " + " | ".join(
        f"{el} ({DISPLAY[el][0]})" for el in ELEMENTS) + " |"
    lines = [head, "|---" * 7 + "|"]

    def line(label, vals):
        lines.append(f"| {label} | " + " | ".join(vals) + " |")

    line("paper: deviation", [f"{v:g}" for v in pdev])
    line("paper: error (3 sigma)", [f"{v:g}" for v in p3])
    nr = r["n"]
    fail = f", {r['n_failed']} with a failed fit left out" if r["n_failed"] else ""
    line(f"recipe (N = {nr}{fail}): mean deviation +- s.e.",
         [f"{_f(r['elements'][el]['mean'], el)} +- {_f(r['elements'][el]['se'], el, 2)}"
          for el in ELEMENTS])
    line("recipe: scatter (1 sigma)", [_f(r["elements"][el]["scatter"], el) for el in ELEMENTS])
    line("recipe: mean quoted error (3 sigma)",
         [_f(r["elements"][el]["quoted3"], el) for el in ELEMENTS])
    line("recipe: inside its quoted 3 sigma",
         [f"{r['elements'][el]['inside3']}/{nr}" for el in ELEMENTS])
    line("recipe: optimum on a grid edge or at e = 0",
         [f"{r['elements'][el]['grid_edge']}/{nr}" for el in ELEMENTS])
    nj = j["n"]
    notconv = f", {j['n_run'] - nj} not converged left out" if j["n_run"] > nj else ""
    line(f"joint (N = {nj}{notconv}): mean error +- s.e.",
         [f"{_f(j['elements'][el]['mean'], el)} +- {_f(j['elements'][el]['se'], el, 2)}"
          for el in ELEMENTS])
    line("joint: scatter (1 sigma)", [_f(j["elements"][el]["scatter"], el) for el in ELEMENTS])
    line("joint: mean quoted error (3 sigma)",
         [_f(j["elements"][el]["quoted3"], el) for el in ELEMENTS])
    for lab, b in (("bound, joint, no prior (3 sigma)", b0),
                   ("bound, joint, the seeds' prior (3 sigma)", bp)):
        if b is not None:
            line(lab, [_f(v, el) for v, el in zip(b["joint3"], ELEMENTS)])
    if b0 is not None:
        line("bound, one at a time (3 sigma)", [_f(v, el) for v, el in zip(b0["one3"], ELEMENTS)])
    return lines


def summary_lines(summaries: list[dict], folder) -> list[str]:
    lines = ["| row | N recipe | N joint | recipe: position error at t0, median (km) | recipe: "
             "quoted position / velocity 3 sigma, largest axis (km, m/s) | joint: position "
             "error, median (km) | joint: quoted position / velocity 3 sigma (km, m/s) | bound "
             "position / velocity 3 sigma (km, m/s): no prior; the seeds' prior | weak axis "
             "to the Crab (deg): joint / bound | joint coverage 1/2/3 sigma, orbit frame 6-d "
             "(%) | joint coverage 1/2/3 sigma, position 3-d (%) | joint (prior): signed "
             "error along the bound's weak axis, mean +- s.e. (km) | paper |",
             "|---" * 13 + "|"]
    for row in ROW_ORDER:
        r = recipe_stats(summaries, row)
        j = joint_stats(summaries, row)
        if r["n"] == 0 and j["n_run"] == 0:
            continue
        b0 = bound_stats(Path(folder) / f"bound_{row}.json")
        bp = bound_stats(Path(folder) / f"bound_{row}_prior.json")

        def med(x):
            return f"{np.median(x) / 1e3:.2f}" if len(x) else "-"

        def pv(p, v):
            return "-" if not np.isfinite(p) else f"{p / 1e3:.2f} / {v:.2f}"

        bound = "; ".join(f"{lab} {pv(b['position3_m'], b['velocity3_m_s'])}" if b else f"{lab} -"
                          for lab, b in (("no prior", b0), ("prior", bp)))
        n = j["n"]
        covs = []
        for name in ("orbit_frame", "position"):
            covs.append(", ".join(_cov(j["coverage"][name][k], n, k) for k in LEVELS))
        ang = f"{j['weak_axis_angle_deg']:.0f} / " + (f"{b0['weak_axis_angle_deg']:.0f}" if b0 else "-")
        wk = "-"
        if b0 is not None and b0.get("weak_axis_direction") is not None:
            e, pr = weak_axis_errors(summaries, row, b0["weak_axis_direction"])
            if len(e) > 1:
                me, _, se = _mean_sd(e)
                mp, _, sp = _mean_sd(pr)
                wk = f"{me / 1e3:+.2f} +- {se / 1e3:.2f} ({mp / 1e3:+.2f} +- {sp / 1e3:.2f})"
        lines.append(f"| {ROW_LABEL[row]} | {r['n']} | {n} of {j['n_run']} | "
                     f"{med(r['position_error_m'])} | {pv(r['position3_m'], r['velocity3_m_s'])} | "
                     f"{med(j['position_error_m'])} | {pv(j['position3_m'], j['velocity3_m_s'])} | "
                     f"{bound} | {ang} | {covs[0]} | {covs[1]} | {wk} | "
                     + ("10 km / 10 m/s (3 sigma)" if row == "all" else "-") + " |")
    ns = sorted({int(s['seed']) for s in summaries if s.get('joint')})
    binom = ", ".join(f"{100 * math.sqrt(p * (1 - p) / max(1, len(ns))):.1f}"
                      for p in LEVELS.values())
    lines.append("")
    lines.append(f"Expected coverage 68.3 / 95.4 / 99.7 %; binomial 1-sigma of a coverage at "
                 f"those levels over {len(ns)} seeds: {binom} %.")
    return lines


def gauss_seidel_stats(gs: list[dict], row: str, truth_recipe: dict | None = None) -> dict:
    """The recipe from an offset prior (``benchmarks/table4_gauss_seidel.py``), per row:
    runs, converged runs, passes, per-element deviation statistics over the runs that
    gave six finite sigmas, the position/velocity error at t0 and the quoted 3 sigma
    (largest axis, the six sigmas independent), the prior's position offset at t0, and,
    with ``truth_recipe`` (seed -> the same seed's recipe-at-truth position error, m), the
    paired change of the position error."""
    from xnav.orbit.elements import Elements, elements_to_state

    dev, sig, perr, verr, pos3, vel3, prior_off, passes, paired, walk = ([] for _ in range(10))
    n_run = n_conv = n_failed = 0
    edges = {el: 0 for el in ELEMENTS}
    for s in gs:
        rec = (s.get("rows") or {}).get(row)
        if not rec:
            continue
        n_run += 1
        if "failed" in rec:
            n_failed += 1
            continue
        n_conv += bool(rec["converged"])
        walking = [q for q in rec.get("passes") or [] if not q.get("bootstrap")]
        passes.append(len(walking) if walking else int(rec["n_passes"]))
        rt, _ = elements_to_state(Elements.from_array(np.asarray(s["elements_truth"], float)))

        def off(el):  # the position offset at t0 of elements ``el`` from the truth (m)
            return float(np.linalg.norm(
                elements_to_state(Elements.from_array(np.asarray(el, float)))[0] - rt))

        # the centre's position error at t0 at the start of each walking pass
        walk.append([off(q["centre"]) for q in walking])
        prior_off.append(off(rec["prior"]))
        for el in rec.get("grid_edges") or {}:
            edges[el] += 1
        d, sg = np.asarray(rec["deviation"], float), np.asarray(rec["sigma"], float)
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(sg))):
            continue
        dev.append(d)
        sig.append(sg)
        pe, ve, p3, v3 = _state_figures(rec["state_error"], rec["state_covariance"])
        perr.append(pe)
        verr.append(ve)
        pos3.append(p3)
        vel3.append(v3)
        if truth_recipe and int(s["seed"]) in truth_recipe:
            paired.append(perr[-1] - truth_recipe[int(s["seed"])])
    dev, sig = np.array(dev, float).reshape(-1, 6), np.array(sig, float).reshape(-1, 6)
    out = {"n_run": n_run, "n_converged": n_conv, "n_failed": n_failed, "n": int(dev.shape[0]),
           "passes": passes, "walk_position_error_m": walk,
           "elements": _element_stats(dev, sig, edges), "position_error_m": perr,
           "velocity_error_m_s": verr, "prior_offset_m": prior_off, "paired_change_m": paired,
           "position3_m": float(np.mean(pos3)) if pos3 else math.nan,
           "velocity3_m_s": float(np.mean(vel3)) if vel3 else math.nan}
    return out


def load_gauss_seidel(folders: str) -> list[dict]:
    """The summaries of ``table4_gauss_seidel.py`` in one or more folders (comma-separated:
    processes that ran different rows of the same seeds), merged per seed."""
    by_seed: dict = {}
    for folder in str(folders).split(","):
        for p in sorted(Path(folder).glob("seed_*.json")):
            s = json.loads(p.read_text())
            have = by_seed.setdefault(int(s["seed"]), s)
            if have is not s:
                for row, rec in s["rows"].items():
                    have["rows"].setdefault(row, rec)
    return [by_seed[k] for k in sorted(by_seed)]


def gauss_seidel_lines(gs: list[dict], summaries: list[dict]) -> list[str]:
    """Markdown: one summary line per row, then per row its element statistics."""
    lines = ["| row | runs | converged (8 passes) | Gauss-Seidel passes, median (range) | prior offset at t0, "
             "median (km) | position error at t0, median (range) (km) | quoted position / "
             "velocity 3 sigma, largest axis (km, m/s) | error beyond the quoted 3 sigma "
             "(largest axis) | change of the error from the recipe at the truth, same seed, "
             "median (km) | paper |", "|---" * 10 + "|"]
    blocks, walk_lines = [], []
    for row in ROW_ORDER:
        at_truth = {}
        for s in summaries:
            rec = (s.get("recipe") or {}).get(row)
            if rec and "state_error" in rec:
                at_truth[int(s["seed"])] = float(np.linalg.norm(np.asarray(rec["state_error"])[:3]))
        g = gauss_seidel_stats(gs, row, at_truth)
        if g["n_run"] == 0:
            continue
        pe = np.asarray(g["position_error_m"]) / 1e3
        beyond = sum(e > g["position3_m"] / 1e3 for e in pe) if pe.size else 0
        rng = f"{np.median(pe):.2f} ({pe.min():.2f}-{pe.max():.2f})" if pe.size else "-"
        ps = g["passes"]
        lines.append(
            f"| {ROW_LABEL[row]} | {g['n_run']}" + (f" ({g['n_failed']} failed)" if g["n_failed"] else "")
            + f" | {g['n_converged']} of {g['n_run'] - g['n_failed']} | "
            + (f"{np.median(ps):.0f} ({min(ps)}-{max(ps)})" if ps else "-") + " | "
            + (f"{np.median(g['prior_offset_m']) / 1e3:.1f}" if g["prior_offset_m"] else "-")
            + f" | {rng} | "
            + ("-" if not np.isfinite(g["position3_m"]) else
               f"{g['position3_m'] / 1e3:.2f} / {g['velocity3_m_s']:.2f}")
            + f" | {beyond} of {pe.size} | "
            + (f"{np.median(g['paired_change_m']) / 1e3:+.2f}" if g["paired_change_m"] else "-")
            + " | " + ("10 km / 10 m/s (3 sigma)" if row == "all" else "-") + " |")
        walks = [w for w in g["walk_position_error_m"] if w]
        if walks:
            m = min(len(w) for w in walks)
            med = np.median(np.array([w[:m] for w in walks]), axis=0) / 1e3
            walk_lines.append(f"| {ROW_LABEL[row]} | {len(walks)} | "
                              + " | ".join(f"{x:.1f}" for x in med) + " |")
        pdev, p3 = PAPER[row]
        b = ["", "| " + ROW_LABEL[row] + ", from an offset prior | " + " | ".join(
            f"{el} ({DISPLAY[el][0]})" for el in ELEMENTS) + " |", "|---" * 7 + "|"]

        def line(label, vals):
            b.append(f"| {label} | " + " | ".join(vals) + " |")

        line("paper: deviation", [f"{v:g}" for v in pdev])
        line("paper: error (3 sigma)", [f"{v:g}" for v in p3])
        n = g["n"]
        line(f"recipe, Gauss-Seidel (N = {n}): mean deviation +- s.e.",
             [f"{_f(g['elements'][el]['mean'], el)} +- {_f(g['elements'][el]['se'], el, 2)}"
              for el in ELEMENTS])
        line("scatter (1 sigma)", [_f(g["elements"][el]["scatter"], el) for el in ELEMENTS])
        line("mean quoted error (3 sigma)", [_f(g["elements"][el]["quoted3"], el) for el in ELEMENTS])
        line("inside its quoted 3 sigma", [f"{g['elements'][el]['inside3']}/{n}" for el in ELEMENTS])
        line("optimum on a grid edge or at e = 0",
             [f"{g['elements'][el]['grid_edge']}/{g['n_run']}" for el in ELEMENTS])
        blocks += b
    if walk_lines:
        n = max(line.count("|") for line in walk_lines) - 3
        walk_lines = (["", "The centre's position error at t0 at the start of each Gauss-Seidel pass "
                       "(pass 1: the prior), median over the runs (km):", "",
                       "| row | runs | " + " | ".join(f"pass {k + 1}" for k in range(n)) + " |",
                       "|---" * (n + 2) + "|"] + walk_lines)
    return lines + walk_lines + blocks


def build(folder, gauss_seidel=None) -> str:
    summaries = load(folder)
    commits = sorted({str(s.get("commit")) for s in summaries})
    out = [f"Seeds: {len(summaries)} summaries in `{folder}` (code snapshot "
           f"{', '.join(c[:10] for c in commits)}).", ""]
    out += summary_lines(summaries, folder)
    for row in ROW_ORDER:
        if not any((s.get("joint") or {}).get(row) or (s.get("recipe") or {}).get(row)
                   for s in summaries):
            continue
        out += [""] + row_block(summaries, row, folder)
    if gauss_seidel:
        gs = load_gauss_seidel(gauss_seidel)
        commits = sorted({str(s.get("commit")) for s in gs})
        out += ["", f"The recipe from an offset prior: {len(gs)} summaries in `{gauss_seidel}` "
                f"(code snapshot {', '.join(c[:10] for c in commits)}).", ""]
        out += gauss_seidel_lines(gs, summaries)
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("-o", "--output")
    ap.add_argument("--gauss-seidel", metavar="DIR[,DIR]",
                    help="also the recipe from an offset prior (table4_gauss_seidel.py's "
                         "summaries; several folders are merged per seed)")
    args = ap.parse_args(argv)
    text = build(args.folder, args.gauss_seidel)
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
