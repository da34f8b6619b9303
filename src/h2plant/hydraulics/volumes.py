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
]

V_FLOOR_SCALE = 1e-9  # [m3] smooth positive floor of chamber volumes (1 mm3; exact above 40 mm3).
ACC_SHARPNESS = 250.0  # softplus sharpness in ln(p/p0): p V_gas^gamma exact to 2e-13 at 1.1 p0.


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
        V_reb = smooth_floor((t["l_reb0"] + Zmax - Z) * A_reb + t["dead_volume_reb"], V_FLOOR_SCALE)
        V_comp = smooth_floor((t["l_comp0"] - (Zmax - Z)) * A_comp + t["dead_volume_comp"],
                              V_FLOOR_SCALE)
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


def volume_node_function() -> ca.Function:
    """``volume_node(p, Q_in, V, dV_dp, dV_dt, fluid) -> dp_dt`` [Pa/s], eq. (1') above.

    Parameters (all scalars): pressure [Pa], net volume flow in at ``rho_ref`` [m3/s], volume
    [m3], its pressure derivative [m3/Pa] (accumulator) and geometric rate [m3/s] (cylinder).
    One function serves every volume node of every kind (called once per node).
    """
    p, Q_in, V, dV_dp, dV_dt = (ca.SX.sym(n) for n in ("p", "Q_in", "V", "dV_dp", "dV_dt"))
    fl = ca.SX.sym("fluid", len(FLUID_NAMES))
    rho, drho = fluid_state_function()(p, fl)
    rho_ref = fl[FLUID_NAMES.index("rho_0")]
    dp_dt = (rho_ref * Q_in - rho * dV_dt) / (V * drho + rho * dV_dp)
    return ca.Function("volume_node", [p, Q_in, V, dV_dp, dV_dt, fl], [dp_dt],
                       ["p", "Q_in", "V", "dV_dp", "dV_dt", "fluid"], ["dp_dt"])


def volume_mass_function() -> ca.Function:
    """``volume_mass(p, V, fluid) -> m`` [kg]: oil mass rho(p) V of a volume node."""
    p, V = ca.SX.sym("p"), ca.SX.sym("V")
    fl = ca.SX.sym("fluid", len(FLUID_NAMES))
    rho, _ = fluid_state_function()(p, fl)
    return ca.Function("volume_mass", [p, V, fl], [rho * V], ["p", "V", "fluid"], ["m"])
