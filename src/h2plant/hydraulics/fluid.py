"""The working fluid: oil with entrained air, and the ambient pressure.

Going beyond the paper (which uses a constant compressibility beta = 1/K, eq. 1), the oil is a
mixture of liquid and a small volume fraction of entrained air. Per unit *oil mass* its specific
volume is

    v(p) = v_l0 exp(-(p - p_atm)/K_oil) + v_g0 (p_atm - p_vap) / (p - p_vap)

- the liquid term: constant bulk modulus ``K_oil`` (``v_l0 = 1/rho_0``, rho_0 = ``oil.density``
  at ``p_atm``);
- the gas term: the entrained air, isothermal (it is finely dispersed and exchanges heat with the
  oil), with volume fraction ``x_air`` at ``p_atm`` (``v_g0 = v_l0 x_air/(1 - x_air)``), written
  relative to the vapour pressure ``p_vap`` so that its volume grows without bound as
  ``p -> p_vap``.

The mixture density is ``rho = 1/v``; ``drho/dp`` and the effective bulk modulus
``K_eff = rho/(drho/dp)`` come from CasADi AD of ``rho(p)`` (never from a hand-copied formula).
Near ``p_vap`` the compliance ``1/K_eff -> 1/(p - p_vap)`` blows up and ``rho -> 0``: expanding a
closed volume only brings ``p`` asymptotically to ``p_vap``, and reaching it would take removing
*all* the oil mass of a volume. An inertial line can do just that (it keeps drawing oil from a
small node after the node's oil is gone): the cavity that then opens is a property of the volume
node, not of the fluid, and is modelled in :mod:`.volumes` ("Cavitation"). At 20 bar with
0.3 % air, ``K_eff`` is about 0.90 ``K_oil``; at 1 bar about 0.02 ``K_oil``.

``(p - p_vap)`` enters through :func:`smooth_floor` with a 1 Pa scale (``P_FLOOR_SCALE``) and a
least value of 1 Pa (``P_FLOOR_MIN``), so that trial pressures a solver may try below ``p_vap``
(rejected stages, Newton iterates, any pressure down to -inf) still give a finite, positive
density and compliance instead of a NaN or an overflow; above ``p_vap + 42 Pa`` it is exact to
round-off.

Volume flows: every flow ``Q`` of the model is a *mass* flow divided by the constant reference
density ``rho_ref = oil.density`` (see :mod:`.volumes` for why this makes oil mass conservation
exact).
"""

from __future__ import annotations

import casadi as ca

from .components import Component, ParamSpec, Relation, register
from .smooth import smooth_floor

__all__ = [
    "Fluid", "Ambient", "specific_volume", "fluid_state_function", "floor_pressure", "FLUID_NAMES",
    "FLUID_PARAM_KEYS",
]

P_FLOOR_SCALE = 1.0  # [Pa] smoothing scale of (p - p_vap) and of absolute pressures.
P_FLOOR_MIN = 1.0  # [Pa] least value of the floored (p - p_vap): keeps v(p) and v'(p) finite.

# Order of the fluid vector that every component function takes (``fluid`` input).
FLUID_NAMES = ("rho_0", "K_oil", "x_air", "p_vap", "nu", "p_atm")
#: Keys of the fluid component's parameters in the order of the first five of FLUID_NAMES
#: (the sixth, p_atm, is the ambient's).
FLUID_PARAM_KEYS = ("density", "bulk_modulus", "air_fraction", "vapour_pressure", "viscosity")


@register
class Fluid(Component):
    """Hydraulic oil with entrained air (kind ``fluid``)."""

    kind = "fluid"
    PARAMS = (
        ParamSpec("density", "density",
                  "density rho_0 of gas-free oil at atmospheric pressure; also rho_ref of flows",
                  500.0, 1500.0),
        ParamSpec("bulk_modulus", "pressure", "bulk modulus K_oil of the gas-free oil",
                  1e8, 1e10),
        ParamSpec("air_fraction", "dimensionless",
                  "entrained-air volume fraction at atmospheric pressure "
                  "(> 0: sets the vapour floor)",
                  1e-6, 0.2),
        ParamSpec("vapour_pressure", "pressure",
                  "absolute vapour pressure p_vap: the floor no pressure can reach", 1.0, 5e4),
        ParamSpec("viscosity", "kinematic_viscosity",
                  "kinematic viscosity nu at operating temperature",
                  1e-7, 1e-3),
    )


@register
class Ambient(Component):
    """The surroundings (kind ``ambient``): atmospheric pressure acting on the piston rods."""

    kind = "ambient"
    PARAMS = (ParamSpec("p_atm", "pressure", "absolute atmospheric pressure", 5e4, 1.2e5),)


def fluid_ambient_relation(fluid: str, ambient: str) -> Relation:
    """``<fluid>.vapour_pressure < <ambient>.p_atm`` (else the oil boils in the open air)."""
    p_vap, p_atm = f"{fluid}.vapour_pressure", f"{ambient}.p_atm"
    return Relation((p_vap, p_atm), f"{p_vap} < {p_atm}", lambda p_vap, p_atm: p_vap < p_atm,
                    "the oil must not boil at atmospheric pressure")


def floor_pressure(x):
    """Smooth floor of a pressure (difference) [Pa]: ``x`` to round-off above 42 Pa, never
    below ``P_FLOOR_MIN`` (finite logarithms and quotients at any trial state)."""
    return P_FLOOR_MIN + smooth_floor(x - P_FLOOR_MIN, P_FLOOR_SCALE)


def specific_volume(p, rho_0, K_oil, x_air, p_vap, p_atm):
    """Specific volume v(p) [m3/kg] of the oil-air mixture per unit oil mass (see module doc).

    Parameters
    ----------
    p : absolute pressure [Pa] (CasADi scalar).
    rho_0 : density of gas-free oil at ``p_atm`` [kg/m3].
    K_oil : bulk modulus of gas-free oil [Pa].
    x_air : entrained-air volume fraction at ``p_atm`` [-], 0 < x_air < 1.
    p_vap, p_atm : vapour and atmospheric pressure [Pa].
    """
    v_l0 = 1.0 / rho_0
    v_g0 = v_l0 * x_air / (1.0 - x_air)
    liquid = v_l0 * ca.exp(-(p - p_atm) / K_oil)
    gas = v_g0 * (p_atm - p_vap) / floor_pressure(p - p_vap)
    return liquid + gas


def fluid_state_function() -> ca.Function:
    """``oil_state(p, fluid) -> (rho, drho_dp)``: mixture density [kg/m3] and its derivative.

    ``fluid`` is the vector :data:`FLUID_NAMES`. ``drho_dp`` is CasADi's exact derivative of
    ``rho = 1/v(p)``; ``K_eff = rho / drho_dp``.
    """
    p = ca.SX.sym("p")
    fl = ca.SX.sym("fluid", len(FLUID_NAMES))
    rho_0, K_oil, x_air, p_vap, _nu, p_atm = (fl[i] for i in range(len(FLUID_NAMES)))
    rho = 1.0 / specific_volume(p, rho_0, K_oil, x_air, p_vap, p_atm)
    drho = ca.jacobian(rho, p)
    return ca.Function("oil_state", [p, fl], [rho, drho], ["p", "fluid"], ["rho", "drho_dp"])
