"""The speed targets of issue 26, measured in one run and written as one table.

1. **Closed loop**: H2Poster on ISO 8608 class C at 20 m/s (``model/control/campaign.toml``
   iso_C_20), 2 ms communication steps, through fmpy's low-level API with the Python loop
   included: each step sets the four post heights, calls ``fmi2DoStep`` and reads ``az_body``,
   the four tyre loads and the four strokes. Real-time factor (simulated / wall seconds, best of
   ``--repeat``) at the trace preset and at the task preset; target >= 30x with the task preset
   (goal 50x).
2. **Fixed-step real time**: the same loop with RK4 (``solver`` = 6) at 1 ms communication
   steps: median and 99.9th percentile of the wall time of one ``fmi2DoStep``; targets 50 us and
   100 us (on a quiet machine). The issue asked for ``fixed_step`` = 1 ms; on the calibrated
   data RK4 is stable on every shipped run only to 0.4 ms (``make_results.FIXED_STEP_LIMITS``,
   ``benchmarks/spectrum.py --fixed-step-limits``) and at 1 ms this road's run is discarded, so
   it runs at 0.4 ms (three steps of 1/3 ms per doStep, 12 right-hand sides).
3. **Trace A/B** (with ``--baseline DIR``, the FMUs of the issue's "today", commit 53eda9e): the
   FMUs' defaults on every scenario of ``benchmarks/solver_profile.py`` that RESULTS.md reports
   (wrap 1 and 5 Hz, bump, curving, ISO C), alternated A/B (``benchmarks/ab_speed.py``'s
   method), CPU inside ``fmi2DoStep``; target: B at most 1/1.5 of A on every one.

Times depend on the machine's load: the lead reruns this on a quiet machine. Example::

    python benchmarks/targets.py --fmu-dir build/fmu --baseline build/fmu_a \\
        --out benchmarks/RESULTS_targets.md
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

CORNERS = ("fl", "fr", "rl", "rr")
SENSORS = ("az_body", *(f"Fz_tyre_{c}" for c in CORNERS), *(f"stroke_{c}" for c in CORNERS))
CLOSED_LOOP_TARGET, CLOSED_LOOP_GOAL = 30.0, 50.0  # x real time, task preset
RK4_MEDIAN_US, RK4_P999_US = 50.0, 100.0
AB_TARGET = 1.5  # trace: today / now
AB_CASES = (("H2Poster", "wrap1", 0.01), ("H2Poster", "wrap5", 0.001),
            ("H2Poster", "bump", 0.001), ("H2Road", "bump", 0.001),
            ("H2Road", "curving", 0.01), ("H2Poster", "iso_c", 0.002),
            ("H2Road", "iso_c", 0.002))


def closed_loop(fmu: Path, values: dict, dt: float, duration: float):
    """The loop of the module docstring on fmpy's low-level API; (wall seconds of the loop,
    per-doStep wall times [s], solver counters)."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    from h2plant.control.manoeuvres import load_campaign
    from h2plant.fmu.sim import FmuInstance, parse_solver_stats

    ex = load_campaign()["excitations"]["iso_C_20"]
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    z = ex.inputs(t)
    inst = FmuInstance(fmu)
    try:
        inst.fmu.setDebugLogging(True, ["logSolver"])
        names = list(z)
        inst.initialize(values={**ex.start_values("poster"), **{k: v[0] for k, v in z.items()},
                                **values})
        f = inst.fmu
        comp = f.component
        vr_in = (fmi2ValueReference * len(names))(*inst.vr(names))
        vr_out = (fmi2ValueReference * len(SENSORS))(*inst.vr(list(SENSORS)))
        u = (fmi2Real * len(names))()
        y = (fmi2Real * len(SENSORS))()
        rows = np.ascontiguousarray(np.column_stack([z[k] for k in names]))
        set_real, do_step, get_real = f.fmi2SetReal, f.fmi2DoStep, f.fmi2GetReal
        each = np.empty(n)
        clock = time.perf_counter
        tic = clock()
        for k in range(n):
            u[:] = rows[k]
            set_real(comp, vr_in, len(names), u)
            s0 = clock()
            do_step(comp, k * dt, dt, 1)
            each[k] = clock() - s0
            get_real(comp, vr_out, len(SENSORS), y)
        wall = clock() - tic
        f.terminate()
        stats = parse_solver_stats(inst.log)
    finally:
        inst.fmu.freeInstance()
    return wall, each, stats


def best_of(fmu, values, dt, duration, repeat):
    runs = [closed_loop(fmu, values, dt, duration) for _ in range(repeat)]
    return min(runs, key=lambda r: r[0])


def ab_trace(a_dir: Path, b_dir: Path, pairs: int):
    """Paired A/B of the trace defaults: [(case text, A median, B median, paired ratio median,
    min, max, A counts, B counts)]."""
    import solver_profile as SP
    from fmpy import extract

    out = []
    for variant, name, dt in AB_CASES:
        duration = SP.SCENARIOS[name][1]
        fmus = {k: d / f"{variant}.fmu" for k, d in (("A", a_dir), ("B", b_dir))}
        trees = {k: extract(str(p)) for k, p in fmus.items()}
        counts = {}
        for k in ("A", "B"):
            _, st = SP.run_once(fmus[k], trees[k], variant, name, dt, "hold", duration, {}, True)
            counts[k] = "/".join(str(st.get(c, "?")) for c in ("steps", "f", "J", "LU"))
        cpu = {"A": [], "B": []}
        for _ in range(pairs):
            for k in ("A", "B"):
                c, _ = SP.run_once(fmus[k], trees[k], variant, name, dt, "hold", duration, {},
                                   False)
                cpu[k].append(c)
        r = [a / b for a, b in zip(cpu["A"], cpu["B"])]
        out.append((f"{variant} {name} {duration:g} s at {dt * 1e3:g} ms",
                    statistics.median(cpu["A"]), statistics.median(cpu["B"]),
                    statistics.median(r), min(r), max(r), counts["A"], counts["B"]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmu",
                    help="folder with H2Poster.fmu and H2Road.fmu (default build/fmu)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="folder with the FMUs of 'today' (53eda9e) for the trace A/B")
    ap.add_argument("--duration", type=float, default=20.0,
                    help="simulated seconds of the closed loop and the RK4 run (default 20)")
    ap.add_argument("--repeat", type=int, default=3, help="closed-loop repeats (best kept)")
    ap.add_argument("--pairs", type=int, default=3, help="A/B pairs per scenario (default 3)")
    ap.add_argument("--out", type=Path, default=None, help="Markdown file to write")
    a = ap.parse_args(argv)
    if a.repeat < 1 or a.pairs < 1 or not a.duration > 0:
        ap.error("--repeat and --pairs: at least 1; --duration: > 0")
    fmu = a.fmu_dir / "H2Poster.fmu"
    for p in [fmu, *([a.baseline / f"{v}.fmu" for v in ("H2Poster", "H2Road")]
                     if a.baseline else []), a.fmu_dir / "H2Road.fmu"]:
        if not p.is_file():
            ap.error(f"{p}: not found (build it: h2plant build-fmu -o {p.parent})")
    load = os.getloadavg()
    tic = time.perf_counter()
    rows = []
    for label, values in (("trace (solver_preset = 0)", {}),
                          ("task (solver_preset = 1)", {"solver_preset": 1})):
        wall, each, st = best_of(fmu, values, 0.002, a.duration, a.repeat)
        rtf = a.duration / wall
        target = (f">= {CLOSED_LOOP_TARGET:g}x (goal {CLOSED_LOOP_GOAL:g}x): "
                  f"{'met' if rtf >= CLOSED_LOOP_TARGET else 'not met'}"
                  if values else "reference")
        rows.append((f"closed loop H2Poster ISO C 20 m/s, 2 ms, {label}",
                     f"{rtf:.1f}x real time ({wall / (a.duration / 0.002) * 1e6:.0f} us per "
                     f"step, doStep median {np.median(each) * 1e6:.0f} us; steps / f / J / LU "
                     f"{st.get('steps')}/{st.get('f')}/{st.get('J')}/{st.get('LU')})", target))
    from make_results import FIXED_STEP_LIMITS

    h_rk4 = FIXED_STEP_LIMITS[6]
    _, each, st = best_of(fmu, {"solver": 6, "fixed_step": h_rk4}, 0.001, a.duration, 1)
    med, p999 = np.median(each) * 1e6, np.percentile(each, 99.9) * 1e6
    rows.append((f"fixed-step RK4 at {h_rk4 * 1e3:g} ms (its stable step; 1 ms is not on the "
                 "calibrated data), 1 ms doStep, H2Poster ISO C 20 m/s: doStep wall time",
                 f"median {med:.1f} us, 99.9th percentile {p999:.1f} us ({st.get('f')} f)",
                 f"<= {RK4_MEDIAN_US:g} / {RK4_P999_US:g} us: "
                 f"{'met' if med <= RK4_MEDIAN_US and p999 <= RK4_P999_US else 'not met'}"))
    ab = ab_trace(a.baseline, a.fmu_dir, a.pairs) if a.baseline else []
    for case, ca, cb, r, rmin, rmax, na, nb in ab:
        rows.append((f"trace A/B {case}", f"today {ca * 1e3:.0f} ms, now {cb * 1e3:.0f} ms CPU: "
                     f"{r:.2f}x faster (pairs {rmin:.2f}..{rmax:.2f}; steps/f/J/LU {na} -> "
                     f"{nb})", f">= {AB_TARGET:g}x: {'met' if r >= AB_TARGET else 'not met'}"))
    wall = time.perf_counter() - tic
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True).stdout.strip()
    except OSError:
        rev = "?"
    cmd = "python benchmarks/targets.py " + " ".join(sys.argv[1:] if argv is None else argv)
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# Issue 26 targets", "",
             f"Written by `{cmd}` in {wall:.0f} s; do not edit by hand. {now}, "
             f"{platform.node()}, {os.cpu_count()} CPUs, load average at start "
             f"{' '.join(f'{x:.2f}' for x in load)}; code at commit {rev}. Times are wall "
             "(closed loop, doStep) or CPU (A/B) on this machine as loaded at the time.", "",
             "| target | measured | bound |", "|---|---|---|"]
    lines += [f"| {r[0]} | {r[1]} | {r[2]} |" for r in rows]
    text = "\n".join(lines) + "\n"
    if a.out:
        a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
