"""Eigenvalues of the plant's Jacobian along a scenario: how stiff is the ODE where it runs?

For each case of ``benchmarks/accuracy.py`` (the FMU's inputs, held over 10 ms communication
steps), this integrates the reference (CVODES on the CasADi model, cached with ``--ref-cache``)
and evaluates the exact state Jacobian df/dx (CasADi AD of the same ODE) at ``--points`` instants
spread over the slice. It prints, per instant, the largest |lambda|, the most negative real part,
and the frequency and damping ratio of the oscillatory eigenvalue of largest modulus; then the
ranges over all instants. An explicit method of stability boundary ``beta`` (DOPRI5: about 3.3
on the negative real axis) is stable at steps below ``beta / max |lambda|``.

    python benchmarks/spectrum.py --fmu-dir build/fmu --case bump --case wrap_1Hz \\
        --ref-cache build/accuracy_ref

The eigenvalues at sampled instants are a linear prediction. ``--fixed-step-limits`` measures
instead: every shipped run of the Kinetic H2 variants (each experiment of ``model/scenarios``,
wrap, curving and bump, and each ISO 8608 road of ``model/control/campaign.toml`` on both rigs,
at 0.3, 0.6, 1.0 and 1.6 A) on fixed steps of RK4 (``solver`` = 6) and DOPRI5 (4), the
communication step the multiple of ``fixed_step`` nearest 2 ms. A bisection (0.05 ms grid, runs
stopped at their first failure) finds the largest step at which every run completes; the limit
stated is the largest 0.1 ms multiple below it by at least ``--margin`` (1.1), checked by running
everything there again; the margin printed is the smallest failing step over that limit.

    python benchmarks/spectrum.py --fmu-dir build/fmu --fixed-step-limits
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import accuracy as A  # noqa: E402

#: Stability polynomial of DOPRI5's 5th-order solution, R(z) = sum_k DOPRI5_R[k] z^k: the
#: Taylor terms to z^5 and z^6 / 600 (the method's b and A; Hairer, Norsett & Wanner I, II.4).
DOPRI5_R = (1.0, 1.0, 1.0 / 2, 1.0 / 6, 1.0 / 24, 1.0 / 120, 1.0 / 600)
#: ... of the classical RK4 (the FMU's solver = 6): the Taylor terms to z^4.
RK4_R = (1.0, 1.0, 1.0 / 2, 1.0 / 6, 1.0 / 24)


def stability_radius(theta: float, coeffs=DOPRI5_R, r_max: float = 10.0) -> float:
    """Largest r with |R(r e^(i theta))| <= 1 on the whole segment [0, r] (theta: the angle of
    h lambda, pi on the negative real axis): a grid of 2000 points to the first crossing, then
    bisection to 1e-12."""
    z = np.exp(1j * theta)

    def amp(r):
        return abs(np.polyval(coeffs[::-1], r * z))

    grid = np.linspace(0.0, r_max, 2001)[1:]
    bad = [r for r in grid if amp(r) > 1.0 + 1e-14]
    if not bad:
        return r_max
    hi = bad[0]
    lo = hi - (grid[1] - grid[0])
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if amp(mid) <= 1.0 + 1e-14 else (lo, mid)
    return lo


def stable_step(ev: np.ndarray, coeffs=DOPRI5_R) -> float:
    """Largest step [s] at which an explicit method (stability polynomial ``coeffs``) is stable
    for every eigenvalue in ``ev`` with a negative real part (the growing and neutral ones, the
    car's free coordinates, bound no explicit or implicit method): min over them of
    radius(angle) / |lambda|; inf if none."""
    ev = np.asarray(ev, dtype=complex)
    ev = ev[ev.real < -1e-9 * max(np.abs(ev).max(initial=0.0), 1.0)]
    if ev.size == 0:
        return float("inf")
    # conjugate pairs share a radius: one angle per pair
    return float(min(stability_radius(float(np.angle(lam)), coeffs) / abs(lam)
                     for lam in ev if lam.imag >= 0))


def spectrum(case: A.Case, fmu: Path, dt: float, points: int, ref_cache=None) -> list[dict]:
    """One dict per instant: t, max_abs, min_real, (f_hz, zeta) of the oscillatory
    eigenvalue of largest modulus (None if all are real), and h_dopri5, DOPRI5's largest stable
    step there (:func:`stable_step`), h_rk4 the same for RK4, and max_imag, the largest
    |Im lambda| [1/s]."""
    import casadi as ca

    spec, t, u, p = A.setup(case, fmu, dt)
    ref = A.cached_reference(spec, p, t, u, "hold", A.REF_RTOL, ref_cache)
    x = ca.MX.sym("x", spec.nx)
    uu = ca.MX.sym("u", spec.nu)
    jac = ca.Function("state_jacobian", [x, uu], [ca.jacobian(spec.ode(x, uu, p), x)])
    uk, _ = A.held_and_slopes(u, t, "hold")
    out = []
    for k in np.linspace(0, t.size - 2, points).round().astype(int):
        ev = np.linalg.eigvals(np.array(jac(ref.x[k], uk[k])))
        osc = ev[np.abs(ev.imag) > 1e-9 * np.abs(ev).max()]
        row = {"t": float(t[k]), "max_abs": float(np.abs(ev).max()),
               "min_real": float(ev.real.min()), "f_hz": None, "zeta": None,
               "h_dopri5": stable_step(ev), "h_rk4": stable_step(ev, RK4_R),
               "max_imag": float(np.abs(ev.imag).max())}
        if osc.size:
            lam = osc[np.argmax(np.abs(osc))]
            row["f_hz"] = float(abs(lam.imag) / (2 * np.pi))
            row["zeta"] = float(-lam.real / abs(lam))
        out.append(row)
    return out


# ---- fixed steps on the shipped runs -----------------------------------------------------------

class _Track:
    """One input of an excitation as a scenario Signal: ``name``, values at times ``t``."""

    def __init__(self, excitation, name):
        self.excitation, self.name = excitation, name

    def __call__(self, t):
        return self.excitation.inputs(t)[self.name]


def shipped_runs(currents=(0.3, 0.6, 1.0, 1.6)):
    """``[(label, rig, Experiment, Case, SpeedControl or None)]``: each experiment of the shipped
    scenarios (model/scenarios) and each ISO road of the control campaign on both rigs (held
    drive force: ``v0`` is the road's speed), for the Kinetic H2 car at ``currents`` [A]; the
    bump and curving first (where the first failures were seen), the long ISO roads last."""
    from h2plant.control.manoeuvres import IsoRoad, load_campaign
    from h2plant.scenarios.spec import Experiment, h2_case, load_scenario

    runs = []
    for name in ("bump", "curving", "wrap"):
        sc = load_scenario(name)
        for e in sc.experiments:
            for i in currents:
                runs.append((f"{e.name} {i:g} A", sc.rig, e, h2_case(i), sc.speed_control))
    for ex in load_campaign()["excitations"].values():
        if not isinstance(ex, IsoRoad):
            continue
        for rig in ("road", "poster"):
            e = Experiment(ex.name, ex.name, ex.duration, 1e-3,
                           tuple(_Track(ex, n) for n in ex.inputs(np.zeros(1))),
                           ex.start_values(rig))
            for i in currents:
                runs.append((f"{ex.name} {rig} {i:g} A", rig, e, h2_case(i), None))
    return runs


def run_fixed(fmu_dir: Path, run, solver: int, h: float, comm: float = 2e-3):
    """One shipped run on fixed steps ``h`` [s] of ``solver``, the communication step the
    multiple of ``h`` nearest to ``comm`` [s] (so that every substep is ``h``): None if it
    completes, else (t [s], the FMU's message). A run whose speed controller asks for a drive
    force outside its range (the states diverging) fails too."""
    import dataclasses
    import re

    from fmpy.fmi1 import FMICallException

    from h2plant.scenarios.runner import run_case

    label, rig, e, case, speed = run
    dt = h * max(1, round(comm / h))
    e = dataclasses.replace(e, output_interval=dt,
                            parameters={**e.parameters, "solver": solver, "fixed_step": h})
    fmu = fmu_dir / f"{case.variant(rig)}.fmu"
    try:
        run_case(str(fmu), rig, e, case, speed)
    except (RuntimeError, FMICallException) as exc:
        m = re.search(r"doStep at t = ([0-9.]+) s", str(exc))
        return (float(m.group(1)) if m else float("nan"), str(exc) or repr(exc))
    return None


def fixed_step_limits(fmu_dir: Path, method: str, lo: float, hi: float, margin: float,
                      runs, resolution: float = 5e-5, say=print) -> dict:
    """Bisection of the largest fixed step (on a ``resolution`` grid in [lo, hi] [s]) at which
    every run completes with ``method`` ("RK4" or "DOPRI5"); then the limit stated (a 0.1 ms
    multiple at least ``margin`` below it), run again. Runs stop at the first failure."""
    solver = {"RK4": 6, "DOPRI5": 4}[method]
    grid = np.round(np.arange(lo, hi + resolution / 2, resolution), 9)

    def first_failure(h):
        for r in runs:
            f = run_fixed(fmu_dir, r, solver, h)
            if f is not None:
                return r[0], f
        return None

    # grid[i_ok] taken to pass (the bracket's low end; the limit's own run checks it), and
    # grid[i_bad] fails
    i_ok, i_bad, fail = 0, len(grid), None
    while i_bad - i_ok > 1:
        mid = (i_ok + i_bad) // 2
        f = first_failure(grid[mid])
        say(f"  {method} fixed_step {grid[mid] * 1e3:.2f} ms: "
            + ("all runs complete" if f is None else f"{f[0]} fails at t = {f[1][0]:.3f} s"))
        if f is None:
            i_ok = mid
        else:
            i_bad, fail = mid, f
    h_ok = float(grid[i_ok])
    h_bad = float(grid[i_bad]) if i_bad < len(grid) else None
    limit = math.floor(h_ok / margin * 1e4 + 1e-9) / 1e4
    check = first_failure(limit)
    return {"method": method, "h_ok": h_ok, "h_bad": h_bad, "fail": fail, "limit": limit,
            "limit_ok": check is None, "margin": (h_bad / limit) if h_bad else None}


def main(argv=None) -> int:
    all_cases = A.cases()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, required=True,
                    help="folder with the built <variant>.fmu files (its start values are used)")
    ap.add_argument("--case", action="append", choices=list(all_cases),
                    help="scenario (repeat; default all)")
    ap.add_argument("--variant", help="run the cases on this variant of the same rig")
    ap.add_argument("--dt", type=float, default=0.01, help="communication step [s] (0.01)")
    ap.add_argument("--points", type=int, default=12, help="instants per case (12)")
    ap.add_argument("--ref-cache", type=Path, metavar="DIR", help="reference cache folder")
    ap.add_argument("--fixed-step-limits", action="store_true",
                    help="measure the stable fixed steps of RK4 and DOPRI5 on every shipped run "
                         "instead (see above)")
    ap.add_argument("--margin", type=float, default=1.1,
                    help="--fixed-step-limits: the limit stated is at least this factor below "
                         "the largest step at which every run completes (1.1)")
    args = ap.parse_args(argv)
    if args.points < 1:
        ap.error(f"--points {args.points}: expected at least 1")
    if args.fixed_step_limits:
        if not args.margin >= 1.0:
            ap.error(f"--margin {args.margin}: expected a factor >= 1")
        for v in ("H2Poster", "H2Road"):
            if not (args.fmu_dir / f"{v}.fmu").is_file():
                ap.error(f"--fmu-dir {args.fmu_dir}: no {v}.fmu")
        return print_fixed_step_limits(args.fmu_dir, args.margin)
    print("| case | variant | t [s] | max abs(lambda) [1/s] | most negative Re [1/s] | "
          "largest oscillatory mode [Hz] | its damping ratio | DOPRI5 stable to [ms] | "
          "RK4 stable to [ms] |")
    print("|---|---|---|---|---|---|---|---|---|")
    allrows = []
    for name in args.case or list(all_cases):
        case = all_cases[name]
        if args.variant:
            case = A.on_variant(case, args.variant, ap.error)
        fmu = args.fmu_dir / f"{case.variant}.fmu"
        if not fmu.is_file():
            ap.error(f"--fmu-dir {args.fmu_dir}: no {fmu.name}")
        for r in spectrum(case, fmu, args.dt, args.points, args.ref_cache):
            allrows.append(r)
            osc = (f"{r['f_hz']:.0f} | {r['zeta']:.3f}" if r["f_hz"] is not None else "- | -")
            print(f"| {name} | {case.variant} | {r['t']:.2f} | {r['max_abs']:.0f} | "
                  f"{r['min_real']:.0f} | {osc} | {1e3 * r['h_dopri5']:.3f} | "
                  f"{1e3 * r['h_rk4']:.3f} |")
    big = [r["max_abs"] for r in allrows]
    osc = [r for r in allrows if r["f_hz"] is not None]
    print(f"\nmax |lambda| {min(big):.0f} to {max(big):.0f} 1/s; most negative real part "
          f"{min(r['min_real'] for r in allrows):.0f} 1/s"
          + (f"; largest oscillatory modes {min(r['f_hz'] for r in osc):.0f}-"
             f"{max(r['f_hz'] for r in osc):.0f} Hz, damping ratio "
             f"{min(r['zeta'] for r in osc):.3f}-{max(r['zeta'] for r in osc):.3f}" if osc else "")
          + f"; stable steps at the smallest: DOPRI5 {1e3 * min(r['h_dopri5'] for r in allrows):.3f}"
          f" ms, RK4 {1e3 * min(r['h_rk4'] for r in allrows):.3f} ms")
    return 0


def print_fixed_step_limits(fmu_dir: Path, margin: float) -> int:
    import time

    runs = shipped_runs()
    print(f"{len(runs)} runs: " + ", ".join(r[0] for r in runs) + "\n")
    rows = []
    for method, lo, hi in (("RK4", 0.1e-3, 2.0e-3), ("DOPRI5", 0.1e-3, 1.6e-3)):
        tic = time.perf_counter()
        rows.append(fixed_step_limits(fmu_dir, method, lo, hi, margin, runs))
        rows[-1]["seconds"] = time.perf_counter() - tic
    print("\n| method | every run completes to [ms] | first failing step [ms] | the run that "
          "fails there | limit stated [ms] | every run completes at the limit | margin |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        f = r["fail"]
        where = f"{f[0]}, t = {f[1][0]:.3f} s" if f else "none up to the bracket's end"
        bad = f"{r['h_bad'] * 1e3:.2f}" if r["h_bad"] else "-"
        mg = f"{r['margin']:.2f}" if r["margin"] else "-"
        print(f"| {r['method']} | {r['h_ok'] * 1e3:.2f} | {bad} | {where} | "
              f"{r['limit'] * 1e3:.1f} | {'yes' if r['limit_ok'] else 'NO'} | {mg} |")
    return 0 if all(r["limit_ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
