"""What the clairvoyant bound costs: IPOPT's CPU per iteration, where it goes (MUMPS, function
evaluations) and the problem's size, against the length of road bounded.

For each duration the class C road at 20 m/s of the campaign (its first seconds), the
multiple-shooting NLP of ``h2plant.control.clairvoyant`` from the best constant current, a few
IPOPT iterations timed apart from the per-call setup. The campaign bounds ``[clairvoyant] duration``
seconds of the road because of these numbers. Usage::

    python benchmarks/clairvoyant_cost.py [--durations 1 5 20] [--iterations 10]
        [--hessian gauss-newton exact]
        [--out benchmarks/RESULTS_clairvoyant.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np


def measure(duration, iterations, hessian):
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
                       cv.stroke_window(), hessian=hessian)
    W0 = prob.initial_guess(np.full((t.size - 1, 8), best))
    # the same problem solved for 1 and for 1 + k iterations: the difference is k iterations,
    # without the per-call setup (CasADi's first evaluations, IPOPT's initial point)
    setup_build = time.process_time() - tic
    _, st1 = prob.solve(W0, max_iter=1)
    _, st2 = prob.solve(W0, max_iter=1 + iterations)
    k = max(st2["iterations"] - st1["iterations"], 1)
    per_iter = (st2["cpu"] - st1["cpu"]) / k
    setup = setup_build + st1["cpu"] - per_iter
    return {"duration": duration, "hessian": hessian, "intervals": t.size - 1,
            "variables": int(prob.lbx.size), "setup": setup, "per_iter": per_iter,
            "iterations": k, "objective": st2["objective"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[1.0, 5.0, 20.0])
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--hessian", nargs="+", default=["gauss-newton"],
                    choices=["gauss-newton", "exact"])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    lines = [f"# Clairvoyant bound: cost against road length ({time.strftime('%Y-%m-%d')}, "
             f"{platform.machine()}, {os.cpu_count()} cores, load average {load:.2f} at the "
             "start)", "",
             f"`python benchmarks/clairvoyant_cost.py --durations "
             f"{' '.join(f'{d:g}' for d in args.durations)} --iterations {args.iterations} "
             f"--hessian {' '.join(args.hessian)}`: "
             "the campaign's class C road at 20 m/s (its first seconds), the NLP of "
             "h2plant.control.clairvoyant from the best constant current, IPOPT with MUMPS; "
             "CPU times (process time), so a loaded machine inflates them less than wall "
             "times.", "",
             "| road [s] | Hessian | intervals | variables | setup CPU [s] | CPU per iteration "
             f"[s] | objective after {args.iterations + 1} iterations [(m/s²)²] |",
             "|---|---|---|---|---|---|---|"]
    for h in args.hessian:
        for d in args.durations:
            m = measure(d, args.iterations, h)
            lines.append(f"| {d:g} | {h} | {m['intervals']} | {m['variables']} | "
                         f"{m['setup']:.1f} | {m['per_iter']:.2f} | {m['objective']:.4f} |")
            print(lines[-1], file=sys.stderr)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
