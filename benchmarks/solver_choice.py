"""Work-precision of the FMU's integration methods (the Rosenbrock tableaus, DOPRI5 and AUTO),
and whether W-method Jacobian reuse pays.

For each test model (and, with ``--spec``, any PlantSpec) and each (tableau, jacobian_reuse)
pair, runs the FMU's Co-Simulation over a scenario at several tolerances and records the time
spent inside ``fmi2DoStep``, the work counters and the error against a tight reference on the
communication grid. Prints the table and, per model and tolerance, the fastest configuration
among those meeting the accuracy of the best one within a factor 3.

    python benchmarks/solver_choice.py                 # the fixture models of tests/
    python benchmarks/solver_choice.py --comm 0.001    # real-time style 1 ms steps
    python benchmarks/solver_choice.py --variant H2Road --t-end 3 \
        --input z_road_fl=bump:0.1:0.5:0.3:0.1        # a variant of h2plant.plant.VARIANTS
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))

from fmu_benchmark import scaled_error, scenario_inputs  # noqa: E402

CONFIGS = [  # (label, solver parameter, jacobian_reuse)
    ("ROS34PW2", 1, 1),
    ("ROS34PW2 reuse 3", 1, 3),
    ("ROS34PW2 reuse 10", 1, 10),
    ("ROS34PW2 reuse 30", 1, 30),
    ("RODAS4", 2, 1),
    ("RODAS3", 3, 1),
    ("DOPRI5", 4, 1),            # explicit: jacobian_reuse unused
    ("AUTO reuse 30", 5, 30),    # DOPRI5, ROS34PW2 (reuse 30) while stiff
]


STIFF_MODELS = {"robertson"}  # eigenvalues down to -1e4 over 1e5 s: no run for DOPRI5 alone


def cases():
    import fmu_models as M

    return {
        "robertson": (M.robertson_spec(), 1e5, {}, "log"),
        "vanderpol": (M.vanderpol_spec(), 2.0, {}, None),
        "quarter_car": (M.quarter_car_spec(), 1.0,
                        {"z_road": "bump:0.03:0.1:0.3:0.1", "I_valve": "step:1.6:0.3:0.6"}, None),
        "coupled_cars_10": (M.coupled_cars_spec(10), 1.0,
                            {f"z_road_{i}": f"bump:0.03:{0.1 + 0.02 * i}:0.3:0.1"
                             for i in range(10)}, None),
    }


def run_fmu(fmu, t, u, values):
    from h2plant.fmu.sim import FmuInstance, parse_solver_stats

    inst = FmuInstance(fmu)
    inst.fmu.setDebugLogging(True, ["logSolver"])
    start = dict(values)
    start.update(dict(zip(inst.inputs, u[0])))
    inst.initialize(values=start)
    vr_in, vr_out = inst.vr(inst.inputs), inst.vr(inst.outputs)
    y = np.empty((t.size, len(vr_out)))
    y[0] = inst.fmu.getReal(vr_out)
    inside = 0.0
    for k in range(t.size - 1):
        if vr_in:
            inst.fmu.setReal(vr_in, list(u[k]))
        tic = time.perf_counter()
        inst.fmu.fmi2DoStep(inst.fmu.component, float(t[k]), float(t[k + 1] - t[k]), 1)
        inside += time.perf_counter() - tic
        y[k + 1] = inst.fmu.getReal(vr_out)
    inst.fmu.terminate()
    stats = parse_solver_stats(inst.log)
    inst.fmu.freeInstance()
    return inside, y, stats


def main(argv=None) -> int:
    from h2plant.fmu.build import build_fmus
    from h2plant.reference import simulate_reference

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--comm", type=float, default=0.01,
                    help="communication step [s] (Robertson: logarithmic grid)")
    ap.add_argument("--rtol", type=float, nargs="+", default=[1e-3, 1e-4, 1e-5, 1e-6])
    ap.add_argument("--repeat", type=int, default=3, help="best of N timings")
    ap.add_argument("--models", nargs="+", default=None)
    ap.add_argument("--variant", help="add a variant of h2plant.plant.VARIANTS (run alone)")
    ap.add_argument("--t-end", type=float, default=1.0, help="with --variant [s]")
    ap.add_argument("--input", action="append", default=[], metavar="NAME=KIND:ARGS",
                    help="with --variant: scenario inputs (see fmu_benchmark.input_signal)")
    args = ap.parse_args(argv)

    all_cases = cases()
    if args.variant:
        from fmu_benchmark import load_spec

        all_cases = {args.variant: (load_spec(variant=args.variant), args.t_end,
                                    dict(s.split("=", 1) for s in args.input), None)}
    keys = args.models or list(all_cases)
    built = build_fmus([all_cases[k][0] for k in keys], ROOT / "build" / "solver_choice")
    print(f"{'model':<16} {'config':<18} {'rtol':>7} {'ms':>8} {'error':>9} {'steps':>6} "
          f"{'rej':>5} {'f':>7} {'J':>6} {'LU':>6}")
    best = {}
    for key, res in zip(keys, built):
        spec, t_end, inputs, grid = all_cases[key]
        if grid == "log":
            t = np.concatenate([[0.0], np.logspace(-5, np.log10(t_end), 60)])
        else:
            t = np.round(np.arange(0.0, t_end + 0.5 * args.comm, args.comm), 12)
        u = scenario_inputs(spec, t, inputs)
        ref = simulate_reference(spec, t, u, rtol=1e-11, atol=1e-13)
        for rtol in args.rtol:
            rows = []
            for label, solver, reuse in CONFIGS:
                if solver == 4 and key in STIFF_MODELS:
                    continue  # explicit: would need ~1e9 steps
                values = {"rtol": rtol, "atol": rtol, "solver": solver, "jacobian_reuse": reuse}
                times = []
                for _ in range(args.repeat):
                    secs, y, st = run_fmu(res.fmu, t, u, values)
                    times.append(secs)
                err = scaled_error(y, ref.y)
                rows.append((label, min(times) * 1e3, err, st))
                print(f"{key:<16} {label:<18} {rtol:7.0e} {min(times) * 1e3:8.3f} {err:9.2e} "
                      f"{st['steps']:6d} {st['rejected']:5d} {st['f']:7d} {st['J']:6d} "
                      f"{st['LU']:6d}")
            target = 3 * min(r[2] for r in rows)
            ok = [r for r in rows if r[2] <= max(target, rtol)]
            best[(key, rtol)] = min(ok, key=lambda r: r[1])[0]
    print("\nfastest configuration with error <= max(rtol, 3 x best error):")
    for (key, rtol), label in best.items():
        print(f"  {key:<16} rtol {rtol:7.0e}: {label}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
