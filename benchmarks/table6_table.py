"""Build the paper's Table 6 at 5 days over seeds (markdown) from the per-seed summaries.

Reads ``DIR/seed_*.json`` (``benchmarks/table6_seeds.py``). Per widening of the profile
(0, 1, 5, 10 %): the recipe's semi-major-axis error (mean quoted 3 sigma, the scatter of its
deviations, the bootstrap spread) and, where run, the joint estimate's (mean quoted 3
sigma, scatter of the errors), with the bound's and the paper's changes. The trend is
measured on per-seed ratios (common random numbers: the four widenings of a seed share
their photons' random numbers), ``r_w = sigma_w / sigma_0 - 1``: mean +- its standard
error, and the number of seeds at which a change of the bound's size would be resolved at
2 sigma, ``N = (2 sd(r_w) / change_bound)^2``.

    python benchmarks/table6_table.py benchmarks/results/table6
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

WIDEN = ("0", "1", "5", "10")
#: docs/paper-reproduction.md section 5: the bound's change of the a error (joint and one
#: at a time alike, every element scales as 1/sqrt(Q)), from ``xnav crlb`` per profile
BOUND_CHANGE = {"1": 0.0125, "5": 0.0667, "10": 0.1347}
#: the paper's Table 6 (3 sigma, m) and its changes
PAPER_3SIGMA_M = {"0": 24.96, "1": 25.12, "5": 26.12, "10": 27.15}


def load(folder) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(folder).glob("seed_*.json"))]


def _ms(x):
    x = np.asarray(x, float)
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan
    sd = float(np.std(x, ddof=1)) if n > 1 else math.nan
    return float(np.mean(x)), sd, sd / math.sqrt(n) if n > 1 else math.nan


def series(summaries: list[dict], kind: str) -> dict:
    """``kind``: "recipe" or "joint". Per widening: the seeds' quoted sigmas and
    deviations (m), over the seeds where all four widenings have a result."""
    out = {w: {"sigma": [], "dev": []} for w in WIDEN}
    for s in summaries:
        rows = s.get("rows", {})
        vals = {}
        for w in WIDEN:
            r = rows.get(w)
            if r is None:
                break
            if kind == "recipe":
                ra = r["recipe_a"]
                if not ra["ok"] or not np.isfinite(ra["sigma_m"]):
                    break
                vals[w] = (ra["sigma_m"], ra["deviation_m"])
            else:
                ja = r.get("joint_a")
                if not ja or not ja["success"]:
                    break
                vals[w] = (ja["sigma_m"], ja["error_m"])
        if len(vals) == len(WIDEN):
            for w, (sg, d) in vals.items():
                out[w]["sigma"].append(sg)
                out[w]["dev"].append(d)
    return out


def trend(ser: dict) -> dict:
    """Per widening w != 0: the per-seed ratio sigma_w / sigma_0 - 1, its mean, standard
    error, sd, and the seeds needed to resolve the bound's change at 2 sigma."""
    s0 = np.asarray(ser["0"]["sigma"], float)
    out = {}
    for w in WIDEN[1:]:
        r = np.asarray(ser[w]["sigma"], float) / s0 - 1.0
        m, sd, se = _ms(r)
        need = (2.0 * sd / BOUND_CHANGE[w]) ** 2 if np.isfinite(sd) else math.nan
        out[w] = {"n": int(r.size), "mean": m, "se": se, "sd": sd, "seeds_needed": need}
    return out


def build(folder) -> str:
    summ = load(folder)
    commits = sorted({str(s.get("commit")) for s in summ})
    lines = [f"Seeds: {len(summ)} summaries in `{folder}` (code snapshot "
             f"{', '.join(c[:10] for c in commits)}).", ""]
    rec, joint = series(summ, "recipe"), series(summ, "joint")
    tr, tj = trend(rec), trend(joint)
    nr, nj = len(rec["0"]["sigma"]), len(joint["0"]["sigma"])
    lines.append(f"| widened | paper (3 sigma) | paper change | bound change | recipe (N = {nr}): "
                 "mean quoted 3 sigma (m) | recipe: 3 x scatter of the deviations (m) | recipe: "
                 "per-seed change of the quoted sigma (mean +- s.e.) | seeds to resolve the "
                 f"bound's change at 2 sigma | joint (N = {nj}): mean quoted 3 sigma (m) | "
                 "joint: per-seed change (mean +- s.e.) | joint: 3 x scatter of the errors (m) | "
                 "joint: |a error| within 1 / 2 / 3 quoted sigma (%) |")
    lines.append("|---" * 12 + "|")
    p0 = PAPER_3SIGMA_M["0"]
    for w in WIDEN:
        def q3(ser):
            m = _ms(ser[w]["sigma"])[0]
            return "-" if not np.isfinite(m) else f"{3 * m:.2f}"

        def sc3(ser):
            sd = _ms(ser[w]["dev"])[1]
            return "-" if not np.isfinite(sd) else f"{3 * sd:.1f}"

        def cover(ser):
            sg, d = np.asarray(ser[w]["sigma"], float), np.asarray(ser[w]["dev"], float)
            if sg.size == 0:
                return "-"
            return " / ".join(f"{100 * np.mean(np.abs(d) <= k * sg):.0f}" for k in (1, 2, 3))

        def ch(t):
            if w == "0" or not np.isfinite(t[w]["mean"]):
                return "-"
            return f"{100 * t[w]['mean']:+.2f} +- {100 * t[w]['se']:.2f} %"

        need = "-" if w == "0" or not np.isfinite(tr[w]["seeds_needed"]) else \
            f"{max(2, math.ceil(tr[w]['seeds_needed']))}"
        pc = "-" if w == "0" else f"{100 * (PAPER_3SIGMA_M[w] / p0 - 1):+.1f} %"
        bc = "-" if w == "0" else f"{100 * BOUND_CHANGE[w]:+.2f} %"
        lines.append(f"| {w} % | {PAPER_3SIGMA_M[w]} m | {pc} | {bc} | {q3(rec)} | {sc3(rec)} | "
                     f"{ch(tr)} | {need} | {q3(joint)} | {ch(tj)} | {sc3(joint)} | {cover(joint)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    args = ap.parse_args(argv)
    sys.stdout.write(build(args.folder))
    return 0


if __name__ == "__main__":
    sys.exit(main())
