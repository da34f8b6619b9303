"""Equilibrium of the car: the spring preloads of the design pose and the equilibrium solve.

Both work on the model graph of a :class:`.assembly.CarAssembly`: the preloads make the design
ride height the static equilibrium with the suspension's static force; the equilibrium
function is the Newton solve the FMU runs at initialisation.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .assembly import CHASSIS_COORDS, CarAssembly
from .data import CORNERS

EQ_ABSTOL = 1e-11  # equilibrium Newton tolerance on accelerations [m/s2, rad/s2]
EQ_MAX_ITER = 30
EQ_CONTINUATION_STAGES = 8  # equilibrium solved at 1/8, 2/8, ... and all of the z_road inputs
EQ_ABSTOL_STEP = 1e-14  # fast_newton: stop when the step is below this [m, rad]


def spring_preloads(a: CarAssembly, static_force: dict) -> dict[str, float]:
    """Spring preloads [N] by parameter name that make the design pose the static equilibrium
    (design masses), with the suspension force ``static_force[axle]`` at every corner."""
    nx = len(a.states)
    x = np.zeros(nx)
    x[: a.n] = a.design_q()
    u = np.array([v.start for v in a.inputs], float)
    for i, c in enumerate(CORNERS):
        u[i] = static_force["front" if c[0] == "f" else "rear"]
    p = np.array([v.start for v in a.params], float)
    xs, us, ps = ca.MX.sym("x", nx), ca.MX.sym("u", len(u)), ca.MX.sym("p", len(p))
    Q_fun = ca.Function("Q", [xs, us, ps], [generalized_forces(a, xs, us, ps)])
    out = {}
    for axle in ("front", "rear"):
        k = a.p_index[f"{axle}.spring_preload"]
        i_c = a.nc + (0 if axle == "front" else 2)
        p0 = p.copy()
        p0[k] = 0.0
        q0 = float(Q_fun(x, u, p0)[i_c])
        p1 = p0.copy()
        p1[k] = 1.0
        q1 = float(Q_fun(x, u, p1)[i_c])
        preload = -q0 / (q1 - q0)
        p[k] = preload
        out[f"{axle}.spring_preload"] = preload
    return out


def generalized_forces(a: CarAssembly, x, u, p):
    """Q (n,) of M udd = Q, for the preload computation."""
    g = a.graph(x, u, p)
    return g["M"] @ g["udd"]


def equilibrium_function(a: CarAssembly, plugin="fast_newton", name="car_equilibrium"):
    """CasADi Function ``(u, p) -> (x_eq, F_drive_eq, res)``; see
    :meth:`.CarModel.equilibrium_function`."""
    n, nc = a.n, a.nc
    nx, nu, npar = len(a.states), len(a.inputs), len(a.params)
    u = ca.MX.sym("u", nu)
    p = ca.MX.sym("p", npar)
    names = CHASSIS_COORDS[a.rig]
    if a.rig == "poster":
        nw = n
    else:
        nw = 3 + 4 + 4 + 1  # z pitch roll, travels (4), alpha_lag (4), F_drive (1)
    w = ca.MX.sym("w", nw)
    x = ca.MX.zeros(nx)
    if a.rig == "poster":
        x = ca.vertcat(w, ca.MX.zeros(n))
        u_eff = u
        res_idx = list(range(n))
    else:
        k = {nm: i for i, nm in enumerate(names)}
        q = ca.MX.zeros(n)
        q[k["chassis_z"]] = w[0]
        q[k["chassis_pitch"]] = w[1]
        q[k["chassis_roll"]] = w[2]
        q[nc:] = w[3:7]
        qd = ca.MX.zeros(n)
        qd[0] = a._p(p, "v0")
        U = {v.name: i for i, v in enumerate(a.inputs)}
        s_cmd = u[U["steer"]] / a.steer_gain
        x = ca.vertcat(q, qd, w[7:11], s_cmd, 0)
        u_eff = ca.vertcat(u[: U["F_drive"]], w[11], u[U["F_drive"] + 1 :])
        res_idx = [
            k["chassis_x"],
            k["chassis_z"],
            k["chassis_pitch"],
            k["chassis_roll"],
        ] + list(range(nc, n))
    g = a.graph(x, u_eff, p)
    res = ca.vertcat(*[g["udd"][i] for i in res_idx])
    unsolved = ca.MX(0, 1)
    if a.rig == "road":
        res = ca.vertcat(res, g["xdot"][2 * n : 2 * n + 4])
        # lateral and yaw accelerations are not unknowns of the straight-line steady state
        # (a symmetric car has none), but they are reported: a left-right road height
        # difference, an asymmetric parameter set or a steer input admit no steady
        # straight-line motion, and the residual then says so
        k = {nm: i for i, nm in enumerate(names)}
        unsolved = ca.vertcat(g["udd"][k["chassis_y"]], g["udd"][k["chassis_yaw"]])
    f_res = ca.Function(f"{name}_res", [w, ca.vertcat(u, p)], [res])
    f_unsolved = ca.Function(f"{name}_unsolved", [w, ca.vertcat(u, p)], [unsolved])
    opts = {"abstol": EQ_ABSTOL, "max_iter": EQ_MAX_ITER}
    if plugin == "fast_newton":
        opts["abstolStep"] = EQ_ABSTOL_STEP
    else:
        opts = {"abstol": EQ_ABSTOL, "max_iter": EQ_MAX_ITER, "error_on_fail": False}
    rf = ca.rootfinder(f"{name}_newton", plugin, f_res, opts)
    # Continuation in the post/road heights: from the design guess (level ground) plain
    # Newton diverges for uneven posts (e.g. 0, -8, -21.5, 0 mm: the soft warp mode lets the
    # first step pitch the body by 0.8 rad); solving for a fraction of the heights first
    # and starting each stage from the previous root keeps every step small.
    iz = [i for i, v in enumerate(a.inputs) if v.name.startswith("z_road_")]
    w_sol = equilibrium_guess(a)
    for k in range(1, EQ_CONTINUATION_STAGES + 1):
        u_k = ca.vertcat(*[u[i] * (k / EQ_CONTINUATION_STAGES) if i in iz else u[i]
                           for i in range(nu)])
        w_sol = rf(w_sol, ca.vertcat(u_k, p))
    res_sol = ca.vertcat(f_res(w_sol, ca.vertcat(u, p)), f_unsolved(w_sol, ca.vertcat(u, p)))
    x_sol = ca.substitute(x, w, w_sol)
    F_eq = w_sol[-1] if a.rig == "road" else ca.MX(0)
    return ca.Function(
        name,
        [u, p],
        [x_sol, F_eq, ca.norm_inf(res_sol)],
        ["u", "p"],
        ["x_eq", "F_drive_eq", "res"],
    )


def equilibrium_guess(a: CarAssembly):
    """Newton starting point: the design pose; on the road also the drive force of rolling
    resistance alone (the speed-dependent drag is left to Newton)."""
    if a.rig == "poster":
        return ca.DM(a.design_q())
    w0 = np.zeros(3 + 4 + 4 + 1)
    w0[0] = a.data.cog_height
    w0[-1] = a.data.tyre.rolling_resistance * a.data.total_mass * a.data.gravity
    return ca.DM(w0)
