"""What the clairvoyant bound costs: IPOPT's CPU per iteration, where it goes (MUMPS, function
evaluations) and the problem's size, against the length of road bounded.

For each duration the class C road at 20 m/s of the campaign (its first seconds), the
multiple-shooting NLP of ``h2plant.control.clairvoyant`` from the best constant current, a few
IPOPT iterations with its timing statistics. The campaign bounds ``[clairvoyant] duration``
seconds of the road because of these numbers. Usage::

    python benchmarks/clairvoyant_cost.py [--durations 1 5 20] [--iterations 10]
        [--out benchmarks/RESULTS_clairvoyant.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np


def measure(duration, iterations):
    import casadi as ca

    from h2plant.control import clairvoyant as cv
    from h2plant.control.manoeuvres import load_campaign
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _shorten, kpi_skip

    camp = load_campaign()
    ex0 = camp["excitations"]["iso_C_20"]
    ex = _shorten(ex0, duration / ex0.duration, camp["dt"])
    plant = reduced_plant("H2Poster", dt=camp["dt"])
    t, Z = plant.road(ex)
    skip = kpi_skip(ex)
    consts = cv.constant_runs(plant, ex, camp["currents"], skip)
    best = min(consts, key=lambda I: consts[I][1]["wk_rms_az"])
    tic = time.process_time()
    prob = cv._Problem(plant, t, Z, skip, consts[best][1]["tyre_load_rms_rel"],
                       cv.stroke_window())
    W0 = prob.initial_guess(np.full((t.size - 1, 8), best))
    nlpsol = ca.nlpsol
    timing = {}

    def capture(name, solver, nlp, opts):
        s = nlpsol(name, solver, nlp, opts)
        timing["solver"] = s
        return s

    ca.nlpsol = capture
    try:
        prob.solve(W0, max_iter=1)  # builds the solver (CasADi's derivatives), one iteration
        setup = time.process_time() - tic
        tic = time.process_time()
        _, st = prob.solve(W0, max_iter=iterations)
    finally:
        ca.nlpsol = nlpsol
    stats = timing["solver"].stats()
    fun = sum(v for k, v in stats.items() if k.startswith("t_proc_nlp_"))
    total = time.process_time() - tic
    return {"duration": duration, "intervals": t.size - 1, "variables": int(prob.lbx.size),
            "setup": setup, "per_iter": total / max(st["iterations"], 1),
            "fun_per_iter": fun / max(st["iterations"], 1), "iterations": st["iterations"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[1.0, 5.0, 20.0])
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    lines = [f"# Clairvoyant bound: cost against road length ({time.strftime('%Y-%m-%d')}, "
             f"{platform.machine()}, {os.cpu_count()} cores, load average {load:.2f} at the "
             "start)", "",
             f"`python benchmarks/clairvoyant_cost.py --durations "
             f"{' '.join(f'{d:g}' for d in args.durations)} --iterations {args.iterations}`: "
             "the campaign's class C road at 20 m/s (its first seconds), the NLP of "
             "h2plant.control.clairvoyant from the best constant current, IPOPT with MUMPS; "
             "CPU times (process time), so a loaded machine inflates them less than wall "
             "times.", "",
             "| road [s] | intervals | variables | setup CPU [s] | CPU per iteration [s] | "
             "of which CasADi functions [s] |", "|---|---|---|---|---|---|"]
    for d in args.durations:
        m = measure(d, args.iterations)
        lines.append(f"| {d:g} | {m['intervals']} | {m['variables']} | {m['setup']:.1f} | "
                     f"{m['per_iter']:.2f} | {m['fun_per_iter']:.2f} |")
        print(lines[-1], file=sys.stderr)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
