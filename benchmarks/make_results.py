"""Write ``benchmarks/RESULTS.md``: every figure of it measured by this one command.

Sections (issue 9):

1. accuracy of the FMU's defaults against an independent CVODES reference on the CasADi model
   that sees the same held inputs (``benchmarks/accuracy.py``), every scenario at 1 ms and
   10 ms communication steps, and the rtol sweep 1e-3 ... 1e-8 with its fitted slope;
2. speed inside ``fmi2DoStep`` at the defaults, at 10 ms and 1 ms, all four variants, median of
   5 runs (min/median/max), against the targets (100x smooth, 30x bump and 5 Hz wrap, 20x ISO C);
3. work against precision: the FMU's Co-Simulation vs fmpy ME + CVODE on the same FMU, CPU ratio
   at equal error (``benchmarks/work_precision.py``);
4. the fixed-step real-time mode: the worst 1 ms doStep and its error;
5. how cost grows with the model (car alone, car with dampers, car with the H2 circuit): RHS and
   Jacobian cost in C, FMU steps;
6. the physical-limit estimate: RHS cost x the steps CVODES needs, and the explicit methods'
   ceiling (DOPRI5 at its stability limit along the references, benchmarks/spectrum.py).

Usage::

    python benchmarks/make_results.py --fmu-dir build/fmu            # the full run, ~10 min
    python benchmarks/make_results.py --fmu-dir /tmp/f --quick --out /tmp/R.md   # smoke run

FMUs missing from ``--fmu-dir`` are built there first (``h2plant build-fmu``). Progress goes
to stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

# CPU inside fmi2DoStep is measured with time.process_time, which counts every thread of this
# process: NumPy's OpenBLAS worker threads spin after each BLAS call (4.7 % of the samples
# of a perf profile of solver_profile.py on 2 cores), so they are kept to the main thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import accuracy as A  # noqa: E402
import work_precision as W  # noqa: E402

VARIANT_NAMES = ("H2Poster", "RefPoster", "H2Road", "RefRoad")
FIXED_SOLVERS = {4: "DOPRI5", 6: "RK4"}  # solvers of section 4 besides the default
#: the explicit methods' fixed steps of section 4 [s]: the limits docs/fmu.md states, at which
#: every shipped run completes on the calibrated data (`python benchmarks/spectrum.py
#: --fixed-step-limits`, RESULTS_spectrum.md; 1 ms, used before, is beyond both now)
FIXED_STEP_LIMITS = {4: 3e-4, 6: 4e-4}
# speed targets of issue 9 (x real time inside doStep, at the defaults)
TARGETS = {"wrap_1Hz": 100, "curving_5deg": 100, "bump": 30, "wrap_5Hz": 30, "iso_C": 20}
SPEED_CASES = {"Poster": ("wrap_1Hz", "wrap_5Hz", "iso_C_poster"),
               "Road": ("curving_5deg", "bump", "iso_C_road")}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ---- configuration ---------------------------------------------------------------------------

@dataclasses.dataclass
class Config:
    quick: bool
    repeats: int
    acc_cases: tuple
    acc_duration: dict          # dt -> slice length [s] (None: the case's own)
    acc_longer: dict            # case -> slice length at 1 ms where the default misses the event
    sweep_cases: tuple          # cases swept over rtol (at sweep_dt)
    sweep_dt: float
    speed_dts: tuple
    speed_variants: tuple
    wp_cases: tuple             # (case, duration, dt)
    acc_other: tuple            # variants the held-input accuracy cases also run on
    fixed_steps: tuple          # (solver or None for the FMU's default, fixed_step [s])
    fixed_cases: tuple          # (case, duration)
    floor_rtols: tuple
    spectrum_points: int = 12   # instants of the explicit ceiling's spectrum per case


def config(quick: bool) -> Config:
    if quick:
        return Config(True, 1, ("wrap_5Hz", "bump"), {1e-3: 0.05, 1e-2: 0.2}, {},
                      ("wrap_5Hz",),
                      1e-2, (1e-2,),
                      ("H2Poster", "H2Road"), (("bump", 0.3, 1e-2),), (),
                      ((None, 1e-3), (4, 1e-3), (6, 1e-3)),
                      (("wrap_5Hz", 0.05),), (1e-4,), 2)
    # at 1 ms: the first 0.5 s (500 held input steps), but 1.5 s of curving (the steer ramp
    # starts at 1 s)
    return Config(False, 5, tuple(A.cases()), {1e-3: 0.5, 1e-2: None}, {"curving_5deg": 1.5},
                  ("wrap_5Hz", "bump"),
                  1e-2, (1e-2, 1e-3),
                  VARIANT_NAMES, (("bump", 1.5, 1e-2), ("wrap_1Hz", 2.0, 1e-2)),
                  ("RefPoster", "RefRoad"),
                  ((None, 1e-3), (None, 5e-4), (4, FIXED_STEP_LIMITS[4]),
                   (6, FIXED_STEP_LIMITS[6])),
                  (("wrap_5Hz", 0.5), ("bump", 0.5), ("iso_C_road", 0.5)),
                  (1e-4, 1e-6))


# ---- machine ---------------------------------------------------------------------------------

def _run(cmd) -> str:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine() -> list[str]:
    import casadi
    import fmpy
    import scipy

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    gcc = _run(["gcc", "--version"]).splitlines()[0] if _run(["gcc", "--version"]) else "?"
    commit = _run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"])
    dirty = _run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"])
    return [
        f"- Date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}",
        f"- Machine: {platform.node()}, {cpu}, {os.cpu_count()} logical CPUs, "
        f"{platform.system()} {platform.release()}; load average at start "
        f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}",
        f"- Software: Python {platform.python_version()}, CasADi {casadi.__version__}, "
        f"fmpy {fmpy.__version__}, NumPy {np.__version__}, SciPy {scipy.__version__}, {gcc}",
        f"- Code: commit {commit}{' (with uncommitted changes)' if dirty else ''}",
    ]


# ---- FMUs ------------------------------------------------------------------------------------

def ensure_fmus(folder: Path, variants) -> dict[str, Path]:
    from h2plant.fmu.build import build_variants

    paths = {v: folder / f"{v}.fmu" for v in variants}
    todo = [v for v, p in paths.items() if not p.is_file()]
    if todo:
        log(f"building {', '.join(todo)} into {folder}")
        build_variants(todo, folder)
    return paths


def can_interpolate(fmu) -> bool:
    from fmpy import read_model_description

    cs = read_model_description(str(fmu)).coSimulation
    return bool(cs is not None and getattr(cs, "canInterpolateInputs", False))


def fmu_defaults(fmu) -> str:
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    keep = ("rtol", "atol", "max_step", "fixed_step", "solver", "jacobian_reuse")
    vals = {v.name: v.start for v in md.modelVariables if v.name in keep}
    return ", ".join(f"{k} = {vals[k]}" for k in keep if k in vals)


# ---- sections --------------------------------------------------------------------------------

def section_accuracy(cfg: Config, fmus, refs: dict, ref_cache=None) -> tuple[list[str], list]:
    all_cases = A.cases()
    results = []
    runs = [(n, None) for n in cfg.acc_cases]
    for v in cfg.acc_other:  # the same held-input cases on the other variants of the rig
        runs += [(n, v) for n in cfg.acc_cases if all_cases[n].variant[-4:] == v[-4:]]
    for name, variant in runs:
        for dt, dur in cfg.acc_duration.items():
            case = all_cases[name]
            if variant:
                case = A.on_variant(case, variant)
            if dur:
                case = case.sliced(cfg.acc_longer.get(name, dur) if dt < 5e-3 else dur)
            sweep = (A.SWEEP_RTOLS if dt == cfg.sweep_dt and name in cfg.sweep_cases
                     and not variant else ())
            log(f"accuracy: {name} on {case.variant}, {case.duration:g} s at {dt * 1e3:g} ms"
                + (" with the rtol sweep" if sweep else ""))
            r = A.check_case(case, fmus[case.variant], dt, sweep=sweep, ref_cache=ref_cache)
            refs[(case.name, case.variant, case.duration, dt)] = r.reference
            r.reference = None
            results.append(r)
    ramp_note = ("The FMUs do not declare `canInterpolateInputs`: no runs with input ramps.")
    ramp_cases = [n for n in ("wrap_5Hz", "iso_C_poster", "iso_C_road") if n in cfg.acc_cases]
    if all(can_interpolate(fmus[all_cases[n].variant]) for n in ramp_cases) and ramp_cases:
        ramp_note = ("Rows with inputs `ramp`: the same samples handed over as ramps "
                     "(`fmi2SetRealInputDerivatives`, first order), against a reference that "
                     "integrates the same ramps.")
        for name in ramp_cases:
            for dt, dur in cfg.acc_duration.items():
                case = all_cases[name]
                if dur:
                    case = case.sliced(dur)
                log(f"accuracy: {name} on {case.variant}, {case.duration:g} s at "
                    f"{dt * 1e3:g} ms, ramped inputs")
                r = A.check_case(case, fmus[case.variant], dt, mode="ramp",
                                 ref_cache=ref_cache)
                r.reference = None
                results.append(r)
    met = sum(r.ok for r in results)
    by_defaults: dict = {}
    for v in dict.fromkeys(r.case.variant for r in results):
        by_defaults.setdefault(fmu_defaults(fmus[v]), []).append(v)
    defaults_text = "; ".join(f"{', '.join(vs)}: {d}" for d, vs in by_defaults.items())
    lines = [
        "## 1. Accuracy at the defaults against an independent reference",
        "",
        f"`python benchmarks/accuracy.py --fmu-dir DIR --case NAME --dt DT [--duration S] "
        f"[--sweep]`. The FMU's Co-Simulation with nothing set but the scenario's parameters "
        f"(its defaults: {defaults_text}) against CVODES (BDF, "
        f"exact Jacobian) on the CasADi model at rtol = atol = {A.REF_RTOL:g} (states scaled by "
        "their nominal values), fed the same inputs held over each communication step and "
        "restarted at each input change. Body outputs (z_body, roll, pitch, strokes): max "
        "error / max(max|y_ref|, nominal), bound 1e-3; pressures and az_body: max error / "
        "swing, bound 1e-2, each sample with the input the FMU holds at that instant. Slices: "
        + "; ".join(f"{dt * 1e3:g} ms: " + (f"first {d:g} s" if d else "each case's default "
                                              "slice") for dt, d in cfg.acc_duration.items())
        + "".join(f" ({n}: {d:g} s at 1 ms)" for n, d in cfg.acc_longer.items())
        + ". Scenarios:",
        "",
    ]
    seen = set()
    for r in results:
        if r.case.name not in seen:
            seen.add(r.case.name)
            lines.append(f"- `{r.case.name}`: {r.case.source}")
    lines += ["", ramp_note, "", A.table(results), "",
              f"**{met} of {len(results)} runs meet both bounds.**", "",
              f"### rtol sweep (rtol = atol, {cfg.sweep_dt * 1e3:g} ms steps)", "",
              "Slope: least-squares fit of log10(error) against log10(rtol).", "",
              A.sweep_table([r for r in results if r.sweep]), ""]
    return lines, results


def _speed_case(name: str, variant: str) -> A.Case:
    case = A.cases()[name]
    return dataclasses.replace(case, variant=variant)


def section_speed(cfg: Config, fmus) -> tuple[list[str], list]:
    rows = []
    for variant in cfg.speed_variants:
        rig = "Road" if variant.endswith("Road") else "Poster"
        for name in SPEED_CASES[rig]:
            case = _speed_case(name, variant)
            if cfg.quick:
                case = case.sliced(0.2)
            target = TARGETS["iso_C" if name.startswith("iso_C") else name]
            for dt in cfg.speed_dts:
                spec, t, u, p = A.setup(case, fmus[variant], dt)
                log(f"speed: {variant} {name} {case.duration:g} s at {dt * 1e3:g} ms, "
                    f"{cfg.repeats} runs")
                runs = [A.run_fmu(fmus[variant], spec, t, u, dict(case.values), "hold",
                                  ["z_body"]) for _ in range(cfg.repeats)]
                sec = np.array([r.seconds for r in runs])
                rtf = case.duration / sec
                rows.append((variant, name, case.duration, dt, rtf.min(), np.median(rtf),
                             rtf.max(), target, runs[0].stats))
    lines = [
        "## 2. Speed inside doStep at the defaults",
        "",
        "`accuracy.run_fmu`: CPU time (`time.process_time`) spent inside `fmi2DoStep` only "
        f"(fmpy low-level calls, held inputs set before each step), {cfg.repeats} runs each; "
        "x real time = simulated time / that CPU time. The same slices and inputs as section 1 (the drive force "
        "held on the road).",
        "",
        "| variant | scenario | simulated [s] | dt [ms] | x real time min / median / max | "
        "target | met | FMU work (first run) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, n, d, dt, lo, med, hi, tg, st in rows:
        lines.append(f"| {v} | {n} | {d:g} | {dt * 1e3:g} | {lo:.1f} / {med:.1f} / {hi:.1f} | "
                     f"{tg}x | {'yes' if med >= tg else '**no**'} | {A._stats_text(st)} |")
    met = sum(r[5] >= r[7] for r in rows)
    lines += ["", f"**{met} of {len(rows)} medians meet their target.**", ""]
    return lines, rows


def section_work_precision(cfg: Config, fmus) -> tuple[list[str], list]:
    lines = [
        "## 3. Work against precision: Co-Simulation vs fmpy ME + CVODE",
        "",
        "`python benchmarks/work_precision.py --fmu-dir DIR --case NAME --duration S --dt DT`. "
        "The same FMU, the same held inputs and output grid; errors against the reference of "
        "section 1 (error = the larger of the body and the pressures/az_body metrics). CPU: the "
        "whole CS stepping loop from Python, and `fmpy.simulate_fmu` (ME, CVODE) on the "
        "extracted FMU. The last column interpolates CVODE's curve at each CS point's error; "
        "the target is >= 3 from the default to errors of 1e-4.",
        "",
    ]
    curves = []
    for name, dur, dt in cfg.wp_cases:
        case = A.cases()[name].sliced(dur)
        log(f"work-precision: {name} on {case.variant}, {dur:g} s at {dt * 1e3:g} ms")
        curve = W.work_precision(case, fmus[case.variant], dt,
                                 progress=lambda m: log(m))
        curves.append(curve)
        lines += [f"### {name} on {case.variant}, {dur:g} s, {dt * 1e3:g} ms steps", "",
                  W.curve_table(curve), ""]
    return lines, curves


def section_fixed_step(cfg: Config, fmus, refs: dict) -> list[str]:
    lines = [
        "## 4. Fixed-step real-time mode",
        "",
        "The FMU parameter `fixed_step` > 0 (fixed internal steps, no error control), 1 ms "
        "communication steps; wall time of every single doStep (target: worst case <= 100 us), "
        "and the error against the reference of section 1 (same metrics). Solver: the "
        "FMU's default (fixed steps take ROS34PW2 with a Jacobian every step), `solver` = 4 "
        "(DOPRI5, explicit, 6 RHS per fixed step: its stability region reaches about 3.3 on "
        "the negative real axis but only about 1.0 along the imaginary axis, where the lightly "
        "damped line/chamber modes sit), or `solver` = 6 (RK4, explicit, 4 RHS per fixed step: "
        "about 2.8 on both axes; section 6 gives the largest stable steps along the "
        "references; the explicit methods run at the fixed steps docs/fmu.md states, which "
        "every shipped run completes, `benchmarks/spectrum.py --fixed-step-limits`).",
        "",
        "| scenario | variant | solver | fixed_step [ms] | doStep median [us] | 99.9 % [us] | "
        "worst [us] | <= 100 us | body error | pressures/az error | FMU work |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    dt = 1e-3
    worst_all = []
    for name, dur in cfg.fixed_cases:
        case = A.cases()[name].sliced(dur)
        fmu = fmus[case.variant]
        spec, t, u, p = A.setup(case, fmu, dt)
        key = (case.name, case.variant, case.duration, dt)
        if key not in refs:
            log(f"fixed step: reference for {name}, {dur:g} s")
            refs[key] = A.reference(spec, p, t, u, "hold")
        ref = refs[key]
        body, swing = A.signal_groups(spec)
        outs = body + swing
        for solver, h in cfg.fixed_steps:
            label = "default" if solver is None else f"{solver} ({FIXED_SOLVERS[solver]})"
            log(f"fixed step: {name} on {case.variant}, solver {label}, fixed_step "
                f"{h * 1e3:g} ms")
            values = {**case.values, "fixed_step": h,
                      **({} if solver is None else {"solver": solver})}
            try:
                runs = [A.run_fmu(fmu, spec, t, u, values, "hold", outs, step_times=True)
                        for _ in range(cfg.repeats)]
            except Exception as exc:  # noqa: BLE001 - report what the FMU said, keep going
                lines.append(f"| {name} | {case.variant} | {label} | {h * 1e3:g} | failed: "
                             f"{str(exc)[:80]} | | | | | | |")
                continue
            each = np.concatenate([r.step_seconds for r in runs]) * 1e6
            e = A.errors(spec, runs[0].y, outs, ref.y)
            worst = each.max()
            worst_all.append((name, h, worst, e, label))
            lines.append(
                f"| {name} | {case.variant} | {label} | {h * 1e3:g} | {np.median(each):.0f} | "
                f"{np.percentile(each, 99.9):.0f} | {worst:.0f} | "
                f"{'yes' if worst <= 100 else '**no**'} | {e['body'][0]:.2e} ({e['body'][1]}) | "
                f"{e['swing'][0]:.2e} ({e['swing'][1]}) | {A._stats_text(runs[0].stats)} |")
    lines += ["", f"Worst case over {cfg.repeats} run(s) of every step; timer resolution "
              "and Python's call overhead (about 1 us) included.", ""]
    return lines, worst_all


def summary(acc_rows, speed_rows, curves, worst, ceiling=()) -> list[str]:
    """The verdicts on issue 9's targets, counted from the tables below."""
    lines = ["## Summary (counted from the tables below)", ""]
    miss = [f"{r.case.name} on {r.case.variant} at {r.dt * 1e3:g} ms" for r in acc_rows
            if not r.ok]
    lines.append(f"- Accuracy at the defaults: {len(acc_rows) - len(miss)} of {len(acc_rows)} "
                 "runs within both bounds" + (f"; missed: {', '.join(miss)}" if miss else ""))
    slow = [f"{r[0]} {r[1]} at {r[3] * 1e3:g} ms ({r[5]:.1f}x of {r[7]}x)" for r in speed_rows
            if r[5] < r[7]]
    lines.append(f"- Speed at the defaults: {len(speed_rows) - len(slow)} of {len(speed_rows)} "
                 "medians at their target" + (f"; short: {', '.join(slow)}" if slow else ""))
    for c in curves:
        ratios = []
        # the CS points whose error lies between the default's and 1e-4 (either may be the
        # larger: the default's error is below 1e-4 on the calibrated data, above it before)
        lo, hi = sorted((c.cs[0].error, 1e-4))
        for pt in c.cs:
            if lo * 0.9999 <= pt.error <= hi * 1.0001:
                v = c.cvode_cost_at(pt.error)
                ratios.append(v / pt.seconds if np.isfinite(v) else float("nan"))
        fin = [r for r in ratios if np.isfinite(r)]
        lines.append(f"- CVODE / CS CPU at equal error, {c.case.name} on {c.case.variant}, from "
                     "the default to 1e-4: " + (f"{min(fin):.2f} to {max(fin):.2f} (target >= 3)"
                                                if fin else "no point inside CVODE's range"))
    for label in dict.fromkeys(q[4] for q in worst):
        mine = [q for q in worst if q[4] == label]
        w = max(mine, key=lambda q: q[2])
        lines.append(f"- Fixed-step mode, solver {label}: worst 1 ms doStep {w[2]:.0f} us "
                     f"({w[0]}, fixed_step {w[1] * 1e3:g} ms; target <= 100 us); largest errors "
                     f"of its runs {max(q[3]['body'][0] for q in mine):.2e} (body), "
                     f"{max(q[3]['swing'][0] for q in mine):.2e} of the swing (bounds 1e-3, "
                     "1e-2)")
    if ceiling:
        lines.append("- Ceiling of explicit methods at this RHS cost, with no error control "
                     "(section 6): " + ", ".join(
                         f"{c[0]} on {c[1]} {c[2]:.0f}x with DOPRI5 or RK4 at their stability "
                         f"limits, about {c[3]:.0f}x for any explicit Runge-Kutta method "
                         f"(target {c[4]}x)" for c in ceiling))
    lines.append("")
    return lines


def _eval_us(fmu: Path, variant: str) -> dict:
    """us per ODE / Jacobian / LU of the FMU's generated C (fmu_benchmark.eval_timings)."""
    import shutil

    import fmu_benchmark as B
    from fmpy import extract

    from h2plant.plant import VARIANTS

    tree = Path(extract(str(fmu)))
    try:
        return B.eval_timings(tree / "sources", variant, VARIANTS[variant](), {})
    finally:
        shutil.rmtree(tree, ignore_errors=True)


def section_growth(cfg: Config, fmus, speed_rows) -> tuple[list[str], dict]:
    import bench_ode_eval as E

    log("cost growth: RHS and Jacobian in C")
    lines = [
        "## 5. How cost grows with the model",
        "",
        "Microseconds per call in C (gcc -O2 timing drivers: `benchmarks/bench_ode_eval.py` for "
        "the car alone, `fmu_benchmark.eval_timings` on each FMU's generated sources), and the "
        "FMU's steps per simulated second on the same scenario at 10 ms (section 2).",
        "",
        "| model | states | ODE [us] | exact Jacobian [us] | Jacobian / ODE | LU [us] | "
        "FMU steps per simulated s (scenario) |",
        "|---|---|---|---|---|---|---|",
    ]
    calls = 2000 if cfg.quick else 20000
    for name in ("car_poster", "car_road"):
        f, x0 = E.MODELS[name]()
        r = E.time_model(f, x0, calls)
        lines.append(f"| car alone, {name[4:]} | {r['nx']} | {r['ode_us']:.1f} | "
                     f"{r['jac_us']:.0f} | {r['jac_us'] / r['ode_us']:.0f} | | |")
    evals = {}
    from h2plant.plant import VARIANTS

    for v in cfg.speed_variants:
        try:
            e = _eval_us(fmus[v], v)
        except Exception as exc:  # noqa: BLE001 - report and keep going
            lines.append(f"| {v} | | failed: {str(exc)[:60]} | | | | |")
            continue
        evals[v] = e
        steps = [f"{r[8].get('steps', 0) / r[2]:.0f} ({r[1]})" for r in speed_rows
                 if r[0] == v and r[3] == 1e-2]
        lines.append(f"| {v} | {VARIANTS[v]().nx} | {e['us_ode']:.1f} | {e['us_jac']:.0f} | "
                     f"{e['us_jac'] / e['us_ode']:.0f} | {e.get('us_lu', float('nan')):.1f} | "
                     f"{', '.join(steps)} |")
    lines.append("")
    return lines, evals


def rhs_cost_us(speed_rows, evals: dict, variant: str, scenario: str) -> tuple[float, str]:
    """Cost of one RHS [us] for the bounds of section 6, and where it comes from: the CPU per f
    of the fastest of section 2's runs of ``scenario`` on ``variant`` at 10 ms (thousands of
    evaluations inside the FMU, solver overhead included, so a slight overestimate; the fastest
    run, so the bound errs high), else section 5's single C timing."""
    for v, n, d, dt, _lo, _med, hi, _tg, st in speed_rows:
        if v == variant and n == scenario and abs(dt - 1e-2) < 1e-12 and st.get("f"):
            return 1e6 * d / hi / st["f"], f"section 2, {scenario} at 10 ms, fastest run"
    return evals.get(variant, {}).get("us_ode", float("nan")), "section 5"


def section_floor(cfg: Config, fmus, evals: dict, refs: dict, ref_cache=None,
                  speed_rows=()) -> list[str]:
    lines = [
        "## 6. The physical-limit estimate",
        "",
        "CVODES (BDF, exact Jacobian, max step = the communication step) on the CasADi model of "
        "H2Road over the bump (section 1's slice at 10 ms, no input changes), at rtol = atol of "
        "the first column; its error against the rtol 1e-10 reference; and RHS cost (below the "
        "table) "
        "x those steps = the CPU any method that takes as many steps would need, one RHS per "
        "step (a lower bound: the implicit solves and Jacobians come on top).",
        "",
        "| rtol | CVODES steps | steps per simulated s | body error | pressures/az error | "
        "RHS us x steps per simulated s [ms/s] | bound [x real time] |",
        "|---|---|---|---|---|---|---|",
    ]
    case = A.cases()["bump"]
    if cfg.quick:
        case = case.sliced(0.3)
    dt = 1e-2
    fmu = fmus[case.variant]
    spec, t, u, p = A.setup(case, fmu, dt)
    key = (case.name, case.variant, case.duration, dt)
    if key not in refs:
        refs[key] = A.reference(spec, p, t, u, "hold")
    ref = refs[key]
    body, swing = A.signal_groups(spec)
    names = [v.name for v in spec.outputs]
    idx = [names.index(n) for n in body + swing]
    us, us_src = rhs_cost_us(speed_rows, evals, case.variant, "bump")
    for rtol in cfg.floor_rtols:
        log(f"floor: CVODES at rtol {rtol:g}")
        r = A.reference(spec, p, t, u, "hold", rtol)
        e = A.errors(spec, r.y[:, idx], body + swing, ref.y)
        per_s = r.stats["steps"] / case.duration
        ms = us * per_s / 1e3
        lines.append(f"| {rtol:.0e} | {r.stats['steps']} | {per_s:.0f} | {e['body'][0]:.2e} | "
                     f"{e['swing'][0]:.2e} | {ms:.1f} | {1e3 / ms:.0f} |")
    lines += ["", f"RHS of {case.variant}: {us:.1f} us ({us_src}).", ""]
    ceiling, rows = section_explicit_ceiling(cfg, fmus, evals, ref_cache, speed_rows)
    return lines + ceiling, rows


def section_explicit_ceiling(cfg: Config, fmus, evals: dict, ref_cache=None,
                             speed_rows=()) -> tuple[list[str], list]:
    """What an explicit method can reach at all: DOPRI5 and RK4 at their stability limits along
    the references (accuracy ignored), and the bound for any explicit Runge-Kutta method,
    against the speed targets; the lines and rows (case, variant, best ceiling, target)."""
    import spectrum as SPEC

    lines = [
        "### The explicit methods' ceiling",
        "",
        f"`benchmarks/spectrum.py` along section 1's references at 10 ms ({cfg.spectrum_points} "
        "instants): the largest stable step of DOPRI5 (6 RHS per step) and of RK4 (4) for every "
        "eigenvalue of the exact Jacobian with a negative real part (each method's exact "
        "stability polynomial at each eigenvalue's angle; the line/chamber modes are lightly "
        "damped, near the imaginary axis), the smallest over the slice; at that step, RHS cost "
        "(below the table) x the RHS per simulated second = the CPU with no error control at "
        "all. "
        "Any explicit Runge-Kutta method of s stages is stable on the imaginary axis only up to "
        "h |lambda| = s - 1 (Kinnmark & Gray, 1984), so it needs more than max |Im lambda| RHS "
        "per simulated second: the last column, an estimate for modes this close to the axis. "
        "Any accurate explicit run costs more.",
        "",
        "| case | variant | max abs(Im lambda) [1/s] | DOPRI5 stable to [ms] | its ceiling "
        "[x real time] | RK4 stable to [ms] | its ceiling | any explicit RK, ceiling | "
        "target |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    out, srcs = [], []
    for name in ("bump", "wrap_1Hz"):
        case = A.cases()[name]
        if cfg.quick:
            case = case.sliced(0.3)
        fmu = fmus.get(case.variant)
        if fmu is None:
            continue
        log(f"explicit ceiling: spectrum of {name}")
        rows = SPEC.spectrum(case, fmu, 1e-2, cfg.spectrum_points, ref_cache)
        us, us_src = rhs_cost_us(speed_rows, evals, case.variant, name)
        srcs.append(f"{case.variant} {us:.1f} us ({us_src})")
        h5 = min(r["h_dopri5"] for r in rows)
        h4 = min(r["h_rk4"] for r in rows)
        im = max(r["max_imag"] for r in rows)

        c5, c4, c_any = (1e6 / (us * rhs_per_s) for rhs_per_s in (6.0 / h5, 4.0 / h4, im))
        lines.append(f"| {name} | {case.variant} | {im:.0f} | {1e3 * h5:.3f} | {c5:.0f} | "
                     f"{1e3 * h4:.3f} | {c4:.0f} | {c_any:.0f} | {TARGETS[name]} |")
        out.append((name, case.variant, max(c5, c4), c_any, TARGETS[name]))
    lines += ["", "RHS cost: " + "; ".join(srcs) + ".", ""]
    return lines, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmu",
                    help="folder of the built FMUs (default build/fmu; missing ones are built)")
    ap.add_argument("--out", type=Path, default=HERE / "RESULTS.md",
                    help="file to write (default benchmarks/RESULTS.md)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: two scenarios, short slices, one repetition (about a "
                         "minute; the figures are not the results)")
    ap.add_argument("--ref-cache", type=Path, metavar="DIR",
                    help="keep the accuracy references in DIR and reuse them while the model, "
                         "parameters, grid and inputs are the same (benchmarks/accuracy.py "
                         "--ref-cache); default: computed afresh")
    args = ap.parse_args(argv)
    cfg = config(args.quick)
    tic = time.perf_counter()
    head = machine()
    fmus = ensure_fmus(args.fmu_dir, VARIANT_NAMES if not args.quick else cfg.speed_variants)
    refs: dict = {}
    acc, acc_rows = section_accuracy(cfg, fmus, refs, args.ref_cache)
    speed, speed_rows = section_speed(cfg, fmus)
    wp, curves = section_work_precision(cfg, fmus)
    fixed, worst = section_fixed_step(cfg, fmus, refs)
    growth, evals = section_growth(cfg, fmus, speed_rows)
    floor, ceiling = section_floor(cfg, fmus, evals, refs, args.ref_cache, speed_rows)
    cmd = " ".join(shlex.quote(a) for a in ["python", "benchmarks/make_results.py",
                                            *(argv if argv is not None else sys.argv[1:])])
    text = ["# Benchmark results", "",
            f"Written by `{cmd}` in {time.perf_counter() - tic:.0f} s; do not edit by hand."
            + (" **Quick smoke run: short slices, one repetition; not the results.**"
               if cfg.quick else ""), "", *head, "",
            *summary(acc_rows, speed_rows, curves, worst, ceiling), *acc, *speed, *wp, *fixed, *growth, *floor]
    args.out.write_text("\n".join(text).rstrip() + "\n")
    log(f"wrote {args.out} in {time.perf_counter() - tic:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
