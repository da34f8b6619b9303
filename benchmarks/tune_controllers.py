"""Tune the semi-active controllers' default gains on the H2Poster FMU (ISO 8608 class C,
20 m/s, the campaign's seed, sensor noise and delay) and print the table behind
``h2plant.control.controllers.DEFAULTS``.

For each design a small grid over its gains is run in closed loop; a candidate is scored by the
issue's target metric (``h2plant.control.report.comfort_gain``): its Wk-weighted RMS body
acceleration against every constant current whose dynamic tyre-load RMS is at most 5 % above
the candidate's (the smallest relative gain; higher is better), with the stop contacts no more
than theirs; a candidate that holds the road better than every constant (no peer) is scored by
its gain over the most comfortable constant. Nothing here is specific to today's plant: rerun it
after the model data change, and copy the best gains into ``DEFAULTS``. Usage::

    python benchmarks/tune_controllers.py [--fmu build/fmu/H2Poster.fmu] [--duration 20]
        [--controller skyhook ...] [--jobs 2] [--out benchmarks/RESULTS_tuning.md]
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import sys
import time
from dataclasses import replace

from h2plant.control.closed_loop import Case, run_cases
from h2plant.control.controllers import DEFAULTS, MODEL_BASED
from h2plant.control.manoeuvres import design_delay, load_campaign
from h2plant.control.report import evaluate, stop_limits
from h2plant.vehicle import CORNERS

GRIDS = {
    "skyhook": {"c_heave": [30000.0, 60000.0], "c_pitch": [60000.0], "c_roll": [60000.0]},
    "groundhook": {"c_ground": [7000.0, 10000.0, 14000.0]},
    "hybrid": {"alpha": [0.15, 0.3], "c_heave": [30000.0], "c_pitch": [60000.0],
               "c_roll": [60000.0], "c_ground": [10000.0, 14000.0]},
    "lqr": {"w_tyre": [16.0, 64.0], "r_force": [1.0, 3.0]},
    "lqr_wk": {"w_wk": [128.0, 512.0], "w_tyre": [1.0, 2.0], "r_force": [5.0, 10.0]},
    "mpc": {"w_tyre": [16.0, 64.0], "r_force": [3.0], "horizon": [0.1, 0.2],
            "c_nominal": [0.0, 3500.0], "wheelbase_preview": [False, True]},
    "mpc_wk": {"w_wk": [512.0, 1024.0, 2048.0], "r_force": [10.0], "c_nominal": [0.0, 3500.0, 4000.0],
               "wheelbase_preview": [False, True]},
}


def score(row, constants):
    import math

    from h2plant.control.report import bound_gain, comfort_gain

    g, peer = comfort_gain(row, constants)
    if peer is None or not math.isfinite(g):  # better road holding than every constant
        return bound_gain(row, constants)[0]
    return g


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", default="build/fmu/H2Poster.fmu")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--controller", action="append", default=None, choices=list(GRIDS))
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = ap.parse_args(argv)
    camp = load_campaign()
    ex = replace(camp["excitations"]["iso_C_20"], duration=args.duration)
    noise = {**{f"az_corner_{c}": camp["noise"]["accel"] for c in CORNERS},
             **{f"stroke_vel_{c}": camp["noise"]["vel"] for c in CORNERS}}
    cases = [Case(f"const {I:g}", args.fmu, ex, "constant", "H2Poster", {"current": I})
             for I in camp["currents"]]
    for name in args.controller or list(GRIDS):
        keys = list(GRIDS[name])
        for vals in itertools.product(*GRIDS[name].values()):
            opts = dict(zip(keys, vals))
            if name in MODEL_BASED:  # the sensor delay they compensate, as h2plant control
                opts["sensor_delay"] = design_delay(camp)
            cases.append(Case(f"{name} {opts}", args.fmu, ex, name, "H2Poster", opts,
                              noise=noise, delay=camp["delay"], dt=camp["dt"], seed=7))
    tic = time.perf_counter()
    load = os.getloadavg()[0]
    res = run_cases(cases, jobs=args.jobs)
    rows = evaluate(res, cases, {"H2Poster": stop_limits(args.fmu)})
    const = [r for r, c in zip(rows, cases) if c.controller == "constant"]
    out = [f"# Controller tuning: H2Poster, {ex.name} ({args.duration:g} s), "
           f"{time.strftime('%Y-%m-%d')}, {time.perf_counter() - tic:.0f} s wall", "",
           f"Machine: {platform.node()} ({os.cpu_count()} CPUs), load average {load:.2f} at "
           f"the start; {len(cases)} closed-loop runs.", "",
           f"`python benchmarks/tune_controllers.py --duration {args.duration:g}`, with the "
           "campaign's sensor noise, delay and seed; score = the least relative Wk gain over "
           "the constant currents whose tyre-load RMS is at most 5 % above the candidate's "
           "(the target asks for 0.15).", "",
           "| case | Wk RMS [m/s²] | tyre load RMS / static | stop contacts | score |",
           "|---|---|---|---|---|"]
    best = {}
    for r, c in zip(rows, cases):
        if r.status != "ok":
            out.append(f"| {c.name} | failed: {r.message} | | | |")
            continue
        s = score(r, const) if c.controller != "constant" else float("nan")
        out.append(f"| {c.name} | {r.kpis['wk_rms_az']:.4f} | "
                   f"{r.kpis['tyre_load_rms_rel']:.4f} | {r.kpis['stop_contacts']:g} | {s:.3f} |")
        if c.controller != "constant" and (c.controller not in best or s > best[c.controller][0]):
            best[c.controller] = (s, {k: v for k, v in c.options.items() if k in GRIDS.get(
                c.controller, {})})
    out += ["", "Best per design:", ""]
    for k, (s, o) in best.items():
        out.append(f"- {k}: {o} (score {s:.3f}; defaults in the code: {DEFAULTS[k]})")
    text = "\n".join(out) + "\n"
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
