"""Volumes (state = pressure): cylinder chambers, accumulators, fixed volumes. Paper 3.1.1-3.1.2.

Exact oil-mass bookkeeping
--------------------------
Every flow ``Q`` is a mass flow divided by a constant reference density ``rho_ref``
(= ``oil.density``). A volume node holding oil of mixture density ``rho(p)`` (:mod:`.fluid`) in
a volume ``V(p, t)`` has oil mass ``m = rho(p) V`` and obeys ``dm/dt = rho_ref Q_in``, hence

    dp/dt = (rho_ref Q_in - rho(p) dV/dt|_geometry) / (V drho/dp + rho dV/dp)          (1')

With ``dV/dp = 0`` and ``rho ~ rho_ref`` this is the paper's eq. (1), (6), (7):
``dp/dt = K_eff (Q - dV/dt)/V`` with ``K_eff = rho/(drho/dp)``. Because each node's mass changes
by exactly ``rho_ref`` times the net flow into it, and every branch takes out of one node what it
puts into the other (junctions: ``sum Q = 0``), the total oil mass of a closed circuit is an exact
invariant of the ODE (an integrator keeps it to its error tolerance). Lines are incompressible
(eq. 16 has no capacitance): their oil mass is a constant, counted as ``rho_ref`` times their
volume.

Cavitation (beyond the paper): a regularised discrete vapour cavity
-------------------------------------------------------------------------
The entrained air of :mod:`.fluid` is carried by the oil (its volume is per unit oil mass), so it
vanishes with the oil of a node. An inertial line can however keep drawing oil out of a node
after its oil is gone: a small accumulator port (10 cm3, gas at its stop) feeding a 1 m line at
several L/s is emptied in milliseconds while the line needs tenths of a second to stop. The
liquid column then separates and a vapour cavity opens at the node, at the vapour pressure,
growing and collapsing with the flows (column separation: Wylie & Streeter, *Fluid Transients in
Systems*, Prentice Hall 1993, ch. 3, "discrete vapour cavity model"; Bergant, Simpson &
Tijsseling, "Water hammer with column separation: a historical review", J. Fluids Struct. 22,
2006). Without it the ODE has no solution (the node's oil mass would have to go negative at
``p > p_vap``): the pressure is pushed into the floor of :func:`.fluid.floor_pressure`, where the
mixture is incompressible, and Radau/BDF stop ("step size less than spacing between numbers") or
LSODA returns -5e9 Pa.

Every volume node therefore holds, besides its oil, a cavity (vapour and the gas released with it)
of volume ``V_cav(p)`` (:func:`cavity_volume`) that is counted at ``rho_ref`` against the node's
oil:

    m = rho(p) V - rho_ref V_cav(p),                                                      (1'')
    dp/dt = (rho_ref Q_in - rho dV/dt|_geometry) / (V drho/dp + rho dV/dp - rho_ref dV_cav/dp)

The discrete vapour cavity model holds ``p = p_vap`` while ``V_cav > 0``; here the pressure is a
smooth, strictly decreasing function of the cavity instead (C2, needed by stiff solvers of
order > 1): ``V_cav = CAVITY_VOLUME_SCALE (CAVITY_BAND/(p - p_vap) - 1)^3`` below
``p_vap + CAVITY_BAND`` and exactly 0 above, so away from cavitation the model is bit for bit
that of eq. (1'). The cavity compliance ``-dV_cav/dp`` grows without bound towards ``p_vap``: the
effective stiffness of a cavitated node falls to 0 instead of rising to infinity, the pressure
stays within ``CAVITY_BAND`` of ``p_vap`` while the cavity holds up to litres, and the
pressure can only reach ``p_vap`` when the cavity is infinite. Below ``p_vap + CAVITY_S_MIN``
(a cavity of 97 m3: only trial states of a solver get there) ``V_cav`` continues linearly, so
the node's compliance is never 0 and its stiffness is bounded at any pressure. A negative node
mass means a cavity larger than the node: it reaches into the line (lines keep their
incompressible oil column in this lumped model). Oil mass stays exact: ``dm/dt = rho_ref Q_in``.

Cylinder, eq. (2)-(8)
---------------------
``Z`` is the extension (``Z = Zmax`` fully rebounded, ``Z = 0`` fully compressed):

    V_reb  = (l_reb0 + Zmax - Z) A_reb + V_dead,reb                                     (2)
    V_comp = (l_comp0 - (Zmax - Z)) A_comp + V_dead,comp                                (3)

``dV/dt`` is the AD derivative of these times ``Zdot`` (eq. 4-5: ``-Zdot A_reb``,
``+Zdot A_comp``). Both volumes pass through a smooth positive floor (``V_FLOOR_SCALE``) so that
nothing divides by ``<= 0`` even if a stroke input leaves the physical range. The force, positive
pushing the cylinder apart, is eq. (8) written in *gauge* pressures (the rod's outer end sees the
atmosphere):

    F = A_comp (p_comp - p_atm) - A_reb (p_reb - p_atm) = A_comp p_comp - A_reb p_reb - A_rod p_atm

so at rest with both chambers at ``p`` it is the static rod force ``A_rod (p - p_atm)``.

Accumulator, eq. (9)-(14)
-------------------------
Adiabatic gas, ``gamma = 1.4``: the oil in the accumulator is ``V_oil = V_port + V0 - V_gas(p)``
with

    V_gas(p) = V0 exp(-softplus_k(ln(p/p0)) / gamma)

a smooth ``min(V0, V0 (p0/p)^(1/gamma))`` (sharpness ``ACC_SHARPNESS``, so that
``p V_gas^gamma`` equals the precharge constant ``p0 V0^gamma`` to 1e-10 relative once
``p > 1.1 p0``). ``dV_oil/dp = -dV_gas/dp`` comes from AD; with incompressible oil (1') reduces to
eq. (14), ``dp/dt = gamma p^(1+1/gamma) Q / (p0 V0^gamma)^(1/gamma)``. Below the precharge the
gas is at its stop (``V_gas = V0``): the accumulator is then a small rigid oil volume ``V_port``
(compressible oil only), not a gas spring.
"""

from __future__ import annotations

import math

import casadi as ca

from .components import Component, ParamSpec, Relation, register
from .fluid import FLUID_NAMES, floor_pressure, fluid_state_function
from .smooth import smooth_floor, softplus

__all__ = [
    "Cylinder",
    "Accumulator",
    "FixedVolume",
    "volume_node_function",
    "volume_mass_function",
    "ACC_SHARPNESS",
    "V_FLOOR_SCALE",
    "V_FLOOR_MIN",
    "chamber_floor",
    "cavity_volume",
    "CAVITY_BAND",
    "CAVITY_S_MIN",
    "CAVITY_VOLUME_SCALE",
]

V_FLOOR_SCALE = 1e-9  # [m3] smooth positive floor of chamber volumes (1 mm3; exact above 40 mm3).
# [m3] least chamber volume (1e-3 mm3), assumed because it only has to be positive: the softplus
# floor alone underflows to exactly 0 once the raw volume is below about -745 V_FLOOR_SCALE (a
# stroke about 0.6 mm past an end of the cylinder), and a cavity opening in such a chamber then
# gave dp/dt = Q/0 (the violent-input matrix, issue 12: posts at 2 m/s, warp 0.15 m, drove a
# cylinder 17 mm past full compression). Above the floor the volume is unchanged to round-off.
V_FLOOR_MIN = 1e-12
ACC_SHARPNESS = 250.0  # softplus sharpness in ln(p/p0): p V_gas^gamma exact to 2e-13 at 1.1 p0.
# Cavity law (module doc, "Cavitation"): numerical regularisation widths of the discrete vapour
# cavity model, not fluid properties (the physical parameter is oil.vapour_pressure).
# A 20 kPa band (200 x the FMU's default pressure atol of 100 Pa) was tried: it does not stop the
# FMU's W-method (Jacobian reused over steps) from accepting steps into the linear tail, so the
# band stays narrow (the least change to the pressures above the vapour pressure).
CAVITY_BAND = 1000.0  # [Pa] a cavity exists only below p_vap + CAVITY_BAND (exactly none above).
CAVITY_VOLUME_SCALE = 1e-4  # [m3] V_cav = 100 cm3 at p_vap + 500 Pa, 2.7 L at p_vap + 250 Pa.
CAVITY_S_MIN = 10.0  # [Pa] linear below p_vap + 10 Pa, where V_cav is already 97 m3 (unreachable).


def chamber_floor(V):
    """Smooth positive floor of a chamber volume [m3]: ``V`` to round-off above 40 mm3, never
    below ``V_FLOOR_MIN`` (finite quotients at any stroke, even one past the cylinder's ends)."""
    return V_FLOOR_MIN + smooth_floor(V - V_FLOOR_MIN, V_FLOOR_SCALE)


@register
class Cylinder(Component):
    """Double-acting cylinder, two chambers (kind ``cylinder``). Paper sec. 3.1.1, eq. (2)-(8)."""

    kind = "cylinder"
    EXTRA_KEYS = ("design_static_stroke",)
    PARAMS = (
        ParamSpec("bore", "length", "piston (bore) diameter; A_comp = pi bore^2/4", 5e-3, 0.3),
        ParamSpec("rod_diameter", "length",
                  "rod diameter; A_rod = pi rod^2/4, A_reb = A_comp - A_rod",
                  1e-3, 0.2),
        ParamSpec("stroke", "length",
                  "stroke Zmax (Z = Zmax fully rebounded, Z = 0 fully compressed)",
                  0.01, 1.0),
        ParamSpec("l_reb0", "length", "rebound chamber length when fully rebounded (Z = Zmax)",
                  0.0, 1.0),
        ParamSpec("l_comp0", "length", "compression chamber length when fully rebounded (Z = Zmax)",
                  0.0, 2.0),
        ParamSpec("dead_volume_reb", "volume", "rebound chamber port and passage volume",
                  0.0, 1e-2),
        ParamSpec("dead_volume_comp", "volume", "compression chamber port and passage volume",
                  0.0, 1e-2),
    )

    def read_extra(self, section, library):
        self.design_static_stroke = section.quantity(
            "design_static_stroke", "length", minimum=0.0, maximum=self.values["stroke"]
        )
        vals = {"design_static_stroke": self.design_static_stroke, **self.own_values}
        for rel in self.design_stroke_relations("design_static_stroke"):
            if rel.violated(vals):
                raise section.error("design_static_stroke", section.data["design_static_stroke"],
                                    rel.expected(vals))

    def design_stroke_relations(self, name: str) -> list[Relation]:
        """A design (static) stroke ``name`` strictly inside the stroke: travel both ways.
        Checked on ``design_static_stroke`` here and on the car's ``<axle>.stroke_design``."""
        stroke = f"{self.name}.stroke"
        return [
            Relation((name,), f"{name} > 0", lambda zd: zd > 0,
                     "the design ride height must leave compression travel"),
            Relation((name, stroke), f"{name} < {stroke}", lambda zd, stroke: zd < stroke,
                     "the design ride height must leave rebound travel"),
        ]

    @classmethod
    def relations(cls):
        # The piston may touch the end at full compression (l_comp0 = stroke: the ports' dead
        # volume still holds oil), so the length relation is not strict; what the chamber
        # equations need is a positive volume at both ends of the stroke.
        return [
            Relation(("rod_diameter", "bore"), "rod_diameter < bore", lambda rod, bore: rod < bore,
                     "the rebound chamber needs a positive annulus area"),
            Relation(("l_comp0", "stroke"), "l_comp0 >= stroke",
                     lambda l_comp0, stroke: l_comp0 >= stroke,
                     "the compression chamber length at full rebound must cover the stroke"),
            Relation(("dead_volume_comp", "l_comp0", "stroke", "bore"),
                     "(l_comp0 - stroke) * pi * bore^2 / 4 + dead_volume_comp > 0",
                     lambda dv, l_comp0, stroke, bore:
                     (l_comp0 - stroke) * (math.pi * bore**2 / 4) + dv > 0,
                     "a positive compression chamber volume at full compression"),
            Relation(("dead_volume_reb", "l_reb0", "bore", "rod_diameter"),
                     "l_reb0 * pi * (bore^2 - rod_diameter^2) / 4 + dead_volume_reb > 0",
                     lambda dv, l_reb0, bore, rod:
                     l_reb0 * (math.pi * bore**2 / 4 - math.pi * rod**2 / 4) + dv > 0,
                     "a positive rebound chamber volume at full rebound"),
        ]

    # -- symbolic ---------------------------------------------------------------------------
    @staticmethod
    def areas(t):
        """(A_comp, A_reb, A_rod) [m2] from the unpacked parameters ``t``."""
        A_comp = math.pi * t["bore"] ** 2 / 4
        A_rod = math.pi * t["rod_diameter"] ** 2 / 4
        return A_comp, A_comp - A_rod, A_rod

    def geometry_function(self) -> ca.Function:
        """``(Z, Zdot, theta) -> (V_reb, dV_reb_dt, V_comp, dV_comp_dt)`` [m3, m3/s], eq. 2-5."""
        Z, Zdot = ca.SX.sym("Z"), ca.SX.sym("Zdot")
        theta = self.theta_sym()
        t = self.unpack(theta)
        A_comp, A_reb, _ = self.areas(t)
        Zmax = t["stroke"]
        V_reb = chamber_floor((t["l_reb0"] + Zmax - Z) * A_reb + t["dead_volume_reb"])
        V_comp = chamber_floor((t["l_comp0"] - (Zmax - Z)) * A_comp + t["dead_volume_comp"])
        dV_reb = ca.jacobian(V_reb, Z) * Zdot  # eq. (4): -Zdot A_reb (above the floor)
        dV_comp = ca.jacobian(V_comp, Z) * Zdot  # eq. (5): +Zdot A_comp
        return ca.Function(
            f"{self.function_key}_volumes", [Z, Zdot, theta], [V_reb, dV_reb, V_comp, dV_comp],
            ["Z", "Zdot", "theta"], ["V_reb", "dV_reb_dt", "V_comp", "dV_comp_dt"],
        )

    def force_function(self) -> ca.Function:
        """``(p_reb, p_comp, theta, fluid) -> F`` [N], eq. (8) in gauge pressure."""
        p_reb, p_comp = ca.SX.sym("p_reb"), ca.SX.sym("p_comp")
        theta = self.theta_sym()
        fl = ca.SX.sym("fluid", len(FLUID_NAMES))
        A_comp, A_reb, A_rod = self.areas(self.unpack(theta))
        p_atm = fl[FLUID_NAMES.index("p_atm")]
        F = A_comp * p_comp - A_reb * p_reb - A_rod * p_atm
        return ca.Function(f"{self.function_key}_force", [p_reb, p_comp, theta, fl], [F],
                           ["p_reb", "p_comp", "theta", "fluid"], ["F"])

    def numeric_areas(self, values: dict | None = None):
        """(A_comp, A_reb, A_rod) [m2] for given parameter values (default: file values)."""
        return self.areas(values or self.values)


@register
class Accumulator(Component):
    """Gas-charged accumulator (kind ``accumulator``). Paper sec. 3.1.2, eq. (9)-(14)."""

    kind = "accumulator"
    PARAMS = (
        ParamSpec("V0", "volume", "gas volume at the precharge pressure (the whole gas space)",
                  1e-6, 0.1),
        ParamSpec("p0", "pressure", "absolute gas precharge pressure", 1e4, 1e8),
        ParamSpec("V_port", "volume",
                  "oil volume that stays in the port when the gas is at its stop",
                  1e-9, 1e-2),
        ParamSpec("gamma", "dimensionless", "adiabatic exponent of the gas (paper: 1.4)",
                  1.0, 1.67),
    )

    def circuit_relations(self, p_static: str, p_vap: str) -> list[Relation]:
        """The precharge between the vapour pressure ``p_vap`` and the static circuit pressure
        ``p_static`` (full parameter names of the circuit the accumulator sits in)."""
        p0 = f"{self.name}.p0"
        return [
            Relation((p0, p_vap), f"{p0} > {p_vap}", lambda p0, p_vap: p0 > p_vap,
                     "a gas precharge above the vapour pressure"),
            Relation((p0, p_static), f"{p0} < {p_static}", lambda p0, p_static: p0 < p_static,
                     "at rest the accumulator must hold oil, else it is no gas spring"),
        ]

    @staticmethod
    def gas_volume(p, t):
        """V_gas(p) [m3]: smooth min(V0, V0 (p0/p)^(1/gamma)), eq. (12)."""
        y = ca.log(floor_pressure(p) / t["p0"])
        return t["V0"] * ca.exp(-softplus(y, ACC_SHARPNESS) / t["gamma"])

    def volume_function(self) -> ca.Function:
        """``(p, theta) -> (V_oil, dV_oil_dp)`` [m3, m3/Pa], eq. (9)-(11); derivative by AD."""
        p = ca.SX.sym("p")
        theta = self.theta_sym()
        t = self.unpack(theta)
        V_oil = t["V_port"] + t["V0"] - self.gas_volume(p, t)
        return ca.Function(f"{self.function_key}_volume", [p, theta],
                           [V_oil, ca.jacobian(V_oil, p)], ["p", "theta"], ["V", "dV_dp"])

    def gas_function(self) -> ca.Function:
        """``(p, theta) -> V_gas`` [m3]."""
        p = ca.SX.sym("p")
        theta = self.theta_sym()
        V_gas = self.gas_volume(p, self.unpack(theta))
        return ca.Function(f"{self.function_key}_gas", [p, theta], [V_gas], ["p", "theta"],
                           ["V_gas"])


@register
class FixedVolume(Component):
    """A rigid volume of oil (kind ``fixed_volume``): eq. (1) with ``dV/dt = 0``."""

    kind = "fixed_volume"
    PARAMS = (ParamSpec("volume", "volume", "oil volume", 1e-9, 1.0),)

    def volume_function(self) -> ca.Function:
        p = ca.SX.sym("p")
        theta = self.theta_sym()
        return ca.Function(f"{self.function_key}_volume", [p, theta], [theta[0], ca.SX(0)],
                           ["p", "theta"], ["V", "dV_dp"])


def cavity_volume(p, fl):
    """Cavity (vapour + released gas) volume ``V_cav(p)`` [m3] of a volume node, see
    "Cavitation" in the module doc. ``fl`` is the fluid vector :data:`FLUID_NAMES`.

    ``V_cav = CAVITY_VOLUME_SCALE * phi(s)``, ``s = p - p_vap``, with
    ``phi = max(CAVITY_BAND/s - 1, 0)^3`` for ``s >= CAVITY_S_MIN`` (exactly 0 above
    ``p_vap + CAVITY_BAND``, C2 there) continued linearly below ``CAVITY_S_MIN`` (C1), so that
    ``dV_cav/dp`` is never 0 below the band and ``V_cav`` is finite at any trial pressure.
    """
    s = p - fl[FLUID_NAMES.index("p_vap")]
    s_c = ca.fmax(s, CAVITY_S_MIN)
    g = ca.fmax(CAVITY_BAND / s_c - 1.0, 0.0)
    r = CAVITY_BAND / CAVITY_S_MIN
    slope = -3.0 * (r - 1.0) ** 2 * r / CAVITY_S_MIN  # phi'(s_min) [1/Pa]
    return CAVITY_VOLUME_SCALE * (g * g * g + slope * ca.fmin(s - CAVITY_S_MIN, 0.0))


def volume_node_function() -> ca.Function:
    """``volume_node(p, Q_in, V, dV_dp, dV_dt, fluid) -> dp_dt`` [Pa/s], eq. (1'') above.

    Parameters (all scalars): pressure [Pa], net volume flow in at ``rho_ref`` [m3/s], volume
    [m3], its pressure derivative [m3/Pa] (accumulator) and geometric rate [m3/s] (cylinder).
    One function serves every volume node of every kind (called once per node). The node's oil
    mass is ``m = rho(p) V - rho_ref V_cav(p)`` (:func:`volume_mass_function`) and
    ``dm/dt = rho_ref Q_in`` exactly.
    """
    p, Q_in, V, dV_dp, dV_dt = (ca.SX.sym(n) for n in ("p", "Q_in", "V", "dV_dp", "dV_dt"))
    fl = ca.SX.sym("fluid", len(FLUID_NAMES))
    rho, drho = fluid_state_function()(p, fl)
    rho_ref = fl[FLUID_NAMES.index("rho_0")]
    dVcav_dp = ca.jacobian(cavity_volume(p, fl), p)  # <= 0
    dp_dt = (rho_ref * Q_in - rho * dV_dt) / (V * drho + rho * dV_dp - rho_ref * dVcav_dp)
    return ca.Function("volume_node", [p, Q_in, V, dV_dp, dV_dt, fl], [dp_dt],
                       ["p", "Q_in", "V", "dV_dp", "dV_dt", "fluid"], ["dp_dt"])


def volume_mass_function() -> ca.Function:
    """``volume_mass(p, V, fluid) -> m`` [kg]: oil mass ``rho(p) V - rho_ref V_cav(p)`` of a
    volume node (negative when its cavity is larger than the node: column separation)."""
    p, V = ca.SX.sym("p"), ca.SX.sym("V")
    fl = ca.SX.sym("fluid", len(FLUID_NAMES))
    rho, _ = fluid_state_function()(p, fl)
    rho_ref = fl[FLUID_NAMES.index("rho_0")]
    m = rho * V - rho_ref * cavity_volume(p, fl)
    return ca.Function("volume_mass", [p, V, fl], [m], ["p", "V", "fluid"], ["m"])
