"""``xnav demo`` (first version): fold the real RXTE PSR B1509-58 data and print the result.

Runs the whole photon timing chain (event and orbit readers, barycentric correction,
par-file phase, folding statistics) on the RXTE PCA observation kept in
``shared/data/rxte_b1509`` beside the repository. The folder is looked for, in order, in
``$XNAV_SHARED_DATA`` (the ``data`` folder itself or the ``shared`` folder above it),
``./shared/data`` and ``../shared/data`` relative to the current directory, and
``../shared/data`` relative to the repository (or installed package). Without it the
command says what it needs and exits with status 2. It will be replaced by a
navigation demo once the navigator exists.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

from xnav.cli.common import command, parser
from xnav.errors import XnavError

FOLDER = "rxte_b1509"
FILES = {"events": "B1509_RXTE_short.fits", "orbit": "FPorbit_Day6223",
         "par": "J1513-5908_PKS_alldata_white.par"}


def candidate_folders(env=None, cwd=None) -> list[Path]:
    """Where the shared data folder may be, most specific first."""
    env = os.environ if env is None else env
    cwd = Path.cwd() if cwd is None else Path(cwd)
    out = []
    if env.get("XNAV_SHARED_DATA"):
        base = Path(env["XNAV_SHARED_DATA"]).expanduser()
        out += [base, base / "data"]
    out += [cwd / "shared" / "data", cwd / ".." / "shared" / "data"]
    here = Path(__file__).resolve()
    # src/xnav/cli/demo.py -> repository root is parents[3]; site-packages/xnav/cli -> parents[2]
    for up in (3, 2):
        if len(here.parents) > up:
            out.append(here.parents[up] / ".." / "shared" / "data")
    seen, unique = set(), []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            unique.append(r)
    return unique


def find_data(env=None, cwd=None, folders=None) -> dict[str, Path]:
    """Paths of the three RXTE files, or XnavError naming what is needed and where."""
    tried = candidate_folders(env, cwd) if folders is None else [Path(f) for f in folders]
    for base in tried:
        folder = base / FOLDER
        paths = {k: folder / v for k, v in FILES.items()}
        if all(p.is_file() for p in paths.values()):
            return paths
    raise XnavError(
        f"the demo needs the RXTE PSR B1509-58 files {', '.join(FILES.values())} in a folder "
        f"'{FOLDER}' of the shared data (set XNAV_SHARED_DATA to the folder that contains "
        f"'{FOLDER}'); looked in: {', '.join(str(p) for p in tried)}")


@command("demo")
def main(argv=None):
    p = parser("demo", "Fold the real RXTE PSR B1509-58 data (first version of the demo).")
    p.add_argument("--nbins", type=int, default=20, help="profile bins (default 20)")
    args = p.parse_args(argv)
    from xnav.cli.fold import fold_statistics
    from xnav.cli.phase import timing_chain

    paths = find_data()
    chain_args = SimpleNamespace(events=str(paths["events"]), orbit=str(paths["orbit"]),
                                 par=str(paths["par"]), ephem=None, max_gap=600.0,
                                 grid_step=20.0, planets=False)
    chain = timing_chain(chain_args, "demo")
    stats = fold_statistics(chain.phase_frac, args.nbins)
    ev = chain.events
    prof = stats["profile"]
    peak = max(range(len(prof)), key=prof.__getitem__)
    h = stats["htest"]
    print(f"xnav demo: RXTE PCA, {chain.model.name} (PSR B1509-58), {stats['n_events']} events, "
          f"{ev.exposure:.0f} s, MJD {ev.mjdref + ev.span[0] / 86400:.4f}")
    print(f"  barycentric correction: DE421, grid error bound {chain.error_bound_ns:.3g} ns")
    print(f"  H-test     H = {h['H']:.1f} (m = {h['m']}), {h['sigma']:.1f} sigma, on the events "
          "inside the GTI (PINT 1.1.8 on all 25,828 events of the file: 727.8)")
    print(f"  chi2       {stats['chi2']:.1f} for {stats['chi2_dof']} dof ({args.nbins} bins), "
          f"log10 FAP {stats['log10_fap_chi2']:.1f}")
    print(f"  profile    {args.nbins} bins, peak in bin {peak} "
          f"(phase {(peak + 0.5) / args.nbins:.3f}), max/min = "
          f"{max(prof) / max(min(prof), 1.0):.2f}")
    print("             " + " ".join(str(int(x)) for x in prof))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
