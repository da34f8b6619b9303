"""The corner's block of the car's equations on tabulated kinematics: the model's formulation.

The carrier of a five-link corner moves relative to the chassis along a path fixed by the
travel ``t`` and the rack travel ``s``; :class:`~h2plant.vehicle.kinematics_table.
KinematicsTable` gives that path and its exact derivatives (wheel centre ``rho`` with its first
and second partials, the Bryant angles, the relative angular velocity per unit rate ``Om_t``,
``Om_s`` with their partials), all in chassis components. The carrier's absolute motion then
follows from the chassis's by relative kinematics (transport and Coriolis terms), with the
chassis's velocities, partial velocities and acceleration biases computed once per right-hand
side for the four corners (:func:`chassis_kinematics`)::

    u_w  = u_c + w_c x rho + rho_t dt + rho_s ds                       (velocity)
    V_w  = [U_c - [rho x] W_c,  rho_t]                                 (partial velocities)
    a0_w = b_c + al0_c x rho + w_c x (w_c x rho) + 2 w_c x rho'
           + rho_tt dt^2 + 2 rho_ts dt ds + rho_ss ds^2 + rho_s dds     (acceleration bias)
    Om_w = w_c + Om_t dt + Om_s ds,   W_w = [W_c, Om_t]
    al0_w = al0_c + w_c x Om_rel + (Om_t)' dt + (Om_s)' ds + Om_s dds

(``x`` the cross product, ``'`` the rate along the motion, all vectors in chassis components:
the rate of a vector's chassis components plus ``w_c x`` is its rate in the world). Kane's
projection is that of :mod:`h2plant.multibody.kane`: ``M = m V^T V + W^T J W``, ``Q = V^T (f -
m a0) - W^T (J al0 + Om x J Om)`` plus the coilover's ``L_t F`` on the travel and the tyre force
through the partial velocities of its contact point.

The corner's block is written in the quasi-speeds ``(u_c, w_c, dt/dt)``: the chassis's CoG
velocity and angular velocity in chassis components and the corner's travel rate. In them the
partial velocities are ``V = [I, -[rho x], rho_t]``, ``W = [0, I, Om_t]``, whatever the
chassis's coordinates, so the block costs a few dozen products; :func:`assemble_quasi_blocks`
maps the four corners' blocks onto the car's generalised speeds once, with ``(u_c, w_c) = T
dq_c/dt`` (``T = [U_c; W_c]``) and the chassis's quasi-acceleration bias. The result is the
same equations as the exact formulation of :func:`h2plant.vehicle.corner.build_corner_functions`
(the reference, with the loop-closure Newton and the velocity maps in every evaluation) to the
tables' accuracy: ``tests/test_kinematics_table.py`` compares the two.
"""

from __future__ import annotations

import functools

import casadi as ca

from ..multibody.kane import Kinematics
from ..multibody.rotations import skew
from .corner import CORNER_PRM, FUNCTION_OPTS, ROAD_TYRE_PRM, chassis_pose
from .forces import (
    add_coilover_potential,
    add_tyre_potential,
    coilover_force,
    tyre_normal_force,
    tyre_slip,
)
from .kinematics_table import KIN_SIZE, unpack_kin


def chassis_layout(nc: int) -> dict:
    """Layout of the packed chassis kinematics (:func:`chassis_kinematics`): name ->
    (offset, shape). World position ``r_c`` and attitude ``R_c``; in chassis components the
    CoG velocity ``u_c``, its partial velocities ``U_c`` (3 x nc), its acceleration bias
    ``b_c``, the angular velocity ``w_c``, its partials ``W_c`` and bias ``al0_c``."""
    out, off = {}, 0
    for name, shape in (("r_c", (3, 1)), ("R_c", (3, 3)), ("u_c", (3, 1)), ("U_c", (3, nc)),
                        ("b_c", (3, 1)), ("w_c", (3, 1)), ("W_c", (3, nc)),
                        ("al0_c", (3, 1))):
        out[name] = (off, shape)
        off += shape[0] * shape[1]
    return out


def chassis_size(nc: int) -> int:
    return sum(s[0] * s[1] for _, s in chassis_layout(nc).values())


def unpack_chassis(ch, nc: int) -> dict:
    return {name: ca.reshape(ch[o : o + s[0] * s[1]], s[0], s[1])
            for name, (o, s) in chassis_layout(nc).items()}


@functools.cache
def chassis_sparsity(rig: str) -> ca.Sparsity:
    """The structural nonzeros of :func:`chassis_kinematics`'s output."""
    return chassis_kinematics(rig).sparsity_out(0)


@functools.cache
def chassis_kinematics(rig: str) -> ca.Function:
    """``(qc, qcd) -> ch``: the chassis's pose, velocities, partial velocities and acceleration
    biases (:func:`chassis_layout`), evaluated once per right-hand side for the four corners."""
    nc = 3 if rig == "poster" else 6
    qc, qcd = ca.SX.sym("qc", nc), ca.SX.sym("qcd", nc)
    K = Kinematics(qc, qcd, ca.SX.eye(nc))
    r_c, R_c = chassis_pose(rig, qc)
    v, V, a0 = K.point(r_c)
    w, W, al0 = K.rotation(R_c)
    RT = R_c.T
    parts = {"r_c": r_c, "R_c": R_c, "u_c": RT @ v, "U_c": RT @ V, "b_c": RT @ a0, "w_c": w,
             "W_c": W, "al0_c": al0}
    ch = ca.vertcat(*[ca.vec(parts[name]) for name in chassis_layout(nc)])
    # the output keeps its structural zeros (the poster's CoG moves along z only, ...): the
    # functions that read it are built on that sparsity (chassis_sparsity), so they skip them
    return ca.Function(f"chassis_kinematics_{rig}", [qc, qcd], ca.cse([ca.sparsify(ch)]),
                       ["qc", "qcd"],
                       ["ch"], FUNCTION_OPTS)


#: The corner's own geometry that the tabulated formulation reads (``cgeom``): upper coilover
#: mount (chassis frame), lower mount (carrier frame), the coilover's design length, the side.
CGEOM_SIZE = 8


def corner_geometry_vector(corner) -> list[float]:
    """``cgeom`` of a :class:`~h2plant.vehicle.data.CornerGeometry`."""
    return [*map(float, corner.coil_chassis), *map(float, corner.coil_carrier),
            corner.coil_length_design, float(corner.side)]


class _Relative:
    """The carrier's motion from the chassis's and the tabulated kinematics (SX)."""

    def __init__(self, C, Kt, td, rack, cgeom):
        sd, sdd = rack[1], rack[2]
        rho = Kt["rho"]
        self.rho = rho
        self.rho_dot = Kt["rho_t"] * td + Kt["rho_s"] * sd
        self.R_rel = Kt["R"]
        self.Om_rel = Kt["Om_t"] * td + Kt["Om_s"] * sd
        w_c = C["w_c"]
        # partial velocities with respect to the quasi-speeds (u_c, w_c, dt/dt): the chassis's
        # CoG velocity and angular velocity in chassis components and the travel rate
        self.V = ca.horzcat(ca.SX.eye(3), -skew(rho), Kt["rho_t"])
        self.W = ca.horzcat(ca.SX.zeros(3, 3), ca.SX.eye(3), Kt["Om_t"])
        self.u = C["u_c"] + ca.cross(w_c, rho) + self.rho_dot
        self.rho_ddb = (Kt["rho_tt"] * td**2 + 2 * Kt["rho_ts"] * td * sd
                        + Kt["rho_ss"] * sd**2 + Kt["rho_s"] * sdd)
        # acceleration biases at zero quasi-accelerations (du_c/dt, dw_c/dt, d2t/dt2 = 0)
        self.a0 = (ca.cross(w_c, C["u_c"]) + ca.cross(w_c, ca.cross(w_c, rho))
                   + 2 * ca.cross(w_c, self.rho_dot) + self.rho_ddb)
        self.Om = w_c + self.Om_rel
        Om_dot_b = ((Kt["Om_t_t"] * td + Kt["Om_t_s"] * sd) * td
                    + (Kt["Om_s_t"] * td + Kt["Om_s_s"] * sd) * sd + Kt["Om_s"] * sdd)
        self.al0 = ca.cross(w_c, self.Om_rel) + Om_dot_b
        self.g_c = C["R_c"][2, :].T  # world z (up) in chassis components
        # coilover between the chassis mount and the carrier mount
        cw = self.R_rel @ cgeom[3:6]
        d = rho + cw - cgeom[0:3]
        self.L = ca.norm_2(d)
        e = d / self.L
        self.L_t = ca.dot(e, Kt["rho_t"] + ca.cross(Kt["Om_t"], cw))
        L_s = ca.dot(e, Kt["rho_s"] + ca.cross(Kt["Om_s"], cw))
        self.L_dot = self.L_t * td + L_s * sd
        self.dL = self.L - cgeom[6]


def assemble_quasi_blocks(C, blocks, nc: int):
    """The car's generalised mass matrix and forces from the chassis's and the corners'.

    ``C``: the chassis kinematics (:func:`unpack_chassis`); ``blocks``: per corner ``(M_q,
    Q_q)``, 7 x 7 and 7, in the quasi-speeds ``(u_c, w_c, dt_i/dt)``. With ``(u_c, w_c) = T
    dq_c/dt``, ``T = [U_c; W_c]`` (6 x nc), and their rates ``T d2q_c/dt2 + beta``, ``beta =
    (b_c - w_c x u_c, al0_c)`` (the rate of the chassis components of the CoG velocity is its
    world acceleration minus ``w_c x u_c``), Kane's projection onto the generalised speeds
    ``(dq_c/dt, dt_1/dt, ..)`` gives ``(M, Q)``, (nc + 4) x (nc + 4) and (nc + 4), to add to
    the chassis body's own terms (SX)."""
    T = ca.vertcat(C["U_c"], C["W_c"])
    beta = ca.vertcat(C["b_c"] - ca.cross(C["w_c"], C["u_c"]), C["al0_c"])
    n = nc + len(blocks)
    M = ca.SX.zeros(n, n)
    Q = ca.SX.zeros(n)
    A = ca.SX.zeros(6, 6)
    q6 = ca.SX.zeros(6)
    for i, (Mq, Qq) in enumerate(blocks):
        A += Mq[:6, :6]
        q6 += Qq[:6]
        B = Mq[:6, 6]
        col = T.T @ B
        M[:nc, nc + i] = col
        M[nc + i, :nc] = col.T
        M[nc + i, nc + i] = Mq[6, 6]
        Q[nc + i] = Qq[6] - ca.dot(B, beta)
    M[:nc, :nc] = T.T @ A @ T
    Q[:nc] = T.T @ (q6 - A @ beta)
    return M, Q


#: The road heights a road corner reads (``hroad``, from :func:`road_heights`): the road's
#: slope under the wheel centre, the road's height and slope under the contact point.
HROAD_SIZE = 3


def _contact(rig, C, rel, R0, hx_w=None):
    """The tyre's contact point: ``(n, arm, P_c, n_world)``, the ground normal (chassis
    components), the carrier point from the wheel centre to the disc's lowest point relative to
    the ground and that point relative to the chassis CoG (chassis components); on the road the
    normal follows the road's slope ``hx_w`` under the wheel centre."""
    axis = rel.R_rel[:, 1]  # wheel spin axis (carrier y), chassis components
    if rig == "poster":
        n, n_world = rel.g_c, None
    else:
        n_world = ca.vertcat(-hx_w, 0, 1) / ca.sqrt(1 + hx_w**2)
        n = C["R_c"].T @ n_world
    radial = n - ca.dot(n, axis) * axis
    arm = -R0 * radial / ca.norm_2(radial)
    return n, arm, rel.rho + arm, n_world


def build_tabulated_corner_functions(rig: str, kin_sparsity: ca.Sparsity | None = None,
                                     suffix: str = ""):
    """The corner's dynamics, energy and stroke on tabulated kinematics (one set of functions
    for the four corners); see :class:`~h2plant.vehicle.corner.CornerFunctions`.

    ``dyn``: ``(ch, t, td, kin, rack, cgeom, prm, inp, alpha_r, hroad) -> (M, Q, alpha_dot,
    y)`` with ``ch`` from :func:`chassis_kinematics`, ``kin`` from the corner's
    :meth:`~h2plant.vehicle.kinematics_table.KinematicsTable.function`, ``cgeom`` from
    :func:`corner_geometry_vector` and, on the road rig, the road heights ``hroad`` of
    :func:`road_heights` (empty on the poster); the other inputs as the reference's. The
    functions are built on the structural nonzeros of ``ch`` (:func:`chassis_sparsity`) and of
    ``kin`` (``kin_sparsity``, that of the corners' table functions: a table of the travel alone
    has no rack derivatives), so they skip the structural zeros; ``suffix`` tells their names
    apart.
    """
    from .corner import CORNER_Y, CornerFunctions

    nc = 3 if rig == "poster" else 6
    kin_sparsity = kin_sparsity or ca.Sparsity.dense(KIN_SIZE, 1)
    ch = ca.SX.sym("ch", chassis_sparsity(rig))
    C = unpack_chassis(ch, nc)
    t, td = ca.SX.sym("t"), ca.SX.sym("td")
    kin = ca.SX.sym("kin", kin_sparsity)
    Kt = unpack_kin(kin)
    rack = ca.SX.sym("rack", 3)  # s, ds/dt, d2s/dt2 [m, m/s, m/s2]
    cgeom = ca.SX.sym("cgeom", CGEOM_SIZE)
    names = CORNER_PRM + (ROAD_TYRE_PRM if rig == "road" else ())
    prm = ca.SX.sym("prm", len(names))
    P = {k: prm[i] for i, k in enumerate(names)}
    inp = ca.SX.sym("inp", 3)  # F_susp [N], z_road [m], F_long (drive share) [N]
    alpha_r = ca.SX.sym("alpha_r")
    hroad = ca.SX.sym("hroad", HROAD_SIZE if rig == "road" else 0)

    rel = _Relative(C, Kt, td, rack, cgeom)
    m_w, g = P["unsprung_mass"], P["gravity"]
    I_diag = ca.vertcat(P["unsprung_Ixx"], P["unsprung_Iyy"], P["unsprung_Izz"])
    J = rel.R_rel @ ca.diag(I_diag) @ rel.R_rel.T  # inertia, chassis components
    V, W = rel.V, rel.W
    M = m_w * (V.T @ V) + W.T @ J @ W
    f_g = -m_w * g * rel.g_c
    Q = V.T @ (f_g - m_w * rel.a0) - W.T @ (J @ rel.al0 + ca.cross(rel.Om, J @ rel.Om))

    F_coil, pen_bump, pen_reb, pen_end = coilover_force(P, rel.dL)
    Q[6] += rel.L_t * (F_coil + inp[0])
    stroke = P["stroke_design"] + rel.dL

    # tyre: rigid disc, its lowest point relative to the ground normal
    R_c, r_c = C["R_c"], C["r_c"]
    n, arm, P_c, n_world = _contact(rig, C, rel, P["unloaded_radius"],
                                    hroad[0] if rig == "road" else None)
    u_P = rel.u + ca.cross(rel.Om, arm)
    V_P = V - skew(arm) @ W
    if rig == "poster":
        pen = inp[1] - (r_c[2] + ca.dot(rel.g_c, P_c))
        pen_rate = -ca.dot(rel.g_c, u_P)
    else:
        P_w = r_c + R_c @ P_c
        v_Pw = R_c @ u_P
        hP, hxP = hroad[1], hroad[2]
        pen = (hP + inp[1] - P_w[2]) * n_world[2]
        pen_rate = (hxP * v_Pw[0] - v_Pw[2]) * n_world[2]
    Fz = tyre_normal_force(P, pen, pen_rate)
    force = Fz * n
    axis = rel.R_rel[:, 1]
    if rig == "road":
        e_long = ca.cross(axis, n)
        e_long = e_long / ca.norm_2(e_long)
        e_lat = ca.cross(n, e_long)
        alpha, alpha_dot, Fx, Fy = tyre_slip(P, ca.dot(u_P, e_long), ca.dot(u_P, e_lat),
                                             alpha_r, Fz, inp[2])
        force = force + Fx * e_long + Fy * e_lat
    else:
        alpha = alpha_dot = Fy = ca.SX(0)
    Q += V_P.T @ force

    side = cgeom[7]
    ys = {"stroke": stroke, "stroke_vel": rel.L_dot, "Fz": Fz, "Fy": Fy, "alpha": alpha,
          "delta": Kt["ang"][2], "camber": -side * ca.asin(axis[2])}
    y = ca.vertcat(*[ys[k] for k in CORNER_Y])

    ins = [ch, t, td, kin, rack, cgeom, prm, inp, alpha_r, hroad]
    in_names = ["ch", "t", "td", "kin", "rack", "cgeom", "prm", "inp", "alpha_r", "hroad"]
    # dense outputs (structural zeros stored), so that no caller converts them
    dyn = ca.Function(f"corner_{rig}{suffix}", ins,
                      ca.cse([ca.densify(e) for e in (M, Q, alpha_dot, y)]), in_names,
                      ["M", "Q", "alpha_dot", "y"], FUNCTION_OPTS)

    T = 0.5 * m_w * ca.dot(rel.u, rel.u) + 0.5 * ca.dot(rel.Om, J @ rel.Om)
    Vpot = add_coilover_potential(m_w * g * (r_c[2] + ca.dot(rel.g_c, rel.rho)), P, rel.dL,
                                  pen_bump, pen_reb, pen_end)
    Vpot = add_tyre_potential(Vpot, P, pen)
    energy = ca.Function(f"corner_energy_{rig}{suffix}", ins, ca.cse([T, Vpot]), in_names,
                         ["T", "V"])

    # the stroke from the kinematics alone (the invariants' geometry): no chassis, no rates
    k_s, cg_s, prm_s = ca.SX.sym("kin", kin_sparsity), ca.SX.sym("cgeom", CGEOM_SIZE), \
        ca.SX.sym("prm", len(names))
    Ks = unpack_kin(k_s)
    L_s = ca.norm_2(Ks["rho"] + Ks["R"] @ cg_s[3:6] - cg_s[0:3])
    stroke_fn = ca.Function(f"corner_stroke_{rig}{suffix}", [k_s, cg_s, prm_s],
                            [prm_s[names.index("stroke_design")] + L_s - cg_s[6]],
                            ["kin", "cgeom", "prm"], ["stroke"], FUNCTION_OPTS)
    out = CornerFunctions(dyn=dyn, energy=energy, nc=nc, stroke=stroke_fn)
    if rig == "road":
        out.road_points = _road_point_functions(names, kin_sparsity, suffix)
    return out


def _road_point_functions(names, kin_sparsity, suffix):
    """``(wheel_x, contact_x)``: SX functions of where a road corner reads the road, the world
    x of its wheel centre ``(ch, kin) -> x_w`` and of its contact point ``(ch, kin, prm, hx_w)
    -> x_P`` (which depends on the slope under the wheel centre through the ground normal)."""
    nc = 6
    ch, kin = ca.SX.sym("ch", chassis_sparsity("road")), ca.SX.sym("kin", kin_sparsity)
    prm, hx_w = ca.SX.sym("prm", len(names)), ca.SX.sym("hx_w")
    C, Kt = unpack_chassis(ch, nc), unpack_kin(kin)
    rho = Kt["rho"]
    x_w = C["r_c"][0] + ca.dot(C["R_c"][0, :].T, rho)

    class _Pose:  # what _contact reads of the relative motion
        R_rel, g_c = Kt["R"], C["R_c"][2, :].T

    _Pose.rho = rho
    _, _, P_c, _ = _contact("road", C, _Pose, prm[names.index("unloaded_radius")], hx_w)
    x_P = C["r_c"][0] + ca.dot(C["R_c"][0, :].T, P_c)
    wheel = ca.Function(f"corner_wheel_x{suffix}", [ch, kin], [x_w], ["ch", "kin"], ["x_w"],
                        FUNCTION_OPTS)
    contact = ca.Function(f"corner_contact_x{suffix}", [ch, kin, prm, hx_w], ca.cse([x_P]),
                          ["ch", "kin", "prm", "hx_w"], ["x_P"], FUNCTION_OPTS)
    return wheel, contact


def road_heights(cf, road_h, ch, kin, prm, road):
    """``hroad`` of one road corner (MX): the slope under its wheel centre, then the height
    and slope under its contact point, by the road function ``road_h``
    (:func:`h2plant.vehicle.forces.road_height_function`)."""
    wheel, contact = cf.road_points
    _, hx_w = road_h(wheel(ch, kin), road)
    hP, hxP = road_h(contact(ch, kin, prm, hx_w), road)
    return ca.vertcat(hx_w, hP, hxP)


def build_tabulated_corner_accelerations(rig: str, kin_sparsity: ca.Sparsity | None = None,
                                         suffix: str = "") -> ca.Function:
    """Absolute vertical accelerations [m/s2] (world z, gravity excluded) of the upper coilover
    mount (a body accelerometer) and the wheel centre, on tabulated kinematics:
    ``(ch, qcdd, t, td, tdd, kin, rack, cgeom) -> (az_mount, az_wheel)``."""
    nc = 3 if rig == "poster" else 6
    ch = ca.SX.sym("ch", chassis_sparsity(rig))
    C = unpack_chassis(ch, nc)
    qcdd = ca.SX.sym("qcdd", nc)
    t, td, tdd = (ca.SX.sym(k) for k in ("t", "td", "tdd"))
    kin = ca.SX.sym("kin", kin_sparsity or ca.Sparsity.dense(KIN_SIZE, 1))
    Kt = unpack_kin(kin)
    rack = ca.SX.sym("rack", 3)
    cgeom = ca.SX.sym("cgeom", CGEOM_SIZE)
    rel = _Relative(C, Kt, td, rack, cgeom)
    w_c = C["w_c"]
    a_c = C["U_c"] @ qcdd + C["b_c"]  # chassis CoG, chassis components
    al_c = C["W_c"] @ qcdd + C["al0_c"]
    mount = cgeom[0:3]
    a_mount = a_c + ca.cross(al_c, mount) + ca.cross(w_c, ca.cross(w_c, mount))
    a_wheel = a_c + ca.cross(al_c, rel.rho) + ca.cross(w_c, ca.cross(w_c, rel.rho)) \
        + 2 * ca.cross(w_c, rel.rho_dot) + Kt["rho_t"] * tdd + rel.rho_ddb
    ins = [ch, qcdd, t, td, tdd, kin, rack, cgeom]
    names = ["ch", "qcdd", "t", "td", "tdd", "kin", "rack", "cgeom"]
    return ca.Function(f"corner_accel_{rig}{suffix}", ins,
                       ca.cse([ca.dot(rel.g_c, a_mount), ca.dot(rel.g_c, a_wheel)]), names,
                       ["az_mount", "az_wheel"], FUNCTION_OPTS)
