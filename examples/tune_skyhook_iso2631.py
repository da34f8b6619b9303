"""Design, tune and evaluate a semi-active controller against the H2Poster FMU in python-control.

A modal skyhook: python-control gives the heave mode's frequency and damping of the design
model; the gain is tuned over a few multiples of that mode's critical damping by closed-loop
runs on the FMU (class C road, 20 m/s), and the best is reported with the ISO 2631 indicators.

    python examples/tune_skyhook_iso2631.py [path/to/H2Poster.fmu or its folder]

Without a path it finds (or builds) the FMU as the h2plant commands do, from any folder.
"""
import sys

import control
import numpy as np

from h2plant.control import closed_loop, design, design_model
from h2plant.control.manoeuvres import IsoRoad
from h2plant.fmu.find import fmu_for
from h2plant.plant import variant
from h2plant.ride.kpi import ride_kpis

try:  # first: a wrong path is said at once
    fmu = str(fmu_for("H2Poster", sys.argv[1] if len(sys.argv) > 1 else None))
except (OSError, ValueError) as exc:  # no such file; no compiler to build it
    sys.exit(str(exc))
dm = design_model("H2Poster")                      # car, gas stiffness, oil columns, F_act_*
body = control.ss(dm.A, dm.B, dm.C[[dm.outputs.index("z_body")]], 0)
wn, zeta, poles = control.damp(body, doprint=False)
k = np.argmin(np.where(np.imag(poles) > 0, wn, np.inf))  # the slowest oscillating mode: heave
m_body = variant("H2Poster").car.data.sprung_mass          # [kg], model/vehicle/audi_a6.toml
c_crit = 2 * m_body * wn[k]                                # heave critical damping [N s/m]
print(f"heave {wn[k] / 2 / np.pi:.2f} Hz, damping ratio {zeta[k]:.2f}; critical {c_crit:.0f} N s/m")

road = IsoRoad(name="C_20", rig="any", duration=8.0, speed=20.0, road_class="C", seed=15)
noise = {f"{s}_{c}": sd for s, sd in (("az_corner", 0.02), ("stroke_vel", 0.002))
         for c in ("fl", "fr", "rl", "rr")}


def evaluate(ctrl):
    sensors = {k: v for k, v in noise.items() if k in ctrl.inputs}
    r = closed_loop(fmu, ctrl, road, noise=sensors, delay=0.002, seed=1)
    static = {c: r[f"Fz_tyre_{c}"][0] for c in ("fl", "fr", "rl", "rr")}
    return ride_kpis(r.t, r.as_dict(), static, skip=2.0)


results = {}
for f in (0.5, 1.0, 2.0):                                  # skyhook gain, x critical damping
    gains = {"c_heave": f * c_crit, "c_pitch": 2 * f * c_crit, "c_roll": 2 * f * c_crit}
    results[f] = evaluate(design("skyhook", "H2Poster", 0.002, **gains))
    print(f"c_heave {f:g} x critical: Wk {results[f]['wk_rms_az']:.3f} m/s2")
best = min(results, key=lambda f: results[f]["wk_rms_az"])
ref = evaluate(design("constant", current=1.0))
for name, kp in ((f"skyhook {best:g} x critical", results[best]), ("constant 1.0 A", ref)):
    print(f"{name}: ISO 2631 Wk RMS {kp['wk_rms_az']:.3f} m/s2, VDV {kp['vdv_az']:.2f} m/s1.75, "
          f"We roll {kp['we_rms_roll_acc']:.3f} rad/s2, tyre load RMS "
          f"{kp['tyre_load_rms_rel']:.3f} of static")
