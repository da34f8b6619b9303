"""Resistances (state = flow where there is inertance): lines and valves. Paper sec. 3.1.3, 3.2.

A valve characteristic ``Q = f(dp)`` (eq. 15) is stored as its inverse ``dp = f^-1(Q)``, the form
that series connection needs (eq. 18-20: at equal flow the drops add), and every law also gives
the forward direction ``Q = f(dp)`` in closed form (or an exact inverse for tables), which the
assembler uses for algebraic flows and to bracket series combinations. All laws are strictly
increasing, at least C1, odd or two-sided with ``dp(0) = 0``, defined on the whole real line, and
AD-safe at ``Q = 0``: no ``|Q|`` under a fractional power, no ``sign``, no branch of an
``if_else`` that could be NaN.

A component is made of *atoms* in series (a valve group is a check-valve pair plus the CES
orifice); a netlist branch folds the atoms of all its elements into one global characteristic.

Laws
----
- line, eq. (16)-(17): inertance ``L_h = l rho/A``; drop laminar Hagen-Poiseuille
  ``128 mu l Q/(pi d^4)`` below ``Re_laminar``, turbulent Blasius
  ``f = 0.3164 Re^-1/4, dp = f (l/d) rho v|v|/2`` above ``Re_turbulent``, blended in between with
  a C2 smootherstep in Re. Because the Blasius drop exceeds the laminar one in the transition
  range and the weight grows with ``|Q|``, the blend is monotone. Both end laws are reproduced
  exactly.
- orifice with laminar transition: ``dp = rho/(2 Cd^2 A^2) Q sqrt(Q^2 + Q_tr^2)``, ``Q_tr`` the
  flow at which the orifice Reynolds number ``Q d_h/(A nu)`` equals ``critical_reynolds``
  (laminar, linear below it; turbulent, quadratic above).
- check valve: leakage conductance ``G`` and cracking pressure ``p_c``; forward flow
  ``Q = G dp + k (dp - p_c)^2`` above cracking, so ``dp = Q/G`` for ``Q <= Qc = G p_c`` and
  ``dp = p_c + 2(Q - Qc)/(G + sqrt(G^2 + 4k(Q - Qc)))`` above (its closed-form inverse, C1 at
  the joint); closed in reverse apart from the leakage. ``k`` follows from one point of the open
  characteristic (``open_flow`` at ``open_pressure_drop``).
- two-sided spring-loaded valve (``blowoff``, the digressive damper valve; also the pair of
  head-to-tail check valves of a valve group): a common linear bleed ``G`` and one disc per
  direction, ``Q = G dp + k_f <dp - p_f>^2 - k_r <-dp - p_r>^2`` (``<x> = max(x, 0)``). This is the
  exact parallel combination of the two discs and the bleed, and it inverts in closed form piece
  by piece. Digressive: slope ``1/G`` up to the blow-off pressure, then ``dp ~ sqrt(Q/k)``.
- CES electro-valve: a current-set low-speed stage, an orifice and a pilot-limited main stage,
  all three monotone tables of the current ``I`` in [0.3, 1.6] A (Fritsch-Carlson). Below the
  blow-off pressure ``dp = Q sqrt(c(I)^2 Q^2 + (c Q_tr)^2 + R_b(I)^2)``: a linear low-speed
  resistance ``R_b(I)`` (``bleed_table``, increasing with current) at small flow, the orifice
  ``c(I) Q^2`` of section ``A(I)`` (decreasing with current) above ``Q ~ R_b/c``; it is the
  orifice law with the transition flow widened to ``sqrt(Q_tr^2 + (R_b/c)^2)``, so C-infinity,
  odd, with the same closed-form inverse. The pilot opens the main stage at the
  current-dependent blow-off pressure ``p_bo(I)``, beyond which the drop grows linearly (C1
  transition), so the damper force stays digressive at high speed. More current, more drop at
  every flow (``c``, ``R_b``, ``p_bo`` all grow with ``I``).

  Why the low-speed stage: without it the check valves' cracking pressures (then 0.2/0.3 bar)
  gave about 100 N per cylinder whatever the current and the orifice (quadratic in ``Q``) added
  only 1-15 N at 0.02 m/s, so the current had no authority at body-motion speeds (1.6/0.3 A
  force ratio 1.1 at 0.02 m/s, 1.6 at 0.05 m/s; ``benchmarks/valve_authority.py``). Real
  CES-type valves (developed by Tenneco with Ohlins) are pilot-operated pressure regulators:
  the solenoid force balances the pressure on the valve member (Ohlins patent applications
  WO 2009/157841 A1, WO 2010/122102 A1), so the current sets the force already at small flow,
  where passive valves have only their bleed. The table is optional (absent: ``R_b = 0``).
- valve group (8 in the H2 circuit): two check valves head-to-tail, each in series with the CES
  valve, i.e. the check pair (parallel, two-sided law above, with ``G = G_f + G_r`` since the
  closed valve's leakage is in parallel with the open one) in series with the CES orifice:
  ``dp_group(Q, I) = dp_pair(Q) + dp_CES(Q, I)`` (eq. 18-20). For ``Q > 0`` that is the forward
  branch (forward check + CES), for ``Q < 0`` the reverse one, and it is C1 through ``Q = 0``
  because both branches share the slope ``1/(G_f + G_r) + dp_CES'(0)`` there.
- tabulated: a measured ``dp(Q)`` table (monotone cubic Hermite, linear beyond the table, exact
  inverse); see :mod:`.tables`.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..modeldata import ModelDataError
from .components import Component, ParamSpec, Relation, read_reference, register, strictly_monotone
from .fluid import FLUID_NAMES
from .smooth import smooth_abs, smooth_floor, smootherstep
from .tables import MonotoneCubic

__all__ = [
    "ResistiveComponent",
    "Line",
    "Orifice",
    "CheckValve",
    "Blowoff",
    "CES",
    "ValveGroup",
    "Tabulated",
    "Atom",
    "line_drop",
    "orifice_drop",
    "orifice_flow",
    "two_sided_drop",
    "two_sided_flow",
    "blowoff_drop",
    "blowoff_flow",
]

BLASIUS = 0.3164  # Blasius friction factor f = 0.3164 Re^-1/4, smooth pipes, Re < 1e5.
HAGEN_POISEUILLE = 128.0  # dp = 128 mu l Q / (pi d^4), laminar pipe flow.
LINE_Q_FLOOR = 1e-12  # [m3/s] |Q| floor in the turbulent law (keeps |Q|^-1/4 finite at Q = 0).
CES_AREA_FLOOR = 1e-9  # [m2] smooth floor of the CES section (linear extrapolation stays > 0).
CES_CURRENT_RANGE = (0.3, 1.6)  # [A] CES operating currents; the section table must cover them.
CES_BLOWOFF_FLOOR = 1e3  # [Pa] smooth floor of the blow-off pressure (linear extrapolation).
CES_BLEED_FLOOR = 1e6  # [Pa s/m3] smooth floor of the low-speed resistance (linear extrapolation).


def _fluid(fluid):
    """(rho_ref, nu) from the fluid vector."""
    return fluid[FLUID_NAMES.index("rho_0")], fluid[FLUID_NAMES.index("nu")]


# ---------------------------------------------------------------------------------------------
# Pure laws (CasADi expressions in, expressions out)
# ---------------------------------------------------------------------------------------------
def line_inertance(d, l, rho):
    """Hydraulic inertance L_h = l rho / A of a line (bore ``d``, length ``l``), eq. (17)."""
    return l * rho / (math.pi * d * d / 4)


def line_drop(Q, d, l, rho, nu, Re_laminar, Re_turbulent):
    """Friction drop dp_tube(Q) [Pa] of a straight smooth line, eq. (16).

    Parameters
    ----------
    Q : volume flow [m3/s]. d, l : bore and length [m]. rho [kg/m3], nu [m2/s].
    Re_laminar, Re_turbulent : Reynolds numbers bounding the transition.
    """
    A = math.pi * d * d / 4
    mu = rho * nu
    dp_lam = HAGEN_POISEUILLE * mu * l * Q / (math.pi * d**4)
    Qa = smooth_abs(Q, LINE_Q_FLOOR)
    Re = 4 * Qa / (math.pi * d * nu)
    # Re^-0.25 as two square roots: about 5x cheaper than libm's pow, equal to rounding
    dp_turb = BLASIUS / ca.sqrt(ca.sqrt(Re)) * (l / d) * rho * Q * Qa / (2 * A * A)
    w = smootherstep((Re - Re_laminar) / (Re_turbulent - Re_laminar))
    return dp_lam + w * (dp_turb - dp_lam)


def orifice_coefficients(A, Cd, Re_crit, rho, nu):
    """(c, Q_tr) of ``dp = c Q sqrt(Q^2 + Q_tr^2)``: c = rho/(2 Cd^2 A^2), Q_tr at Re = Re_crit."""
    d_h = ca.sqrt(4 * A / math.pi)
    return rho / (2 * Cd * Cd * A * A), Re_crit * nu * A / d_h


def orifice_drop(Q, c, Q_tr):
    """Orifice drop [Pa] with laminar transition: ``c Q sqrt(Q^2 + Q_tr^2)``."""
    return c * Q * ca.sqrt(Q * Q + Q_tr * Q_tr)


def orifice_flow(dp, c, Q_tr):
    """Exact inverse of :func:`orifice_drop` [m3/s], rationalised so it is smooth at dp = 0."""
    y = dp / c
    return y * ca.sqrt(2 / (Q_tr * Q_tr + ca.sqrt(Q_tr**4 + 4 * y * y)))


def _opening(x, G, k):
    """Drop above cracking for excess flow ``x >= 0``: root of ``k s^2 + G s = x``, NaN-free."""
    x = ca.fmax(x, 0)
    return 2 * x / (G + ca.sqrt(G * G + 4 * k * x))


def two_sided_drop(Q, G, p_f, k_f, p_r, k_r):
    """Drop [Pa] of a bleed ``G`` in parallel with a forward and a reverse spring-loaded disc.

    Inverse of :func:`two_sided_flow`. Cracking flows ``Qc = G p``; in between, the bleed alone
    (``Q/G``); beyond, the closed-form root of the quadratic. C1 at both joints. ``k = 0`` turns
    a disc off (the law continues linearly with the bleed), which is a single check valve.
    """
    Qc_f, Qc_r = G * p_f, G * p_r
    fwd = p_f + _opening(Q - Qc_f, G, k_f)
    rev = -(p_r + _opening(-Q - Qc_r, G, k_r))
    return ca.if_else(Q > Qc_f, fwd, ca.if_else(Q < -Qc_r, rev, Q / G))


def two_sided_flow(dp, G, p_f, k_f, p_r, k_r):
    """``Q = G dp + k_f <dp - p_f>^2 - k_r <-dp - p_r>^2`` [m3/s] (forward form, C1)."""
    a, b = ca.fmax(dp - p_f, 0), ca.fmax(-dp - p_r, 0)
    return G * dp + k_f * a * a - k_r * b * b


def disc_gain(G, p_open, Q_ref, dp_ref):
    """``k`` [m3/(s Pa2)] such that ``Q_ref = G dp_ref + k (dp_ref - p_open)^2``."""
    return (Q_ref - G * dp_ref) / (dp_ref - p_open) ** 2


# ---------------------------------------------------------------------------------------------
# Atoms: one closed-form law with both directions, bound to its symbolic parameters
# ---------------------------------------------------------------------------------------------
class Atom:
    """One law in series within a branch: ``drop(Q)`` and (if it exists) ``flow(dp)``."""

    def __init__(self, drop, flow=None):
        self.drop = drop
        self.flow = flow


# ---------------------------------------------------------------------------------------------
# Component kinds
# ---------------------------------------------------------------------------------------------
class ResistiveComponent(Component):
    """A component that can sit in a branch: a series of atoms, maybe an inertance."""

    needs_current = False  # True for kinds driven by a current input (CES, valve group)
    has_inertance = False  # True for kinds with inertia (lines): their branch has a flow state

    def atoms(self, I, theta, fluid) -> list[Atom]:
        raise NotImplementedError

    def inertance(self, theta, fluid):
        """Inertance [Pa s2/m3] expression, or None for a component without inertia."""
        return None

    # -- shared functions -------------------------------------------------------------------
    def _syms(self):
        return ca.SX.sym("I"), self.theta_sym(), ca.SX.sym("fluid", len(FLUID_NAMES))

    def drop_function(self) -> ca.Function:
        """``(Q, I, theta, fluid) -> dp`` [Pa]: the atoms' drops added (eq. 18-19)."""
        Q = ca.SX.sym("Q")
        I, theta, fl = self._syms()
        dp = sum((a.drop(Q) for a in self.atoms(I, theta, fl)), ca.SX(0))
        return ca.Function(f"{self.function_key}_drop", [Q, I, theta, fl], [dp],
                           ["Q", "I", "theta", "fluid"], ["dp"])

    def inertance_function(self) -> ca.Function | None:
        """``(theta, fluid) -> L_h`` or None."""
        _, theta, fl = self._syms()
        L = self.inertance(theta, fl)
        if L is None:
            return None
        return ca.Function(f"{self.function_key}_inertance", [theta, fl], [L],
                           ["theta", "fluid"], ["L_h"])


@register
class Line(ResistiveComponent):
    """Hydraulic line (kind ``line``), eq. (16)-(17)."""

    kind = "line"
    has_inertance = True
    PARAMS = (
        ParamSpec("bore", "length", "inner diameter d", 1e-3, 0.1),
        ParamSpec("length", "length", "length l", 1e-2, 50.0),
        ParamSpec("Re_laminar", "dimensionless", "Reynolds number below which the flow is laminar",
                  100.0, 3000.0),
        ParamSpec("Re_turbulent", "dimensionless",
                  "Reynolds number above which the flow is fully turbulent (Blasius)", 500.0, 1e5),
    )

    @classmethod
    def relations(cls):
        return [Relation(("Re_turbulent", "Re_laminar"), "Re_turbulent > Re_laminar",
                         lambda re_t, re_l: re_t > re_l,
                         "the laminar-turbulent transition needs a positive width")]

    def atoms(self, I, theta, fluid):
        t = self.unpack(theta)
        rho, nu = _fluid(fluid)
        return [Atom(lambda Q: line_drop(Q, t["bore"], t["length"], rho, nu,
                                         t["Re_laminar"], t["Re_turbulent"]))]

    def inertance(self, theta, fluid):
        t = self.unpack(theta)
        return line_inertance(t["bore"], t["length"], _fluid(fluid)[0])

    def volume(self, values=None) -> float:
        v = values or self.values
        return math.pi * v["bore"] ** 2 / 4 * v["length"]


@register
class Orifice(ResistiveComponent):
    """Fixed sharp-edged orifice with laminar transition (kind ``orifice``)."""

    kind = "orifice"
    PARAMS = (
        ParamSpec("area", "area", "flow section A", 1e-10, 1e-2),
        ParamSpec("discharge_coefficient", "dimensionless", "discharge coefficient Cd", 0.1, 1.0),
        ParamSpec("critical_reynolds", "dimensionless",
                  "orifice Reynolds number of the laminar-turbulent transition", 1.0, 1e4),
    )

    def atoms(self, I, theta, fluid):
        t = self.unpack(theta)
        rho, nu = _fluid(fluid)
        c, Q_tr = orifice_coefficients(t["area"], t["discharge_coefficient"],
                                       t["critical_reynolds"], rho, nu)
        return [Atom(lambda Q: orifice_drop(Q, c, Q_tr), lambda dp: orifice_flow(dp, c, Q_tr))]


def _disc_relations(G, opening, flow, drop, label):
    """A disc's open point ``(flow, drop)`` beyond its opening pressure and above the flow of
    the bleed (conductance ``G``) alone: else the disc never opens."""
    return [
        Relation((drop, opening), f"{drop} > {opening}", lambda dp, p_open: dp > p_open,
                 f"the open point must lie beyond the {label} pressure"),
        Relation((flow, G, drop), f"{flow} > {G} * {drop}", lambda Q, g, dp: Q > g * dp,
                 "more flow than the bleed/leakage alone passes at that drop: the disc must "
                 "open"),
    ]


@register
class CheckValve(ResistiveComponent):
    """Spring-loaded check valve (kind ``check``): opens forward, leaks only in reverse."""

    kind = "check"
    PARAMS = (
        ParamSpec("cracking_pressure", "pressure", "drop at which the valve starts to open",
                  0.0, 1e7),
        ParamSpec("leakage_conductance", "conductance",
                  "leakage Q/dp of the closed valve (both directions)", 1e-16, 1e-6),
        ParamSpec("open_flow", "flow", "a flow on the open characteristic", 1e-9, 1.0),
        ParamSpec("open_pressure_drop", "pressure", "the drop at that flow", 1.0, 1e8),
    )

    @classmethod
    def relations(cls):
        return _disc_relations("leakage_conductance", "cracking_pressure", "open_flow",
                               "open_pressure_drop", "cracking")

    def law(self, t):
        """(G, p_c, k) from unpacked parameters."""
        G = t["leakage_conductance"]
        k = disc_gain(G, t["cracking_pressure"], t["open_flow"], t["open_pressure_drop"])
        return G, t["cracking_pressure"], k

    def atoms(self, I, theta, fluid):
        G, p_c, k = self.law(self.unpack(theta))
        args = (G, p_c, k, 0.0, 0.0)  # reverse: no disc, leakage only
        return [Atom(lambda Q: two_sided_drop(Q, *args), lambda dp: two_sided_flow(dp, *args))]


@register
class Blowoff(ResistiveComponent):
    """Two-sided digressive damper valve (kind ``blowoff``): bleed + one disc per direction."""

    kind = "blowoff"
    PARAMS = (
        ParamSpec("bleed_conductance", "conductance", "linear bleed Q/dp (both directions)",
                  1e-16, 1e-6),
        ParamSpec("forward_opening_pressure", "pressure", "forward disc blow-off pressure",
                  0.0, 1e8),
        ParamSpec("forward_open_flow", "flow", "a forward flow on the open characteristic",
                  1e-9, 1.0),
        ParamSpec("forward_open_pressure_drop", "pressure", "the forward drop at that flow",
                  1.0, 1e8),
        ParamSpec("reverse_opening_pressure", "pressure", "reverse disc blow-off pressure",
                  0.0, 1e8),
        ParamSpec("reverse_open_flow", "flow",
                  "a reverse flow (magnitude) on the open characteristic", 1e-9, 1.0),
        ParamSpec("reverse_open_pressure_drop", "pressure",
                  "the reverse drop (magnitude) at that flow", 1.0, 1e8),
    )

    @classmethod
    def relations(cls):
        return (_disc_relations("bleed_conductance", "forward_opening_pressure",
                                "forward_open_flow", "forward_open_pressure_drop",
                                "forward opening")
                + _disc_relations("bleed_conductance", "reverse_opening_pressure",
                                  "reverse_open_flow", "reverse_open_pressure_drop",
                                  "reverse opening"))

    def atoms(self, I, theta, fluid):
        t = self.unpack(theta)
        G = t["bleed_conductance"]
        k_f = disc_gain(G, t["forward_opening_pressure"], t["forward_open_flow"],
                        t["forward_open_pressure_drop"])
        k_r = disc_gain(G, t["reverse_opening_pressure"], t["reverse_open_flow"],
                        t["reverse_open_pressure_drop"])
        args = (G, t["forward_opening_pressure"], k_f, t["reverse_opening_pressure"], k_r)
        return [Atom(lambda Q: two_sided_drop(Q, *args), lambda dp: two_sided_flow(dp, *args))]


def _blowoff_joints(c, Q_tr, p_bo, s2, w):
    """Joints of the blow-off law: blow-off flow ``Q1``, orifice slope ``s1`` there, width
    ``dQ`` of the transition, its curvature ``a`` and the drop ``p2`` at its end."""
    Q1 = orifice_flow(p_bo, c, Q_tr)
    s1 = c * (2 * Q1 * Q1 + Q_tr * Q_tr) / ca.sqrt(Q1 * Q1 + Q_tr * Q_tr)
    dQ = w * Q1
    return Q1, s1, dQ, (s2 - s1) / (2 * dQ), p_bo + 0.5 * (s1 + s2) * dQ


def blowoff_drop(Q, c, Q_tr, p_bo, s2, w):
    """CES drop [Pa]: orifice up to the blow-off pressure ``p_bo``, then pilot-limited.

    Below ``p_bo`` the drop is the orifice law :func:`orifice_drop` (flow ``Q1`` at ``p_bo``,
    slope ``s1`` there). Beyond it the main stage opens: the slope falls linearly with flow from
    ``s1`` to ``s2`` over ``[Q1, Q1 (1 + w)]`` (a quadratic piece) and stays ``s2`` after that.
    Odd, strictly increasing (``s1, s2 > 0``), C1 everywhere.
    """
    Q1, s1, dQ, a, p2 = _blowoff_joints(c, Q_tr, p_bo, s2, w)

    def beyond(q):  # q >= Q1
        x = q - Q1
        return ca.if_else(x <= dQ, p_bo + s1 * x + a * x * x, p2 + s2 * (x - dQ))

    return ca.if_else(Q > Q1, beyond(Q), ca.if_else(Q < -Q1, -beyond(-Q), orifice_drop(Q, c, Q_tr)))


def blowoff_flow(dp, c, Q_tr, p_bo, s2, w):
    """Exact inverse of :func:`blowoff_drop` [m3/s]."""
    Q1, s1, dQ, a, p2 = _blowoff_joints(c, Q_tr, p_bo, s2, w)

    def beyond(d):  # d >= p_bo
        e = d - p_bo
        # root of a x^2 + s1 x = e on the transition piece; the discriminant is the squared
        # slope there (>= min(s1, s2)^2 > 0), floored only for the unused branch
        x = 2 * e / (s1 + ca.sqrt(ca.fmax(s1 * s1 + 4 * a * e, s2 * s2 * 1e-6)))
        return ca.if_else(d <= p2, Q1 + x, Q1 + dQ + (d - p2) / s2)

    return ca.if_else(dp > p_bo, beyond(dp), ca.if_else(dp < -p_bo, -beyond(-dp),
                                                           orifice_flow(dp, c, Q_tr)))


@register
class CES(ResistiveComponent):
    """CES electro-valve (kind ``ces``): a pilot-operated, current-controlled damper valve.

    More current raises the low-speed resistance ``R_b(I)`` (optional monotone table
    ``bleed_table``: the pilot sets the pressure already at small flow), closes the orifice
    section ``A(I)`` (monotone table: more drop at a given flow, as the paper says) and raises
    the pilot (blow-off) pressure ``p_bo(I)`` (monotone table) at which the main stage opens;
    beyond it the drop grows with the slope ``blowoff_slope`` (:func:`blowoff_drop`). Without
    the blow-off a plain orifice makes the damping grow with the square of the speed, far above
    passenger-car damper forces at 1 m/s; without ``R_b`` the current has no authority at
    body-motion speeds (see the module docstring).
    """

    kind = "ces"
    EXTRA_KEYS = ("area_table", "blowoff_table", "bleed_table")
    needs_current = True
    PARAMS = (
        ParamSpec("discharge_coefficient", "dimensionless", "discharge coefficient Cd", 0.1, 1.0),
        ParamSpec("critical_reynolds", "dimensionless",
                  "orifice Reynolds number of the laminar-turbulent transition", 1.0, 1e4),
        ParamSpec("area_scale", "dimensionless", "factor on the tabulated section (tuning)",
                  0.05, 20.0),
        ParamSpec("blowoff_scale", "dimensionless",
                  "factor on the tabulated blow-off pressure (tuning)", 0.05, 20.0),
        ParamSpec("blowoff_slope", "resistance",
                  "drop per flow once the main stage is open", 1e5, 1e12),
        ParamSpec("blowoff_width", "dimensionless",
                  "flow range of the opening transition, as a fraction of the blow-off flow",
                  0.01, 10.0),
    )

    @property
    def function_key(self) -> str:
        return f"ces_{self.name}"  # bakes in its section and blow-off tables

    def _current_table(self, section, key, col, dim, sign):
        table = section.csv_table(key, {"current": "current", col: dim})
        strictly_monotone(section, key, table, "current", col, sign=sign)
        I, y = table["current"], table[col]
        if not np.all(y > 0):
            i = int(np.argmax(~(y > 0)))
            raise ModelDataError(table.file, f"column {col}, data row {i + 1}", float(y[i]),
                                 f"a positive {col}")
        lo, hi = CES_CURRENT_RANGE
        if I[0] > lo or I[-1] < hi:
            raise ModelDataError(table.file, "column current", [float(I[0]), float(I[-1])],
                                 f"a table covering the CES current range [{lo}, {hi}] A")
        return table.file, MonotoneCubic(I, y)

    def read_extra(self, section, library):
        self.table_file, self.area_table = self._current_table(
            section, "area_table", "area", "area", -1)
        self.blowoff_file, self.blowoff_table = self._current_table(
            section, "blowoff_table", "pressure", "pressure", +1)
        self.bleed_file = self.bleed_table = None  # optional: without it, no low-speed stage
        if "bleed_table" in section.keys():
            self.bleed_file, self.bleed_table = self._current_table(
                section, "bleed_table", "resistance", "resistance", +1)

    def area(self, I, scale):
        """Section A(I) [m2]: the monotone table, linear beyond it, floored at CES_AREA_FLOOR."""
        return scale * smooth_floor(self.area_table.eval(I), CES_AREA_FLOOR)

    def blowoff_pressure(self, I, scale):
        """Pilot pressure p_bo(I) [Pa]: the monotone table, linear beyond, floored positive."""
        return scale * smooth_floor(self.blowoff_table.eval(I), CES_BLOWOFF_FLOOR)

    def bleed_resistance(self, I):
        """Low-speed resistance R_b(I) [Pa s/m3]: the monotone table, linear beyond, floored
        positive; 0 without a ``bleed_table``."""
        if self.bleed_table is None:
            return 0.0
        return smooth_floor(self.bleed_table.eval(I), CES_BLEED_FLOOR)

    def atoms(self, I, theta, fluid):
        t = self.unpack(theta)
        rho, nu = _fluid(fluid)
        A = self.area(I, t["area_scale"])
        c, Q_tr = orifice_coefficients(A, t["discharge_coefficient"], t["critical_reynolds"],
                                       rho, nu)
        # Low-speed stage: dp = Q sqrt(c^2 Q^2 + (c Q_tr)^2 + R_b^2), i.e. the orifice law with
        # the transition flow widened to sqrt(Q_tr^2 + (R_b/c)^2): slope R_b (+ c Q_tr) at
        # Q = 0, the orifice c Q^2 far above R_b/c; same closed-form inverse (orifice_flow).
        R_b = self.bleed_resistance(I)
        Q_tr = ca.sqrt(Q_tr * Q_tr + (R_b / c) ** 2)
        args = (c, Q_tr, self.blowoff_pressure(I, t["blowoff_scale"]), t["blowoff_slope"],
                t["blowoff_width"])
        return [Atom(lambda Q: blowoff_drop(Q, *args), lambda dp: blowoff_flow(dp, *args))]


@register
class ValveGroup(ResistiveComponent):
    """Valve group (kind ``valve_group``): two head-to-tail check valves, each in series with
    the CES valve; one global characteristic ``dp_group(Q, I)`` (paper sec. 3.3, Fig. 6)."""

    kind = "valve_group"
    EXTRA_KEYS = ("forward_check", "reverse_check", "ces")
    needs_current = True
    has_references = True
    PARAMS = ()

    @property
    def function_key(self) -> str:
        return f"valve_group_{self.name}"  # bakes in its CES table

    def read_extra(self, section, library):
        self.forward_check = read_reference(section, "forward_check", library, ["check"])
        self.reverse_check = read_reference(section, "reverse_check", library, ["check"])
        self.ces = read_reference(section, "ces", library, ["ces"])

    def referenced(self):
        return [self.forward_check, self.reverse_check, self.ces]

    def atoms(self, I, theta, fluid):
        _, th_f, th_r, th_c = self.split_theta(theta)
        G_f, p_f, k_f = self.forward_check.law(self.forward_check.unpack(th_f))
        G_r, p_r, k_r = self.reverse_check.law(self.reverse_check.unpack(th_r))
        # Head-to-tail = in parallel: the closed valve's leakage adds to the open one's.
        args = (G_f + G_r, p_f, k_f, p_r, k_r)
        pair = Atom(lambda Q: two_sided_drop(Q, *args), lambda dp: two_sided_flow(dp, *args))
        return [pair] + self.ces.atoms(I, th_c, fluid)


@register
class Tabulated(ResistiveComponent):
    """A measured characteristic (kind ``tabulated``): CSV ``flow [..], pressure_drop [..]``,
    strictly increasing, through (0, 0), covering both flow directions."""

    kind = "tabulated"
    EXTRA_KEYS = ("table",)
    PARAMS = ()

    @property
    def function_key(self) -> str:
        return f"tabulated_{self.name}"

    def read_extra(self, section, library):
        table = section.csv_table("table", {"flow": "flow", "pressure_drop": "pressure"})
        strictly_monotone(section, "table", table, "flow", "pressure_drop", sign=+1)
        Q, dp = table["flow"], table["pressure_drop"]
        zero = np.flatnonzero(Q == 0)
        if zero.size != 1 or dp[zero[0]] != 0:
            raise ModelDataError(table.file, "column flow", list(map(float, Q)),
                                 "a row with flow 0 and pressure_drop 0 (no flow, no drop)")
        if not (Q[0] < 0 < Q[-1]):
            raise ModelDataError(table.file, "column flow", [float(Q[0]), float(Q[-1])],
                                 "flows of both signs (a characteristic for both directions)")
        self.table_file = table.file
        self.table = MonotoneCubic(Q, dp)

    def atoms(self, I, theta, fluid):
        return [Atom(self.table.eval, self.table.inverse)]
