"""Closed-loop speed: 20 s of ISO 8608 class C at 20 m/s on H2Poster with a controller in
Python at 2 ms, against the target of 2 s of CPU (10x real time), and where the time goes;
and the model-predictive controller's CPU per control step with each QP solver it can use.

Runs each controller ``--repeat`` times and reports min/median/max CPU, split into the FMU's
``fmi2DoStep`` (its internal solver), the controller's ``step`` and the loop itself, plus the
FMU solver's work counters. The MPC table replays the sensor samples of one closed-loop run on
the reduced plant (noise and delay as the campaign's) through the controller alone, every
solver and two horizons, and states whether the median and the 99th percentile of the CPU per
step stay below the 2 ms control step. Usage::

    python benchmarks/closed_loop_speed.py [--fmu build/fmu/H2Poster.fmu] [--repeat 5]
        [--out benchmarks/RESULTS_closed_loop.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import replace

import numpy as np

from h2plant.control import DEFAULTS, design
from h2plant.control.manoeuvres import load_campaign


def timed_run(fmu, ctrl, ex):
    """The closed loop of h2plant.control.closed_loop with the three parts timed apart."""
    from h2plant.control.closed_loop import _Raw
    from h2plant.fmu.sim import FmuInstance, parse_solver_stats

    inst = FmuInstance(fmu)
    inst.fmu.setDebugLogging(True, ["logSolver"])
    dt = ctrl.dt
    n = int(round(ex.duration / dt))
    t = np.arange(n + 1) * dt
    z = ex.inputs(t)
    names = list(ctrl.inputs)
    from h2plant.control.closed_loop import CAMPAIGN_START_VALUES

    inst.initialize(values={**CAMPAIGN_START_VALUES, **{k: v[0] for k, v in z.items()},
                            **{k: 1.0 for k in ctrl.outputs}})
    raw = _Raw(inst.fmu, inst.vr(list(ctrl.outputs) + list(z)), inst.vr(names))
    cols = [np.asarray(v) for v in z.values()]
    ctrl.reset()
    t_fmu = t_ctrl = 0.0
    pt = time.process_time
    tic = pt()
    raw.get()
    for k in range(n):
        a = pt()
        I = ctrl.step(t[k], raw.y)
        b = pt()
        raw.u[:8] = I
        for j, c in enumerate(cols):
            raw.u[8 + j] = c[k]
        raw.set()
        c0 = pt()
        raw.step(t[k], t[k + 1] - t[k])
        c1 = pt()
        raw.get()
        t_ctrl += b - a
        t_fmu += c1 - c0
    total = pt() - tic
    inst.fmu.terminate()
    stats = parse_solver_stats(inst.log)
    inst.fmu.freeInstance()
    return total, t_fmu, t_ctrl, stats


def mpc_table(duration):
    """The MPC's CPU per control step by QP solver and horizon (controller alone)."""
    from h2plant.control.mpc import SOLVERS
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _campaign_noise
    from h2plant.vehicle import CORNERS

    camp = load_campaign()
    ex = replace(camp["excitations"]["iso_C_20"], duration=duration, taper=0.25 * duration)
    plant = reduced_plant("H2Poster", dt=camp["dt"])
    run = plant.closed_loop(design("lqr"), ex, noise=_campaign_noise(camp),
                            delay=camp["delay"], seed=1)
    sens = [f"az_corner_{c}" for c in CORNERS] + [f"stroke_vel_{c}" for c in CORNERS]
    Y = np.column_stack([run[n] for n in sens])
    out = [f"MPC CPU per control step (controller alone, {Y.shape[0] - 1} steps of sensor "
           f"samples from a {duration:g} s lqr run on the reduced plant; prediction step "
           f"{1e3 * DEFAULTS['mpc']['step']:g} ms; real time at 2 ms: median and 99th "
           "percentile below 2 ms):", "",
           "| solver | horizon [s] | QP size | median [us] | 99th percentile [us] | max [us] | "
           "real time |", "|---|---|---|---|---|---|---|"]
    for solver in SOLVERS:
        for horizon in (0.1, 0.2):
            try:
                c = design("mpc", solver=solver, horizon=horizon)
            except Exception as exc:  # noqa: BLE001 - a solver that refuses is a result
                out.append(f"| {solver} | {horizon:g} | | failed: {exc} | | | |")
                continue
            c.reset()
            times = []
            for k in range(Y.shape[0] - 1):
                tic = time.process_time()
                c.step(run.t[k], Y[k])
                times.append(time.process_time() - tic)
            tt = np.array(times[20:]) * 1e6
            med, p99 = np.median(tt), np.percentile(tt, 99)
            out.append(f"| {solver} | {horizon:g} | {4 * c.N} | {med:.0f} | {p99:.0f} | "
                       f"{tt.max():.0f} | {'yes' if p99 < 2000 else 'no'} |")
            print(out[-1], file=sys.stderr)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", default="build/fmu/H2Poster.fmu")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--controllers", nargs="+",
                    default=["constant", "skyhook", "lqr", "lqr_wk", "mpc", "mpc_wk"])
    ap.add_argument("--mpc-duration", type=float, default=4.0,
                    help="seconds of sensor samples replayed through the MPC per solver")
    ap.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = ap.parse_args(argv)
    ex = replace(load_campaign()["excitations"]["iso_C_20"], duration=args.duration)
    lines = [f"# Closed-loop speed ({time.strftime('%Y-%m-%d')}, "
             f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.2f} at "
             "the start)", "",
             f"`python benchmarks/closed_loop_speed.py --fmu {args.fmu} --repeat {args.repeat} "
             f"--duration {args.duration:g}`: H2Poster, {ex.name} ({args.duration:g} s at 20 m/s), "
             "controller at 2 ms, FMU at its default tolerances. Target: CPU <= 0.1 s per "
             "simulated second (2 s for 20 s).", "",
             "| controller | CPU min / median / max [s] | per sim. s (median) | of which FMU doStep | "
             "controller step | loop | us per step | FMU steps per 2 ms | f evals | Jacobians | "
             "meets 0.1 s/s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in args.controllers:
        runs = [timed_run(args.fmu, design(name, "H2Poster", 0.002), ex)
                for _ in range(args.repeat)]
        tot = [r[0] for r in runs]
        med = statistics.median(tot)
        r = runs[tot.index(med)] if med in tot else runs[0]
        n = int(round(args.duration / 0.002))
        st = r[3]
        lines.append(
            f"| {name} | {min(tot):.2f} / {med:.2f} / {max(tot):.2f} | {med / args.duration:.3f} | "
            f"{r[1] / r[0]:.0%} | {r[2] / r[0]:.0%} | {(r[0] - r[1] - r[2]) / r[0]:.0%} | "
            f"{1e6 * med / n:.0f} | {st.get('steps', 0) / n:.2f} | {st.get('f', 0)} | "
            f"{st.get('J', 0)} | {'yes' if med / args.duration <= 0.1 else 'no'} |")
        print(lines[-1], file=sys.stderr)
    lines += ["", *mpc_table(args.mpc_duration)]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
