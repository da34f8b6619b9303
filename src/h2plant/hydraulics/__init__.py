"""Hydraulic library and netlist assembler: the Kinetic H2 circuit as a CasADi ODE.

Delannoy et al. (2005), sec. 3, generalised: component equations (:mod:`.volumes`,
:mod:`.resistances`, :mod:`.fluid`, :mod:`.tables`), a validated netlist format
(:mod:`.netlist`, data in ``model/hydraulics/``) and a generic assembler (:mod:`.circuit`) that
turns any netlist into ``ode(x, u, p) -> xdot`` without virtual volumes, with its algebraic
solves in :mod:`.algebraic` and its numeric helpers (rest and steady states, fast ODE) in
:mod:`.numeric`. Relations between parameters (:class:`h2plant.variables.Relation`) are owned
by the component kinds and checked once, by the same expression, on files, on parameter
vectors and in the FMU.

>>> from h2plant.hydraulics import load_circuit
>>> c = load_circuit("kinetic_h2")        # 22 states: 10 pressures, 12 flows
>>> x = c.rest_state()
>>> c.ode(x, c.u0, c.p0)                  # zero at rest
>>> c.force(x, c.u0, c.p0)                # static rod force, about 932 N per cylinder

Physics decisions (details in each module)
------------------------------------------
1. Exact oil-mass bookkeeping: flows are mass flows / ``rho_ref``; a volume obeys
   ``d(rho V)/dt = rho_ref Q_in`` so ``dp/dt = (rho_ref Q_in - rho dV/dt)/(V drho/dp + rho dV/dp)``,
   which is eq. (1)/(6)/(7) with ``K_eff = rho/(drho/dp)``, and the oil mass of a closed circuit
   is an exact invariant. Lines are incompressible (eq. 16 has no capacitance): their oil mass is
   constant.
2. Oil with entrained air and a vapour-pressure floor; ``K_eff`` and ``drho/dp`` by CasADi AD.
3. Accumulator eq. (9)-(14), gamma = 1.4, a smooth ``min(V0, V0 (p0/p)^(1/gamma))`` gas volume;
   below precharge a small rigid oil volume.
4. AD-safe at rest (all flows 0): no ``|Q|`` under fractional powers, smooth transitions, no NaN
   branch in an ``if_else``; the Jacobian there is finite and exact.
5. Components as CasADi functions called once per instance (generated C stays small).
6. Generic assembly: series folding (eq. 18-20, 23), flow states where there is inertance,
   algebraic flows (exact inverses) where there is none, junction pressures from the derivative
   of the flow constraints (eq. 26 generalised to N lines and to linked junctions).

Valve authority at body-motion speeds
-------------------------------------
A semi-active controller needs the current to change the force where the body moves
(0.02-0.1 m/s at the cylinder). ``benchmarks/valve_authority.py`` measures it (1 Hz sine at one
cylinder and in roll, force at peak velocity): before the CES had a low-speed stage, the check
valves' cracking pressures (0.2/0.3 bar) set about 100 N per cylinder whatever the current,
the CES orifice (quadratic in flow) added 1-15 N at 0.02 m/s, the 0.5 (L/min)/bar bleed of the
closed checks acts only below 1 mm/s and the lines add a few N; the 1.6/0.3 A ratio was 1.11 at
0.02 m/s and 1.58 at 0.05 m/s. Real CES-type valves are pilot-operated pressure regulators whose
solenoid force sets the pressure already at small flow (Ohlins patent applications
WO 2009/157841 A1, WO 2010/122102 A1; CES was developed by Tenneco with Ohlins), so the CES now
has a current-dependent linear low-speed resistance ``R_b(I)`` (``ces_bleed.csv``, 0.6 to
7.2 kN s/m per cylinder) and the checks crack at the light end of standard poppet checks
(0.07/0.14 bar, Swagelok C series 0.02-1.7 bar): the ratio is now 2.4-4.5 at 0.02-0.1 m/s (see
``model/hydraulics/components/h2_valves.toml`` for the measured breakdown).

Why the car is roll-stiff and wrap-soft
---------------------------------------
Car-scale values (``model/hydraulics/components/h2_*.toml``): bore 50 mm, rod 25 mm, stroke
160 mm (design static stroke at mid-stroke), 10 mm lines of 1.5 m (chamber) and 1.0 m
(accumulator), 0.85 L accumulators precharged to 11 bar, static pressure 20 bar (0.555 L of gas
at rest, ``kappa = gamma p_static / V_gas = 5.05e9 Pa/m3``). Quasi-statically, for a stroke ``d``
per cylinder:

- roll pushes ``2 (A_comp + A_reb) d`` of oil into one accumulator and pulls as much from the
  other: ``k_roll = 2 kappa (A_comp + A_reb)^2 = 1.19e5 N/m`` per cylinder;
- bounce moves only ``2 A_rod d`` per circuit: ``k_bounce = 2 kappa A_rod^2 = 2.4e3 N/m``;
- wrap leaves both circuit volumes unchanged: no stiffness, only valve damping;

so ``k_roll / k_bounce = ((A_comp + A_reb)/A_rod)^2 = 49``. The static rod force
``A_rod (p_static - p_atm) = 932 N`` per cylinder partly carries the car; the vehicle model must
account for it in the spring preload. The reference car's dampers (``reference_dampers``) are
twin-tube dampers built by the same assembler (12 pressures, algebraic valve flows).

Conventions: SI units, absolute pressures [Pa]; ``Z`` = cylinder extension (``Zmax`` fully
rebounded); forces positive pushing the cylinder apart; branch flows positive from ``from`` to
``to`` (in ``kinetic_h2``: into the chamber, into the accumulator).
"""

__all__ = ["Circuit", "CylinderPorts", "NumericODE", "load_circuit"]


def __getattr__(name):
    # Lazy (PEP 562): ``h2plant --help`` imports ``h2plant.hydraulics.plots`` and must not pay
    # for CasADi; the assembler is imported on first use of one of these names.
    if name in __all__:
        from . import circuit

        return getattr(circuit, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
