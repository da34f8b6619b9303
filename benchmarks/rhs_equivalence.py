"""Two builds of the FMUs compute the same trajectories: a change of formulation, not of model.

For each accuracy scenario of ``benchmarks/accuracy.py`` (wrap 1 and 5 Hz, the sleeping
policeman, entry curving, ISO 8608 class C on both rigs; the Kinetic H2 variants and the
reference cars) both FMUs ``--a`` and ``--b`` run the same inputs at the same settings, once at
tight solver tolerances (rtol = atol = 1e-11, so that what differs is the right-hand side, not
the solvers' errors: A at 1e-10 against A at 1e-11 is reported beside it, the solvers' own
floor) and once at the defaults, and every output of B is compared with A's::

    max |y_B - y_A| / max(max y_A - min y_A, 1e-4 nominal)

(its swing; an output that the scenario barely moves, such as the roll in the straight
bump or the constant F_drive_eq, is scaled by 1e-4 of its nominal instead). The worst output of each run is reported, and the worst of all against ``--bound`` (1e-6 of
the swing: issue 26, item 3). The exit status is 1 when a tight-tolerance run exceeds it.

Example (A: the FMUs before the change, B: after)::

    python benchmarks/rhs_equivalence.py --a build/fmu_a --b build/fmu --out benchmarks/RESULTS_rhs_equivalence.md
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

TIGHT = {"rtol": 1e-11, "atol": 1e-11}  # the FMU's default method (AUTO/ROS34PW2) at 1e-11
FLOOR = {"rtol": 1e-10, "atol": 1e-10}  # A at 1e-10 against A at 1e-11: the solvers' own floor
BOUND = 1e-6
SWING_FLOOR = 1e-4  # of the nominal: the scale of an output the scenario barely moves
#: (case of accuracy.py, variant, communication step [s])
RUNS = (
    ("wrap_1Hz", "H2Poster", 0.01), ("wrap_5Hz", "H2Poster", 0.001),
    ("iso_C_poster", "H2Poster", 0.001), ("bump", "H2Road", 0.001),
    ("curving_5deg", "H2Road", 0.01), ("iso_C_road", "H2Road", 0.001),
    ("wrap_1Hz", "RefPoster", 0.01), ("iso_C_poster", "RefPoster", 0.001),
    ("bump", "RefRoad", 0.001), ("curving_5deg", "RefRoad", 0.01),
)


def compare(y_a: np.ndarray, y_b: np.ndarray, names, nominal) -> tuple[float, str]:
    """Worst ``max |y_b - y_a| / max(swing(y_a), SWING_FLOOR nominal)`` over the outputs, and
    its output."""
    worst, which = 0.0, ""
    for k, n in enumerate(names):
        a, b = y_a[:, k], y_b[:, k]
        swing = max(float(a.max() - a.min()), SWING_FLOOR * nominal[n])
        e = float(np.abs(b - a).max() / swing)
        if not np.isfinite(e):
            return float("inf"), n
        if e > worst:
            worst, which = e, n
    return worst, which


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--a", type=Path, required=True, help="folder with the FMUs before")
    ap.add_argument("--b", type=Path, required=True, help="folder with the FMUs after")
    ap.add_argument("--bound", type=float, default=BOUND,
                    help="largest accepted difference, of the swing (default 1e-6)")
    ap.add_argument("--case", action="append", default=None,
                    help="only these cases of accuracy.py (repeatable)")
    ap.add_argument("--out", type=Path, help="also write the table to this Markdown file")
    a = ap.parse_args(argv)
    import accuracy


    for d in (a.a, a.b):
        if not d.is_dir():
            ap.error(f"{d}: not a folder")
    if not (a.bound > 0):
        ap.error(f"--bound {a.bound}: expected a positive number")
    cases = accuracy.cases()
    runs = [r for r in RUNS if a.case is None or r[0] in a.case]
    if not runs:
        ap.error(f"--case {a.case}: expected some of {', '.join(sorted({r[0] for r in RUNS}))}")
    lines = ["| case | variant | dt [ms] | B vs A, rtol 1e-11: worst output, of its swing | "
             "A at 1e-10 vs A at 1e-11 (the solvers' floor) | B vs A at the defaults | "
             "doStep CPU A / B at the defaults [s] |",
             "|---|---|---|---|---|---|---|"]
    worst_tight = 0.0
    t0 = time.time()
    for name, variant, dt in runs:
        case = accuracy.on_variant(cases[name], variant)
        fa, fb = a.a / f"{variant}.fmu", a.b / f"{variant}.fmu"
        for f in (fa, fb):
            if not f.is_file():
                ap.error(f"{f}: missing")
        spec, t, u, p = accuracy.setup(case, fb, dt)
        names = [v.name for v in spec.outputs]
        nominal = {v.name: float(v.nominal) for v in spec.outputs}
        cells, cpu, tight_a = [], [], None
        for values in (TIGHT, FLOOR, {}):
            settings = {**case.values, **values}
            ra = accuracy.run_fmu(fa, spec, t, u, settings, "hold", names)
            if values is FLOOR:  # A against A: how far the solver itself is from converged
                e, which = compare(tight_a.y, ra.y, names, nominal)
                cells.append(f"{e:.1e} ({which})")
                continue
            rb = accuracy.run_fmu(fb, spec, t, u, settings, "hold", names)
            e, which = compare(ra.y, rb.y, names, nominal)
            cells.append(f"{e:.1e} ({which})")
            if values is TIGHT:
                tight_a = ra
                worst_tight = max(worst_tight, e)
            else:
                cpu = [ra.seconds, rb.seconds]
        lines.append(f"| {name} | {variant} | {dt * 1e3:g} | {cells[0]} | {cells[1]} | "
                     f"{cells[2]} | {cpu[0]:.2f} / {cpu[1]:.2f} |")
        print(lines[-1], flush=True)
    verdict = "met" if worst_tight <= a.bound else "NOT met"
    summary = (f"Largest difference at rtol 1e-11: {worst_tight:.1e} of the swing, bound "
               f"{a.bound:g}: {verdict}. At the defaults the differences are the solvers' own "
               "error (step sequences differ when the right-hand side changes in its last "
               "digits), bounded by the accuracy of the defaults (benchmarks/RESULTS.md).")
    print(summary)
    if a.out:
        cmd = "python benchmarks/rhs_equivalence.py " + " ".join(
            argv if argv is not None else sys.argv[1:])
        commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True).stdout.strip() or "unknown"
        head = ["# Same trajectories from two builds of the FMUs", "",
                f"Written by `{cmd}`; do not edit by hand. "
                f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, "
                f"{platform.machine()}, Python {platform.python_version()}, code at commit "
                f"{commit}, {time.time() - t0:.0f} s. A: `{a.a}`, B: `{a.b}`. Every output of "
                "each FMU is compared at every communication point; inputs and settings are "
                "the same for both.", ""]
        a.out.write_text("\n".join(head + lines + ["", summary]) + "\n")
    return 0 if worst_tight <= a.bound else 1


if __name__ == "__main__":
    sys.exit(main())
