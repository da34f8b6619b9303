"""Soak: a long run of the H2Poster FMU on an ISO 8608 road with changing valve currents.

The four posts follow an ISO 8608 road (class ``--road-class``, isotropic left/right coherence,
rear posts a wheelbase behind) at ``--speed``; the eight valve currents jump to new random values
in [0.3, 1.6] A every ``--current-period`` seconds. After ``--duration`` seconds the road is faded
to level over 5 s, the currents return to their start value and the car is held for ``--settle``
seconds. Reported (Markdown):

- oil mass per sub-circuit, computed every second from the FMU's outputs (all 22 hydraulic states
  and the strokes) with the circuit's own ``oil_mass``: its largest relative change (the model
  conserves it exactly; the integrator keeps it to its tolerance);
- drift: mean and RMS of body heave, roll, pitch and accumulator pressures over the first and the
  last ``--window`` seconds of the road;
- return to equilibrium: body pose, strokes and pressures at the end against the initial
  equilibrium;
- doSteps, discards, wall time.

    python benchmarks/soak.py --fmu build/fmu/H2Poster.fmu            # 1 hour of road
    python benchmarks/soak.py --fmu build/fmu/H2Poster.fmu --duration 60
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

CORNERS = ("fl", "fr", "rl", "rr")
WHEELBASE = 2.76  # [m] model/vehicle/audi_a6.toml (as h2plant.control.manoeuvres.IsoRoad)
TRACK = 1.555  # [m] front track, as IsoRoad
FADE = 5.0  # [s] road faded to level after the run
POSE = ("z_body", "roll", "pitch")


def soak(fmu, duration=3600.0, dt=0.01, speed=20.0, road_class="C", seed=3,
         current_period=0.5, settle=20.0, window=300.0, progress=False, settings=None):
    from h2plant.fmu.sim import FmuInstance
    from h2plant.hydraulics import load_circuit
    from h2plant.ride.iso8608 import corner_inputs, iso8608_tracks

    circuit = load_circuit("kinetic_h2")
    left, right = iso8608_tracks(road_class, speed * duration + WHEELBASE, seed,
                                 track_width=TRACK, coherence="isotropic")
    inst = FmuInstance(fmu, name="soak")
    inst.initialize(values=dict(settings or {}))
    outs = list(inst.outputs)
    vr_out = inst.vr(outs)
    vr_road = inst.vr([f"z_road_{c}" for c in CORNERS])
    vr_I = inst.vr([f"I_valve_{k}" for k in range(1, 9)])
    I0 = list(inst.get([f"I_valve_{k}" for k in range(1, 9)]))
    hyd = [outs.index(n) for n in circuit.state_names]
    strokes = [outs.index(f"stroke_{c}") for c in CORNERS]
    pose = [outs.index(n) for n in POSE]
    acc = [outs.index(n) for n in ("p_acc_a", "p_acc_b")]
    params = circuit.p0
    u = circuit.u0.copy()
    n = len(CORNERS)

    def mass(y):
        u[:n] = y[strokes]
        return np.asarray(circuit.oil_mass(y[hyd], u, params)).ravel()

    y0 = np.array(inst.fmu.getReal(vr_out))
    m0 = mass(y0)
    rng = np.random.default_rng(seed)
    n_road = int(round(duration / dt))
    n_fade = int(round(FADE / dt))
    n_settle = int(round(settle / dt))
    per_current = max(1, int(round(current_period / dt)))
    chunk = int(round(60.0 / dt))
    samples = []  # (t, pose..., p_acc...) every 10 steps during the road
    m_dev = np.zeros(len(m0))
    discards = 0
    tic = time.perf_counter()
    t = 0.0
    k = 0
    total = n_road + n_fade + n_settle
    heights = None
    while k < total:
        if k < n_road + n_fade and (heights is None or (k % chunk) == 0):
            tt = (np.arange(k, min(k + chunk, n_road + n_fade)) * dt)
            heights = np.array(list(corner_inputs(left, right, speed, WHEELBASE,
                                                  np.minimum(tt, duration)).values())).T
            base_k = k
        if k < n_road + n_fade:
            z = heights[k - base_k]
            if k >= n_road:
                z = z * max(0.0, 1.0 - (k - n_road + 1) / n_fade)
            inst.fmu.setReal(vr_road, list(map(float, z)))
        elif k == n_road + n_fade:
            inst.fmu.setReal(vr_road, [0.0] * 4)
        if k < n_road and k % per_current == 0:
            inst.fmu.setReal(vr_I, list(rng.uniform(0.3, 1.6, 8)))
        elif k == n_road:
            inst.fmu.setReal(vr_I, I0)
        st = inst.fmu.doStep(t, dt)
        if st not in (0, None):
            discards += 1
            raise RuntimeError(f"doStep at t = {t:.3f} s: status {st}: {inst.log.messages(2)}")
        k += 1
        t = k * dt
        if k % 10 == 0 or k == total:
            y = np.array(inst.fmu.getReal(vr_out))
            if not np.all(np.isfinite(y)):
                raise RuntimeError(f"non-finite outputs at t = {t:.3f} s")
            if k <= n_road:
                samples.append([t, *y[pose], *y[acc]])
            if k % 100 == 0 or k == total:
                m_dev = np.maximum(m_dev, np.abs(mass(y) / m0 - 1.0))
        if progress and k % int(round(60 / dt)) == 0:
            print(f"  t = {t:.0f} s, {time.perf_counter() - tic:.0f} s wall", file=sys.stderr,
                  flush=True)
    seconds = time.perf_counter() - tic
    y_end = np.array(inst.fmu.getReal(vr_out))
    inst.free()
    S = np.array(samples)
    w = min(window, duration / 2)
    first, last = S[S[:, 0] <= w], S[S[:, 0] > duration - w]
    return {
        "duration": duration, "dt": dt, "speed": speed, "road_class": road_class, "seed": seed,
        "steps": total, "discards": discards, "seconds": seconds,
        "mass0": m0, "mass_drift": m_dev,
        "first_mean": first[:, 1:].mean(0), "last_mean": last[:, 1:].mean(0),
        "first_rms": first[:, 1:].std(0), "last_rms": last[:, 1:].std(0),
        "y0": y0, "y_end": y_end, "names": outs,
    }


def report(r, out=sys.stdout):
    names = list(POSE) + ["p_acc_a", "p_acc_b"]
    units = {"z_body": ("mm", 1e3), "roll": ("mrad", 1e3), "pitch": ("mrad", 1e3),
             "p_acc_a": ("bar", 1e-5), "p_acc_b": ("bar", 1e-5)}
    print(f"{r['duration']:.0f} s of ISO 8608 class {r['road_class']} road at "
          f"{r['speed']:g} m/s (seed {r['seed']}), currents changed every period, dt "
          f"{r['dt']:g} s: {r['steps']} doSteps, {r['discards']} discarded, "
          f"{r['seconds']:.0f} s wall.\n", file=out)
    print("| circuit | oil mass [kg] | largest relative change |", file=out)
    print("|---|---|---|", file=out)
    for name, m, d in zip(("A", "B"), r["mass0"], r["mass_drift"]):
        print(f"| {name} | {m:.6f} | {d:.2e} |", file=out)
    print("\n| signal | first window mean | last window mean | first window RMS | "
          "last window RMS |", file=out)
    print("|---|---|---|---|---|", file=out)
    for i, n in enumerate(names):
        unit, f = units[n]
        print(f"| {n} [{unit}] | {r['first_mean'][i] * f:.4f} | {r['last_mean'][i] * f:.4f} | "
              f"{r['first_rms'][i] * f:.4f} | {r['last_rms'][i] * f:.4f} |", file=out)
    print("\nReturn to equilibrium (after the road is faded out and the car held):\n", file=out)
    print("| output | initial equilibrium | end | difference |", file=out)
    print("|---|---|---|---|", file=out)
    idx = {n: i for i, n in enumerate(r["names"])}
    for n in list(POSE) + [f"stroke_{c}" for c in CORNERS] + ["p_acc_a", "p_acc_b"]:
        a, b = r["y0"][idx[n]], r["y_end"][idx[n]]
        print(f"| {n} | {a:.6g} | {b:.6g} | {b - a:.3g} |", file=out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu", required=True, help="H2Poster.fmu")
    ap.add_argument("--duration", type=float, default=3600.0, help="road time [s] (3600)")
    ap.add_argument("--dt", type=float, default=0.01, help="communication step [s] (0.01)")
    ap.add_argument("--speed", type=float, default=20.0, help="road speed [m/s] (20)")
    ap.add_argument("--road-class", default="C", help="ISO 8608 class A..H (C)")
    ap.add_argument("--seed", type=int, default=3, help="road and current seed (3)")
    ap.add_argument("--current-period", type=float, default=0.5,
                    help="valve currents change every this many seconds (0.5)")
    ap.add_argument("--settle", type=float, default=20.0, help="hold after the road [s] (20)")
    ap.add_argument("--window", type=float, default=300.0,
                    help="first/last window for the drift statistics [s] (300)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a start value (repeatable), e.g. --set project_invariants=0")
    args = ap.parse_args(argv)
    settings = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        try:
            settings[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            ap.error(f"--set {item!r}: expected NAME=VALUE with a number, e.g. rtol=1e-4")
    r = soak(args.fmu, args.duration, args.dt, args.speed, args.road_class, args.seed,
             args.current_period, args.settle, args.window, progress=True, settings=settings)
    report(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
