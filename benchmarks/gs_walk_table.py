"""The Gauss-Seidel walk pass by pass, from ``table4_gauss_seidel.py`` summaries made with
its objective record: per pass, the centre's position error at t0 and the recipe's
objective there against the truth's; per run, where it ended.

    python benchmarks/gs_walk_table.py benchmarks/results/gs_walk/chi2 \\
        benchmarks/results/gs_walk/z2 benchmarks/results/gs_walk/z2_pattern

Each folder holds ``seed_NNNNN.json`` summaries (one statistic and pass rule a folder,
recorded in the summary). Markdown on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _position(elements) -> np.ndarray:
    from xnav.orbit.elements import Elements, elements_to_state

    return elements_to_state(Elements.from_array(np.asarray(elements, float)))[0]


def _label(summ: dict) -> str:
    st = summ.get("statistic", {"kind": "chi2", "n_bins": 50})
    name = (f"chi2 ({st.get('n_bins', 50)} bins)" if st["kind"] == "chi2"
            else f"Z^2_{st.get('n_harmonics')}")
    return name + (", pattern moves" if summ.get("pattern_moves") else "")


def runs(folders) -> list[dict]:
    out = []
    for folder in folders:
        for f in sorted(Path(folder).glob("seed_*.json")):
            summ = json.loads(f.read_text())
            rt = _position(summ["elements_truth"])  # the truth's position at t0, once

            def km(el, rt=rt):
                return float(np.linalg.norm(_position(el) - rt) / 1e3)
            for row, rec in summ["rows"].items():
                if "objective" not in rec:
                    continue
                obj = rec["objective"]
                passes = [(km(p["centre"]),
                           obj[f"pass_{k + 1}"] - obj["truth"], p["bootstrap"])
                          for k, p in enumerate(rec["passes"])]
                out.append({"label": _label(summ), "seed": summ["seed"], "row": row,
                            "passes": passes, "converged": rec["converged"],
                            "end_km": km(rec["estimate"]),
                            "end_objective": obj["estimate"] - obj["truth"],
                            "prior_km": km(rec["prior"]),
                            "wall_s": rec.get("wall_s"), "message": rec["message"]})
    return out


def table(rs: list[dict]) -> str:
    n = max((len(r["passes"]) for r in rs), default=0)
    head = ("| statistic, passes | seed | row | " + " | ".join(f"pass {k + 1}" for k in range(n))
            + " | answer | converged |")
    lines = ["Position error at t0 of each pass's centre (km), and the recipe's objective there "
             "minus the truth's (pass 1: the prior; a bootstrap pass marked b):", "",
             head, "|" + "---|" * (n + 5)]
    for r in rs:
        cells = [f"{km:.1f} ({dobj:+.0f}){' b' if boot else ''}" for km, dobj, boot in r["passes"]]
        cells += [""] * (n - len(cells))
        lines.append(f"| {r['label']} | {r['seed']} | {r['row']} | " + " | ".join(cells)
                     + f" | {r['end_km']:.1f} ({r['end_objective']:+.0f}) | "
                     + ("yes" if r["converged"] else "no") + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    args = ap.parse_args(argv)
    rs = runs(args.folders)
    if not rs:
        print(f"no summaries with an objective record in {', '.join(args.folders)}",
              file=sys.stderr)
        return 1
    print(table(rs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
