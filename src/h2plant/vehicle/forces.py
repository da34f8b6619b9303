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


# -- coilover: coil spring with preload, quadratic bump/rebound stops, cylinder end stop ------
def coilover_force(P, dL):
    """Axial force of spring and stops [N] (positive pushes the mounts apart) at the length
    change ``dL`` from design; returns ``(force, pen_bump, pen_reb, pen_end)``.

    ``pen_end`` is how far the cylinder (damper) is past full compression, ``-(stroke_design +
    dL)`` = minus its stroke Z: its end stop (``end_stop_stiffness``, quadratic like the other
    stops) pushes only there, outside the stroke, so inside it the force is exactly that of
    spring and bump/rebound stops."""
    F_spring = P["spring_preload"] - P["spring_rate"] * dL
    pen_bump = -dL - P["bump_clearance"]
    pen_reb = dL - P["rebound_clearance"]
    pen_end = -(P["stroke_design"] + dL)
    F_stops = (
        P["bump_stiffness"] * _pos(pen_bump) ** 2 - P["rebound_stiffness"] * _pos(pen_reb) ** 2
        + P["end_stop_stiffness"] * _pos(pen_end) ** 2
    )
    return F_spring + F_stops, pen_bump, pen_reb, pen_end


def add_coilover_potential(V, P, dL, pen_bump, pen_reb, pen_end):
    """``V`` plus the potential energy of spring (with preload) and stops [J]."""
    return (
        V
        - P["spring_preload"] * dL
        + 0.5 * P["spring_rate"] * dL**2
        + P["bump_stiffness"] * _pos(pen_bump) ** 3 / 3
        + P["rebound_stiffness"] * _pos(pen_reb) ** 3 / 3
        + P["end_stop_stiffness"] * _pos(pen_end) ** 3 / 3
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


def road_height(x, rp, coefs, table=None):
    """Road height [m] at longitudinal position ``x`` [m]: flat + bump + height table.

    The trapezoid bump rises over ``bump_slope_length``, stays flat, and falls again over the
    same length; its four corners are rounded over ``bump_corner_radius`` by a C1 quadratic so
    the profile has a continuous slope. ``table`` is the :class:`RoadTable` of the fixed grid and
    ``coefs`` its spline pieces (:meth:`RoadTable.coefficients` of the heights): the not-a-knot
    cubic spline through the heights (C2), evaluated at ``x`` clamped to the grid, so the
    profile holds the end heights beyond it.
    """
    H, x0, Lb, Ls, w = (rp[k] for k in range(5))

    def ramp(xi):  # C1 rounded max(xi, 0): quadratic blend over |xi| < w
        return ca.if_else(xi <= -w, 0, ca.if_else(xi >= w, xi, (xi + w) ** 2 / (4 * w)))

    rise = (ramp(x - x0) - ramp(x - x0 - Ls)) / Ls
    fall = (ramp(x - (x0 + Lb - Ls)) - ramp(x - (x0 + Lb))) / Ls
    h = H * (rise - fall)
    if table is not None and coefs.numel():
        lo, hi = table.grid
        h = h + table(ca.fmin(ca.fmax(x, lo), hi), coefs)
    return h


def road_height_slope(x, rp, coefs, table=None):
    """``(h, dh/dx)`` of :func:`road_height` at ``x`` (an SX symbol: the bump's slope is its AD
    derivative), the table's slope from its spline (0 beyond the grid, where the end heights
    hold; at the grid ends the one-sided slope from inside)."""
    hb = road_height(x, rp, coefs[:0], None)
    h, hx = hb, ca.jacobian(hb, x)
    if table is not None and coefs.numel():
        lo, hi = table.grid
        ht, htx = table.with_slope(ca.fmin(ca.fmax(x, lo), hi), coefs)
        h, hx = h + ht, hx + ca.if_else(ca.logic_and(x >= lo, x <= hi), htx, 0)
    return h, hx


def road_height_function(table=None) -> ca.Function:
    """``(x, road) -> (h, dh/dx)``: :func:`road_height_slope` as one MX Function of the road
    vector ``road`` (the ``ROAD_PRM`` values, then the table's pieces), so that the model
    passes the road to it by reference instead of copying its pieces into every caller. The
    bump is one SX function of ``x`` and the bump parameters (its slope by AD), the table the
    table's own function (:meth:`RoadTable.with_slope`)."""
    nr = len(ROAD_PRM)
    ncoef = table.ncoef if table is not None else 0
    xs, rps = ca.SX.sym("x"), ca.SX.sym("rp", nr)
    hb = road_height(xs, rps, ca.SX(0, 1), None)
    bump = ca.Function("road_bump", [xs, rps], [hb, ca.jacobian(hb, xs)], ["x", "rp"],
                       ["h", "h_x"])
    x, road = ca.MX.sym("x"), ca.MX.sym("road", nr + ncoef)
    h, hx = bump(x, road[:nr])
    if ncoef:
        lo, hi = table.grid
        ht, htx = table.with_slope(ca.fmin(ca.fmax(x, lo), hi), road[nr:])
        h, hx = h + ht, hx + ca.if_else(ca.logic_and(x >= lo, x <= hi), htx, 0)
    return ca.Function("road_h", [x, road], [h, hx], ["x", "road"], ["h", "h_x"],
                       {"never_inline": True})


class RoadTable:
    """The not-a-knot cubic interpolating spline of heights on a fixed uniform grid (C2), with
    the heights as model parameters.

    Once per model evaluation, :meth:`coefficients` turns the heights into the spline's
    polynomial pieces: first its B-spline coefficients ``c`` (knots: the grid without its
    second and second-to-last points, the ends repeated four times; de Boor, A Practical Guide
    to Splines, rev. ed., Springer 2001, ch. IX and XIII), which solve the collocation system
    ``C c = h``; ``C`` depends on the grid only, so its LU factors are computed here, once, and
    applied as a banded forward and back substitution with numeric coefficients (bandwidth 2).
    Then, for each grid interval ``k``, the Taylor coefficients of the piece at its left end,
    four numeric combinations of four ``c``. Evaluating at a point (:meth:`__call__`,
    :meth:`with_slope`) finds its piece by ``floor``, looks its four coefficients up (CasADi's
    parametric index, an array lookup in the generated C) and evaluates one cubic (Horner).

    Before, a parametric ``casadi.interpolant`` refitted the coefficients by an iterative
    least-squares solve at each of its 16 calls per right-hand side (37 % of the instructions of
    the H2Road ODE). The interpolant is the same: the not-a-knot spline through given points is
    unique (``scipy.interpolate.CubicSpline(bc_type="not-a-knot")`` gives it too,
    tests/test_road_table.py).
    """

    DEGREE = 3

    def __init__(self, start: float, spacing: float, points: int):
        from scipy.interpolate import BSpline

        if points < 4:
            raise ValueError(f"road table: points = {points}, expected at least 4 for a "
                             "not-a-knot cubic spline")
        grid = start + spacing * np.arange(points)
        d = self.DEGREE
        knots = np.concatenate([[grid[0]] * (d + 1), grid[2:-2], [grid[-1]] * (d + 1)])
        C = BSpline.design_matrix(grid, knots, d).toarray()
        self._L, self._U = _banded_lu(C)
        self.band = int(max(abs(i - j) for i, j in zip(*np.nonzero(C))))
        # Taylor coefficients of piece k at grid[k] from all B-spline coefficients: row block
        # r (0..3) holds s^(r)(grid[k]+) / r!; each row has at most d + 1 nonzeros.
        self._taylor = np.zeros((4, points - 1, points))
        for j in range(points):
            e = np.zeros(points)
            e[j] = 1.0
            bj = BSpline(knots, e, d, extrapolate=False)
            for r in range(4):
                vals = bj.derivative(r)(grid[:-1]) if r else bj(grid[:-1])
                self._taylor[r, :, j] = np.nan_to_num(vals) / np.prod(np.arange(1, r + 1))
        for blk in self._taylor:  # round-off of the basis, relative to each derivative order
            blk[np.abs(blk) < 1e-14 * np.abs(blk).max()] = 0.0
        self.start, self.spacing = float(start), float(spacing)
        self.grid = (float(grid[0]), float(grid[-1]))
        self.points = points
        self.ncoef = 4 * (points - 1)  # length of coefficients(): a, b, c, d of each piece
        self.fn = self._build_fn()

    def coefficients(self, heights):
        """The pieces of the spline through ``heights`` (one per grid point; SX, MX or DM):
        ``[a_0 .. a_{n-2}, b_.., c_.., d_..]``, piece k being ``a + b t + c t^2 + d t^3`` with
        ``t = x - grid[k]``."""
        n, b = self.points, self.band
        h = [heights[k] for k in range(n)]
        y = []
        for i in range(n):  # L y = h, L unit lower triangular, bandwidth b
            acc = h[i]
            for j in range(max(0, i - b), i):
                if self._L[i, j] != 0.0:
                    acc = acc - float(self._L[i, j]) * y[j]
            y.append(acc)
        c = [None] * n
        for i in reversed(range(n)):  # U c = y, bandwidth b
            acc = y[i]
            for j in range(i + 1, min(n, i + b + 1)):
                if self._U[i, j] != 0.0:
                    acc = acc - float(self._U[i, j]) * c[j]
            c[i] = acc / float(self._U[i, i])
        out = []
        for r in range(4):
            for k in range(n - 1):
                row = self._taylor[r, k]
                out.append(sum((float(row[j]) * c[j] for j in np.nonzero(row)[0]), 0 * c[0]))
        return ca.vertcat(*out)

    def __call__(self, x, coefs):
        """The spline at ``x`` (within the grid) from :meth:`coefficients`."""
        return self.fn(x, coefs)[0]

    def with_slope(self, x, coefs):
        """``(h, dh/dx)`` of the spline at ``x`` (within the grid): one call of the generated
        function ``road_spline``, not inlined, whose slope is the piece's own derivative (no AD
        through the pick; the model's derivatives call its derivatives instead of repeating the
        pick in every copy of the corner)."""
        out = self.fn(x, coefs)
        return out[0], out[1]

    def _build_fn(self):
        x = ca.MX.sym("x")
        c = ca.MX.sym("c", self.ncoef)
        m = self.points - 1
        x0, dx = self.start, self.spacing  # grid[k] = start + k * spacing, as in __init__
        k = ca.fmin(ca.fmax(ca.floor((x - x0) / dx), 0), m - 1)  # the piece that holds x
        a, b, cc, d = (c[r * m + k] for r in range(4))  # parametric index: a lookup in C
        t = x - (x0 + dx * k)
        h = a + t * (b + t * (cc + t * d))
        hx = b + t * (2 * cc + 3 * t * d)
        return ca.Function("road_spline", [x, c], [h, hx], ["x", "c"], ["h", "h_x"],
                           {"never_inline": True})


def _banded_lu(C):
    """LU factors of ``C`` without pivoting (``L`` unit lower); the collocation matrix of a
    spline is totally positive, so Gauss elimination without pivoting is stable (de Boor,
    ch. XIII) and keeps the band."""
    n = C.shape[0]
    U = np.array(C, dtype=float)
    L = np.eye(n)
    for k in range(n - 1):
        if U[k, k] == 0.0:
            raise ValueError(f"road table: singular collocation matrix at point {k}")
        for i in range(k + 1, n):
            if U[i, k] != 0.0:
                L[i, k] = U[i, k] / U[k, k]
                U[i, k:] -= L[i, k] * U[k, k:]
                U[i, k] = 0.0
    return L, U
