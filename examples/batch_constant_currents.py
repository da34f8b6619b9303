"""Batch script with fmpy alone: the H2Poster FMU on an ISO 8608 class C road at 20 m/s for
each constant current, with the ride indicators of each run.

    python examples/batch_constant_currents.py [path/to/H2Poster.fmu]

Without a path it finds the FMU as the h2plant commands do (``build/fmu`` of the checkout, or
of the current folder for an installed package; built there if missing or stale), so it runs
from any folder. The path may also be the folder holding ``H2Poster.fmu`` (``build/fmu``).
"""
import sys

import numpy as np
from fmpy import simulate_fmu

from h2plant.fmu.find import fmu_for
from h2plant.ride.iso8608 import corner_inputs, iso8608_tracks
from h2plant.ride.kpi import ride_kpis

try:  # first: a wrong path is said at once
    fmu = str(fmu_for("H2Poster", sys.argv[1] if len(sys.argv) > 1 else None))
except (OSError, ValueError) as exc:  # no such file; no compiler to build it
    sys.exit(str(exc))
dt, T, v = 0.002, 10.0, 20.0
t = np.arange(0.0, T + dt / 2, dt)
left, right = iso8608_tracks("C", v * T + 3.0, seed=15, coherence="isotropic")
z = corner_inputs(left, right, v, 2.76, t, s0=2.76)
fade = np.clip(t / 1.0, 0, 1) ** 2 * (3 - 2 * np.clip(t / 1.0, 0, 1))  # start on flat posts
valves = [f"I_valve_{k}" for k in range(1, 9)]
forces = [f"F_act_{c}" for c in ("fl", "fr", "rl", "rr")]  # design-only inputs: 0
signals = np.zeros(t.size, dtype=[(n, float) for n in ["time", *z, *valves, *forces]])
signals["time"] = t
for n in z:
    signals[n] = z[n] * fade
outputs = ["az_body", "roll_rate", "pitch_rate"] + [f"{k}_{c}" for k in ("Fz_tyre", "stroke")
                                                     for c in ("fl", "fr", "rl", "rr")]
for current in (0.3, 0.6, 1.0, 1.6):
    for n in valves:
        signals[n] = current
    res = simulate_fmu(fmu, stop_time=T, step_size=dt, output_interval=dt, input=signals,
                       output=outputs)
    y = {n: res[n] for n in outputs}
    k = ride_kpis(res["time"], y, {c: y[f"Fz_tyre_{c}"][0] for c in ("fl", "fr", "rl", "rr")},
                  skip=2.0)
    print(f"{current:.1f} A: Wk RMS {k['wk_rms_az']:.3f} m/s2, VDV {k['vdv_az']:.2f} m/s^1.75,"
          f" tyre load RMS {k['tyre_load_rms_rel']:.3f} of static")
