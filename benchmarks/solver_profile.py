"""Where the FMU's Co-Simulation solver spends its work: counts and CPU inside fmi2DoStep.

For each variant x scenario x communication step x input mode this runs the FMU at its default
solver settings (or ``--set`` overrides) and reports, per simulated second, the accepted and
rejected internal steps, right-hand-side (f), Jacobian (J) and LU counts, the states that most
often had the largest scaled error (the FMU's ``logSolver`` statistics at ``fmi2Terminate``),
and the CPU time spent inside ``fmi2DoStep`` only (median, min and max of ``--repeat`` runs,
``time.process_time`` around each call; "worst us" is the slowest single call of all timed
runs, for the fixed-step real-time mode, ``--set fixed_step=0.001``); the counts are from a
separate logged run so that logging costs no timed CPU.

Input modes: ``hold`` sets each sampled input at the start of the communication step and holds
it (zero-order hold, FMI without input derivatives); ``ramp`` also hands the slope to the next
sample over with ``fmi2SetRealInputDerivatives`` (first order), so the FMU sees the
piecewise-linear interpolant of the samples. The road rig's PI speed controller output
(``F_drive``) is always held: it is a sampled controller.

Scenarios (the paper's, ``model/scenarios/*.toml``, shortened by ``--duration`` if given):
``wrap1``/``wrap5`` (poster, 0.02 m wrap at 1 / 5 Hz), ``bump`` (road: the parameterised
0.1 m x 3 m sleeping policeman at 10 m/s; poster: the same profile as post heights, rear axle
delayed by wheelbase / speed), ``curving`` (road, 5 deg entry curving), ``iso_c`` (ISO 8608
class C road at 20 m/s, seed 0, both rigs). Example::

    python benchmarks/solver_profile.py --fmu-dir build/fmu --variant H2Poster H2Road \\
        --scenario wrap1 bump --dt 0.01 0.001 --mode hold ramp --repeat 5
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import statistics
import sys
import time
from pathlib import Path

# CPU inside fmi2DoStep is measured with time.process_time, which counts every thread of this
# process: NumPy's OpenBLAS worker threads spin after each BLAS call (4.7 % of the samples
# of a perf profile of solver_profile.py on 2 cores), so they are kept to the main thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

POSTER = ("H2Poster", "RefPoster")
ROAD = ("H2Road", "RefRoad")
SCENARIOS = {  # name: (rigs it runs on, default duration [s])
    "wrap1": (("poster",), 5.0),
    "wrap5": (("poster",), 3.0),
    "bump": (("poster", "road"), 3.0),
    "curving": (("road",), 10.0),
    "iso_c": (("poster", "road"), 3.0),
}
WRAP_AMPLITUDE = 0.02  # [m], paper section 6.1 (model/scenarios/wrap.toml)
SPEED = 10.0  # [m/s], paper sections 6.2 and 6.3 (bump.toml, curving.toml)
ISO_SPEED = 20.0  # [m/s], issue 9's ISO class C road
ISO_TAPER = 1.0  # [s] fade-in from the flat start, as model/control/campaign.toml (at most a
#                  quarter of the run, so that short profiling runs see the full road)
BUMP = {"road.bump_height": 0.1, "road.bump_length": 3.0, "road.bump_slope_length": 1.0,
        "road.bump_start": 4.0}  # [m], model/scenarios/bump.toml
WHEELBASE = 2.76  # [m], as h2plant.control.manoeuvres.IsoRoad
STEER = np.deg2rad(5.0)  # [rad] road-wheel angle, curving.toml
KP, KI = 2000.0, 600.0  # PI on F_drive [N s/m], [N/m], curving.toml


def rig_of(variant: str) -> str:
    return "poster" if variant in POSTER else "road"


def _trapezoid(s, height, start, length, slope):
    """Height of a trapezoid bump at road position s [m]."""
    up = np.clip((s - start) / slope, 0.0, 1.0)
    down = np.clip((start + length - s) / slope, 0.0, 1.0)
    return height * np.minimum(up, down)


def scenario(name: str, variant: str, duration: float):
    """(start values, {input name: samples function of t}) of one scenario on one variant."""
    rig = rig_of(variant)
    if rig not in SCENARIOS[name][0]:
        raise ValueError(f"scenario {name} does not run on the {rig} rig ({variant})")
    if name.startswith("wrap"):
        f = float(name[4:])
        sine = lambda t: WRAP_AMPLITUDE * np.sin(2 * np.pi * f * t)  # noqa: E731
        return {}, {"z_road_fl": sine, "z_road_rr": sine,
                    "z_road_fr": lambda t: -sine(t), "z_road_rl": lambda t: -sine(t)}
    if name == "bump":
        if rig == "road":
            return {**BUMP, "v0": SPEED}, {}
        b = dict(height=0.1, start=4.0 - 1.17, length=3.0, slope=1.0)
        front = lambda t: _trapezoid(SPEED * t, **b)  # noqa: E731
        rear = lambda t: _trapezoid(SPEED * t - WHEELBASE, **b)  # noqa: E731
        return {}, {"z_road_fl": front, "z_road_fr": front, "z_road_rl": rear, "z_road_rr": rear}
    if name == "curving":
        def steer(t):
            w = np.clip(np.asarray(t, float) - 1.0, 0.0, 1.0)
            return STEER * w * w * (3 - 2 * w)
        return {"v0": SPEED}, {"steer": steer}
    if name == "iso_c":
        from h2plant.control.manoeuvres import IsoRoad

        road = IsoRoad(name="iso_c", rig="any", duration=duration + 0.1, speed=ISO_SPEED,
                       road_class="C", seed=0, taper=min(ISO_TAPER, 0.25 * duration))
        start = {"v0": ISO_SPEED} if rig == "road" else {}
        return start, {k: (lambda t, k=k: road.inputs(np.atleast_1d(t))[k])
                       for k in ("z_road_fl", "z_road_fr", "z_road_rl", "z_road_rr")}
    raise ValueError(f"unknown scenario {name!r}: expected one of {', '.join(SCENARIOS)}")


def run_once(fmu: Path, unzip_dir, variant, name, dt, mode, duration, overrides, logged):
    """One run; returns (doStep CPU [s], statistics dict with the worst single doStep
    [s] as ``worst``)."""
    from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

    from h2plant.fmu.sim import FmuInstance, parse_solver_stats

    start, sig = scenario(name, variant, duration)
    t = np.round(np.arange(0.0, duration + 0.5 * dt, dt), 12)
    inst = FmuInstance(fmu, unzip_dir=unzip_dir, name=f"{variant}/{name}")
    try:
        if logged:
            inst.fmu.setDebugLogging(True, ["logSolver"])
        names_in = list(sig)
        samples = np.array([np.asarray(sig[n](t), float) for n in names_in]).T.reshape(t.size, -1)
        values = {**start, **overrides, **{n: samples[0, i] for i, n in enumerate(names_in)}}
        inst.initialize(values=values)
        road = rig_of(variant) == "road"
        f = inst.fmu._functions
        c = inst.fmu.component
        nin = len(names_in) + (1 if road else 0)
        vr = (fmi2ValueReference * max(nin, 1))(*inst.vr(names_in + (["F_drive"] if road else [])))
        u = (fmi2Real * max(nin, 1))()
        ud = (fmi2Real * max(nin, 1))()
        order = (fmi2Integer * max(nin, 1))(*([1] * nin))
        set_real, set_der, do_step = f["fmi2SetReal"], f["fmi2SetRealInputDerivatives"], f["fmi2DoStep"]
        if road:
            f_hold = float(inst.get(["F_drive_eq"])[0])
            vx_vr = (fmi2ValueReference * 1)(*inst.vr(["vx"]))
            vx = (fmi2Real * 1)()
            target = float(values.get("v0", SPEED))
            integral = 0.0
        slopes = np.diff(samples, axis=0) / np.diff(t)[:, None] if mode == "ramp" else None
        cpu = worst = 0.0
        for k in range(t.size - 1):
            for i in range(len(names_in)):
                u[i] = samples[k, i]
                if slopes is not None:
                    ud[i] = slopes[k, i]
            if road:
                f["fmi2GetReal"](c, vx_vr, 1, vx)
                err = target - vx[0]
                u[nin - 1] = f_hold + KP * err + KI * integral
                integral += err * dt
                ud[nin - 1] = 0.0
            if nin and set_real(c, vr, nin, u) > 1:
                raise RuntimeError("fmi2SetReal refused: " + "; ".join(inst.log.messages(2)))
            if slopes is not None and set_der(c, vr, nin, order, ud) > 1:
                raise RuntimeError("fmi2SetRealInputDerivatives refused: "
                                   + "; ".join(inst.log.messages(2)))
            tic = time.process_time()
            st = do_step(c, ctypes.c_double(t[k]), ctypes.c_double(t[k + 1] - t[k]), 1)
            one = time.process_time() - tic
            cpu += one
            worst = max(worst, one)
            if st > 1:
                raise RuntimeError(f"fmi2DoStep at t = {t[k]:.4f} s: status {st}: "
                                   + "; ".join(inst.log.messages(2)))
        inst.fmu.terminate()
        stats = {"worst": worst}
        if logged:
            stats = parse_solver_stats(inst.log)
            for msg in reversed(inst.log.messages(category="logSolver")):
                m = re.search(r"largest error share: (.*)$", msg)
                if m:
                    stats["limits"] = m.group(1)
                    break
        inst.fmu.freeInstance()
    except Exception:
        inst.free()
        raise
    return cpu, stats


def main(argv=None) -> int:
    from fmpy import extract

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", default="build/fmu", help="folder of <variant>.fmu "
                    "(default: build/fmu)")
    ap.add_argument("--variant", nargs="+", default=list(POSTER + ROAD))
    ap.add_argument("--scenario", nargs="+", default=list(SCENARIOS),
                    help=f"any of {', '.join(SCENARIOS)} (default: all that fit each rig)")
    ap.add_argument("--dt", nargs="+", type=float, default=[0.01, 0.001],
                    help="communication steps [s] (default: 0.01 0.001)")
    ap.add_argument("--mode", nargs="+", default=["hold", "ramp"], choices=["hold", "ramp"])
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time [s] of every run (default: each scenario's own)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per case (default: 5)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="solver or plant parameter before initialisation (repeatable), "
                         "e.g. --set rtol=1e-6")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: expected at least 1")
    overrides = {}
    for s in args.set:
        k, sep, v = s.partition("=")
        if not sep:
            ap.error(f"--set {s!r}: expected NAME=VALUE")
        overrides[k] = float(v)
    print(f"# solver_profile: {' '.join(sys.argv[1:]) if argv is None else ' '.join(argv)}")
    print("# per simulated second: steps, rejected, f, J, LU; CPU inside fmi2DoStep "
          f"(median [min-max] of {args.repeat}); RTF = simulated / CPU time")
    hdr = (f"{'variant':<10}{'scenario':<9}{'dt[ms]':>7}{'mode':>5}{'steps/s':>9}{'rej/s':>7}"
           f"{'f/s':>8}{'J/s':>6}{'LU/s':>7}{'ms CPU/s':>9}{'RTF':>7}{'RTF min-max':>14}"
           f"{'worst us':>9}  largest error share")
    print(hdr)
    for variant in args.variant:
        fmu = Path(args.fmu_dir) / f"{variant}.fmu"
        if not fmu.exists():
            raise SystemExit(f"--fmu-dir {args.fmu_dir}: no {fmu.name}")
        unzip = extract(str(fmu))
        for name in args.scenario:
            if name not in SCENARIOS:
                ap.error(f"--scenario {name}: expected one of {', '.join(SCENARIOS)}")
            if rig_of(variant) not in SCENARIOS[name][0]:
                continue
            dur = args.duration or SCENARIOS[name][1]
            for dt in args.dt:
                for mode in args.mode:
                    try:
                        _, st = run_once(fmu, unzip, variant, name, dt, mode, dur, overrides,
                                         True)
                        timed = [run_once(fmu, unzip, variant, name, dt, mode, dur, overrides,
                                          False) for _ in range(args.repeat)]
                    except RuntimeError as exc:  # a discarded step: report it, go on
                        print(f"{variant:<10}{name:<9}{dt * 1e3:>7g}{mode:>5}  failed: "
                              f"{str(exc)[:160]}", flush=True)
                        continue
                    cpus = [c for c, _ in timed]
                    worst = max(s["worst"] for _, s in timed)
                    med = statistics.median(cpus)
                    per = {k: st.get(k, 0) / dur for k in ("steps", "rejected", "f", "J", "LU")}
                    print(f"{variant:<10}{name:<9}{dt * 1e3:>7g}{mode:>5}{per['steps']:>9.0f}"
                          f"{per['rejected']:>7.0f}{per['f']:>8.0f}{per['J']:>6.0f}"
                          f"{per['LU']:>7.0f}{med / dur * 1e3:>9.2f}{dur / med:>7.1f}"
                          f"{dur / max(cpus):>7.1f}-{dur / min(cpus):<6.1f}{worst * 1e6:>9.0f}  "
                          f"{st.get('limits', '')}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
