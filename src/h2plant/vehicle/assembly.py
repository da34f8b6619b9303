"""Kinematics and assembly of the car: its variables, the model graph, the equations of motion.

:class:`CarAssembly` holds the named states, inputs, parameters (from the catalogue,
:mod:`.catalogue`) and outputs, and builds the graph ``(x, u, p, ref) -> xdot, y, ...`` from the
chassis body and the four corner blocks (:mod:`.corner`, forces from :mod:`.forces`), solved by
an unrolled Cholesky factorisation (:mod:`h2plant.multibody`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..multibody.kane import Kinematics
from ..multibody.linalg import cholesky_solve
from ..variables import Var
from .corner import (
    CORNER_Y,
    FUNCTION_OPTS,
    CornerKinematics,
    build_corner_accelerations,
    build_corner_functions,
    chassis_pose,
    corner_param_names,
)
from .corner_tabulated import (
    assemble_quasi_blocks,
    build_tabulated_corner_accelerations,
    build_tabulated_corner_functions,
    chassis_kinematics,
    chassis_sparsity,
    corner_geometry_vector,
    road_heights,
    unpack_chassis,
)
from .data import CORNERS, CarData
from .forces import (
    ROAD_PRM,
    RoadTable,
    add_arb_forces,
    add_arb_potential,
    add_drag,
    road_height_function,
)
from .kinematics_table import kinematics_table

CHASSIS_COORDS = {
    "poster": ("chassis_z", "chassis_pitch", "chassis_roll"),
    "road": ("chassis_x", "chassis_y", "chassis_z", "chassis_yaw", "chassis_pitch", "chassis_roll"),
}
#: The chassis coordinates of the reference ``ref`` (their equilibrium values), in order.
REF_COORDS = ("chassis_z", "chassis_pitch", "chassis_roll")
_COORD_UNITS = {
    "chassis_x": "m",
    "chassis_y": "m",
    "chassis_z": "m",
    "chassis_yaw": "rad",
    "chassis_pitch": "rad",
    "chassis_roll": "rad",
}
#: Chassis parameters (catalogue names) of the chassis block, in order.
_CHASSIS_PRM = (
    "gravity",
    "chassis.mass",
    "chassis.Ixx",
    "chassis.Iyy",
    "chassis.Izz",
    "front.arb_rate",
    "rear.arb_rate",
)
_CHASSIS_PRM_ROAD = ("aero.drag_area", "aero.air_density")
_CY = {name: i for i, name in enumerate(CORNER_Y)}  # column of each corner output


@dataclass(frozen=True)
class Output:
    """One output: its variable and its expression of the model's signals ``s`` (see
    :meth:`CarAssembly.graph`: ``q``, ``qd``, ``udd``, ``cy``, ``U``, ``ref``, ``az``, ``k``)."""

    var: Var
    expr: Callable


def output_table(rig: str) -> list[Output]:
    """The car's outputs, in order: each output's variable and expression as one entry."""
    Y = [
        Output(
            Var(
                "z_body",
                "m",
                "chassis CoG vertical displacement from static equilibrium",
                nominal=0.01,
            ),
            lambda s: s.q[s.k["chassis_z"]] - s.ref["chassis_z"],
        ),
        Output(
            Var(
                "roll",
                "rad",
                "chassis roll angle from equilibrium (ISO: right side down positive)",
                nominal=0.01,
            ),
            lambda s: s.q[s.k["chassis_roll"]] - s.ref["chassis_roll"],
        ),
        Output(
            Var(
                "pitch",
                "rad",
                "chassis pitch angle from equilibrium (ISO: nose down positive)",
                nominal=0.01,
            ),
            lambda s: s.q[s.k["chassis_pitch"]] - s.ref["chassis_pitch"],
        ),
        Output(
            Var("az_body", "m/s2", "chassis CoG vertical acceleration (world)", nominal=1.0),
            lambda s: s.udd[s.k["chassis_z"]],
        ),
        Output(
            Var("roll_rate", "rad/s", "rate of the chassis roll angle", nominal=0.1),
            lambda s: s.qd[s.k["chassis_roll"]],
        ),
        Output(
            Var("pitch_rate", "rad/s", "rate of the chassis pitch angle", nominal=0.1),
            lambda s: s.qd[s.k["chassis_pitch"]],
        ),
    ]

    def per_corner(name, unit, text, nominal, fn):
        return [
            Output(
                Var(f"{name}_{c}", unit, text.format(c=c), nominal=nominal),
                lambda s, i=i, c=c: fn(s, i, c),
            )
            for i, c in enumerate(CORNERS)
        ]

    Y += per_corner(
        "az_corner",
        "m/s2",
        "absolute vertical acceleration of the body at the suspension top mount {c} "
        "(world z, gravity excluded: a production body accelerometer)",
        1.0,
        lambda s, i, c: s.az[i][0],
    )
    Y += per_corner(
        "az_wheel",
        "m/s2",
        "absolute vertical acceleration of the wheel centre {c} (world z)",
        5.0,
        lambda s, i, c: s.az[i][1],
    )
    Y += per_corner(
        "stroke",
        "m",
        "cylinder/damper extension Z {c}",
        0.05,
        lambda s, i, c: s.cy[i, _CY["stroke"]],
    )
    Y += per_corner(
        "stroke_vel",
        "m/s",
        "cylinder/damper extension rate {c}",
        0.1,
        lambda s, i, c: s.cy[i, _CY["stroke_vel"]],
    )
    Y += per_corner(
        "F_susp", "N", "cylinder/damper axial force {c}", 1e3, lambda s, i, c: s.U[f"F_susp_{c}"]
    )
    Y += per_corner(
        "Fz_tyre", "N", "tyre vertical (normal) force {c}", 4e3, lambda s, i, c: s.cy[i, _CY["Fz"]]
    )
    if rig == "road":
        Y += [
            Output(Var("x_body", "m", "chassis CoG x (world)", nominal=10.0), lambda s: s.q[0]),
            Output(Var("y_body", "m", "chassis CoG y (world)", nominal=1.0), lambda s: s.q[1]),
            Output(Var("yaw", "rad", "chassis yaw angle", nominal=0.1), lambda s: s.psi),
            Output(
                Var("yaw_rate", "rad/s", "rate of the chassis yaw angle", nominal=0.1),
                lambda s: s.qd[s.k["chassis_yaw"]],
            ),
            Output(
                Var("vx", "m/s", "forward speed of the CoG (heading frame)", nominal=10.0),
                lambda s: ca.cos(s.psi) * s.qd[0] + ca.sin(s.psi) * s.qd[1],
            ),
            Output(
                Var(
                    "ay_body",
                    "m/s2",
                    "lateral acceleration of the CoG (heading frame)",
                    nominal=1.0,
                ),
                lambda s: -ca.sin(s.psi) * s.ax + ca.cos(s.psi) * s.ay,
            ),
        ]
        Y += per_corner(
            "alpha",
            "rad",
            "tyre slip angle {c} (contact-point velocity)",
            0.02,
            lambda s, i, c: s.cy[i, _CY["alpha"]],
        )
        Y += per_corner(
            "Fy_tyre", "N", "tyre lateral force {c}", 1e3, lambda s, i, c: s.cy[i, _CY["Fy"]]
        )
        Y += [
            Output(
                Var(
                    "delta_fl",
                    "rad",
                    "road-wheel steer angle front left (relative to chassis)",
                    nominal=0.05,
                ),
                lambda s: s.cy[0, _CY["delta"]],
            ),
            Output(
                Var(
                    "delta_fr",
                    "rad",
                    "road-wheel steer angle front right (relative to chassis)",
                    nominal=0.05,
                ),
                lambda s: s.cy[1, _CY["delta"]],
            ),
        ]
    return Y


#: The corner kinematics formulations: ``"table"`` (the model: the exact closure tabulated at
#: build time with its exact derivatives, :mod:`.kinematics_table`, :mod:`.corner_tabulated`)
#: and ``"closure"`` (the reference: the loop-closure Newton and the velocity maps in every
#: evaluation, :mod:`.corner`).
KINEMATICS = ("table", "closure")


class CarAssembly:
    """The car on one rig: variables, corner functions, the model graph and the EOM functions.

    Parameters
    ----------
    rig, arb, data, stroke_design, kinematics : see :func:`h2plant.vehicle.car`.
    """

    def __init__(self, rig, arb, data: CarData, stroke_design, kinematics: str = "table"):
        if kinematics not in KINEMATICS:
            raise ValueError(f"kinematics = {kinematics!r}: expected one of "
                             f"{', '.join(KINEMATICS)}")
        self.rig, self.arb, self.data = rig, arb, data
        self.kinematics = kinematics
        self.nc = len(CHASSIS_COORDS[rig])
        self.n = self.nc + 4
        self.kin = CornerKinematics()
        self.n_table = data.road.table_points if rig == "road" else 0
        r = data.road
        self.table = (
            RoadTable(r.table_start, r.table_spacing, r.table_points) if rig == "road" else None
        )
        self.geoms = {c: data.corners[c].flat() for c in CORNERS}
        # the closure's static pivot orders (its unrolled Newton solve; tests and the reference)
        self.pivots = {c: self.kin.pivot_order(data.corners[c]) for c in CORNERS}
        max_rack = data.max_rack_travel
        self.guess_C = {c: self.kin.fit_guess(data.corners[c], max_rack) for c in CORNERS}
        if kinematics == "table":
            self.ktab = {c: kinematics_table(self.kin, data.corners[c], self.guess_C[c],
                                             rig == "road" and data.corners[c].steered)
                         for c in CORNERS}
            self.cgeom = {c: corner_geometry_vector(data.corners[c]) for c in CORNERS}
            self.chassis_kin = chassis_kinematics(rig)
            # one set of corner functions per sparsity of the tables' outputs (the steered
            # corners on the road have rack derivatives, the others none)
            self.cf, self.accel, sets = {}, {}, {}
            for c in CORNERS:
                sp = self.ktab[c].function().sparsity_out(0)
                key = (sp.nnz(), tuple(sp.row()))
                if key not in sets:
                    suffix = "" if not sets else "_steered"
                    sets[key] = (build_tabulated_corner_functions(rig, sp, suffix),
                                 build_tabulated_corner_accelerations(rig, sp, suffix))
                self.cf[c], self.accel[c] = sets[key]
            self.road_h = road_height_function(self.table) if rig == "road" else None
        else:  # the reference: the closure's Newton solve and velocity maps in every evaluation
            self.pre = {c: self.kin.preconditioner(data.corners[c]) for c in CORNERS}
            self.cf = build_corner_functions(rig, self.kin, self.table)
            self.accel = build_corner_accelerations(rig, self.kin)
        self.steer_gain = self._steer_gain() if rig == "road" else 0.0
        self.params = self._params(stroke_design)
        self.p_index = {v.name: i for i, v in enumerate(self.params)}
        self.states = self._states()
        self.inputs = self._inputs()
        self.output_table = output_table(rig)
        self.outputs = [o.var for o in self.output_table]
        self._build_eom()

    # -- variables -----------------------------------------------------------------------------
    def _steer_gain(self):
        """d(mean front road-wheel angle)/d(rack travel) at the design pose [rad/m]."""
        ds = 1e-5
        deltas = []
        for s in (ds, -ds):
            mean = 0.0
            for c in ("fl", "fr"):
                g = self.geoms[c]
                v = np.array(self.kin.solve(0.0, s, g, self.guess_C[c])).ravel()
                mean += 0.5 * v[4]
            deltas.append(mean)
        return (deltas[0] - deltas[1]) / (2 * ds)

    def _params(self, stroke_design):
        """The parameter vector from the catalogue; the spring preloads start at 0 (set by
        :func:`.equilibrium.spring_preloads`)."""
        d = self.data
        values = {"chassis.mass": d.sprung_mass}
        for axle in ("front", "rear"):
            values[f"{axle}.spring_preload"] = 0.0
            if stroke_design[axle] is None:  # no cylinder given: no end of its stroke either
                values[f"{axle}.stroke_design"] = 0.0
                values[f"{axle}.end_stop_stiffness"] = 0.0
            else:
                values[f"{axle}.stroke_design"] = stroke_design[axle]
            if not self.arb:
                values[f"{axle}.arb_rate"] = 0.0
        r = d.road
        grid = [r.table_start + k * r.table_spacing for k in range(self.n_table)]
        return d.catalogue.params(self.rig, values, grid)

    def _states(self):
        coords = list(CHASSIS_COORDS[self.rig]) + [f"travel_{c}" for c in CORNERS]
        units = [_COORD_UNITS.get(k, "m") for k in coords]
        S = [
            Var(k, u, f"independent coordinate {k}", nominal=(0.1 if u == "m" else 0.02))
            for k, u in zip(coords, units)
        ]
        S += [
            Var(f"der_{k}", f"{u}/s", f"rate of {k}", nominal=(1.0 if u == "m" else 0.2))
            for k, u in zip(coords, units)
        ]
        if self.rig == "road":
            S[0] = Var("chassis_x", "m", "chassis CoG x (world)", nominal=10.0)
            S[1] = Var("chassis_y", "m", "chassis CoG y (world)", nominal=1.0)
            S[self.n] = Var("der_chassis_x", "m/s", "rate of chassis_x", nominal=10.0)
            S += [
                Var(
                    f"alpha_lag_{c}",
                    "rad",
                    f"lagged slip angle {c} (relaxation length)",
                    nominal=0.02,
                )
                for c in CORNERS
            ]
            S += [
                Var("rack_pos", "m", "steering rack travel", nominal=0.01),
                Var("rack_vel", "m/s", "steering rack velocity", nominal=0.05),
            ]
        return S

    def _inputs(self):
        """The input vector from the input entries (``model/vehicle/inputs.toml``); the steer
        command's range is the rack's travel through the steering gain."""
        U = []
        for e in self.data.inputs:
            if self.rig not in e.rigs:
                continue
            if "{c}" in e.name:
                U += [e.var(name=e.name.format(c=c), fmt={"c": c}) for c in CORNERS]
            elif e.name == "steer":
                lim = abs(self.steer_gain) * self.data.max_rack_travel
                U.append(e.var(bounds=(-lim, lim)))
            else:
                U.append(e.var())
        return U

    # -- graph ---------------------------------------------------------------------------------
    def _p(self, p, name):
        return p[self.p_index[name]]

    def _corner_prm(self, p, corner):
        axle = "front" if corner[0] == "f" else "rear"
        return ca.vertcat(*[self._p(p, k) for k in corner_param_names(axle, self.rig)])

    def _road_prm(self, p):
        if self.rig != "road":
            return ca.DM.zeros(0)
        vals = [self._p(p, f"road.{k}") for k in ROAD_PRM]
        if self.n_table:  # the corners take the table's spline pieces, fitted once here
            heights = ca.vertcat(*[self._p(p, f"road.table_h[{k}]") for k in range(self.n_table)])
            vals.append(self.table.coefficients(heights))
        return ca.vertcat(*vals)

    def graph(self, x, u, p, ref=None):
        """Model graph on MX (or DM) vectors; see :meth:`.CarModel.symbolic`."""
        n, nc = self.n, self.nc
        q = x[:n]
        qd = x[n : 2 * n]
        qc, qcd = q[:nc], qd[:nc]
        travels, traveld = q[nc:], qd[nc:]
        U = {v.name: u[i] for i, v in enumerate(self.inputs)}
        if self.rig == "road":
            alpha_r = x[2 * n : 2 * n + 4]
            s, sd = x[2 * n + 4], x[2 * n + 5]
            wn, zeta = self._p(p, "steering.rack_wn"), self._p(p, "steering.rack_zeta")
            s_cmd = U["steer"] / self.steer_gain
            sdd = wn**2 * (s_cmd - s) - 2 * zeta * wn * sd
            F_long = 0.5 * U["F_drive"]
        else:
            alpha_r = ca.DM.zeros(4)
            s = sd = sdd = 0
            F_long = 0
        road = self._road_prm(p)
        rack = ca.vertcat(s, sd, sdd)
        ch = self.chassis_kin(qc, qcd) if self.kinematics == "table" else None
        blocks, cys, alpha_dots, vs = [], [], [], []
        for i, c in enumerate(CORNERS):
            inp = ca.vertcat(U[f"F_susp_{c}"], U[f"z_road_{c}"], F_long if c[0] == "f" else 0)
            v = self._corner_kinematics(c, travels[i], s)
            vs.append(v)
            if self.kinematics == "table":
                prm = self._corner_prm(p, c)
                M_b, Q_b, ad, yc = self.cf[c].dyn(ch, travels[i], traveld[i], v, rack,
                                                  ca.DM(self.cgeom[c]), prm, inp, alpha_r[i],
                                                  self._hroad(c, ch, v, prm, road))
            else:
                M_b, Q_b, ad, yc = self.cf.dyn(qc, qcd, travels[i], traveld[i], v, rack,
                                               ca.DM(self.geoms[c]), ca.DM(self.pre[c]),
                                               self._corner_prm(p, c), inp, alpha_r[i], road)
            blocks.append((M_b, Q_b))
            cys.append(yc)
            alpha_dots.append(ad)
        chassis_prm = ca.vertcat(*[self._p(p, k) for k in self._chassis_prm_names()])
        blk_args = []
        for M_b, Q_b in blocks:
            blk_args += [M_b, Q_b]
        lead = [qc, qcd, travels, chassis_prm] + ([ch] if self.kinematics == "table" else [])
        udd = self.eom(*lead, *blk_args)
        M = self.eom_M(*lead, *blk_args)
        xdot = [qd, udd]
        if self.rig == "road":
            xdot += [ca.vertcat(*alpha_dots), sd, sdd]
        xdot = ca.vertcat(*xdot)
        corner_y = ca.horzcat(*cys).T  # (4, 7)
        out = {"xdot": xdot, "udd": udd, "corner_y": corner_y, "M": M}
        if ref is not None:
            if self.kinematics == "table":
                az = [self.accel[c](ch, udd[:nc], travels[i], traveld[i], udd[nc + i], vs[i],
                                    rack, ca.DM(self.cgeom[c]))
                      for i, c in enumerate(CORNERS)]
            else:
                az = [self.accel(qc, qcd, udd[:nc], travels[i], traveld[i], udd[nc + i], vs[i],
                                 rack, ca.DM(self.geoms[c]), ca.DM(self.pre[c]))
                      for i, c in enumerate(CORNERS)]
            s = self._signals(q, qd, udd, corner_y, U, ref, az)
            out["y"] = ca.vertcat(*[o.expr(s) for o in self.output_table])
        return out

    def _corner_kinematics(self, c, travel, rack):
        """The corner's kinematics at ``travel`` and rack travel ``rack`` (MX): the packed
        table outputs (``"table"``) or the dependent coordinates of the loop-closure Newton
        (``"closure"``)."""
        if self.kinematics == "table":
            return self.ktab[c].function()(travel, rack)
        return self.kin.solve_unrolled(travel, rack, ca.DM(self.geoms[c]),
                                       ca.DM(self.guess_C[c]), self.pivots[c])

    def _hroad(self, c, ch, kin, prm, road):
        """The road heights the tabulated road corner ``c`` reads (empty on the poster)."""
        if self.rig != "road":
            return ca.MX(0, 1)
        return road_heights(self.cf[c], self.road_h, ch, kin, prm, road)

    def _signals(self, q, qd, udd, cy, U, ref, az):
        """The signals the output expressions read (``cy``: corner outputs,
        ``az``: corner accelerations, ``ref``: equilibrium values of :data:`REF_COORDS`)."""
        k = {nm: i for i, nm in enumerate(CHASSIS_COORDS[self.rig])}
        s = SimpleNamespace(q=q, qd=qd, udd=udd, cy=cy, U=U, az=az, k=k)
        s.ref = {name: ref[i] for i, name in enumerate(REF_COORDS)}
        if self.rig == "road":
            s.psi = q[k["chassis_yaw"]]
            s.ax, s.ay = udd[0], udd[1]
        return s

    def _chassis_prm_names(self):
        return list(_CHASSIS_PRM) + (list(_CHASSIS_PRM_ROAD) if self.rig == "road" else [])

    def _build_eom(self):
        """SX functions assembling M and Q from the chassis and four corner blocks, and solving."""
        nc, n = self.nc, self.n
        qc = ca.SX.sym("qc", nc)
        qcd = ca.SX.sym("qcd", nc)
        travels = ca.SX.sym("travels", 4)
        names = self._chassis_prm_names()
        cp = ca.SX.sym("cp", len(names))
        C = {k: cp[i] for i, k in enumerate(names)}
        kin = Kinematics(qc, qcd, ca.SX.eye(nc))
        r_c, R_c = chassis_pose(self.rig, qc)
        m = C["chassis.mass"]
        I = ca.diag(ca.vertcat(C["chassis.Ixx"], C["chassis.Iyy"], C["chassis.Izz"]))
        force = ca.vertcat(0, 0, -m * C["gravity"])
        if self.rig == "road":
            force = add_drag(force, qcd[:3], C)
        blk = []
        if self.kinematics == "table":
            # the chassis body and the corners in the quasi-speeds (u_c, w_c, dt_i/dt) of
            # corner_tabulated, mapped once onto the generalised speeds
            ch = ca.SX.sym("ch", chassis_sparsity(self.rig))
            Ch = unpack_chassis(ch, nc)
            u_c, w_c = Ch["u_c"], Ch["w_c"]
            chassis = ca.SX.zeros(7, 7)
            chassis[:3, :3] = m * ca.SX.eye(3)
            chassis[3:6, 3:6] = I
            q_chassis = ca.vertcat(Ch["R_c"].T @ force - m * ca.cross(w_c, u_c),
                                   -ca.cross(w_c, I @ w_c), 0)
            blocks = [(chassis, q_chassis)]
            for i in range(4):
                Mb = ca.SX.sym(f"M_{CORNERS[i]}", 7, 7)
                Qb = ca.SX.sym(f"Q_{CORNERS[i]}", 7)
                blk += [Mb, Qb]
                blocks.append((Mb, Qb))
            Mq, Qq = assemble_quasi_blocks(Ch, blocks, nc)  # the chassis: no travel of its own
            M = ca.vertcat(Mq[:nc, :], Mq[nc + 1 :, :])
            M = ca.horzcat(M[:, :nc], M[:, nc + 1 :])
            Q = ca.vertcat(Qq[:nc], Qq[nc + 1 :])
            lead, lead_names = [qc, qcd, travels, cp, ch], ["qc", "qcd", "travels",
                                                            "chassis_prm", "ch"]
        else:
            kin.add_body(m, I, r_c, R_c, force=force)
            M = ca.SX.zeros(n, n)
            Q = ca.SX.zeros(n)
            M[:nc, :nc] = kin.M
            Q[:nc] = kin.Q
            for i in range(4):
                Mb = ca.SX.sym(f"M_{CORNERS[i]}", nc + 1, nc + 1)
                Qb = ca.SX.sym(f"Q_{CORNERS[i]}", nc + 1)
                blk += [Mb, Qb]
                idx = list(range(nc)) + [nc + i]
                for a, ia in enumerate(idx):
                    Q[ia] += Qb[a]
                    for b, ib in enumerate(idx):
                        M[ia, ib] += Mb[a, b]
            lead, lead_names = [qc, qcd, travels, cp], ["qc", "qcd", "travels", "chassis_prm"]
        add_arb_forces(Q, nc, travels, C)
        udd = cholesky_solve(M, Q)
        ins = lead + blk
        in_names = lead_names + [f"{k}_{c}" for c in CORNERS for k in ("M", "Q")]
        self.eom = ca.Function("car_eom", ins, ca.cse([udd]), in_names, ["udd"], FUNCTION_OPTS)
        self.eom_M = ca.Function("car_mass", ins, [M], in_names, ["M"])
        # chassis energy for the energy function
        v_c = qcd[:3] if self.rig == "road" else ca.vertcat(0, 0, qcd[0])
        omega, _, _ = kin.rotation(R_c)
        T = 0.5 * m * ca.dot(v_c, v_c) + 0.5 * ca.dot(omega, I @ omega)
        V = m * C["gravity"] * r_c[2]
        V = add_arb_potential(V, travels, C)
        self.chassis_energy = ca.Function("chassis_energy", [qc, qcd, travels, cp], [T, V])

    def strokes(self, x, p):
        """The four suspension strokes [m] (``corner_y[:, 0]`` of :meth:`graph`) from the
        kinematics alone: the loop closure and the coilover length, no dynamics (the FMU's
        invariant projection evaluates them once per accepted step)."""
        n, nc = self.n, self.nc
        s = x[2 * n + 4] if self.rig == "road" else 0
        out = []
        for i, c in enumerate(CORNERS):
            v = self._corner_kinematics(c, x[nc + i], s)
            if self.kinematics == "table":
                out.append(self.cf[c].stroke(v, ca.DM(self.cgeom[c]), self._corner_prm(p, c)))
            else:
                out.append(self.cf.stroke(x[nc + i], v, ca.DM(self.geoms[c]),
                                          self._corner_prm(p, c)))
        return ca.vertcat(*out)

    def functions(self) -> dict:
        """The model's CasADi functions by name (``ode``, ``y``, ``mass_matrix``,
        ``accelerations``, ``corner_outputs``, ``energy``)."""
        m = SimpleNamespace()
        nx, nu, npar = len(self.states), len(self.inputs), len(self.params)
        x = ca.MX.sym("x", nx)
        u = ca.MX.sym("u", nu)
        p = ca.MX.sym("p", npar)
        ref = ca.MX.sym("ref", 3)
        g = self.graph(x, u, p, ref)
        m.ode = ca.Function("car_ode", [x, u, p], [g["xdot"]], ["x", "u", "p"], ["xdot"])
        m.y = ca.Function("car_y", [x, u, p, ref], [g["y"]], ["x", "u", "p", "ref"], ["y"])
        m.mass_matrix = ca.Function("car_M", [x, u, p], [g["M"]], ["x", "u", "p"], ["M"])
        m.accelerations = ca.Function("car_udd", [x, u, p], [g["udd"]], ["x", "u", "p"], ["udd"])
        m.corner_outputs = ca.Function(
            "car_corner_y", [x, u, p], [g["corner_y"]], ["x", "u", "p"], ["corner_y"]
        )
        # energy
        n, nc = self.n, self.nc
        q, qd = x[:n], x[n : 2 * n]
        Tc, Vc = self.chassis_energy(
            q[:nc], qd[:nc], q[nc:], ca.vertcat(*[self._p(p, k) for k in self._chassis_prm_names()])
        )
        T, V = Tc, Vc
        U = {v.name: u[i] for i, v in enumerate(self.inputs)}
        s = x[2 * n + 4] if self.rig == "road" else 0
        sd = x[2 * n + 5] if self.rig == "road" else 0
        road = self._road_prm(p)  # the table's pieces fitted once for the four corners
        rack = ca.vertcat(s, sd, 0)
        ch = self.chassis_kin(q[:nc], qd[:nc]) if self.kinematics == "table" else None
        for i, c in enumerate(CORNERS):
            v = self._corner_kinematics(c, q[nc + i], s)
            inp = ca.vertcat(U[f"F_susp_{c}"], U[f"z_road_{c}"], 0)
            if self.kinematics == "table":
                prm = self._corner_prm(p, c)
                Ti, Vi = self.cf[c].energy(ch, q[nc + i], qd[nc + i], v, rack,
                                           ca.DM(self.cgeom[c]), prm, inp, 0,
                                           self._hroad(c, ch, v, prm, road))
            else:
                Ti, Vi = self.cf.energy(q[:nc], qd[:nc], q[nc + i], qd[nc + i], v, rack,
                                        ca.DM(self.geoms[c]), ca.DM(self.pre[c]),
                                        self._corner_prm(p, c), inp, 0, road)
            T += Ti
            V += Vi
        m.energy = ca.Function("car_energy", [x, u, p], [T, V], ["x", "u", "p"], ["T", "V"])
        return vars(m)

    def design_q(self):
        q = np.zeros(self.n)
        names = CHASSIS_COORDS[self.rig]
        q[names.index("chassis_z")] = self.data.cog_height
        return q
