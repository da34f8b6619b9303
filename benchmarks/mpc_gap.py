"""Where the gap between the best causal controller and the clairvoyant bound lies (issue 28).

    python benchmarks/mpc_gap.py [--kpis docs/control/kpis.csv] [--bound-iterations N]
        [--out benchmarks/RESULTS_mpc_gap.md]

On the bound's stretch of the campaign's target road (``h2plant control``: the first
``[clairvoyant] duration`` seconds of iso_C_20, the reduced plant, the campaign's sensor noise,
its noise seed and its 2 ms delay), ``mpc_wk`` is run with what a causal controller lacks
given back one piece at a time: sensors without noise, then without delay, then the road ahead
over the horizon (a preview sensor), then all of it, and with longer horizons and a finer
prediction step at full information; and without the compensation of the known sensor delay
(``sensor_delay``) that the campaign gives the model-based designs, without its causal
wheelbase preview, with its force as the decision instead of about a nominal damper
(``c_nominal`` 0), and as it was before both (the former defaults). Diagnostics of the
horizon: the force as the decision at 0.3 s, the plain ``mpc`` (no Wk filter, no terminal
cost) and a plant whose valves lag by 0.5 ms instead of 10 ms, each at 0.1 and 0.3 s. Each
row: Wk RMS, tyre-load RMS, the comfort gain over the best constant current and its share of
the bound's gain, as ``docs/control/summary.md`` states them (the bound and the best constant
are read from ``--kpis``, the campaign's ``kpis.csv``), and for the MPCs the share of their
planned later forces that push with the plan's own predicted motion (which no valve makes).

If a controller given everything it lacks (full information) still stays far below the bound,
the gap is the design's (its convexified force box on a linear model, its horizon), not the
information a causal controller cannot have.

``--bound-iterations N`` (N > 0, 1-6 s of IPOPT CPU per iteration and start) also solves the
bound again, as ``h2plant control`` does (from the best constant and from ``mpc_wk``'s
schedule), and replays its schedule with each corner's two valves at their mean current, as
every design here commands them: what the eight independent currents add.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

TARGET = "iso_C_20"


def _bound_rows(path: Path):
    """(bound Wk, best constant's label and Wk) on the bound window, from the campaign's CSV."""
    if not path.is_file():
        raise SystemExit(f"mpc_gap: --kpis {path}: no such file (the kpis.csv that h2plant "
                         "control writes, with its clairvoyant bound)")
    bound, consts = None, {}
    with open(path) as fh:
        for r in csv.DictReader(fh):
            if r["excitation"] != TARGET or r["condition"] != "reduced plant" or r["status"] != "ok":
                continue
            if r["kind"] == "clairvoyant":
                bound = (float(r["wk_rms_az"]), float(r["tyre_load_rms_rel"]))
            elif r["kind"] == "constant":
                consts[r["case"]] = (float(r["wk_rms_az"]), float(r["tyre_load_rms_rel"]))
    if bound is None or not consts:
        raise SystemExit(f"mpc_gap: {path} has no clairvoyant bound or constant rows of {TARGET} "
                         "on the reduced plant (run h2plant control first)")
    best = min(consts, key=lambda k: consts[k][0])
    return bound, best, consts[best]


#: the valve lag [s] of the rows that ask what a faster valve would give (the plant's
#: ``ces.time_constant`` set to it as well as the design's)
FAST_VALVE = 0.0005

#: mpc_wk as it was before its force was decided about a nominal damper and before the
#: wheelbase preview (its defaults until 2026-12-22)
FORMER = {"c_nominal": 0.0, "wheelbase_preview": False, "w_wk": 512.0}

VARIANTS = [
    # label, design, options, sensor noise, delay; the designs compensate the campaign's
    # delay (sensor_delay, as h2plant control sets it) unless a row says otherwise
    ("the former mpc_wk (the force itself as decision, no wheelbase preview, w_wk 512)",
     "mpc_wk", FORMER, True, True),
    ("mpc_wk without the wheelbase preview", "mpc_wk", {"wheelbase_preview": False}, True,
     True),
    ("mpc_wk with the force itself as decision (c_nominal 0)", "mpc_wk", {"c_nominal": 0.0},
     True, True),
    ("mpc_wk without the delay compensation (sensor_delay 0)", "mpc_wk",
     {"sensor_delay": 0.0}, True, True),
    ("mpc_wk (the campaign's: causal, noisy sensors, 2 ms delay compensated)", "mpc_wk", {},
     True, True),
    ("mpc_wk, causal as the campaign's, horizon 0.2 s", "mpc_wk", {"horizon": 0.2}, True,
     True),
    ("mpc_wk, sensors without noise", "mpc_wk", {}, False, True),
    ("mpc_wk, sensors without noise or delay", "mpc_wk", {"sensor_delay": 0.0}, False, False),
    ("mpc_wk with the road ahead (preview), noisy sensors, delay", "mpc_wk",
     {"preview": True}, True, True),
    ("mpc_wk, full information (preview, no noise, no delay)", "mpc_wk",
     {"preview": True, "sensor_delay": 0.0}, False, False),
    ("full information, prediction step 2 ms", "mpc_wk",
     {"preview": True, "step": 0.002, "sensor_delay": 0.0}, False, False),
    ("full information, horizon 0.2 s", "mpc_wk",
     {"preview": True, "horizon": 0.2, "sensor_delay": 0.0}, False, False),
    ("full information, horizon 0.3 s", "mpc_wk",
     {"preview": True, "horizon": 0.3, "sensor_delay": 0.0}, False, False),
    ("full information, horizon 0.3 s, the force itself as decision (c_nominal 0)", "mpc_wk",
     {"preview": True, "horizon": 0.3, "sensor_delay": 0.0, "c_nominal": 0.0}, False, False),
    ("the plain mpc (no Wk filter, no terminal cost), full information", "mpc",
     {"preview": True, "sensor_delay": 0.0}, False, False),
    ("the plain mpc, full information, horizon 0.3 s", "mpc",
     {"preview": True, "horizon": 0.3, "sensor_delay": 0.0}, False, False),
    ("full information, valves of 0.5 ms lag instead of 10 ms (plant and design; a plant with "
     "its own, higher bound: the share is of the 10 ms plant's)", "mpc_wk",
     {"preview": True, "sensor_delay": 0.0, "time_constant": FAST_VALVE}, False, False),
    ("full information, valves of 0.5 ms lag, horizon 0.3 s", "mpc_wk",
     {"preview": True, "horizon": 0.3, "sensor_delay": 0.0, "time_constant": FAST_VALVE},
     False, False),
    ("lqr_wk without the delay compensation", "lqr_wk", {"sensor_delay": 0.0}, True, True),
    ("lqr_wk (the campaign's)", "lqr_wk", {}, True, True),
]


CAMPAIGN_ROW = next(v[0] for v in VARIANTS if v[0].startswith("mpc_wk (the campaign's"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kpis", type=Path, default=ROOT / "docs" / "control" / "kpis.csv",
                    help="the campaign's kpis.csv with the bound (default docs/control/)")
    ap.add_argument("--bound-iterations", type=int, default=0,
                    help="solve the bound again for N IPOPT iterations and replay it with "
                    "paired valves (default 0: not)")
    ap.add_argument("--out", type=Path, default=None, help="write the table to this file")
    args = ap.parse_args(argv)
    if args.bound_iterations < 0:
        ap.error(f"--bound-iterations {args.bound_iterations}: expected N >= 0")

    from h2plant.control.controllers import design
    from h2plant.control.manoeuvres import design_delay, load_campaign
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _campaign_noise, _shorten, kpi_skip, kpis_of

    (b_wk, b_tyre), best_label, (c_wk, c_tyre) = _bound_rows(args.kpis)
    g_bound = 1 - b_wk / c_wk
    campaign = load_campaign()
    names = list(campaign["excitations"])
    ex0 = campaign["excitations"][TARGET]
    dt = campaign["dt"]
    ex = _shorten(ex0, min(1.0, campaign["clairvoyant"]["duration"] / ex0.duration), dt)
    seed = 100 + names.index(TARGET)  # the campaign's noise seed of this road
    plant = reduced_plant("H2Poster", dt=dt)
    skip = kpi_skip(ex)
    noise = _campaign_noise(campaign)
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load0 = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    rows = []

    def row(label, run, cpu, ctrl=None):
        k = kpis_of(run, None, ex, skip)
        g = 1 - k["wk_rms_az"] / c_wk
        push = getattr(ctrl, "plan_pushing", None)
        push = 100.0 * push[0] / push[1] if push and push[1] else float("nan")
        rows.append((label, k["wk_rms_az"], k["tyre_load_rms_rel"], g, g / g_bound, push, cpu))
        print(f"{label}: Wk {k['wk_rms_az']:.4f}, tyre {k['tyre_load_rms_rel']:.4f}, gain "
              f"{100 * g:.2f} %, share {100 * g / g_bound:.1f} %", flush=True)
        return run

    runs = {}
    extra: list[str] = []
    nominal_delay = design_delay(campaign)
    for label, name, opts, noisy, delayed in VARIANTS:
        c = design(name, "H2Poster", dt, road_class=ex.road_class, speed=ex.speed,
                   **{"sensor_delay": nominal_delay, **opts})
        tic = time.process_time()
        p = plant if "time_constant" not in opts else reduced_plant(
            "H2Poster", dt=dt, params={"ces.time_constant": opts["time_constant"]})
        run = p.closed_loop(c, ex, noise=noise if noisy else None,
                                delay=campaign["delay"] if delayed else 0.0, seed=seed,
                                case=label)
        runs[label] = row(label, run, time.process_time() - tic, c)
    if args.bound_iterations:
        from h2plant.control.clairvoyant import clairvoyant_bound

        start = runs[CAMPAIGN_ROW].u[:-1]
        tic = time.process_time()
        b = clairvoyant_bound(ex, plant=plant, currents=campaign["currents"], skip=skip,
                              warm_starts=[start], max_iter=args.bound_iterations)
        cpu = time.process_time() - tic
        U = np.asarray(b.currents, float)
        row(f"the bound again ({args.bound_iterations} IPOPT iterations from the best constant "
            "and from mpc_wk's schedule), eight currents", plant.run_schedule(ex, U), cpu)
        for st in b.stats.get("starts", []):
            print(f"  bound from {st['start']}: Wk {st['wk_rms_az']:.4f}, tyre "
                  f"{st['tyre_load_rms_rel']:.4f}, {st.get('iterations')} iterations, "
                  f"{st.get('cpu', 0):.0f} s CPU", flush=True)
            extra.append(f"- IPOPT from {st['start']} ({st.get('iterations')} iterations, "
                         f"{st.get('cpu', 0):.0f} s CPU): Wk {st['wk_rms_az']:.4f}, tyre load "
                         f"{st['tyre_load_rms_rel']:.4f}.")
        from h2plant.control.controllers import VALVES
        from h2plant.control.valve_map import ValveForceMap

        P = U.copy()
        for reb, comp in ValveForceMap().layout.values():  # each corner's two valve inputs
            ir, ic = VALVES.index(reb), VALVES.index(comp)
            P[:, ir] = P[:, ic] = 0.5 * (U[:, ir] + U[:, ic])
        row("its schedule with each corner's two valves at their mean current",
            plant.run_schedule(ex, P), 0.0)

    L = ["# Where the gap to the clairvoyant bound lies", "",
         f"- Command: `python benchmarks/mpc_gap.py {' '.join(sys.argv[1:] if argv is None else argv)}`",
         f"- Date: {started}; machine: {platform.processor() or platform.machine()}, "
         f"{os.cpu_count()} logical CPUs, Python {platform.python_version()}; load average "
         f"at the start {load0}",
         f"- Road: the first {ex.duration:g} s of {TARGET} on the reduced plant (the bound's "
         f"stretch), noise seed {seed}, the campaign's noise and {1000 * campaign['delay']:g} ms "
         "delay where a row keeps them.",
         f"- Bound (from `{args.kpis.relative_to(ROOT) if args.kpis.is_relative_to(ROOT) else args.kpis}`): "
         f"Wk {b_wk:.4f} m/s², tyre load {b_tyre:.4f}; best constant "
         f"{best_label.split('/')[-1].replace(' (reduced plant)', '')}: Wk {c_wk:.4f}, tyre load "
         f"{c_tyre:.4f}; the bound's gain {100 * g_bound:.2f} %. A row's road holding is as the "
         f"bound's when its tyre load is at most {c_tyre:.4f}.", "",
         "Plan pushing: the share of the MPC's planned later forces (steps 2..N of each "
         "solve) that push with the plan's own predicted stroke rate, which no valve can make.",
         "",
         "| case | Wk RMS [m/s²] | tyre load RMS / static | road holding as the bound's | "
         "gain [%] | share of the bound [%] | plan pushing [%] | CPU [s] |",
         "|---|---|---|---|---|---|---|---|"]
    for label, wk, ty, g, s, push, cpu in rows:
        L.append(f"| {label} | {wk:.4f} | {ty:.4f} | {'yes' if ty <= c_tyre else 'no'} | "
                 f"{100 * g:.2f} | {100 * s:.1f} | "
                 f"{'' if push != push else f'{push:.1f}'} | {cpu:.1f} |")
    if extra:
        L += ["", "The bound's starts:", ""] + extra
    text = "\n".join(L) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
