"""The unified hydro-mechanical plant (paper section 5, eq. 32, Fig. 8), one ODE per variant.

Within one evaluation of the right-hand side, the multibody kinematics give the cylinder
strokes ``Z`` and rates ``Zdot``, the hydraulic circuit turns them (and its pressures and
flows) into pressure and flow derivatives and cylinder forces, and the forces act back on the
car as generalised forces: no co-simulation between the two. The state is
``x = [x_car; x_hydraulics]``.

Variants (SPEC section 4):

============  =====================================  =========================================
name          car                                    rig
============  =====================================  =========================================
H2Poster      Kinetic H2 circuit (22 states)         4-poster: bounce, pitch, roll + 4 travels
H2Road        Kinetic H2 circuit                     road: 6-DOF chassis, Magic Formula tyres
RefPoster     4 twin-tube dampers + anti-roll bars   4-poster
RefRoad       4 twin-tube dampers + anti-roll bars   road
============  =====================================  =========================================

``h2plant.plant.VARIANTS`` maps each name to a function returning its :class:`PlantSpec`;
:func:`plant` builds any combination (e.g. the reference car without bars).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .hydraulics import load_circuit
from .plant_spec import PlantSpec
from .variables import Relation, Var
from .vehicle import CORNERS, car
from .vehicle.forces import RELATIONS as VEHICLE_RELATIONS

#: Netlist of each suspension kind.
SUSPENSIONS = {"h2": "kinetic_h2", "ref": "reference_dampers"}
EQ_TOL = 1e-8  # [m/s2] largest residual acceleration accepted at initialisation
#: Design-only force actuators in parallel with the cylinders (0 on the real car).
# Defaults of the FMU's Co-Simulation solver per suspension: the method (FMU parameter `solver`,
# c_src/rosenbrock.h RosMethod) and rtol = atol (atol relative to each state's nominal), chosen by
# measurement (issue 9) against a CVODES reference that sees the FMU's inputs, on the issue's
# scenarios (wrap 1 and 5 Hz, bump, entry curving, ISO 8608 class C on both rigs; 1 and 10 ms
# communication steps; held and ramped inputs): `python benchmarks/accuracy.py --fmu-dir
# build/fmu` (and `--inputs ramp`), 2026-12-21.
# - Kinetic H2: AUTO (5: DOPRI5, ROS34PW2 while stiff) at 1e-6 meets all 18 runs; the largest
#   error is az_body on entry curving at 10 ms, 8.4e-3 of its swing (bound 1e-2). The car with
#   this circuit is not stiff at the steps its accuracy needs: along the scenarios the Jacobian's
#   largest eigenvalues are the 190-270 Hz line/chamber modes (damping ratio 0.015-0.25) and real
#   modes down to -1371 1/s, |lambda| <= 1682 1/s (benchmarks/spectrum.py,
#   benchmarks/RESULTS_spectrum.md), so the explicit order-5 method at 1e-6 takes 1.3-1.8x fewer
#   f than ROS34PW2 at 3e-6 (1.6-2.2x counting its differenced Jacobians), with no LU
#   (benchmarks/RESULTS_ab.md). ROS34PW2 at 3e-6 missed 4 runs (az_body on entry curving
#   1.5-3.3e-2; the 5 Hz wrap with ramps 1.2-1.7e-2); DOPRI5/AUTO at 3e-6 missed curving at
#   10 ms (2.4-2.7e-2), at 1e-6 it meets it.
# - Independent twin-tube dampers (`accuracy.py --variant RefPoster` / `RefRoad`, held inputs):
#   ROS34PW2, the loosest of 3e-6, 1e-5, 3e-5 that meets all 12 runs: 1e-5 (entry curving at
#   10 ms, az_body 3.2e-3 of the swing; 1.9e-2 at 3e-5, 7.9e-4 at 3e-6). Their chamber modes are
#   stiffer (DOPRI5's steps capped at 0.16 ms on the 1 Hz wrap at 1e-6), where AUTO takes
#   1.1-1.8x the f of ROS34PW2 at 1e-5 (RefRoad bump, RefPoster 1 Hz wrap;
#   `benchmarks/solver_profile.py --set solver=5` against `--set solver=1`).
# Task preset (FMU parameter solver_preset = 1, issue 26): see SOLVER_PRESETS below.
SOLVER_DEFAULTS = {"h2": {"solver": 5, "tol": 1e-6}, "ref": {"solver": 1, "tol": 1e-5}}
# Solver presets per suspension beside the trace defaults above (preset 0): the settings that
# preset 1 (task) gives every solver parameter the master does not set, and what they
# guarantee, measured by `python benchmarks/preset_study.py` (benchmarks/RESULTS_preset.md:
# 17 experiments of the paper and the control campaign, two closed loops included, at 1, 2, 5
# and 10 ms, against trace, on the calibrated data). Candidates: AUTO at 1e-4, 3e-5 and 1e-5,
# and ROS34PW2 at a fixed 1 ms reusing its Jacobian; the fastest that meets the issue's bounds
# (indicators 0.5 %, traces 1 % of the swing) on every run is AUTO at 3e-5 (1.49x less CPU
# than trace over the study); AUTO at 1e-4 misses them (rr tyre load 1.9 % of its swing at
# 5-10 ms), the fixed step misses them far (az peak, roll, vdv). On the data before the
# calibration (--params assumed_2026_12) no candidate met them everywhere. The reference cars
# have no task preset: not measured.
SOLVER_PRESETS = {
    "h2": {"task": {
        "values": {"solver": 5, "rtol": 3e-5, "atol": 3e-5},
        "guarantee": "measured against trace by benchmarks/preset_study.py at 1-10 ms "
                     "communication steps on the paper's experiments and the control campaign's "
                     "roads and manoeuvres (closed loops included): ride, handling and control "
                     "indicators within 0.27 %, body, stroke and tyre-load traces within 0.24 % "
                     "of their swing"}},
    "ref": {},
}
SOLVER_TOL = SOLVER_DEFAULTS["h2"]["tol"]  # the Kinetic H2 variants' rtol = atol
F_ACT_MAX = 2e4  # [N] range of F_act_*: twice the largest cylinder force of a 1 m/s stroke


def _actuator_params() -> list[Var]:
    """``ces.time_constant`` from ``model/hydraulics/ces_actuator.toml``."""
    from .modeldata import load_toml, model_dir

    doc = load_toml(model_dir() / "hydraulics" / "ces_actuator.toml")
    sec = doc.section("ces")
    tau = sec.quantity("time_constant", "time", nonnegative=True, maximum=0.5)
    sec.finish()
    doc.finish()
    return [
        Var(
            "ces.time_constant",
            "s",
            "first-order time constant of each CES valve from commanded to effective current "
            f"(0: instantaneous); {sec.source or ''}".strip(),
            tau,
            0.0,
            0.5,
            0.01,
        )
    ]


def _force_actuator_inputs() -> list[Var]:
    return [
        Var(
            f"F_act_{c}",
            "N",
            f"design-only force in parallel with cylinder/damper {c} (positive pushes the mounts "
            "apart): the virtual input of linear designs and active-suspension what-ifs; keep 0 "
            "for the semi-active car",
            0.0,
            -F_ACT_MAX,
            F_ACT_MAX,
            1e3,
        )
        for c in CORNERS
    ]


@dataclass
class Plant:
    """One coupled model: the :class:`PlantSpec` plus the parts it was built from."""

    spec: PlantSpec
    car: object  # h2plant.vehicle.CarModel
    circuit: object  # h2plant.hydraulics.Circuit
    suspension: str
    rig: str
    arb: bool

    @property
    def nx_car(self) -> int:
        return len(self.car.states)

    @property
    def relations(self) -> list[Relation]:
        """The parameter relations this variant checks, in the order of ``spec.check_texts``
        (the expressions behind ``spec.checks``; see :func:`plant_relations`)."""
        return _variant_relations(self.circuit, self.spec.params)


def plant(
    suspension: str = "h2",
    rig: str = "poster",
    arb: bool | None = None,
    identifier: str | None = None,
    kinematics: str = "table",
) -> Plant:
    """Build the coupled plant.

    Parameters
    ----------
    suspension : ``"h2"`` (Kinetic H2 circuit) or ``"ref"`` (independent dampers).
    rig : ``"poster"`` or ``"road"``.
    arb : anti-roll bars; default False for H2 (the circuit replaces them), True for ref.
    identifier : FMI model identifier; default e.g. ``"H2Poster"``.
    kinematics : the car's five-link kinematics, ``"table"`` (the model) or ``"closure"`` (the
        exact reference formulation); see :func:`h2plant.vehicle.car`.
    """
    if suspension not in SUSPENSIONS:
        raise ValueError(f"suspension = {suspension!r}: expected one of {', '.join(SUSPENSIONS)}")
    if arb is None:
        arb = suspension == "ref"
    circuit = load_circuit(SUSPENSIONS[suspension])
    if list(circuit.cylinders) != list(CORNERS):
        raise ValueError(f"{circuit.name}: cylinders {circuit.cylinders}, expected {list(CORNERS)}")
    # design static force and stroke of each cylinder: the springs' default preloads are set so
    # that the design ride height is the static equilibrium with this force
    F_static = np.asarray(circuit.static_force()).ravel()
    Z_design = np.array([circuit.u0[p.i_Z] for p in circuit.cylinder_ports])
    vehicle = car(
        rig,
        arb,
        static_susp_force={"front": F_static[0], "rear": F_static[2]},
        stroke_design={"front": Z_design[0], "rear": Z_design[2]},
        kinematics=kinematics,
    )
    ident = identifier or f"{'H2' if suspension == 'h2' else 'Ref'}{rig.capitalize()}"
    spec = _couple(ident, suspension, rig, arb, vehicle, circuit)
    return Plant(spec=spec, car=vehicle, circuit=circuit, suspension=suspension, rig=rig, arb=arb)


def _check_force_independent_of_strokes(circuit):
    """The coupling evaluates the cylinder forces before the strokes exist in the graph."""
    x = ca.MX.sym("x", circuit.nx)
    u = ca.MX.sym("u", len(circuit.inputs))
    p = ca.MX.sym("p", len(circuit.params))
    sp = ca.jacobian_sparsity(circuit.force(x, u, p), u)
    for port in circuit.cylinder_ports:
        if sp.has_nz(port.i_force, port.i_Z) or sp.has_nz(port.i_force, port.i_Zdot):
            raise ValueError(
                f"{circuit.name}: the force of cylinder {port.name} depends on its "
                "stroke; the coupling needs forces that depend on pressures only"
            )


def _couple(ident, suspension, rig, arb, vehicle, circuit) -> PlantSpec:
    _check_force_independent_of_strokes(circuit)
    car_x, car_u, car_p, car_y = vehicle.states, vehicle.inputs, vehicle.params, vehicle.outputs
    hyd_x, hyd_u, hyd_p = circuit.states, circuit.inputs, circuit.params
    names_p = [v.name for v in car_p]
    clash = set(names_p) & {v.name for v in hyd_p}
    if clash:
        raise ValueError(f"parameter names used by both the car and the circuit: {sorted(clash)}")

    # --- variables of the plant -----------------------------------------------------------------
    currents = [v for v in hyd_u if v.name.startswith("I_valve")]
    road_inputs = [v for v in car_u if v.name.startswith("z_road_")]
    drive_inputs = [v for v in car_u if v.name in ("steer", "F_drive")]
    act_inputs = _force_actuator_inputs()
    inputs = road_inputs + currents + act_inputs + drive_inputs
    # valve actuator states (not hydraulic states): the effective CES currents
    lag_states = [
        Var(
            f"I_ces_{v.name.rsplit('_', 1)[1]}",
            "A",
            f"effective current of CES valve {v.name.rsplit('_', 1)[1]} (first-order lag of "
            f"{v.name}, time constant ces.time_constant)",
            v.start,
            v.min,
            v.max,
            1.0,
        )
        for v in currents
    ]
    lag_params = _actuator_params() if currents else []
    states = list(car_x) + list(hyd_x) + lag_states
    params = list(car_p) + list(hyd_p) + lag_params
    outputs = list(car_y)
    hyd_outputs = []
    if suspension == "h2":
        hyd_outputs = [Var(v.name, v.unit, v.description, nominal=v.nominal) for v in hyd_x]
    else:  # damper chamber pressures are worth watching too
        hyd_outputs = [
            Var(v.name, v.unit, v.description, nominal=v.nominal) for v in hyd_x if v.unit == "Pa"
        ]
    outputs += hyd_outputs
    ref_names = ["z_eq", "pitch_eq", "roll_eq"]
    if rig == "road":
        ref_names.append("F_drive_eq")
        outputs.append(
            Var(
                "F_drive_eq",
                "N",
                "drive force holding v0 on the straight (computed at initialisation)",
                nominal=200.0,
            )
        )

    outputs += [
        Var(v.name, v.unit, v.description, nominal=v.nominal) for v in lag_states
    ]
    nx, nu, npar = len(states), len(inputs), len(params)
    ncx, nhx = len(car_x), len(hyd_x)
    x = ca.MX.sym("x", nx)
    u = ca.MX.sym("u", nu)
    p = ca.MX.sym("p", npar)
    ref = ca.MX.sym("ref", len(ref_names))
    xc, xh, xa = x[:ncx], x[ncx : ncx + nhx], x[ncx + nhx :]
    pc, ph = p[: len(car_p)], p[len(car_p) : len(car_p) + len(hyd_p)]
    U = {v.name: u[i] for i, v in enumerate(inputs)}
    # the currents the valves see: the lag states, or the commands when the lag is off
    I_eff, xdot_a = {}, []
    if currents:
        tau = p[len(car_p) + len(hyd_p)]
        on = tau > 0
        tau_safe = ca.if_else(on, tau, 1.0)
        for k, v in enumerate(currents):
            I_eff[v.name] = ca.if_else(on, xa[k], U[v.name])
            xdot_a.append(ca.if_else(on, (U[v.name] - xa[k]) / tau_safe, 0.0))

    def hyd_inputs(Z, Zdot):
        vals = []
        for v in hyd_u:
            if v.name.startswith("I_valve"):
                vals.append(I_eff[v.name])
            elif v.name.startswith("Zdot_"):
                vals.append(Zdot[CORNERS.index(v.name[5:])])
            elif v.name.startswith("Z_"):
                vals.append(Z[CORNERS.index(v.name[2:])])
            else:
                raise ValueError(f"{circuit.name}: unexpected circuit input {v.name}")
        return ca.vertcat(*vals)

    def car_inputs(F):
        vals = []
        for v in car_u:
            if v.name.startswith("F_susp_"):
                c = v.name[7:]
                vals.append(F[CORNERS.index(c)] + U[f"F_act_{c}"])
            else:
                vals.append(U[v.name])
        return ca.vertcat(*vals)

    # forces from the pressures (strokes are not needed: checked above)
    F = circuit.force(xh, hyd_inputs(ca.MX.zeros(4), ca.MX.zeros(4)), ph)
    g = vehicle.symbolic(xc, car_inputs(F), pc, ref[:3])
    Z, Zdot = g["corner_y"][:, 0], g["corner_y"][:, 1]
    xdot_h = circuit.ode(xh, hyd_inputs(Z, Zdot), ph)
    invariants = _oil_mass_invariants(ident, vehicle, circuit, x, p, ref, xc, pc, xh, ph,
                                      ncx)
    xdot = ca.vertcat(g["xdot"], xdot_h, *xdot_a)
    # outputs by name: the car's (with F_susp_* the cylinder force alone, not F_act), the
    # hydraulic states, the holding drive force, the effective currents
    Y = dict(zip(vehicle.y_names, ca.vertsplit(g["y"])))
    for i, c in enumerate(CORNERS):
        Y[f"F_susp_{c}"] = F[i]
    Y.update({v.name: xh[i] for i, v in enumerate(hyd_x)})
    if rig == "road":
        Y["F_drive_eq"] = ref[3]
    Y.update({s.name: I_eff[v.name] for s, v in zip(lag_states, currents)})
    y = ca.vertcat(*[Y[v.name] for v in outputs])
    opts = {"max_num_dir": 1}
    ode = ca.Function(f"{ident}_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], opts)
    out = ca.Function(f"{ident}_out", [x, u, p, ref], [y], ["x", "u", "p", "ref"], ["y"], opts)
    init = _init_function(ident, rig, vehicle, circuit, inputs, len(car_p), npar)
    if rig == "road":  # default drive force: the one that holds v0 with the default parameters
        _, ref0, _ = init([v.start for v in inputs], [v.start for v in params])
        k = [v.name for v in inputs].index("F_drive")
        inputs[k] = inputs[k].with_start(float(ref0[3]))
    description = {
        "h2": "Audi A6 class sedan with a Kinetic H2 interconnected semi-active suspension",
        "ref": "Audi A6 class sedan with independent twin-tube dampers"
        + (" and anti-roll bars" if arb else ", no anti-roll bars"),
    }[suspension] + (" on a 4-poster rig" if rig == "poster" else " on the road")
    checks, check_texts = _parameter_checks(params, p, ident, circuit)
    events = _road_events(ident, vehicle, states, params) if rig == "road" else None
    spec = PlantSpec(
        identifier=ident,
        description=description,
        states=states,
        inputs=inputs,
        params=params,
        outputs=outputs,
        ref_names=ref_names,
        ode=ode,
        out=out,
        init=init,
        init_tol=EQ_TOL,
        rtol=SOLVER_DEFAULTS[suspension]["tol"],
        atol=SOLVER_DEFAULTS[suspension]["tol"],
        max_step=0.01,
        checks=checks,
        check_texts=tuple(check_texts),
        extra={"suspension": suspension, "rig": rig, "arb": arb, "nx_car": ncx,
               "solver_defaults": {"solver": SOLVER_DEFAULTS[suspension]["solver"]},
               "solver_presets": SOLVER_PRESETS[suspension],
               **({"events": events} if events is not None else {}), **invariants},
    )
    spec.check()
    return spec


def _oil_mass_invariants(ident, vehicle, circuit, x, p, ref, xc, pc, xh, ph, ncx) -> dict:
    """The circuit's oil mass per sub-circuit as invariants of the plant's ODE, for the FMU's
    solver (``spec.extra``, see :class:`~h2plant.plant_spec.PlantSpec`):

    - ``invariant_geometry`` ``(x, p, ref) -> w``: the four strokes [m], from the car's
      kinematics alone (:meth:`~h2plant.vehicle.car.CarModel.strokes`);
    - ``invariants`` ``(x, w, p, ref) -> m`` [kg], the circuit's ``oil_mass`` at those strokes;
    - ``invariant_states``: the circuit's pressure states, the only states a projection may
      correct (``w`` does not depend on them, so it is evaluated once per projection);
    - ``invariant_names``.

    The mass depends on the states only, never on the inputs or the stroke rates (checked), so
    it is constant along every solution whatever the inputs do: the circuit has no pump, no
    tank and no external leak, ``dm/dt = rho_ref Q_in`` sums to 0 over each sub-circuit
    (:mod:`h2plant.hydraulics.volumes`)."""
    w = vehicle.strokes(xc, pc)
    ws = ca.MX.sym("w", 4)
    uh = []
    for v in circuit.inputs:  # the strokes from w; rates and currents do not enter the mass
        uh.append(ws[CORNERS.index(v.name[2:])] if v.name.startswith("Z_") else ca.MX(0))
    m = circuit.oil_mass(xh, ca.vertcat(*uh), ph)
    us = ca.MX.sym("u", len(circuit.inputs))
    m_u = circuit.oil_mass(xh, us, ph)
    rates = [i for i, v in enumerate(circuit.inputs) if not v.name.startswith("Z_")]
    if any(c in rates for c in ca.jacobian_sparsity(m_u, us).get_col()):
        raise ValueError(f"{ident}: the circuit's oil mass depends on stroke rates or currents, "
                         "so it is no invariant")
    return {
        "invariant_geometry": ca.Function(f"{ident}_invariant_geometry", [x, p, ref], [w],
                                          ["x", "p", "ref"], ["w"]),
        "invariants": ca.Function(f"{ident}_invariants", [x, ws, p, ref], [m],
                                  ["x", "w", "p", "ref"], ["m"]),
        "invariant_states": tuple(ncx + i for i in range(circuit.nv)),
        "invariant_names": tuple(f"oil mass of sub-circuit {c} [kg]" for c in circuit.circuits),
    }


def plant_relations(circuit) -> list[Relation]:
    """Relations between plant parameters that ranges cannot express, on full names.

    The circuit's own (:meth:`Circuit.relations <h2plant.hydraulics.Circuit.relations>`: rod
    thinner than the bore, precharge between the vapour and the static pressure, valve-opening
    points beyond cracking, ...), the same expressions its loader and ``check_params`` evaluate,
    then those of the coupling (the design stroke of each axle inside the cylinder stroke) and
    the car's (:data:`h2plant.vehicle.forces.RELATIONS`: tyre curvature, road bump).
    """
    rules = list(circuit.relations())
    cylinder = circuit.netlist.cylinders[0].component
    for axle in ("front", "rear"):
        rules += cylinder.design_stroke_relations(f"{axle}.stroke_design")
    rules += VEHICLE_RELATIONS  # the car's own (tyre curvature, road bump)
    return rules


def _variant_relations(circuit, params) -> list[Relation]:
    names = {v.name for v in params}
    return [r for r in plant_relations(circuit) if set(r.names) <= names]


def _parameter_checks(params, p, ident, circuit):
    """``(p) -> g`` with a text per relation of :func:`plant_relations` whose parameters the
    variant has: ``g_i`` is the relation's own expression on the symbols (1 holds, 0 not); the
    FMU refuses initialisation unless every ``g_i > 0``."""
    P = {v.name: p[i] for i, v in enumerate(params)}
    rules = _variant_relations(circuit, params)
    texts = [r.text for r in rules]
    g = ca.vertcat(*[r.evaluate(P) for r in rules]) if rules else ca.MX(0, 1)
    return ca.Function(f"{ident}_checks", [p], [g], ["p"], ["g"]), texts


def road_breakpoints(rp, grid) -> list:
    """The x [m] where the road profile is not smooth, as CasADi expressions of the road
    parameters ``rp`` (``ROAD_PRM`` order) and the table's fixed ``grid = (lo, hi)``: the eight
    ends of the bump's rounded corners (x0 -+ w, x0 + Ls -+ w, x0 + Lb - Ls -+ w, x0 + Lb -+ w:
    the second derivative jumps there) and the two ends of the height table (the spline's slope
    jumps to 0 where the end heights start to hold; inside the grid the spline is C2)."""
    H, x0, Lb, Ls, w = rp
    corners = [x0, x0 + Ls, x0 + Lb - Ls, x0 + Lb]
    return [c + sgn * w for c in corners for sgn in (-1, 1)] + [grid[0], grid[1]]


def _road_events(ident, vehicle, states, params) -> ca.Function:
    """``(x, u, p) -> z``: FMI event indicators at the breakpoints of the road profile.

    For each wheel (fl, fr, rl, rr) and each breakpoint ``b`` of :func:`road_breakpoints`,
    ``z = x_wheel - b`` [m], which changes sign when the wheel crosses ``b``: a Model Exchange
    importer then stops its integrator there and restarts it, so that a step-unbounded solver
    cannot step over the bump (on a flat road the solution is steady and its steps grow to
    seconds). ``x_wheel = x_body + cos(yaw) x_wc - sin(yaw) y_wc`` is the design wheel centre
    (``x_wc``, ``y_wc`` in chassis axes), the point the road is looked up at on a flat road; on a
    slope the contact point moves ahead of it by about R0 * slope (3 cm at the paper's bump),
    so the indicators locate a breakpoint to that accuracy -- enough to restart the integrator
    before the road changes. The bump's eight indicators are held at 1 (never cross) when the
    bump height is 0, the table's two when all table heights are 0, so a flat road has no
    events.
    """
    from .vehicle.corner import ROAD_PRM

    x = ca.MX.sym("x", len(states))
    p = ca.MX.sym("p", len(params))
    si = {v.name: i for i, v in enumerate(states)}
    pi = {v.name: i for i, v in enumerate(params)}
    rp = [p[pi[f"road.{k}"]] for k in ROAD_PRM]
    table = [p[i] for n, i in pi.items() if n.startswith("road.table_h[")]
    r = vehicle.data.road
    grid = (r.table_start, r.table_start + r.table_spacing * (r.table_points - 1))
    bps = road_breakpoints(rp, grid)
    bump_on = rp[0] != 0
    table_on = ca.sum1(ca.fabs(ca.vertcat(*table))) > 0 if table else ca.MX(0)
    X, psi = x[si["chassis_x"]], x[si["chassis_yaw"]]
    z = []
    for c in CORNERS:
        wc = vehicle.data.corners[c].wheel_centre
        xw = X + ca.cos(psi) * float(wc[0]) - ca.sin(psi) * float(wc[1])
        z += [ca.if_else(bump_on if k < 8 else table_on, xw - b, 1.0) for k, b in enumerate(bps)]
    return ca.Function(f"{ident}_events", [x, p], [ca.vertcat(*z)], ["x", "p"], ["z"])


def _init_function(ident, rig, vehicle, circuit, inputs, n_car_p, npar) -> ca.Function:
    """``(u, p) -> (x0, ref, res)``: the car in static (poster) or steady straight-line (road)
    equilibrium with the circuit at rest at its static pressure.

    At rest every chamber and accumulator of a sub-circuit is at the static circuit pressure
    ``circuit.p_static`` and every flow is 0 (so the oil fill follows from that pressure at the
    equilibrium strokes); the cylinder forces are then the static rod forces, which enter the
    car's equilibrium solve.
    """
    nu = len(inputs)
    u = ca.MX.sym("u", nu)
    p = ca.MX.sym("p", npar)
    pc, ph = p[:n_car_p], p[n_car_p : n_car_p + len(circuit.params)]
    U = {v.name: u[i] for i, v in enumerate(inputs)}
    n_vol = len(circuit.volume_nodes)
    p_static = ph[circuit.param_index("circuit.p_static")]
    xh0 = ca.vertcat(ca.repmat(p_static, n_vol, 1), ca.MX.zeros(circuit.nx - n_vol))
    uh = []
    for v in circuit.inputs:
        uh.append(U[v.name] if v.name.startswith("I_valve") else 0)
    F = circuit.force(xh0, ca.vertcat(*uh), ph)
    uc = []
    for v in vehicle.inputs:
        if v.name.startswith("F_susp_"):
            c = v.name[7:]
            uc.append(F[CORNERS.index(c)] + U[f"F_act_{c}"])
        else:
            uc.append(U[v.name])
    eq = vehicle.equilibrium_function("fast_newton", f"{ident}_car_equilibrium")
    xc0, F_drive_eq, res = eq(ca.vertcat(*uc), pc)
    # valve actuator states start at the commanded currents
    xa0 = [U[v.name] for v in inputs if v.name.startswith("I_valve")]
    x0 = ca.vertcat(xc0, xh0, *xa0)
    names = vehicle.x_names
    ref = [xc0[names.index(k)] for k in ("chassis_z", "chassis_pitch", "chassis_roll")]
    if rig == "road":
        ref.append(F_drive_eq)
    return ca.Function(
        f"{ident}_init",
        [u, p],
        [x0, ca.vertcat(*ref), res],
        ["u", "p"],
        ["x0", "ref", "res"],
        {"max_num_dir": 1},
    )


#: FMU variant name -> (suspension, rig) of :func:`plant`.
VARIANT_TABLE = {
    "H2Poster": ("h2", "poster"),
    "H2Road": ("h2", "road"),
    "RefPoster": ("ref", "poster"),
    "RefRoad": ("ref", "road"),
}


@functools.cache
def _variant(suspension: str, rig: str) -> Plant:
    return plant(suspension, rig)


def variant(name: str) -> Plant:
    """The :class:`Plant` of a named variant (cached)."""
    if name not in VARIANT_TABLE:
        raise ValueError(f"variant = {name!r}: expected one of {', '.join(VARIANT_TABLE)}")
    return _variant(*VARIANT_TABLE[name])


def _spec_of(name: str) -> PlantSpec:
    return variant(name).spec


#: Variant name -> zero-argument function returning its PlantSpec (built on first call).
VARIANTS = {name: functools.partial(_spec_of, name) for name in VARIANT_TABLE}
