"""The five-link corner: loop closure and its block of the car's equations (forces: .forces).

One corner is one set of CasADi functions, called four times with each corner's geometry
(``CornerGeometry.flat()``) and axle data as inputs, so the generated C holds a single copy.

Coordinates (chassis frame, ISO 8855): the wheel carrier's reference point (the wheel centre) is
at ``rho = (x, y, z)`` and its attitude relative to the chassis is ``R_rel = Rx(a) Ry(b) Rz(c)``.
The independent coordinate is the travel ``t = z - z_design`` (positive in bump); the dependent
ones ``v = (x, y, a, b, c)`` follow from the five rod-length constraints
``h_i = (|rho + R_rel B_i - A_i|^2 - L_i^2) / (2 L_i) = 0`` (a length error in metres), where the
tie rod's chassis point ``A_5`` moves by the rack travel ``s`` along y at the front.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..multibody.kane import Kinematics
from ..multibody.loop import LoopClosure, static_pivot_order
from ..multibody.rotations import bryant, rot_x, rot_y, yaw_pitch_roll
from .data import GEOM_SIZE, TIEROD, CornerGeometry
from .forces import (
    ROAD_PRM,
    RoadTable,
    add_coilover_potential,
    add_tyre_potential,
    coilover_force,
    road_height_slope,
    tyre_normal_force,
    tyre_slip,
)

#: Order of the per-corner physical parameters (an axle's and the tyre's data) in ``prm``.
CORNER_PRM = (
    "unsprung_mass",
    "unsprung_Ixx",
    "unsprung_Iyy",
    "unsprung_Izz",
    "spring_rate",
    "spring_preload",
    "bump_clearance",
    "bump_stiffness",
    "rebound_clearance",
    "rebound_stiffness",
    "end_stop_stiffness",
    "stroke_design",
    "gravity",
    "unloaded_radius",
    "vertical_stiffness",
    "vertical_damping",
)
#: Extra tyre parameters of the road rig (Magic Formula, relaxation, rolling resistance).
ROAD_TYRE_PRM = (
    "relaxation_length",
    "slip_speed_floor",
    "rolling_resistance",
    "FNOMIN",
    "PCY1",
    "PDY1",
    "PDY2",
    "PEY1",
    "PEY2",
    "PKY1",
    "PKY2",
)
#: Corner outputs, in order.
CORNER_Y = ("stroke", "stroke_vel", "Fz", "Fy", "alpha", "delta", "camber")
_TYRE_PRM = ("unloaded_radius", "vertical_stiffness", "vertical_damping")


def corner_param_names(axle: str, rig: str) -> list[str]:
    """Catalogue names (:mod:`.catalogue`) of a corner's ``prm`` vector, in order: the axle's
    ``<axle>.<key>``, ``gravity`` and the tyre's ``tyre.<key>``."""
    names = []
    for k in CORNER_PRM:
        if k == "gravity":
            names.append("gravity")
        elif k in _TYRE_PRM:
            names.append(f"tyre.{k}")
        else:
            names.append(f"{axle}.{k}")
    if rig == "road":
        names += [f"tyre.{k}" for k in ROAD_TYRE_PRM]
    return names


GUESS_DEG_TRAVEL = 3  # polynomial degree of the Newton starting guess in travel
GUESS_DEG_RACK = 3  # ... and in rack travel (front corners)
GUESS_TERMS = (GUESS_DEG_TRAVEL + 1) * (GUESS_DEG_RACK + 1)
FIT_TRAVEL = 0.14  # [m] half-range of travel over which the guess is fitted
#: Newton updates of the model's loop closure from the fitted guess, and how many of them take a
#: fresh Jacobian (the rest reuse its factors). Measured against the rootfinder over the whole
#: rack travel (tests/test_vehicle.py::test_unrolled_loop_closure_matches_the_rootfinder): 2 + 1
#: reach it to rounding (4e-14 m) over +-FIT_TRAVEL of travel, 2 + 2 also over +-0.2 m (2e-12),
#: beyond any stop. 2 + 2 are 1898 SX instructions per corner against 3750 for four full
#: Newton updates.
NEWTON_STEPS = 4
NEWTON_JACOBIANS = 2
#: Options of the generated functions: derivatives are built one direction at a time, so the
#: exact Jacobian of the ODE calls one small forward-derivative function per column instead of
#: inlining dozens of directions (generated C stays small and compiles in seconds).
FUNCTION_OPTS = {"max_num_dir": 1}


def unpack_geom(g):
    """Split a geometry vector (SX/MX/DM, length 45) into named parts."""
    return {
        "wc": g[0:3],
        "rod_c": [g[3 + 3 * i : 6 + 3 * i] for i in range(5)],
        "rod_w": [g[18 + 3 * i : 21 + 3 * i] for i in range(5)],
        "L": g[33:38],
        "coil_c": g[38:41],
        "coil_w": g[41:44],
        "steered": g[44],
    }


def chassis_pose(rig: str, qc):
    """CoG position (world) and attitude of the chassis from its coordinates.

    poster: ``qc = (z, pitch, roll)``; road: ``qc = (x, y, z, yaw, pitch, roll)``.
    """
    if rig == "poster":
        return ca.vertcat(0, 0, qc[0]), rot_y(qc[1]) @ rot_x(qc[2])
    return ca.vertcat(qc[0], qc[1], qc[2]), yaw_pitch_roll(qc[3], qc[4], qc[5])


class CornerKinematics:
    """Loop closure of the five-link corner (one solver for all four corners)."""

    def __init__(self):
        v = ca.SX.sym("v", 5)
        z = ca.SX.sym("z")
        s = ca.SX.sym("s")
        geom = ca.SX.sym("geom", GEOM_SIZE)
        G = unpack_geom(geom)
        rho = ca.vertcat(v[0], v[1], z)
        R = bryant(v[2], v[3], v[4])
        h = []
        for i in range(5):
            A = G["rod_c"][i]
            if i == TIEROD:
                A = A + ca.vertcat(0, G["steered"] * s, 0)
            d = rho + R @ G["rod_w"][i] - A
            Li = G["L"][i]
            h.append((ca.dot(d, d) - Li**2) * (0.5 / Li))
        self.v, self.z, self.s, self.geom = v, z, s, geom
        self.R_rel = R
        self.rho = rho
        self.loop = LoopClosure("corner", ca.vertcat(*h), v, z, s, geom)
        # starting guess: v = C @ monomials(t, s); the coefficient matrix C is an input
        t = ca.SX.sym("t")
        C = ca.SX.sym("C", 5, GUESS_TERMS)
        mono = ca.vertcat(
            *[t**i * s**j for i in range(GUESS_DEG_TRAVEL + 1) for j in range(GUESS_DEG_RACK + 1)]
        )
        self.guess = ca.Function("corner_guess", [t, s, C], [C @ mono], ["t", "s", "C"], ["v0"])
        self._mono = ca.Function("mono", [t, s], [mono])
        self._closures = {}

    def solve(self, travel, rack, geom, C):
        """Dependent coordinates for a travel [m] and rack travel [m] (MX or numeric)."""
        wc_z = geom[2]
        guess = self.guess(travel, rack, C)
        return self.loop.solve(guess, wc_z + travel, rack, geom)

    def closure(self, rows) -> ca.Function:
        """``(t, s, geom, C) -> v``: the model's loop closure, :data:`NEWTON_STEPS` unrolled
        Newton updates (:data:`NEWTON_JACOBIANS` of them with a fresh Jacobian) from the fitted
        guess ``C``, the Jacobian's rows eliminated in the static order ``rows``
        (:meth:`pivot_order`). One function per pivot order (all four corners share one)."""
        rows = tuple(int(r) for r in rows)
        if rows not in self._closures:
            t, s = ca.SX.sym("t"), ca.SX.sym("s")
            C = ca.SX.sym("C", 5, GUESS_TERMS)
            v = self.loop.newton_unrolled(
                C @ self._mono(t, s),
                self.geom[2] + t,
                s,
                self.geom,
                rows,
                NEWTON_STEPS,
                NEWTON_JACOBIANS,
            )
            name = "corner_closure" + ("" if not self._closures else f"_{len(self._closures)}")
            self._closures[rows] = ca.Function(
                name, [t, s, self.geom, C], [v], ["t", "s", "geom", "C"], ["v"]
            )
        return self._closures[rows]

    def solve_unrolled(self, travel, rack, geom, C, rows):
        """The same as :meth:`solve` by :meth:`closure` (what the model uses)."""
        return self.closure(rows)(travel, rack, geom, C)

    def pivot_order(self, corner: CornerGeometry) -> tuple[int, ...]:
        """Static pivot order of the loop Jacobian ``dh/dv`` at the design pose."""
        return static_pivot_order(np.linalg.inv(self.preconditioner(corner)))

    def preconditioner(self, corner: CornerGeometry) -> np.ndarray:
        """Inverse of the loop Jacobian ``dh/dv`` at the design pose (5 x 5)."""
        v_design = np.array([corner.wheel_centre[0], corner.wheel_centre[1], 0, 0, 0])
        Jv = ca.Function(
            "Jv", [self.v, self.z, self.s, self.geom], [ca.jacobian(self.loop.h, self.v)]
        )
        return np.linalg.inv(np.array(Jv(v_design, corner.wheel_centre[2], 0.0, corner.flat())))

    def fit_guess(self, corner: CornerGeometry, max_rack: float) -> np.ndarray:
        """Fit the polynomial starting guess for one corner by solving the loop on a grid."""
        geom = corner.flat()
        v_design = np.array([corner.wheel_centre[0], corner.wheel_centre[1], 0, 0, 0])
        half = np.linspace(0, FIT_TRAVEL, 15)
        racks = np.linspace(-max_rack, max_rack, 17) if corner.steered else np.array([0.0])
        rows, targets = [], []
        for s in racks:
            # continuation outward from the design travel, each solve starting from the last
            for direction in (1.0, -1.0):
                prev = v_design
                for t in direction * half[(1 if direction < 0 else 0) :]:
                    v = np.array(self.loop.solve(prev, corner.wheel_centre[2] + t, s, geom)).ravel()
                    res = np.abs(
                        np.array(self.loop.residual(v, np.r_[corner.wheel_centre[2] + t, s, geom]))
                    ).max()
                    if not res < 1e-12:
                        raise RuntimeError(
                            f"corner {corner.name}: loop closure failed at travel "
                            f"{t:+.3f} m, rack {s:+.3f} m (residual {res:.1e} m)"
                        )
                    prev = v
                    rows.append(np.array(self._mono(t, s)).ravel())
                    targets.append(v)
        A = np.array(rows)
        Y = np.array(targets)
        if not corner.steered:  # only the s^0 terms are identifiable
            cols = [k for k in range(GUESS_TERMS) if k % (GUESS_DEG_RACK + 1) == 0]
            coef = np.zeros((GUESS_TERMS, 5))
            coef[cols] = np.linalg.lstsq(A[:, cols], Y, rcond=None)[0]
        else:
            coef = np.linalg.lstsq(A, Y, rcond=None)[0]
        return coef.T  # (5, GUESS_TERMS)


@dataclass
class CornerFunctions:
    """The CasADi functions of one corner for one rig."""

    dyn: (
        ca.Function
    )  # (qc, qcd, t, td, v, rack, geom, pre, prm, inp, alpha_r, road) -> (M, Q, alpha_dot, y)
    energy: ca.Function  # same inputs -> (T, V)
    nc: int
    stroke: ca.Function = None  # (t, v, geom, prm) -> stroke [m], the kinematics alone
    road_points: tuple = None  # tabulated road corners: where they read the road


def build_corner_functions(
    rig: str, kin: CornerKinematics, table: RoadTable | None = None
) -> CornerFunctions:
    """Build the corner's dynamics and energy functions for ``rig`` (``"poster"``/``"road"``)."""
    n_table = table.ncoef if (rig == "road" and table is not None) else 0
    nc = 3 if rig == "poster" else 6
    qc = ca.SX.sym("qc", nc)
    qcd = ca.SX.sym("qcd", nc)
    t = ca.SX.sym("t")
    td = ca.SX.sym("td")
    v = kin.v
    rack = ca.SX.sym("rack", 3)  # s, ds/dt, d2s/dt2 [m, m/s, m/s2]
    geom = kin.geom
    names = CORNER_PRM + (ROAD_TYRE_PRM if rig == "road" else ())
    prm = ca.SX.sym("prm", len(names))
    P = {k: prm[i] for i, k in enumerate(names)}
    inp = ca.SX.sym("inp", 3)  # F_susp [N], z_road [m], F_long (drive share) [N]
    alpha_r = ca.SX.sym("alpha_r")
    # road parameters, then the height table's spline pieces (RoadTable.coefficients)
    road = ca.SX.sym("road", len(ROAD_PRM) + n_table)
    G = unpack_geom(geom)
    pre = ca.SX.sym("pre", 5, 5)  # inverse of the loop Jacobian J_v at the design pose

    # --- loop closure: the loop's independent coordinate is z = wc_z + t ---------------------
    z = kin.z
    maps = kin.loop.velocity_maps(ca.vertcat(td), ca.vertcat(rack[1]), precond=pre)
    sub_from = ca.vertcat(z, kin.s)
    sub_to = ca.vertcat(G["wc"][2] + t, rack[0])

    def at(expr):
        return ca.substitute(expr, sub_from, sub_to)

    B_u, B_s, c_v = at(maps.B_u), at(maps.B_s), at(maps.c_v)
    c = ca.vertcat(qc, v, t)
    w = ca.vertcat(qcd, td)
    Gamma = ca.vertcat(
        ca.horzcat(ca.SX.eye(nc), ca.SX.zeros(nc, 1)),
        ca.horzcat(ca.SX.zeros(5, nc), B_u),
        ca.horzcat(ca.SX.zeros(1, nc), ca.SX.ones(1, 1)),
    )
    gamma = ca.vertcat(ca.SX.zeros(nc), B_s @ rack[1], 0)
    bias = ca.vertcat(ca.SX.zeros(nc), B_s @ rack[2] + c_v, 0)
    K = Kinematics(c, w, Gamma, gamma, bias)

    # --- poses --------------------------------------------------------------------------------
    r_c, R_c = chassis_pose(rig, qc)
    rho = ca.vertcat(v[0], v[1], G["wc"][2] + t)
    R_rel = bryant(v[2], v[3], v[4])
    r_w = r_c + R_c @ rho
    R_w = R_c @ R_rel
    g = P["gravity"]
    m_w = P["unsprung_mass"]
    I_w = ca.diag(ca.vertcat(P["unsprung_Ixx"], P["unsprung_Iyy"], P["unsprung_Izz"]))
    v_w, omega_w = K.add_body(m_w, I_w, r_w, R_w, force=ca.vertcat(0, 0, -m_w * g))

    # --- coilover: spring with preload, stops, suspension cylinder/damper force (input) ------
    d_coil = rho + R_rel @ G["coil_w"] - G["coil_c"]
    L = ca.norm_2(d_coil)
    L_d = ca.norm_2(G["wc"] + G["coil_w"] - G["coil_c"])  # design length
    Ld = K.rate(L)
    dL = L - L_d
    F_coil, pen_bump, pen_reb, pen_end = coilover_force(P, dL)
    K.add_distance_force(L, F_coil + inp[0])
    stroke = P["stroke_design"] + dL

    # --- tyre: rigid disc, lowest point relative to the ground normal --------------------------
    R0 = P["unloaded_radius"]
    axis = R_w[:, 1]  # wheel spin axis (carrier y)
    if rig == "poster":
        n = ca.vertcat(0, 0, 1)
        slope_fn = None
    else:
        xs = ca.SX.sym("xs")
        h_expr, hx_expr = road_height_slope(xs, road[: len(ROAD_PRM)], road[len(ROAD_PRM) :],
                                            table)
        slope_fn = ca.Function("road_h", [xs, road], [h_expr, hx_expr])
        _, hx_c = slope_fn(r_w[0], road)
        n = ca.vertcat(-hx_c, 0, 1) / ca.sqrt(1 + hx_c**2)
    radial = n - ca.dot(n, axis) * axis
    d_down = -radial / ca.norm_2(radial)
    P_c = r_w + R0 * d_down  # geometric contact point
    v_P, V_P = K.material_point(r_w, R_w, P_c)
    if rig == "poster":
        pen = inp[1] - P_c[2]
        pen_rate = -v_P[2]
    else:
        hP, hxP = slope_fn(P_c[0], road)
        pen = (hP + inp[1] - P_c[2]) * n[2]
        pen_rate = (hxP * v_P[0] - v_P[2]) * n[2]
    Fz = tyre_normal_force(P, pen, pen_rate)
    force = Fz * n
    if rig == "road":
        e_long = ca.cross(axis, n)
        e_long = e_long / ca.norm_2(e_long)
        e_lat = ca.cross(n, e_long)
        vx = ca.dot(v_P, e_long)
        vy = ca.dot(v_P, e_lat)
        alpha, alpha_dot, Fx, Fy = tyre_slip(P, vx, vy, alpha_r, Fz, inp[2])
        force = force + Fx * e_long + Fy * e_lat
    else:
        alpha = ca.SX(0)
        alpha_dot = ca.SX(0)
        Fy = ca.SX(0)
    K.add_point_force(V_P, force)

    # --- outputs ------------------------------------------------------------------------------
    axis_c = R_rel[:, 1]
    side = ca.sign(G["wc"][1])
    camber = -side * ca.asin(axis_c[2])
    ys = {"stroke": stroke, "stroke_vel": Ld, "Fz": Fz, "Fy": Fy, "alpha": alpha, "delta": v[4]}
    ys["camber"] = camber
    y = ca.vertcat(*[ys[k] for k in CORNER_Y])

    ins = [qc, qcd, t, td, v, rack, geom, pre, prm, inp, alpha_r, road]
    in_names = ["qc", "qcd", "t", "td", "v", "rack", "geom", "pre", "prm", "inp", "alpha_r", "road"]
    dyn = ca.Function(
        f"corner_{rig}",
        ins,
        ca.cse([K.M, K.Q, alpha_dot, y]),
        in_names,
        ["M", "Q", "alpha_dot", "y"],
        FUNCTION_OPTS,
    )

    # --- energy (tests): kinetic, and potential of gravity, springs, stops, vertical tyre -----
    T = 0.5 * m_w * ca.dot(v_w, v_w) + 0.5 * ca.dot(omega_w, I_w @ omega_w)
    V = add_coilover_potential(m_w * g * r_w[2], P, dL, pen_bump, pen_reb, pen_end)
    V = add_tyre_potential(V, P, pen)
    energy = ca.Function(f"corner_energy_{rig}", ins, ca.cse([T, V]), in_names, ["T", "V"])
    stroke_fn = ca.Function(f"corner_stroke_{rig}", [t, v, geom, prm], [stroke],
                            ["t", "v", "geom", "prm"], ["stroke"], FUNCTION_OPTS)
    return CornerFunctions(dyn=dyn, energy=energy, nc=nc, stroke=stroke_fn)


def build_corner_accelerations(rig: str, kin: CornerKinematics) -> ca.Function:
    """Absolute vertical accelerations [m/s2] (world z, gravity excluded) at one corner.

    ``(qc, qcd, qcdd, t, td, tdd, v, rack, geom, pre) -> (az_mount, az_wheel)``: the chassis
    point of the coilover's upper mount (where a production body accelerometer sits) and the
    wheel centre. The dependent velocities and accelerations come from the loop's exact maps
    (``dv/dt = B_u dt/dt + B_s ds/dt``, ``d2v/dt2 = B_u d2t/dt2 + B_s d2s/dt2 + c_v``), so no
    derivative of the Newton solve is needed: the accelerations are exact second time
    derivatives of the positions ``r_c + R_c a`` and ``r_c + R_c rho``.
    """
    nc = 3 if rig == "poster" else 6
    qc, qcd, qcdd = (ca.SX.sym(k, nc) for k in ("qc", "qcd", "qcdd"))
    t, td, tdd = (ca.SX.sym(k) for k in ("t", "td", "tdd"))
    v = kin.v
    rack = ca.SX.sym("rack", 3)
    geom = kin.geom
    pre = ca.SX.sym("pre", 5, 5)
    G = unpack_geom(geom)
    maps = kin.loop.velocity_maps(ca.vertcat(td), ca.vertcat(rack[1]), precond=pre)
    sub = (ca.vertcat(kin.z, kin.s), ca.vertcat(G["wc"][2] + t, rack[0]))
    B_u, B_s, c_v = (ca.substitute(e, *sub) for e in (maps.B_u, maps.B_s, maps.c_v))
    vd = B_u @ td + B_s @ rack[1]
    vdd = B_u @ tdd + B_s @ rack[2] + c_v
    # generalised coordinates of both points, their rates and accelerations
    c = ca.vertcat(qc, v, t)
    cd_sym = ca.SX.sym("cd", c.numel())
    cd = ca.vertcat(qcd, vd, td)
    cdd = ca.vertcat(qcdd, vdd, tdd)
    r_c, R_c = chassis_pose(rig, qc)
    mount = r_c + R_c @ G["coil_c"]
    wheel = r_c + R_c @ ca.vertcat(v[0], v[1], G["wc"][2] + t)

    def accel(z):
        vel = ca.jtimes(z, c, cd_sym)  # J dc/dt
        acc = ca.jtimes(z, c, cdd) + ca.jtimes(vel, c, cd_sym)
        return ca.substitute(acc, cd_sym, cd)

    ins = [qc, qcd, qcdd, t, td, tdd, v, rack, geom, pre]
    in_names = ["qc", "qcd", "qcdd", "t", "td", "tdd", "v", "rack", "geom", "pre"]
    return ca.Function(
        f"corner_accel_{rig}",
        ins,
        ca.cse([accel(mount[2]), accel(wheel[2])]),
        in_names,
        ["az_mount", "az_wheel"],
        FUNCTION_OPTS,
    )
