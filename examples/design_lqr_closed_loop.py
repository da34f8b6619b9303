"""Design a semi-active LQR with python-control and run it in closed loop on the H2Poster FMU.

    python examples/design_lqr_closed_loop.py [path/to/H2Poster.fmu]

Without a path it finds the FMU as the h2plant commands do (``build/fmu`` of the checkout, or
of the current folder for an installed package; built there if missing or stale), so it runs
from any folder. The path may also be the folder holding ``H2Poster.fmu`` (``build/fmu``).
"""
import sys

import control
import numpy as np

from h2plant.control import Controller, closed_loop, design_model, valve_force_map
from h2plant.control.manoeuvres import IsoRoad
from h2plant.fmu.find import fmu_for
from h2plant.ride.kpi import ride_kpis

try:  # first: a wrong path is said at once
    fmu = str(fmu_for("H2Poster", sys.argv[1] if len(sys.argv) > 1 else None))
except (OSError, ValueError) as exc:  # no such file; no compiler to build it
    sys.exit(str(exc))
dt = 0.002
dm = design_model("H2Poster")                      # car + gas stiffness + F_act_* inputs
sens = [f"{k}_{c}" for k in ("az_corner", "stroke_vel") for c in ("fl", "fr", "rl", "rr")]
sysd = control.c2d(dm.ss(outputs=sens), dt)       # inputs F_act_*, then road velocities w_*
A, B, G = sysd.A, sysd.B[:, :4], sysd.B[:, 4:]
Cz, Dz = sysd.C[:4], sysd.D[:4, :4]                # cost: the four body accelerations
K, _, _ = control.dlqr(A, B, Cz.T @ Cz, Dz.T @ Dz + 1e-6 * np.eye(4), Cz.T @ Dz)
_, P, _ = control.dlqe(A, G, sysd.C[:8], 1e-3 * np.eye(4), np.diag([4e-4] * 4 + [4e-6] * 4))
RN = np.diag([4e-4] * 4 + [4e-6] * 4)
L = P @ sysd.C[:8].T @ np.linalg.inv(sysd.C[:8] @ P @ sysd.C[:8].T + RN)
vmap = valve_force_map()


class MyLQR(Controller):
    name = "my_lqr"

    def reset(self):
        super().reset()
        self.x, self.u = np.zeros(A.shape[0]), np.zeros(4)

    def _currents(self, t, y):
        x = self.x + L @ (y - sysd.C[:8] @ self.x - sysd.D[:8, :4] @ self.u)
        vel = y[4:]
        I = vmap.current_for_force(vel, -dm.c_min * vel - K @ x)   # clipped: never active
        self.u = vmap.force(vel, I) + dm.c_min * vel               # the force actually made
        self.x = A @ x + B @ self.u
        return np.r_[I, I]                                          # rebound, compression valves


road = IsoRoad(name="C_20", rig="any", duration=10.0, speed=20.0, road_class="C", seed=15)
res = closed_loop(fmu, MyLQR(dt, sens), road)
k = ride_kpis(res.t, res.as_dict(), {c: res[f"Fz_tyre_{c}"][0] for c in "fl fr rl rr".split()},
              skip=2.0)
print(f"Wk RMS {k['wk_rms_az']:.3f} m/s2, tyre load RMS {k['tyre_load_rms_rel']:.3f} of static, "
      f"CPU {res.cpu:.1f} s for {road.duration:g} s")
