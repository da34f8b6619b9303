"""How firm mpc_wk's share of the clairvoyant bound is, and which plant data its robustness loss
comes from (issue 28), on the reduced plant.

    python benchmarks/mpc_wk_sensitivity.py [--kpis docs/control/kpis.csv] [--seeds 104 7 9]
        [--out benchmarks/RESULTS_mpc_wk_sensitivity.md]

1. **Noise seeds.** On the bound's stretch of iso_C_20 (as ``h2plant control`` and
   ``benchmarks/mpc_gap.py``: its first ``[clairvoyant] duration`` seconds, the campaign's
   noise and 2 ms delay), ``mpc_wk`` with its defaults, as it was before its nominal damper
   and wheelbase preview (``c_nominal`` 0, no preview, ``w_wk`` 512), designed for a 15 ms
   valve lag (the robustness remedy of part 2), and with its estimator's rear road exactly in
   the front's tracks (``rear_road_noise`` 0), each with the sensor
   noise drawn from several seeds (the campaign's is 104): the share of the bound's gain (the
   bound and the best constant from ``--kpis``).
2. **The robustness corner that costs most.** The campaign's corner plant ``lhlh`` (narrow
   chamber lines, large accumulators, small and slow valves: ``[robustness]`` of
   ``model/control/campaign.toml``) and each of its four data moved alone, over the whole 20 s
   of iso_C_20: the constant currents on that plant, and ``mpc_wk`` designed on the nominal
   plant (its defaults, without the wheelbase preview, with the force as decision, the former
   design, and designed for a 15 ms valve lag), each scored as the robustness table of
   ``docs/control/summary.md`` scores it: the least comfort gain over the constant currents of
   no better road holding (tyre-load RMS at most 5 % above the controller's).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

TARGET = "iso_C_20"
FORMER = {"c_nominal": 0.0, "wheelbase_preview": False, "w_wk": 512.0}
DESIGNS = [
    ("mpc_wk (defaults)", {}),
    ("without the wheelbase preview", {"wheelbase_preview": False}),
    ("the force as decision (c_nominal 0)", {"c_nominal": 0.0}),
    ("the former mpc_wk", FORMER),
    ("designed for a 15 ms valve lag", {"time_constant": 0.015}),
]

SEED_DESIGNS = [DESIGNS[0], DESIGNS[3], DESIGNS[4],
                ("the rear exactly in the front's tracks (rear_road_noise 0)",
                 {"rear_road_noise": 0.0})]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kpis", type=Path, default=ROOT / "docs" / "control" / "kpis.csv",
                    help="the campaign's kpis.csv with the bound (default docs/control/)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[104, 7, 9],
                    help="sensor-noise seeds of part 1 (default 104 7 9; 104 is the campaign's)")
    ap.add_argument("--out", type=Path, default=None, help="write the tables to this file")
    args = ap.parse_args(argv)

    from mpc_gap import _bound_rows

    from h2plant.control.clairvoyant import constant_runs
    from h2plant.control.controllers import design
    from h2plant.control.manoeuvres import design_delay, load_campaign
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _campaign_noise, _shorten, kpi_skip, kpis_of
    from h2plant.progress import Progress

    (b_wk, _), best_label, (c_wk, _) = _bound_rows(args.kpis)
    g_bound = 1 - b_wk / c_wk
    campaign = load_campaign()
    dt, noise, delay = campaign["dt"], _campaign_noise(campaign), campaign["delay"]
    ex_full = campaign["excitations"][TARGET]
    ex5 = _shorten(ex_full, min(1.0, campaign["clairvoyant"]["duration"] / ex_full.duration), dt)
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load0 = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    tic = time.perf_counter()

    def run(plant, ex, opts, seed):
        c = design("mpc_wk", "H2Poster", dt, road_class=ex.road_class, speed=ex.speed,
                   sensor_delay=design_delay(campaign), **opts)
        r = plant.closed_loop(c, ex, noise=noise, delay=delay, seed=seed)
        return kpis_of(r, None, ex, kpi_skip(ex))

    nominal = reduced_plant("H2Poster", dt=dt)
    rob = campaign["robustness"]
    names = [p[0] for p in rob["parameters"]]
    corner = rob["corners"]["lhlh"]
    plants = [("lhlh (all four)", corner)] + [(f"{n} = {corner[n]:g} (SI) alone", {n: corner[n]})
                                              for n in names]
    n_runs = len(SEED_DESIGNS) * len(args.seeds) + len(plants) * (len(DESIGNS) + 1)
    bar = Progress(n_runs, "mpc_wk sensitivity")
    seeds_rows = []
    for label, opts in SEED_DESIGNS:
        shares = []
        for seed in args.seeds:
            k = run(nominal, ex5, opts, seed)
            shares.append((seed, k["wk_rms_az"], (1 - k["wk_rms_az"] / c_wk) / g_bound))
            bar.step(f"{label}, seed {seed}")
        seeds_rows.append((label, shares))
    skip = kpi_skip(ex_full)
    corner_rows = []
    for plabel, params in plants:
        plant = reduced_plant("H2Poster", dt=dt, params=params)
        consts = [k for _, k in constant_runs(plant, ex_full, campaign["currents"], skip).values()]
        bar.step(f"{plabel}: constant currents")
        cells = []
        for dlabel, opts in DESIGNS:
            k = run(plant, ex_full, opts, 100 + list(campaign["excitations"]).index(TARGET))
            peers = [c for c in consts
                     if c["tyre_load_rms_rel"] <= 1.05 * k["tyre_load_rms_rel"]]
            g = (min(1 - k["wk_rms_az"] / c["wk_rms_az"] for c in peers) if peers else
                 1 - k["wk_rms_az"] / min(c["wk_rms_az"] for c in consts))
            cells.append((g, k["wk_rms_az"], k["tyre_load_rms_rel"], not peers))
            bar.step(f"{plabel}: {dlabel}")
        corner_rows.append((plabel, cells))

    wall = time.perf_counter() - tic

    L = ["# mpc_wk: how firm its share of the bound is, and where its robustness goes", "",
         f"- Command: `python benchmarks/mpc_wk_sensitivity.py "
         f"{' '.join(sys.argv[1:] if argv is None else argv)}`",
         f"- Date: {started}; machine: {platform.processor() or platform.machine()}, "
         f"{os.cpu_count()} logical CPUs, Python {platform.python_version()}; load average at "
         f"the start {load0}; {wall:.0f} s wall",
         f"- Bound (from `{args.kpis.name}`): Wk {b_wk:.4f} m/s², the best constant "
         f"{best_label.split('/')[-1]} {c_wk:.4f}: gain {100 * g_bound:.2f} %.", "",
         f"## Share of the bound on its {ex5.duration:g} s, by sensor-noise seed", "",
         "| design | " + " | ".join(f"seed {s}" + (" (the campaign's)" if s == 104 else "")
                                    for s in args.seeds) + " | mean |",
         "|---|" + "---|" * (len(args.seeds) + 1)]
    for label, shares in seeds_rows:
        mean = sum(s for _, _, s in shares) / len(shares)
        L.append(f"| {label} | " + " | ".join(f"{100 * s:.1f} % (Wk {wk:.4f})"
                                              for _, wk, s in shares) + f" | {100 * mean:.1f} % |")
    L += ["", f"## The lhlh corner and its data one at a time, {ex_full.duration:g} s of "
          f"{TARGET}", "",
          "Each cell: the least comfort gain [%] over the constant currents of no better road "
          "holding on that plant (* none within 5 %: the gain over the most comfortable), "
          "Wk RMS [m/s²] / tyre-load RMS.", "",
          "| plant | " + " | ".join(d for d, _ in DESIGNS) + " |",
          "|---|" + "---|" * len(DESIGNS)]
    for plabel, cells in corner_rows:
        L.append(f"| {plabel} | " + " | ".join(
            f"{100 * g:.1f}{'*' if star else ''} ({wk:.3f} / {ty:.3f})"
            for g, wk, ty, star in cells) + " |")
    text = "\n".join(L) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
