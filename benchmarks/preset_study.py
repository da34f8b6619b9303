"""Choose the FMU's task solver preset (``solver_preset`` = 1) by measurement (issue 26 item 1).

Every candidate solver setting runs the same experiments as the trace setting (the FMU's
defaults, ``solver_preset`` = 0) at each communication step asked for, through the sweep's own
stepping code (:func:`h2plant.sweep.runs._simulate`: the scenario's inputs and the road rig's PI
speed controller; the closed-loop controllers with their sensor noise and delay), and is
compared with trace on the issue's two criteria:

* **indicators**: every key performance indicator of :mod:`h2plant.sweep.kpis` that applies to
  the run (ISO 2631 ride values, dynamic tyre load, travel, roll and heave peaks, steady roll
  and lateral acceleration, overshoot, settling, the periodic amplitudes, the peak pressure),
  ``|k - k_trace| / |k_trace|``, bound 0.5 %. An indicator whose trace value is below its
  ``NEGLIGIBLE`` floor (roll of a symmetric bump: rounding) is scaled by that floor instead;
* **traces**: body (``z_body``, ``roll``, ``pitch``), the four strokes and the four tyre loads,
  ``max |y - y_trace| / swing(y_trace)``, bound 1 % (a signal swinging less than 1 % of its
  nominal value is scaled by 1 % of its nominal: not excited).

The experiments: the paper's (``model/scenarios``: wrap at 1, 5, 10 and 20 Hz on H2Poster, the
sleeping policeman and entry curving at 5 and 15 deg on H2Road), the control campaign's
(``model/control/campaign.toml``: its five ISO 8608 roads on H2Poster at a constant 1.0 A, the
sleeping policeman, curving and the ISO 7401 step steer on H2Road) and closed loops (skyhook
and groundhook on ISO C at 20 m/s, H2Poster). The fastest candidate (CPU inside the runs,
summed over everything) that meets both bounds on every run is the task preset; the command
prints the ``h2plant.plant.SOLVER_PRESETS`` entry to set with its measured guarantee. Rerun it
after the model data change. Example::

    python benchmarks/preset_study.py --fmu-dir build/fmu --out benchmarks/RESULTS_preset.md

``--quick`` runs one road, one wrap, the bump and the step steer at 2 and 10 ms (a check that
the command works, minutes).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

CORNERS = ("fl", "fr", "rl", "rr")
TRACES = ("z_body", "roll", "pitch", *(f"stroke_{c}" for c in CORNERS),
          *(f"Fz_tyre_{c}" for c in CORNERS))
KPI_BOUND = 5e-3    # issue 26 item 1: indicators within 0.5 % of trace
TRACE_BOUND = 1e-2  # issue 26 item 1: body, stroke and tyre-load traces within 1 % of their swing
#: trace values below which an indicator is not excited (its error is scaled by the floor):
#: 1e-4 rad of roll (0.006 deg), 0.1 mm, 1e-3 m/s2, 1e-3 of a tyre load, 1 ms, ...
NEGLIGIBLE = {"rad": 1e-4, "m": 1e-4, "m/s2": 1e-3, "m/s1.75": 1e-3, "1": 1e-3, "s": 1e-3,
              "Pa": 1e3}
NOT_EXCITED = 1e-2  # a trace swinging less than this fraction of its nominal value

#: candidate settings (name -> FMU solver parameters); "trace" is the FMU's defaults
CANDIDATES = {
    "ros_1e-2_reuse": {"solver": 1, "rtol": 1e-2, "atol": 1e-2, "jacobian_reuse": 100},
    "ros_1e-3_reuse": {"solver": 1, "rtol": 1e-3, "atol": 1e-3, "jacobian_reuse": 100},
    "ros_3e-4_reuse": {"solver": 1, "rtol": 3e-4, "atol": 3e-4, "jacobian_reuse": 100},
    "ros_1e-4_reuse": {"solver": 1, "rtol": 1e-4, "atol": 1e-4, "jacobian_reuse": 100},
    "auto_1e-3": {"solver": 5, "rtol": 1e-3, "atol": 1e-3},
    "auto_1e-4": {"solver": 5, "rtol": 1e-4, "atol": 1e-4},
    "auto_3e-5": {"solver": 5, "rtol": 3e-5, "atol": 3e-5},
    "auto_1e-5": {"solver": 5, "rtol": 1e-5, "atol": 1e-5},
    "ros_fix1ms_reuse": {"solver": 1, "fixed_step": 1e-3, "jacobian_reuse": 100},
}
DTS = (0.001, 0.002, 0.005, 0.01)


def experiments(road_duration: float, quick: bool):
    """The study's experiments (h2plant.sweep.runs.Experiment), with a label each."""
    from h2plant.sweep.spec import campaign_names, scenario_experiments

    out = []
    if quick:
        entries = [("wrap/wrap_5Hz", None), ("control/iso_C_20", None), ("bump", None),
                   ("control/step_steer", None)]
    else:
        entries = [("wrap", None), ("bump", None), ("curving", None)]
        entries += [(f"control/{n}", None) for n in campaign_names()]
        entries += [("control/iso_C_20", "skyhook"), ("control/iso_C_20", "groundhook")]
    for entry, ctrl in entries:
        for exp in scenario_experiments(entry, "H2", 1.0, ctrl):
            if exp.kind == "random" and road_duration < exp.duration:
                exp = dataclasses.replace(exp, duration=road_duration)
            label = exp.key + (f" {ctrl}" if ctrl else "")
            out.append((label, exp))
    return out


def _settings_text(values: dict) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in values.items()) or "the FMU's defaults"


def run(fmus: dict, exp, dt: float, values: dict) -> dict:
    """One experiment at communication step dt with solver settings ``values``: outputs,
    KPIs, CPU seconds and the solver's counters."""
    from h2plant.fmu.sim import parse_solver_stats
    from h2plant.sweep import kpis as kpi_mod
    from h2plant.sweep.runs import _simulate, acquire, release

    exp = dataclasses.replace(exp, dt=dt)
    n = int(round(exp.duration / dt))
    exp = dataclasses.replace(exp, duration=n * dt)
    blob = fmus[exp.variant]
    ld = acquire(blob)
    try:
        inst = ld.fresh()
        inst.fmu.setDebugLogging(True, ["logSolver"])
        cpu = time.process_time()
        t, y = _simulate(inst, exp, dict(values))
        cpu = time.process_time() - cpu
        inst.fmu.fmi2Terminate(inst.fmu.component)
        stats = parse_solver_stats(inst.log)
    finally:
        release(ld)
    names = kpi_mod.kpis_for(exp.kind, exp.rig)
    k = kpi_mod.compute(names, exp.kind, t, y, frequency=exp.frequency,
                        pressure_outputs=ld.pressures)
    return {"t": t, "y": {n_: y[n_] for n_ in TRACES if n_ in y}, "kpis": k, "cpu": cpu,
            "stats": stats}


def compare(tr: dict, cand: dict, nominals: dict) -> dict:
    """Worst indicator and trace errors of a candidate run against the trace run."""
    from h2plant.sweep.kpis import KPIS

    worst_k, name_k, per = 0.0, "", {}
    for name, ref in tr["kpis"].items():
        v = cand["kpis"][name]
        floor = NEGLIGIBLE.get(KPIS[name].unit, 0.0)
        if not (math.isfinite(ref) and math.isfinite(v)):
            e = 0.0 if (math.isnan(ref) and math.isnan(v)) else math.inf
        else:
            e = abs(v - ref) / max(abs(ref), floor, 1e-300)
        per[name] = e
        if e > worst_k or not name_k:
            worst_k, name_k = e, name
    worst_t, name_t = 0.0, ""
    for name, ref in tr["y"].items():
        r = np.asarray(ref)
        sw = max(float(r.max() - r.min()), NOT_EXCITED * nominals.get(name, 1.0))
        e = float(np.abs(np.asarray(cand["y"][name]) - r).max() / sw)
        per[name] = e
        if e > worst_t or not name_t:
            worst_t, name_t = e, name
    return {"kpi": (worst_k, name_k), "trace": (worst_t, name_t), "per": per}


def _nominals(fmu_path) -> dict:
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    out = {}
    for v in md.modelVariables:
        nom = getattr(v, "nominal", None)
        if nom is not None:
            out[v.name] = abs(float(nom))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmu",
                    help="folder with H2Poster.fmu and H2Road.fmu (default build/fmu)")
    ap.add_argument("--dt", type=float, nargs="+", default=list(DTS),
                    help="communication steps [s] (default 0.001 0.002 0.005 0.01)")
    ap.add_argument("--candidate", action="append", default=None, metavar="NAME",
                    help=f"candidates to run (default all: {', '.join(CANDIDATES)})")
    ap.add_argument("--road-duration", type=float, default=10.0,
                    help="simulated seconds of each ISO road (default 10, of their 20)")
    ap.add_argument("--quick", action="store_true",
                    help="four experiments at 2 and 10 ms (checks the command)")
    ap.add_argument("--out", type=Path, default=None, help="Markdown report to write")
    a = ap.parse_args(argv)
    from h2plant.progress import Progress
    from h2plant.sweep.runs import FmuBlob

    names = a.candidate or list(CANDIDATES)
    bad = [n for n in names if n not in CANDIDATES]
    if bad:
        ap.error(f"--candidate {bad[0]}: expected one of {', '.join(CANDIDATES)}")
    dts = [0.002, 0.01] if a.quick else list(a.dt)
    if any(not (d > 0) for d in dts):
        ap.error(f"--dt {dts}: expected positive communication steps [s]")
    fmus = {}
    for v in ("H2Poster", "H2Road"):
        p = a.fmu_dir / f"{v}.fmu"
        if not p.is_file():
            ap.error(f"--fmu-dir {a.fmu_dir}: no {v}.fmu (build it: h2plant build-fmu -o "
                     f"{a.fmu_dir})")
        fmus[v] = FmuBlob.read(v, p)
    nominals = {v: _nominals(a.fmu_dir / f"{v}.fmu") for v in fmus}
    exps = experiments(a.road_duration, a.quick)
    tic = time.perf_counter()
    load = os.getloadavg()
    rows = []  # (label, dt, candidate, kpi err, kpi name, trace err, trace name, cpu, stats)
    cpu = {n: 0.0 for n in ["trace", *names]}
    sim = 0.0
    failures = []
    per_q: dict = {}  # (candidate, indicator or trace, dt <= 2 ms) -> worst error
    jobs = [(lab, exp, dt) for lab, exp in exps for dt in dts]
    bar = Progress(len(jobs), label="experiments x communication steps", every=10.0)
    for lab, exp, dt in jobs:
        tr = run(fmus, exp, dt, {})
        cpu["trace"] += tr["cpu"]
        sim += exp.duration
        rows.append((lab, dt, "trace", 0.0, "", 0.0, "", tr["cpu"], tr["stats"]))
        for n in names:
            try:
                c = run(fmus, exp, dt, CANDIDATES[n])
            except Exception as exc:  # noqa: BLE001 - a failed candidate is a result
                failures.append((lab, dt, n, str(exc).splitlines()[0][:200]))
                rows.append((lab, dt, n, math.inf, "failed", math.inf, "failed", math.nan, {}))
                cpu[n] = math.inf
                continue
            e = compare(tr, c, nominals[exp.variant])
            for q, v in e["per"].items():
                key = (n, q, dt <= 0.002)
                per_q[key] = max(per_q.get(key, 0.0), v)
            cpu[n] += c["cpu"]
            rows.append((lab, dt, n, *e["kpi"], *e["trace"], c["cpu"], c["stats"]))
        bar.step(f"{lab} {dt * 1e3:g} ms")
    wall = time.perf_counter() - tic

    def worst(n, col):
        vals = [r[col] for r in rows if r[2] == n]
        return max(vals) if vals else math.nan

    summary = []
    for n in names:
        wk, wt = worst(n, 3), worst(n, 5)
        ok = wk <= KPI_BOUND and wt <= TRACE_BOUND
        summary.append((n, wk, wt, cpu[n], cpu["trace"] / cpu[n] if cpu[n] > 0 else math.nan,
                        ok))
    passing = [s for s in summary if s[5]]
    chosen = min(passing, key=lambda s: s[3]) if passing else None
    lines = _report(a, argv, rows, summary, chosen, failures, wall, load, dts, sim, per_q)
    text = "\n".join(lines) + "\n"
    if a.out:
        a.out.write_text(text)
        print(f"wrote {a.out}")
    print(text if not a.out else "\n".join(lines[:2] + _summary_table(summary, chosen)))
    print(f"preset study: {len(jobs)} experiment runs x {len(names) + 1} settings in {wall:.0f} s")
    return 0 if chosen else 1


def _summary_table(summary, chosen) -> list[str]:
    out = ["| candidate | settings | worst indicator error | worst trace error | CPU [s] | "
           "speed-up over trace | meets both |", "|---|---|---|---|---|---|---|"]
    for n, wk, wt, c, sp, ok in summary:
        out.append(f"| {n}{' (chosen)' if chosen and chosen[0] == n else ''} | "
                   f"{_settings_text(CANDIDATES[n])} | {wk:.2e} | {wt:.2e} | {c:.1f} | "
                   f"{sp:.2f}x | {'yes' if ok else 'no'} |")
    return out


def _per_quantity(per_q, names) -> list[str]:
    """Worst error of every indicator and trace over all runs, per candidate, at 1-2 ms and
    at 5-10 ms communication steps (which quantities keep a candidate from the bounds)."""
    qs = sorted({q for _, q, _ in per_q}, key=lambda q: (q in TRACES, q))
    head = "| quantity | bound | " + " | ".join(f"{n} (<= 2 ms / > 2 ms)" for n in names) + " |"
    out = ["Worst error of each indicator and trace over all runs (1-2 ms / 5-10 ms "
           "communication steps); bold: above its bound.", "", head,
           "|---|---|" + "---|" * len(names)]
    for q in qs:
        bound = TRACE_BOUND if q in TRACES else KPI_BOUND
        cells = []
        for n in names:
            vals = []
            for short in (True, False):
                v = per_q.get((n, q, short))
                vals.append("-" if v is None else (f"**{v:.1e}**" if v > bound else f"{v:.1e}"))
            cells.append(" / ".join(vals))
        out.append(f"| {q} | {bound:g} | " + " | ".join(cells) + " |")
    return out + [""]


def _report(a, argv, rows, summary, chosen, failures, wall, load, dts, sim,
            per_q) -> list[str]:
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True).stdout.strip()
    except OSError:
        rev = "?"
    cmd = "python benchmarks/preset_study.py " + " ".join(argv if argv is not None
                                                           else sys.argv[1:])
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# Solver presets: task against trace", "",
             f"Written by `{cmd}` in {wall:.0f} s; do not edit by hand. {now}, "
             f"{platform.node()}, {os.cpu_count()} CPUs, load average at start "
             f"{' '.join(f'{x:.2f}' for x in load)}; code at commit {rev}. "
             f"Communication steps {', '.join(f'{d * 1e3:g}' for d in dts)} ms; "
             f"{sim:.0f} simulated seconds per setting. CPU: this process inside the runs "
             "(process time, Python stepping loop included), taken on a shared machine.", "",
             f"Criteria (issue 26): every applicable indicator of h2plant.sweep.kpis within "
             f"{KPI_BOUND:.1%} of trace (scaled by at least its NEGLIGIBLE floor); z_body, roll, "
             f"pitch, the strokes and the tyre loads within {TRACE_BOUND:.0%} of their swing "
             f"(at least {NOT_EXCITED:.0%} of their nominal value).", ""]
    lines += _summary_table(summary, chosen)
    lines.append("")
    if chosen:
        n, wk, wt, c, sp, _ = chosen
        lines += [f"**Chosen: {n}** ({_settings_text(CANDIDATES[n])}): the fastest candidate "
                  f"that meets both bounds on every run; largest indicator error {wk:.2e}, "
                  f"largest trace error {wt:.2e} of the swing, {sp:.2f}x less CPU than trace "
                  "over the study. Set in src/h2plant/plant.py:", "",
                  "```python",
                  f'"task": {{"values": {CANDIDATES[n]!r},',
                  f'         "guarantee": "indicators within {wk:.1e} and body, stroke and '
                  f'tyre-load traces within {wt:.1e} of their swing of trace, measured at '
                  f'{"-".join(f"{d * 1e3:g}" for d in (min(dts), max(dts)))} ms by '
                  'benchmarks/preset_study.py"}',
                  "```", ""]
    else:
        lines += ["**No candidate meets both bounds on every run.**", ""]
    names = [s_[0] for s_ in summary]
    lines += _per_quantity(per_q, names)
    if failures:
        lines += ["Failed runs:", ""] + [f"- {lab} at {dt * 1e3:g} ms, {n}: {msg}"
                                          for lab, dt, n, msg in failures] + [""]
    lines += ["Every run: worst indicator and worst trace error against trace, CPU, solver "
              "counters (steps / f / J / LU).", "",
              "| experiment | dt [ms] | setting | indicator error | worst indicator | "
              "trace error | worst trace | CPU [s] | steps / f / J / LU |",
              "|---|---|---|---|---|---|---|---|---|"]
    for lab, dt, n, ek, nk, et, nt, c, st in rows:
        cnt = " / ".join(str(st.get(k, "-")) for k in ("steps", "f", "J", "LU"))
        if n == "trace":
            lines.append(f"| {lab} | {dt * 1e3:g} | trace | | | | | {c:.2f} | {cnt} |")
        else:
            lines.append(f"| {lab} | {dt * 1e3:g} | {n} | {ek:.2e} | {nk} | {et:.2e} | {nt} | "
                         f"{c:.2f} | {cnt} |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
