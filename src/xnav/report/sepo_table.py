"""Text table of a SEPO result in the layout of the paper's Table 4.

Rows per payload: "deviation" (estimate - prior, or estimate - truth when the truth is
known) and "error (3 sigma)"; columns da (m), de (1e-3), di, draan, dargp, dM (deg).
Plain text, no plotting imports.
"""

from __future__ import annotations

from xnav.sepo.scan import ELEMENTS

HEAD = ["da", "de", "di", "draan", "dargp", "dM"]
UNITS = ["m", "1e-3", "deg", "deg", "deg", "deg"]
SCALE = [1.0, 1e3, 1.0, 1.0, 1.0, 1.0]


def _row(label, what, values):
    cells = []
    for k, n in enumerate(ELEMENTS):
        v = values.get(n)
        cells.append("      -" if v is None else f"{v * SCALE[k]:9.4g}")
    return f"{label:<14}{what:<18}" + "".join(f"{c:>11}" for c in cells)


def table(result: dict, against: str = "auto") -> str:
    """The paper's Table 4 layout for ``result`` (the JSON dictionary).

    ``against``: "prior", "truth" or "auto" (truth when the result has one).
    """
    use_truth = (against == "truth") or (against == "auto" and "truth" in result)
    ref = result["truth"] if use_truth else result["prior"]
    what = "error vs truth" if use_truth else "deviation"
    lines = [
        f"{'Payload':<14}{'':<18}" + "".join(f"{h:>11}" for h in HEAD),
        f"{'':<14}{'':<18}" + "".join(f"{u:>11}" for u in UNITS),
    ]
    rows = list(result.get("per_instrument", {}).items())
    label_all = "all detectors" if len(rows) > 1 else (rows[0][0] if rows else "combined")
    for name, d in rows if len(rows) > 1 else []:
        dev = {n: d["estimate"][n] - ref[n] for n in ELEMENTS}
        lines.append(_row(name, what, dev))
        lines.append(_row("", "error (3 sigma)", d["sigma3"]))
    dev = {n: result["estimate"][n] - ref[n] for n in ELEMENTS}
    lines.append(_row(label_all, what, dev))
    lines.append(_row("", "error (3 sigma)", result["sigma3"]))
    if use_truth and "error_over_sigma" in result:
        z = result["error_over_sigma"]
        lines.append(f"{'':<14}{'error / sigma':<18}" + "".join(
            f"{'-' if z[n] is None else format(z[n], '.2f'):>11}" for n in ELEMENTS))
    st = result["state_t0"]
    lines.append("")
    lines.append("3-sigma state errors at t0 (GCRS): x, y, z = " +
                 ", ".join(f"{v / 1e3:.3f}" for v in st["sigma3_r_m"]) + " km; vx, vy, vz = " +
                 ", ".join(f"{v:.3f}" for v in st["sigma3_v_m_s"]) + " m/s")
    if "state_error_vs_truth" in result:
        import math
        dr = result["state_error_vs_truth"]["dr_m"]
        dv = result["state_error_vs_truth"]["dv_m_s"]
        lines.append(f"state error vs truth at t0: |dr| = {math.sqrt(sum(x * x for x in dr)) / 1e3:.3f} km, "
                     f"|dv| = {math.sqrt(sum(x * x for x in dv)):.3f} m/s")
    lines.append(result.get("message", ""))
    return "\n".join(lines)
