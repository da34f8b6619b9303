"""What limits the explicit step: which states dominate the error estimate (issue 9, item 3).

For each case of ``benchmarks/accuracy.py`` (the FMU's inputs, held over the communication
steps, the integration restarted at every step as a ``doStep`` does), this integrates the CasADi
ODE with Dormand & Prince 5(4) (``scipy.integrate.RK45``: the tableau and error estimate of the
FMU's ``solver = 4``) at the FMU's default tolerance, atol scaled by each state's nominal as in
the FMU. At every accepted step it takes the scaled error estimate
``e_i / (atol_i + rtol max(|x_i|, |x_i,new|))`` and reports

- the share of the summed squared scaled error by state group (chassis and wheel coordinates,
  their rates, pressures, line flows, valve currents) and the states with the largest shares;
- in how many steps each group holds the largest component;
- the steps and evaluations when only one group's error counts (the other groups' atol set to
  1e30): the step that the mechanical states alone would allow is the headroom of a multirate
  method that evaluates the multibody part less often than the hydraulics; with the errors of
  such a run against the reference (``--ref-cache``), so that it is clear what leaving a group
  uncontrolled costs.

    python benchmarks/step_limit.py --fmu-dir build/fmu --case wrap_1Hz --case bump \\
        --ref-cache build/accuracy_ref --out benchmarks/RESULTS_step_limit.md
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

import accuracy as A  # noqa: E402

#: State groups by name prefix, in report order.
GROUPS = (
    ("mechanical coordinates", ("chassis_", "travel_", "rack")),
    ("mechanical rates", ("der_", "alpha_")),
    ("pressures", ("p_",)),
    ("line flows", ("Q_",)),
    ("valve currents", ("I_",)),
)
MECHANICAL = ("mechanical coordinates", "mechanical rates")


def group_of(name: str) -> str:
    """The group (of :data:`GROUPS`) of a state name."""
    for g, prefixes in GROUPS:
        if name.startswith(prefixes):
            return g
    return "other"


def integrate(case: A.Case, fmu: Path, dt: float, rtol: float, atol: float,
              only: tuple[str, ...] | None = None, ref_cache=None) -> dict:
    """DOPRI5 over the case with restarts at every communication point; see the module
    docstring. ``only``: the groups whose error counts (None: all)."""
    from scipy.integrate import RK45

    spec, t, u, p = A.setup(case, fmu, dt)
    (f, g), free = A._compiled_functions(spec, p)
    q = p[free]
    names = [v.name for v in spec.states]
    groups = [group_of(n) for n in names]
    nom = np.array([float(v.nominal) for v in spec.states])
    abs_tol = atol * nom
    if only is not None:
        abs_tol = np.where([gr in only for gr in groups], abs_tol, 1e30)
    ref = A.cached_reference(spec, p, t, u, "hold", A.REF_RTOL, ref_cache)
    x0, refv, _ = (np.asarray(v, dtype=float).ravel() for v in spec.init(u[0], p))
    x = x0.copy()
    uk, _ = A.held_and_slopes(u, t, "hold")
    sq = np.zeros(len(names))
    largest = dict.fromkeys([gname for gname, _ in GROUPS] + ["other"], 0)
    steps = nfev = 0
    hs = []
    xs = [x.copy()]
    tic = time.process_time()
    for k in range(t.size - 1):
        ukk = uk[k]

        def fun(_t, xx, ukk=ukk):
            return np.asarray(f(xx, ukk, q), dtype=float).ravel()

        s = RK45(fun, t[k], x, t[k + 1], rtol=rtol, atol=abs_tol)
        while s.status == "running":
            y_old = s.y.copy()
            s.step()
            if s.status == "failed":
                raise RuntimeError(f"{case.name}: RK45 failed at t = {s.t}")
            h = s.h_previous
            err = h * (s.K.T @ s.E)
            scale = atol * nom + rtol * np.maximum(np.abs(y_old), np.abs(s.y))
            e2 = (err / scale) ** 2
            sq += e2
            largest[groups[int(np.argmax(e2))]] += 1
            hs.append(h)
            steps += 1
        nfev += s.nfev
        x = s.y.copy()
        xs.append(x.copy())
    seconds = time.process_time() - tic
    xs = np.array(xs)
    # outputs at t_j with the input held over the step before it (as in accuracy.reference)
    u_at = np.vstack([uk[:1], uk])
    ys = np.array(g.map(t.size)(xs.T, u_at.T, p, refv)).T
    body, swing = A.signal_groups(spec)
    outs = body + swing
    out_names = [v.name for v in spec.outputs]
    e = A.errors(spec, ys[:, [out_names.index(o) for o in outs]], outs, ref.y)
    share = {gname: float(sq[[gr == gname for gr in groups]].sum() / sq.sum())
             for gname, _ in GROUPS}
    top = sorted(zip(names, sq / sq.sum()), key=lambda kv: -kv[1])[:5]
    return {"variant": case.variant, "steps": steps, "nfev": nfev, "seconds": seconds,
            "mean_step": float(t[-1] - t[0]) / max(steps, 1), "median_step": float(np.median(hs)),
            "share": share, "top": top, "largest": largest, "body": e["body"],
            "swing": e["swing"]}


def _git_head() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, check=True,
                              capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> int:
    all_cases = A.cases()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, required=True,
                    help="folder with the built <variant>.fmu files (their start values are used)")
    ap.add_argument("--case", action="append", choices=list(all_cases),
                    help="scenario (repeat; default: wrap_1Hz and bump)")
    ap.add_argument("--dt", type=float, default=0.01,
                    help="communication step [s] (default 0.01)")
    ap.add_argument("--rtol", type=float, default=1e-6,
                    help="rtol = atol (x nominal) of the runs (default 1e-6, the H2 default)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time [s] (default: the case's slice)")
    ap.add_argument("--ref-cache", type=Path, default=None,
                    help="folder of cached references (benchmarks/accuracy.py)")
    ap.add_argument("--out", type=Path, help="also write the report to this Markdown file")
    a = ap.parse_args(argv)
    if not a.rtol > 0 or not a.dt > 0:
        ap.error(f"--rtol = {a.rtol}, --dt = {a.dt}: expected positive values")
    if a.duration is not None and not a.duration > 0:
        ap.error(f"--duration = {a.duration}: expected a positive number of seconds")
    names = a.case or ["wrap_1Hz", "bump"]
    lines = [
        "# What limits the explicit step: the error estimate by state group",
        "",
        f"Written by `python benchmarks/step_limit.py {' '.join(sys.argv[1:] if argv is None else argv)}`"
        f"; do not edit by hand. {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"{platform.machine()}, code at {_git_head()}.",
        "",
        f"Dormand & Prince 5(4) (scipy RK45, the FMU's solver = 4) on the CasADi ODE, inputs held "
        f"over {a.dt * 1e3:g} ms steps with a restart at each, rtol = atol = {a.rtol:g} (atol x "
        "nominal). Share: of the squared scaled error estimate summed over all accepted steps. "
        "'Largest in': steps in which the group holds the largest scaled component. Errors "
        "against the reference of `accuracy.py` (bounds 1e-3 body, 1e-2 of the swing).",
        "",
    ]
    for name in names:
        case = all_cases[name]
        if a.duration is not None:
            case = case.sliced(a.duration)
        fmu = a.fmu_dir / f"{case.variant}.fmu"
        if not fmu.is_file():
            ap.error(f"--fmu-dir {a.fmu_dir}: no {case.variant}.fmu")
        try:
            full = integrate(case, fmu, a.dt, a.rtol, a.rtol, None, a.ref_cache)
        except ValueError as e:  # e.g. a --dt that does not divide the slice
            ap.error(f"--case {name}: {e}")
        lines += [f"## {name} on {case.variant}, {case.duration:g} s", "",
                  "| group | share of the error | largest in (steps) |", "|---|---|---|"]
        for gname, _ in GROUPS:
            lines.append(f"| {gname} | {100 * full['share'][gname]:.1f} % | "
                         f"{full['largest'][gname]} of {full['steps']} |")
        lines += ["", "Largest shares: " + ", ".join(f"{n} {100 * s:.1f} %"
                                                     for n, s in full["top"]), ""]
        lines += ["| error counted for | steps | f | mean step [ms] | median step [ms] | "
                  "body error | pressures/az error |", "|---|---|---|---|---|---|---|"]
        runs = [("all states", full)]
        runs.append(("mechanical states only",
                     integrate(case, fmu, a.dt, a.rtol, a.rtol, MECHANICAL, a.ref_cache)))
        runs.append(("hydraulic states only",
                     integrate(case, fmu, a.dt, a.rtol, a.rtol,
                               tuple(g for g, _ in GROUPS if g not in MECHANICAL),
                               a.ref_cache)))
        for label, r in runs:
            lines.append(f"| {label} | {r['steps']} | {r['nfev']} | {1e3 * r['mean_step']:.3f} | "
                         f"{1e3 * r['median_step']:.3f} | {r['body'][0]:.2e} ({r['body'][1]}) | "
                         f"{r['swing'][0]:.2e} ({r['swing'][1]}) |")
        lines.append("")
        print("\n".join(lines[-20:]), flush=True)
    text = "\n".join(lines)
    if a.out:
        try:
            a.out.write_text(text + "\n")
        except OSError as e:
            ap.error(f"--out {a.out}: cannot write it ({e.strerror})")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
