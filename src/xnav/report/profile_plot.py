"""Pulse-profile plot: two cycles, Poisson error bars, statistics in the corner.

Uses matplotlib's object API with the Agg canvas (no pyplot, no global state, no
display); never imported by the computation modules.
"""

from __future__ import annotations

import numpy as np


def plot_profile(profile: np.ndarray, path, *, title: str = "", htest: float | None = None,
                 chi2: float | None = None, weighted: bool = False,
                 sum_w2_per_bin: float | None = None, fmt: str = "png", dpi: int = 200) -> None:
    """Write a publication-style profile plot of ``profile`` (counts per phase bin).

    Two cycles are drawn as a step curve; error bars are Poisson (sqrt of the counts),
    or for a weighted profile sqrt(sum w^2 per bin) (the null variance). ``path`` is
    written as ``fmt`` (png, pdf, svg).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p = np.asarray(profile, dtype=float)
    nb = p.size
    if weighted and sum_w2_per_bin is not None:
        err = np.full(nb, np.sqrt(sum_w2_per_bin))
    else:
        err = np.sqrt(np.maximum(p, 0.0))
    edges = np.arange(2 * nb + 1) / nb
    centres = (np.arange(2 * nb) + 0.5) / nb
    y = np.concatenate([p, p])
    e = np.concatenate([err, err])

    fig = Figure(figsize=(6.4, 4.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.stairs(y, edges, color="black", linewidth=1.0)
    ax.errorbar(centres, y, yerr=e, fmt="none", ecolor="0.45", elinewidth=0.7, capsize=0)
    ax.axhline(p.mean(), color="0.6", linestyle=":", linewidth=0.8)
    ax.set_xlim(0.0, 2.0)
    lo = float(np.min(y - e))
    hi = float(np.max(y + e))
    pad = 0.05 * (hi - lo if hi > lo else 1.0)
    ax.set_ylim(lo - pad, hi + 5 * pad)
    ax.set_xlabel("Pulse phase (cycles)")
    ax.set_ylabel("Weighted counts per bin" if weighted else "Counts per bin")
    if title:
        ax.set_title(title, fontsize=10)
    notes = [f"{nb} bins"]
    if chi2 is not None:
        notes.append(rf"$\chi^2$ = {chi2:.1f} ({nb - 1} dof)")
    if htest is not None:
        notes.append(f"H = {htest:.1f}")
    ax.text(0.99, 0.97, "\n".join(notes), transform=ax.transAxes, ha="right", va="top",
            fontsize=8, bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    ax.tick_params(direction="in", top=True, right=True)
    fig.savefig(str(path), format=fmt, dpi=dpi)
