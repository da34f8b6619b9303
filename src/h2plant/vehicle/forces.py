"""Force elements of the car: coil spring, bump/rebound stops, anti-roll bars, drag, tyre, road.

Each law is a function of CasADi expressions and named parameters (``P[key]`` or catalogue
names), used by the corner block (:mod:`.corner`) and the chassis assembly (:mod:`.assembly`);
the potential energies next to the forces are those of the energy function (tests).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..variables import Relation


def _pos(x):
    """max(x, 0), whose square is C1."""
    return ca.fmax(x, 0)


# -- coilover: coil spring with preload and quadratic bump/rebound stops ----------------------
def coilover_force(P, dL):
    """Axial force of spring and stops [N] (positive pushes the mounts apart) at the length
    change ``dL`` from design; returns ``(force, pen_bump, pen_reb)``."""
    F_spring = P["spring_preload"] - P["spring_rate"] * dL
    pen_bump = -dL - P["bump_clearance"]
    pen_reb = dL - P["rebound_clearance"]
    F_stops = (
        P["bump_stiffness"] * _pos(pen_bump) ** 2 - P["rebound_stiffness"] * _pos(pen_reb) ** 2
    )
    return F_spring + F_stops, pen_bump, pen_reb


def add_coilover_potential(V, P, dL, pen_bump, pen_reb):
    """``V`` plus the potential energy of spring (with preload) and stops [J]."""
    return (
        V
        - P["spring_preload"] * dL
        + 0.5 * P["spring_rate"] * dL**2
        + P["bump_stiffness"] * _pos(pen_bump) ** 3 / 3
        + P["rebound_stiffness"] * _pos(pen_reb) ** 3 / 3
    )


# -- anti-roll bars: V = 1/2 k (t_left - t_right)^2 per axle ----------------------------------
ARB_AXLES = (("front.arb_rate", (0, 1)), ("rear.arb_rate", (2, 3)))


def add_arb_forces(Q, nc, travels, C):
    """Add the bars' generalized forces to ``Q`` (travel rows ``nc ..``) in place."""
    for axle, (il, ir) in ARB_AXLES:
        dt = travels[il] - travels[ir]
        Q[nc + il] -= C[axle] * dt
        Q[nc + ir] += C[axle] * dt


def add_arb_potential(V, travels, C):
    """``V`` plus the bars' potential energy."""
    for axle, (il, ir) in ARB_AXLES:
        V += 0.5 * C[axle] * (travels[il] - travels[ir]) ** 2
    return V


# -- aerodynamic drag on the chassis (road rig) -----------------------------------------------
DRAG_SPEED_FLOOR2 = 1e-6  # [m2/s2] keeps the drag law's speed differentiable at standstill


def add_drag(force, vcog, C):
    """``force`` plus the quadratic drag on the CoG velocity ``vcog`` (world)."""
    speed = ca.sqrt(vcog[0] ** 2 + vcog[1] ** 2 + DRAG_SPEED_FLOOR2)
    drag = -0.5 * C["aero.air_density"] * C["aero.drag_area"] * speed
    return force + ca.vertcat(drag * vcog[0], drag * vcog[1], 0)


# -- tyre ---------------------------------------------------------------------------------------
def tyre_normal_force(P, pen, pen_rate):
    """Radial tyre force [N]: spring-damper on the penetration, never pulling."""
    return ca.if_else(
        pen > 0, ca.fmax(P["vertical_stiffness"] * pen + P["vertical_damping"] * pen_rate, 0), 0
    )


def tyre_slip(P, vx, vy, alpha_r, Fz, F_drive):
    """Road-plane tyre forces: ``(alpha, alpha_dot, Fx, Fy)`` from the contact-point velocity
    (``vx`` along, ``vy`` across the wheel), the lagged slip angle ``alpha_r`` and the drive
    force share ``F_drive``."""
    v_reg = ca.sqrt(vx**2 + P["slip_speed_floor"] ** 2)
    alpha = ca.atan(vy / v_reg)  # ISO: Fy = K alpha with K < 0 opposes the sliding
    alpha_dot = v_reg / P["relaxation_length"] * (alpha - alpha_r)
    Fy = magic_formula_fy(alpha_r, Fz, P)
    Fx = F_drive - P["rolling_resistance"] * Fz * ca.tanh(vx / P["slip_speed_floor"])
    return alpha, alpha_dot, Fx, Fy


def add_tyre_potential(V, P, pen):
    """``V`` plus the potential energy of the radial tyre spring [J]."""
    return V + 0.5 * P["vertical_stiffness"] * _pos(pen) ** 2


#: The Magic Formula's curvature factor E = PEY1 + PEY2 dfz stays below 1 over the loads
#: 0 .. 2 FNOMIN (dfz in [-1, 1]).
TYRE_CURVATURE_RELATION = Relation(
    ("tyre.PEY1", "tyre.PEY2"),
    "tyre.PEY1 + |tyre.PEY2| < 1",
    lambda e1, e2: e1 + abs(e2) < 1,
    "the curvature factor E must stay below 1 for loads up to twice FNOMIN (Pacejka 2006, "
    "sec. 4.3.2), or the lateral force falls back past its peak the wrong way",
)


def magic_formula_fy(alpha, Fz, P):
    """Pure-slip lateral force [N], Magic Formula (Pacejka 2006, eq. 4.E19-4.E30, zero camber).

    ``P`` maps FNOMIN, PCY1, PDY1, PDY2, PEY1, PEY2, PKY1, PKY2 to values or symbols. ``B`` is
    written without dividing by Fz (``sin(2 atan y) = 2y/(1+y^2)``), so a lifted wheel (Fz = 0)
    gives zero force with finite derivatives.
    """
    F0 = P["FNOMIN"]
    dfz = (Fz - F0) / F0
    C = P["PCY1"]
    mu = P["PDY1"] + P["PDY2"] * dfz
    D = mu * Fz
    y = Fz / (P["PKY2"] * F0)
    B = 2 * P["PKY1"] / (P["PKY2"] * (1 + y**2) * C * mu)  # = K_alpha / (C D)
    E = P["PEY1"] + P["PEY2"] * dfz
    Ba = B * alpha
    return D * ca.sin(C * ca.atan(Ba - E * (Ba - ca.atan(Ba))))


# -- road ---------------------------------------------------------------------------------------
#: Road-profile parameters before the height table (catalogue names ``road.<key>``).
ROAD_PRM = ("bump_height", "bump_start", "bump_length", "bump_slope_length", "bump_corner_radius")


#: The road bump's two slopes fit in its length.
ROAD_BUMP_RELATION = Relation(
    ("road.bump_slope_length", "road.bump_length"),
    "road.bump_slope_length <= road.bump_length / 2",
    lambda slope, length: slope <= length / 2,
    "the rising and the falling slope of the bump must fit in its length",
)

#: Relations between the car's parameters that their ranges cannot express: checked by the
#: loader (:func:`.data.load_car_data`) and, through ``h2plant.plant.plant_relations``, by the
#: plant's checks function that the FMU evaluates before initialisation.
RELATIONS = (TYRE_CURVATURE_RELATION, ROAD_BUMP_RELATION)


def road_height(x, rp, table, table_fn=None):
    """Road height [m] at longitudinal position ``x`` [m]: flat + bump + height table.

    The trapezoid bump rises over ``bump_slope_length``, stays flat, and falls again over the
    same length; its four corners are rounded over ``bump_corner_radius`` by a C1 quadratic so
    the profile has a continuous slope. ``table_fn`` is a parametric cubic-spline interpolant
    ``(x, heights) -> h`` on the table's fixed grid (C2; evaluated at ``x`` clamped to the grid,
    so the profile holds the end heights beyond it).
    """
    H, x0, Lb, Ls, w = (rp[k] for k in range(5))

    def ramp(xi):  # C1 rounded max(xi, 0): quadratic blend over |xi| < w
        return ca.if_else(xi <= -w, 0, ca.if_else(xi >= w, xi, (xi + w) ** 2 / (4 * w)))

    rise = (ramp(x - x0) - ramp(x - x0 - Ls)) / Ls
    fall = (ramp(x - (x0 + Lb - Ls)) - ramp(x - (x0 + Lb))) / Ls
    h = H * (rise - fall)
    if table_fn is not None and table.numel():
        lo, hi = table_fn.grid
        h = h + table_fn(ca.fmin(ca.fmax(x, lo), hi), table)
    return h


class RoadTable:
    """Parametric cubic-spline height table on a fixed grid (heights are model parameters)."""

    def __init__(self, start: float, spacing: float, points: int):
        grid = start + spacing * np.arange(points)
        self.fn = ca.interpolant("road_table", "bspline", [grid], 1, {})
        self.grid = (float(grid[0]), float(grid[-1]))
        self.points = points

    def __call__(self, x, heights):
        return self.fn(x, heights)
