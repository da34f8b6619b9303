"""The A6 car on a 4-poster rig or on the road: chassis + four five-link corners (paper section 4).

State ``x = [u; du/dt; extra]`` with the independent coordinates ``u``:

* poster: chassis ``z`` (CoG height, world), ``pitch``, ``roll`` + 4 travels = 7;
* road: chassis ``x``, ``y``, ``z``, ``yaw``, ``pitch``, ``roll`` + 4 travels = 10, and as
  ``extra`` the 4 lagged tyre slip angles (relaxation length) and the steering rack position
  and rate (a 2nd-order actuator from the commanded road-wheel angle, so that the rack's
  velocity and acceleration enter the loop closure consistently).

The equations of motion ``M(u) d2u/dt2 = Q(u, du/dt)`` (paper eq. 30-31) are assembled from the
chassis body and the four corner blocks (one corner function called four times) and solved by an
unrolled Cholesky factorisation. Inputs: ``F_susp_*`` (cylinder or damper axial force, positive
pushes the mounts apart), ``z_road_*`` (post height, or road height added to the profile),
and on the road ``steer`` (mean front road-wheel angle command) and ``F_drive`` (total drive force
shared by the front wheels). Angles follow ISO 8855: roll positive = right side down, pitch
positive = nose down, yaw positive = to the left.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..multibody.kane import Kinematics
from ..multibody.linalg import cholesky_solve
from ..variables import Var, VariableSets, names
from .corner import (
    CORNER_PRM,
    FUNCTION_OPTS,
    ROAD_PRM,
    ROAD_TYRE_PRM,
    CornerKinematics,
    RoadTable,
    build_corner_accelerations,
    build_corner_functions,
    chassis_pose,
)
from .data import CORNERS, CarData, load_car_data

RIGS = ("poster", "road")
_CHASSIS_COORDS = {
    "poster": ("chassis_z", "chassis_pitch", "chassis_roll"),
    "road": ("chassis_x", "chassis_y", "chassis_z", "chassis_yaw", "chassis_pitch", "chassis_roll"),
}
_COORD_UNITS = {
    "chassis_x": "m",
    "chassis_y": "m",
    "chassis_z": "m",
    "chassis_yaw": "rad",
    "chassis_pitch": "rad",
    "chassis_roll": "rad",
}
EQ_ABSTOL = 1e-11  # equilibrium Newton tolerance on accelerations [m/s2, rad/s2]
EQ_MAX_ITER = 30
EQ_CONTINUATION_STAGES = 8  # equilibrium solved at 1/8, 2/8, ... and all of the z_road inputs


@dataclass
class CarModel(VariableSets):
    """A car on one rig: named variables, CasADi functions and the equilibrium solve.

    Attributes
    ----------
    ode : casadi.Function ``(x, u, p) -> xdot``
    y : casadi.Function ``(x, u, p, ref) -> y``; ``ref = (z, pitch, roll)`` at equilibrium
        (from :meth:`reference`), so that ``z_body``, ``pitch`` and ``roll`` read 0 at rest.
    energy : casadi.Function ``(x, u, p) -> (T, V)`` kinetic and potential energy [J]
        (gravity, springs, stops, tyres, bars); non-conservative loads are not included.
    mass_matrix : casadi.Function ``(x, u, p) -> M`` generalized mass matrix (n x n).
    """

    rig: str
    arb: bool
    data: CarData
    states: list[Var]
    inputs: list[Var]
    params: list[Var]
    outputs: list[Var]
    ode: ca.Function = None
    y: ca.Function = None
    energy: ca.Function = None
    mass_matrix: ca.Function = None
    accelerations: ca.Function = None
    corner_outputs: ca.Function = None
    steer_gain: float = 0.0  # mean front road-wheel angle per rack travel at design [rad/m]
    design_q: np.ndarray = None
    _graph: object = field(default=None, repr=False)
    _equilibrium_builder: object = field(default=None, repr=False)

    # -- names (x_names, u_names, p_names, p0, u0 from VariableSets) --------------------------
    @property
    def y_names(self):
        return names(self.outputs)

    @property
    def n_coords(self) -> int:
        return len(_CHASSIS_COORDS[self.rig]) + 4

    def symbolic(self, x, u, p, ref=None):
        """Build the model graph on MX expressions: dict with ``xdot``, ``y``, ``udd``,
        ``corner_y`` (4 x 7: stroke, stroke_vel, Fz, Fy, alpha, delta, camber) and ``M``.

        ``u`` may hold expressions (the plant passes the hydraulic cylinder forces as
        ``F_susp_*``) as long as they do not depend on the corner outputs of this same call.
        """
        return self._graph(x, u, p, ref)

    # -- equilibrium ---------------------------------------------------------------------------
    def equilibrium_function(self, plugin: str = "fast_newton", name: str = "car_equilibrium"):
        """CasADi Function ``(u, p) -> (x_eq, F_drive_eq, res)``.

        poster: static equilibrium (all accelerations zero at zero speed). road: steady
        straight-line motion at ``v0``: zero accelerations of x, z, pitch, roll and the travels,
        with the drive force that holds the speed, and lagged slip angles at their steady
        values; x, y, yaw start at 0. ``res`` is the largest residual acceleration, including
        the lateral and yaw accelerations, which are not solved for: inputs or parameters that
        admit no straight-line steady state (a left-right road height difference, a steer
        command) give a large ``res``, and the FMU refuses them at initialisation.
        """
        return self._equilibrium_builder(plugin, name)

    def equilibrium(self, u=None, p=None):
        """Static (poster) or steady straight-line (road) equilibrium state, numpy (nx,)."""
        u = self.u0 if u is None else np.asarray(u, float)
        p = self.p0 if p is None else np.asarray(p, float)
        f = self.equilibrium_function("newton", "car_equilibrium_py")
        x_eq, _, res = f(u, p)
        if not float(res) < 1e-8:
            raise RuntimeError(f"equilibrium not found: residual {float(res):.3e}")
        return np.array(x_eq).ravel()

    def holding_drive_force(self, u=None, p=None) -> float:
        """Drive force [N] that holds ``v0`` on a straight road (0 on the poster)."""
        u = self.u0 if u is None else np.asarray(u, float)
        p = self.p0 if p is None else np.asarray(p, float)
        return float(self.equilibrium_function("newton", "car_equilibrium_py")(u, p)[1])

    def reference(self, x_eq) -> np.ndarray:
        """``ref = (z, pitch, roll)`` of an equilibrium state."""
        x_eq = np.asarray(x_eq, float).ravel()
        names = self.x_names
        return np.array(
            [x_eq[names.index(k)] for k in ("chassis_z", "chassis_pitch", "chassis_roll")]
        )


def car(
    rig: str = "poster",
    arb: bool = True,
    *,
    data: CarData | None = None,
    static_susp_force: dict | None = None,
    stroke_design: dict | None = None,
) -> CarModel:
    """Build the car on a rig.

    Parameters
    ----------
    rig : ``"poster"`` (4-poster, 3-DOF chassis) or ``"road"`` (6-DOF chassis, MF tyres).
    arb : with anti-roll bars (rates from ``model/``) or without (rates 0).
    data : vehicle data; default :func:`load_car_data`.
    static_susp_force : ``{"front": N, "rear": N}`` axial force the suspension cylinder/damper
        exerts at the design ride height (e.g. the H2 rod force at static circuit pressure);
        the default spring preloads are computed so that the design ride height is the static
        equilibrium with that force. Default 0.
    stroke_design : ``{"front": m, "rear": m}`` cylinder/damper extension Z at the design
        ride height (the ``stroke_*`` outputs are Z). Default 0 (stroke = travel of the mounts).
    """
    if rig not in RIGS:
        raise ValueError(f"rig = {rig!r}: expected one of {', '.join(RIGS)}")
    if not isinstance(arb, bool):
        raise ValueError(f"arb = {arb!r}: expected True or False")
    data = data or load_car_data()
    static_susp_force = {"front": 0.0, "rear": 0.0, **(static_susp_force or {})}
    stroke_design = {"front": 0.0, "rear": 0.0, **(stroke_design or {})}
    builder = _CarBuilder(rig, arb, data, static_susp_force, stroke_design)
    return builder.model


class _CarBuilder:
    def __init__(self, rig, arb, data: CarData, static_force, stroke_design):
        self.rig, self.arb, self.data = rig, arb, data
        self.nc = len(_CHASSIS_COORDS[rig])
        self.n = self.nc + 4
        self.kin = CornerKinematics()
        self.n_table = data.road.table_points if rig == "road" else 0
        r = data.road
        self.table = (
            RoadTable(r.table_start, r.table_spacing, r.table_points) if rig == "road" else None
        )
        self.cf = build_corner_functions(rig, self.kin, self.table)
        self.accel = build_corner_accelerations(rig, self.kin)
        self.geoms = {c: data.corners[c].flat() for c in CORNERS}
        self.pre = {c: self.kin.preconditioner(data.corners[c]) for c in CORNERS}
        max_rack = data.max_rack_travel
        self.guess_C = {c: self.kin.fit_guess(data.corners[c], max_rack) for c in CORNERS}
        self.steer_gain = self._steer_gain() if rig == "road" else 0.0
        self.params = self._params(static_force, stroke_design)
        self.p_index = {v.name: i for i, v in enumerate(self.params)}
        self.states = self._states()
        self.inputs = self._inputs()
        self.outputs = self._outputs()
        self._build_eom()
        model = CarModel(
            rig=rig,
            arb=arb,
            data=data,
            states=self.states,
            inputs=self.inputs,
            params=self.params,
            outputs=self.outputs,
            steer_gain=self.steer_gain,
        )
        model._graph = self.graph
        model._equilibrium_builder = self.equilibrium_function
        self.model = model
        self._set_preloads(static_force)
        self._functions()

    # -- variables -----------------------------------------------------------------------------
    def _steer_gain(self):
        """d(mean front road-wheel angle)/d(rack travel) at the design pose [rad/m]."""
        ds = 1e-5
        deltas = []
        for s in (ds, -ds):
            mean = 0.0
            for c in ("fl", "fr"):
                g = self.geoms[c]
                v = np.array(self.kin.solve(0.0, s, g, self.guess_C[c])).ravel()
                mean += 0.5 * v[4]
            deltas.append(mean)
        return (deltas[0] - deltas[1]) / (2 * ds)

    def _params(self, static_force, stroke_design):
        d = self.data
        P: list[Var] = [
            Var("gravity", "m/s2", "gravitational acceleration", d.gravity, 0.0, 30.0, 10.0),
            Var("chassis.mass", "kg", "sprung (body) mass", d.sprung_mass, 1.0, 1e5, 1e3),
            Var(
                "chassis.Ixx",
                "kg m2",
                "body roll inertia about its CoG",
                d.chassis_inertia[0],
                1e-3,
                1e6,
                1e3,
            ),
            Var(
                "chassis.Iyy",
                "kg m2",
                "body pitch inertia about its CoG",
                d.chassis_inertia[1],
                1e-3,
                1e6,
                1e3,
            ),
            Var(
                "chassis.Izz",
                "kg m2",
                "body yaw inertia about its CoG",
                d.chassis_inertia[2],
                1e-3,
                1e6,
                1e3,
            ),
        ]
        for axle in ("front", "rear"):
            a = getattr(d, axle)
            P += [
                Var(
                    f"{axle}.unsprung_mass",
                    "kg",
                    f"{axle} wheel carrier + wheel mass, per corner",
                    a.unsprung_mass,
                    1e-3,
                    1e3,
                    50.0,
                ),
                Var(
                    f"{axle}.unsprung_Ixx",
                    "kg m2",
                    f"{axle} carrier + wheel inertia about x",
                    a.unsprung_inertia[0],
                    1e-6,
                    1e2,
                    1.0,
                ),
                Var(
                    f"{axle}.unsprung_Iyy",
                    "kg m2",
                    f"{axle} carrier + wheel inertia about the spin axis",
                    a.unsprung_inertia[1],
                    1e-6,
                    1e2,
                    1.0,
                ),
                Var(
                    f"{axle}.unsprung_Izz",
                    "kg m2",
                    f"{axle} carrier + wheel inertia about z",
                    a.unsprung_inertia[2],
                    1e-6,
                    1e2,
                    1.0,
                ),
                Var(
                    f"{axle}.spring_rate",
                    "N/m",
                    f"{axle} coil spring rate (along the coilover)",
                    a.spring_rate,
                    0.0,
                    1e7,
                    3e4,
                ),
                Var(
                    f"{axle}.spring_preload",
                    "N",
                    f"{axle} coil spring force at the design length "
                    "(default: static equilibrium at the design ride height)",
                    0.0,
                    -1e5,
                    1e5,
                    3e3,
                ),
                Var(
                    f"{axle}.bump_clearance",
                    "m",
                    f"{axle} coilover compression before the bump stop",
                    a.bump_clearance,
                    0.0,
                    1.0,
                    0.05,
                ),
                Var(
                    f"{axle}.bump_stiffness",
                    "N/m2",
                    f"{axle} bump stop, force per squared penetration",
                    a.bump_stiffness,
                    0.0,
                    1e10,
                    1e7,
                ),
                Var(
                    f"{axle}.rebound_clearance",
                    "m",
                    f"{axle} coilover extension before the rebound stop",
                    a.rebound_clearance,
                    0.0,
                    1.0,
                    0.05,
                ),
                Var(
                    f"{axle}.rebound_stiffness",
                    "N/m2",
                    f"{axle} rebound stop, force per squared penetration",
                    a.rebound_stiffness,
                    0.0,
                    1e10,
                    1e7,
                ),
                Var(
                    f"{axle}.stroke_design",
                    "m",
                    f"{axle} cylinder/damper extension Z at the design ride height",
                    stroke_design[axle],
                    -1.0,
                    1.0,
                    0.1,
                ),
                Var(
                    f"{axle}.arb_rate",
                    "N/m",
                    f"{axle} anti-roll bar rate per metre of left-right travel difference "
                    "(0 = no bar)",
                    a.arb_rate if self.arb else 0.0,
                    0.0,
                    1e7,
                    1e4,
                ),
            ]
        t = d.tyre
        P += [
            Var(
                "tyre.unloaded_radius",
                "m",
                "tyre unloaded radius",
                t.unloaded_radius,
                0.05,
                1.0,
                0.3,
            ),
            Var(
                "tyre.vertical_stiffness",
                "N/m",
                "tyre radial stiffness",
                t.vertical_stiffness,
                1e3,
                1e8,
                2e5,
            ),
            Var(
                "tyre.vertical_damping",
                "N s/m",
                "tyre radial damping",
                t.vertical_damping,
                0.0,
                1e5,
                100.0,
            ),
        ]
        if self.rig == "road":
            P += [
                Var(
                    "tyre.relaxation_length",
                    "m",
                    "lateral relaxation length",
                    t.relaxation_length,
                    1e-3,
                    5.0,
                    0.4,
                ),
                Var(
                    "tyre.slip_speed_floor",
                    "m/s",
                    "speed floor in the slip-angle and relaxation formulas",
                    t.slip_speed_floor,
                    1e-3,
                    10.0,
                    0.5,
                ),
                Var(
                    "tyre.rolling_resistance",
                    "1",
                    "rolling resistance coefficient (force per load)",
                    t.rolling_resistance,
                    0.0,
                    0.2,
                    0.01,
                ),
                Var("tyre.FNOMIN", "N", "Magic Formula nominal load", t.FNOMIN, 1.0, 1e5, 4e3),
                Var("tyre.PCY1", "1", "Magic Formula shape factor Cy", t.PCY1, 0.1, 3.0, 1.0),
                Var(
                    "tyre.PDY1",
                    "1",
                    "Magic Formula peak friction at nominal load (ISO sign)",
                    t.PDY1,
                    -3.0,
                    3.0,
                    1.0,
                ),
                Var(
                    "tyre.PDY2",
                    "1",
                    "Magic Formula load dependence of the peak friction",
                    t.PDY2,
                    -3.0,
                    3.0,
                    0.1,
                ),
                Var("tyre.PEY1", "1", "Magic Formula curvature Ey", t.PEY1, -10.0, 1.0, 1.0),
                Var(
                    "tyre.PEY2",
                    "1",
                    "Magic Formula load dependence of Ey",
                    t.PEY2,
                    -10.0,
                    10.0,
                    0.5,
                ),
                Var(
                    "tyre.PKY1",
                    "1",
                    "Magic Formula cornering stiffness factor (ISO sign)",
                    t.PKY1,
                    -100.0,
                    100.0,
                    10.0,
                ),
                Var(
                    "tyre.PKY2",
                    "1",
                    "Magic Formula load at peak cornering stiffness / FNOMIN",
                    t.PKY2,
                    0.05,
                    20.0,
                    2.0,
                ),
                Var(
                    "aero.drag_area",
                    "m2",
                    "drag coefficient times frontal area",
                    d.drag_area,
                    0.0,
                    10.0,
                    0.6,
                ),
                Var("aero.air_density", "kg/m3", "air density", d.air_density, 0.0, 2.0, 1.2),
                Var(
                    "steering.rack_wn",
                    "rad/s",
                    "steering actuator natural frequency",
                    d.rack_wn,
                    0.1,
                    1e3,
                    40.0,
                ),
                Var(
                    "steering.rack_zeta",
                    "1",
                    "steering actuator damping ratio",
                    d.rack_zeta,
                    0.05,
                    10.0,
                    1.0,
                ),
                Var(
                    "v0",
                    "m/s",
                    "initial forward speed (steady straight-line start)",
                    d.road.initial_speed,
                    0.0,
                    70.0,
                    10.0,
                ),
            ]
            r = d.road
            P += [
                Var(
                    "road.bump_height",
                    "m",
                    "trapezoid bump height (0 = flat road)",
                    r.bump_height,
                    -0.5,
                    0.5,
                    0.1,
                ),
                Var(
                    "road.bump_start",
                    "m",
                    "x where the bump's up-slope starts",
                    r.bump_start,
                    -1e5,
                    1e5,
                    10.0,
                ),
                Var(
                    "road.bump_length",
                    "m",
                    "bump length, slopes included",
                    r.bump_length,
                    0.01,
                    100.0,
                    3.0,
                ),
                Var(
                    "road.bump_slope_length",
                    "m",
                    "length of each bump slope",
                    r.bump_slope_length,
                    0.005,
                    50.0,
                    1.0,
                ),
                Var(
                    "road.bump_corner_radius",
                    "m",
                    "rounding of the bump corners (C1 profile)",
                    r.bump_corner_radius,
                    1e-4,
                    1.0,
                    0.05,
                ),
            ]
            P += [
                Var(
                    f"road.table_h[{k}]",
                    "m",
                    f"road height at x = {r.table_start + k * r.table_spacing:g} m "
                    "(cubic-spline table)",
                    0.0,
                    -1.0,
                    1.0,
                    0.01,
                )
                for k in range(self.n_table)
            ]
        return P

    def _states(self):
        coords = list(_CHASSIS_COORDS[self.rig]) + [f"travel_{c}" for c in CORNERS]
        units = [_COORD_UNITS.get(k, "m") for k in coords]
        S = [
            Var(k, u, f"independent coordinate {k}", nominal=(0.1 if u == "m" else 0.02))
            for k, u in zip(coords, units)
        ]
        S += [
            Var(f"der_{k}", f"{u}/s", f"rate of {k}", nominal=(1.0 if u == "m" else 0.2))
            for k, u in zip(coords, units)
        ]
        if self.rig == "road":
            S[0] = Var("chassis_x", "m", "chassis CoG x (world)", nominal=10.0)
            S[1] = Var("chassis_y", "m", "chassis CoG y (world)", nominal=1.0)
            S[self.n] = Var("der_chassis_x", "m/s", "rate of chassis_x", nominal=10.0)
            S += [
                Var(
                    f"alpha_lag_{c}",
                    "rad",
                    f"lagged slip angle {c} (relaxation length)",
                    nominal=0.02,
                )
                for c in CORNERS
            ]
            S += [
                Var("rack_pos", "m", "steering rack travel", nominal=0.01),
                Var("rack_vel", "m/s", "steering rack velocity", nominal=0.05),
            ]
        return S

    def _inputs(self):
        U = [
            Var(
                f"F_susp_{c}",
                "N",
                f"suspension cylinder/damper axial force {c}, positive pushes the mounts apart",
                0.0,
                -1e6,
                1e6,
                1e3,
            )
            for c in CORNERS
        ]
        U += [
            Var(
                f"z_road_{c}",
                "m",
                f"{'post' if self.rig == 'poster' else 'road'} height under wheel {c}",
                0.0,
                -1.0,
                1.0,
                0.01,
            )
            for c in CORNERS
        ]
        if self.rig == "road":
            lim = abs(self.steer_gain) * self.data.max_rack_travel
            U += [
                Var(
                    "steer",
                    "rad",
                    "commanded mean front road-wheel angle (positive = left)",
                    0.0,
                    -lim,
                    lim,
                    0.05,
                ),
                Var(
                    "F_drive",
                    "N",
                    "total drive force, shared by the front wheels",
                    0.0,
                    -2e4,
                    2e4,
                    300.0,
                ),
            ]
        return U

    def _outputs(self):
        Y = [
            Var(
                "z_body",
                "m",
                "chassis CoG vertical displacement from static equilibrium",
                nominal=0.01,
            ),
            Var(
                "roll",
                "rad",
                "chassis roll angle from equilibrium (ISO: right side down positive)",
                nominal=0.01,
            ),
            Var(
                "pitch",
                "rad",
                "chassis pitch angle from equilibrium (ISO: nose down positive)",
                nominal=0.01,
            ),
            Var("az_body", "m/s2", "chassis CoG vertical acceleration (world)", nominal=1.0),
            Var("roll_rate", "rad/s", "rate of the chassis roll angle", nominal=0.1),
            Var("pitch_rate", "rad/s", "rate of the chassis pitch angle", nominal=0.1),
        ]
        Y += [
            Var(
                f"az_corner_{c}",
                "m/s2",
                f"absolute vertical acceleration of the body at the suspension top mount {c} "
                "(world z, gravity excluded: a production body accelerometer)",
                nominal=1.0,
            )
            for c in CORNERS
        ]
        Y += [
            Var(
                f"az_wheel_{c}",
                "m/s2",
                f"absolute vertical acceleration of the wheel centre {c} (world z)",
                nominal=5.0,
            )
            for c in CORNERS
        ]
        Y += [
            Var(f"stroke_{c}", "m", f"cylinder/damper extension Z {c}", nominal=0.05)
            for c in CORNERS
        ]
        Y += [
            Var(f"stroke_vel_{c}", "m/s", f"cylinder/damper extension rate {c}", nominal=0.1)
            for c in CORNERS
        ]
        Y += [
            Var(f"F_susp_{c}", "N", f"cylinder/damper axial force {c}", nominal=1e3)
            for c in CORNERS
        ]
        Y += [
            Var(f"Fz_tyre_{c}", "N", f"tyre vertical (normal) force {c}", nominal=4e3)
            for c in CORNERS
        ]
        if self.rig == "road":
            Y += [
                Var("x_body", "m", "chassis CoG x (world)", nominal=10.0),
                Var("y_body", "m", "chassis CoG y (world)", nominal=1.0),
                Var("yaw", "rad", "chassis yaw angle", nominal=0.1),
                Var("yaw_rate", "rad/s", "rate of the chassis yaw angle", nominal=0.1),
                Var("vx", "m/s", "forward speed of the CoG (heading frame)", nominal=10.0),
                Var(
                    "ay_body",
                    "m/s2",
                    "lateral acceleration of the CoG (heading frame)",
                    nominal=1.0,
                ),
            ]
            Y += [
                Var(
                    f"alpha_{c}",
                    "rad",
                    f"tyre slip angle {c} (contact-point velocity)",
                    nominal=0.02,
                )
                for c in CORNERS
            ]
            Y += [Var(f"Fy_tyre_{c}", "N", f"tyre lateral force {c}", nominal=1e3) for c in CORNERS]
            Y += [
                Var(
                    "delta_fl",
                    "rad",
                    "road-wheel steer angle front left (relative to chassis)",
                    nominal=0.05,
                ),
                Var(
                    "delta_fr",
                    "rad",
                    "road-wheel steer angle front right (relative to chassis)",
                    nominal=0.05,
                ),
            ]
        return Y

    # -- graph ---------------------------------------------------------------------------------
    def _p(self, p, name):
        return p[self.p_index[name]]

    def _corner_prm(self, p, corner):
        axle = "front" if corner[0] == "f" else "rear"
        vals = []
        for k in CORNER_PRM:
            if k == "gravity":
                vals.append(self._p(p, "gravity"))
            elif k in ("unloaded_radius", "vertical_stiffness", "vertical_damping"):
                vals.append(self._p(p, f"tyre.{k}"))
            else:
                vals.append(self._p(p, f"{axle}.{k}"))
        if self.rig == "road":
            vals += [self._p(p, f"tyre.{k}") for k in ROAD_TYRE_PRM]
        return ca.vertcat(*vals)

    def _road_prm(self, p):
        if self.rig != "road":
            return ca.DM.zeros(0)
        vals = [self._p(p, f"road.{k}") for k in ROAD_PRM]
        vals += [self._p(p, f"road.table_h[{k}]") for k in range(self.n_table)]
        return ca.vertcat(*vals)

    def graph(self, x, u, p, ref=None):
        """Model graph on MX (or DM) vectors; see :meth:`CarModel.symbolic`."""
        n, nc = self.n, self.nc
        q = x[:n]
        qd = x[n : 2 * n]
        qc, qcd = q[:nc], qd[:nc]
        travels, traveld = q[nc:], qd[nc:]
        U = {v.name: u[i] for i, v in enumerate(self.inputs)}
        if self.rig == "road":
            alpha_r = x[2 * n : 2 * n + 4]
            s, sd = x[2 * n + 4], x[2 * n + 5]
            wn, zeta = self._p(p, "steering.rack_wn"), self._p(p, "steering.rack_zeta")
            s_cmd = U["steer"] / self.steer_gain
            sdd = wn**2 * (s_cmd - s) - 2 * zeta * wn * sd
            F_long = 0.5 * U["F_drive"]
        else:
            alpha_r = ca.DM.zeros(4)
            s = sd = sdd = 0
            F_long = 0
        road = self._road_prm(p)
        blocks, cys, alpha_dots, vs = [], [], [], []
        for i, c in enumerate(CORNERS):
            geom = ca.DM(self.geoms[c])
            v = self.kin.solve(travels[i], s, geom, ca.DM(self.guess_C[c]))
            vs.append(v)
            inp = ca.vertcat(U[f"F_susp_{c}"], U[f"z_road_{c}"], F_long if c[0] == "f" else 0)
            M_b, Q_b, ad, yc = self.cf.dyn(
                qc,
                qcd,
                travels[i],
                traveld[i],
                v,
                ca.vertcat(s, sd, sdd),
                geom,
                ca.DM(self.pre[c]),
                self._corner_prm(p, c),
                inp,
                alpha_r[i],
                road,
            )
            blocks.append((M_b, Q_b))
            cys.append(yc)
            alpha_dots.append(ad)
        chassis_prm = ca.vertcat(*[self._p(p, k) for k in self._chassis_prm_names()])
        blk_args = []
        for M_b, Q_b in blocks:
            blk_args += [M_b, Q_b]
        udd = self.eom(qc, qcd, travels, chassis_prm, *blk_args)
        M = self.eom_M(qc, qcd, travels, chassis_prm, *blk_args)
        xdot = [qd, udd]
        if self.rig == "road":
            xdot += [ca.vertcat(*alpha_dots), sd, sdd]
        xdot = ca.vertcat(*xdot)
        corner_y = ca.horzcat(*cys).T  # (4, 7)
        out = {"xdot": xdot, "udd": udd, "corner_y": corner_y, "M": M}
        if ref is not None:
            rack = ca.vertcat(s, sd, sdd)
            az = [
                self.accel(
                    qc, qcd, udd[:nc], travels[i], traveld[i], udd[nc + i], vs[i], rack,
                    ca.DM(self.geoms[c]), ca.DM(self.pre[c]),
                )
                for i, c in enumerate(CORNERS)
            ]
            expr = self._outputs_expr(q, qd, udd, corner_y, U, ref, az)
            out["y"] = ca.vertcat(*[expr[v.name] for v in self.outputs])
        return out

    def _chassis_prm_names(self):
        names = [
            "gravity",
            "chassis.mass",
            "chassis.Ixx",
            "chassis.Iyy",
            "chassis.Izz",
            "front.arb_rate",
            "rear.arb_rate",
        ]
        if self.rig == "road":
            names += ["aero.drag_area", "aero.air_density"]
        return names

    def _build_eom(self):
        """SX functions assembling M and Q from the chassis and four corner blocks, and solving."""
        nc, n = self.nc, self.n
        qc = ca.SX.sym("qc", nc)
        qcd = ca.SX.sym("qcd", nc)
        travels = ca.SX.sym("travels", 4)
        names = self._chassis_prm_names()
        cp = ca.SX.sym("cp", len(names))
        C = {k: cp[i] for i, k in enumerate(names)}
        kin = Kinematics(qc, qcd, ca.SX.eye(nc))
        r_c, R_c = chassis_pose(self.rig, qc)
        m = C["chassis.mass"]
        I = ca.diag(ca.vertcat(C["chassis.Ixx"], C["chassis.Iyy"], C["chassis.Izz"]))
        force = ca.vertcat(0, 0, -m * C["gravity"])
        if self.rig == "road":
            vcog = qcd[:3]
            speed = ca.sqrt(vcog[0] ** 2 + vcog[1] ** 2 + 1e-6)
            drag = -0.5 * C["aero.air_density"] * C["aero.drag_area"] * speed
            force = force + ca.vertcat(drag * vcog[0], drag * vcog[1], 0)
        kin.add_body(m, I, r_c, R_c, force=force)
        M = ca.SX.zeros(n, n)
        Q = ca.SX.zeros(n)
        M[:nc, :nc] = kin.M
        Q[:nc] = kin.Q
        blk = []
        for i in range(4):
            Mb = ca.SX.sym(f"M_{CORNERS[i]}", nc + 1, nc + 1)
            Qb = ca.SX.sym(f"Q_{CORNERS[i]}", nc + 1)
            blk += [Mb, Qb]
            idx = list(range(nc)) + [nc + i]
            for a, ia in enumerate(idx):
                Q[ia] += Qb[a]
                for b, ib in enumerate(idx):
                    M[ia, ib] += Mb[a, b]
        # anti-roll bars: V = 1/2 k (t_left - t_right)^2 per axle
        for axle, (il, ir) in (("front.arb_rate", (0, 1)), ("rear.arb_rate", (2, 3))):
            dt = travels[il] - travels[ir]
            Q[nc + il] -= C[axle] * dt
            Q[nc + ir] += C[axle] * dt
        udd = cholesky_solve(M, Q)
        ins = [qc, qcd, travels, cp] + blk
        in_names = ["qc", "qcd", "travels", "chassis_prm"] + [
            f"{k}_{c}" for c in CORNERS for k in ("M", "Q")
        ]
        self.eom = ca.Function("car_eom", ins, ca.cse([udd]), in_names, ["udd"], FUNCTION_OPTS)
        self.eom_M = ca.Function("car_mass", ins, [M], in_names, ["M"])
        # chassis energy for the energy function
        v_c = qcd[:3] if self.rig == "road" else ca.vertcat(0, 0, qcd[0])
        omega, _, _ = kin.rotation(R_c)
        T = 0.5 * m * ca.dot(v_c, v_c) + 0.5 * ca.dot(omega, I @ omega)
        V = m * C["gravity"] * r_c[2]
        for axle, (il, ir) in (("front.arb_rate", (0, 1)), ("rear.arb_rate", (2, 3))):
            V += 0.5 * C[axle] * (travels[il] - travels[ir]) ** 2
        self.chassis_energy = ca.Function("chassis_energy", [qc, qcd, travels, cp], [T, V])

    def _outputs_expr(self, q, qd, udd, cy, U, ref, az) -> dict:
        """Output name -> expression (``cy``: corner outputs, ``az``: corner accelerations)."""
        k = {nm: i for i, nm in enumerate(_CHASSIS_COORDS[self.rig])}
        y = {
            "z_body": q[k["chassis_z"]] - ref[0],
            "roll": q[k["chassis_roll"]] - ref[2],
            "pitch": q[k["chassis_pitch"]] - ref[1],
            "az_body": udd[k["chassis_z"]],
            "roll_rate": qd[k["chassis_roll"]],
            "pitch_rate": qd[k["chassis_pitch"]],
        }
        for i, c in enumerate(CORNERS):
            y[f"stroke_{c}"] = cy[i, 0]
            y[f"stroke_vel_{c}"] = cy[i, 1]
            y[f"F_susp_{c}"] = U[f"F_susp_{c}"]
            y[f"Fz_tyre_{c}"] = cy[i, 2]
            y[f"az_corner_{c}"] = az[i][0]
            y[f"az_wheel_{c}"] = az[i][1]
        if self.rig == "road":
            psi = q[k["chassis_yaw"]]
            ax, ay = udd[0], udd[1]
            y["x_body"] = q[0]
            y["y_body"] = q[1]
            y["yaw"] = psi
            y["yaw_rate"] = qd[k["chassis_yaw"]]
            y["vx"] = ca.cos(psi) * qd[0] + ca.sin(psi) * qd[1]
            y["ay_body"] = -ca.sin(psi) * ax + ca.cos(psi) * ay
            for i, c in enumerate(CORNERS):
                y[f"alpha_{c}"] = cy[i, 4]
                y[f"Fy_tyre_{c}"] = cy[i, 3]
            y["delta_fl"] = cy[0, 5]
            y["delta_fr"] = cy[1, 5]
        return y

    def _functions(self):
        m = self.model
        nx, nu, npar = len(self.states), len(self.inputs), len(self.params)
        x = ca.MX.sym("x", nx)
        u = ca.MX.sym("u", nu)
        p = ca.MX.sym("p", npar)
        ref = ca.MX.sym("ref", 3)
        g = self.graph(x, u, p, ref)
        m.ode = ca.Function("car_ode", [x, u, p], [g["xdot"]], ["x", "u", "p"], ["xdot"])
        m.y = ca.Function("car_y", [x, u, p, ref], [g["y"]], ["x", "u", "p", "ref"], ["y"])
        m.mass_matrix = ca.Function("car_M", [x, u, p], [g["M"]], ["x", "u", "p"], ["M"])
        m.accelerations = ca.Function("car_udd", [x, u, p], [g["udd"]], ["x", "u", "p"], ["udd"])
        m.corner_outputs = ca.Function(
            "car_corner_y", [x, u, p], [g["corner_y"]], ["x", "u", "p"], ["corner_y"]
        )
        # energy
        n, nc = self.n, self.nc
        q, qd = x[:n], x[n : 2 * n]
        Tc, Vc = self.chassis_energy(
            q[:nc], qd[:nc], q[nc:], ca.vertcat(*[self._p(p, k) for k in self._chassis_prm_names()])
        )
        T, V = Tc, Vc
        U = {v.name: u[i] for i, v in enumerate(self.inputs)}
        s = x[2 * n + 4] if self.rig == "road" else 0
        sd = x[2 * n + 5] if self.rig == "road" else 0
        for i, c in enumerate(CORNERS):
            geom = ca.DM(self.geoms[c])
            v = self.kin.solve(q[nc + i], s, geom, ca.DM(self.guess_C[c]))
            inp = ca.vertcat(U[f"F_susp_{c}"], U[f"z_road_{c}"], 0)
            Ti, Vi = self.cf.energy(
                q[:nc],
                qd[:nc],
                q[nc + i],
                qd[nc + i],
                v,
                ca.vertcat(s, sd, 0),
                geom,
                ca.DM(self.pre[c]),
                self._corner_prm(p, c),
                inp,
                0,
                self._road_prm(p),
            )
            T += Ti
            V += Vi
        m.energy = ca.Function("car_energy", [x, u, p], [T, V], ["x", "u", "p"], ["T", "V"])
        m.design_q = self.design_q()

    def design_q(self):
        q = np.zeros(self.n)
        names = _CHASSIS_COORDS[self.rig]
        q[names.index("chassis_z")] = self.data.cog_height
        return q

    # -- preloads and equilibrium ----------------------------------------------------------------
    def _set_preloads(self, static_force):
        """Spring preloads that make the design pose the static equilibrium (design masses)."""
        nx = len(self.states)
        x = np.zeros(nx)
        x[: self.n] = self.design_q()
        u = np.array([v.start for v in self.inputs], float)
        for i, c in enumerate(CORNERS):
            u[i] = static_force["front" if c[0] == "f" else "rear"]
        p = np.array([v.start for v in self.params], float)
        xs, us, ps = ca.MX.sym("x", nx), ca.MX.sym("u", len(u)), ca.MX.sym("p", len(p))
        Q_fun = ca.Function("Q", [xs, us, ps], [self._generalized_forces(xs, us, ps)])
        for axle in ("front", "rear"):
            k = self.p_index[f"{axle}.spring_preload"]
            i_c = self.nc + (0 if axle == "front" else 2)
            p0 = p.copy()
            p0[k] = 0.0
            q0 = float(Q_fun(x, u, p0)[i_c])
            p1 = p0.copy()
            p1[k] = 1.0
            q1 = float(Q_fun(x, u, p1)[i_c])
            preload = -q0 / (q1 - q0)
            p[k] = preload
            self.params[k] = self.params[k].with_start(preload)
        self.model.params = self.params

    def _generalized_forces(self, x, u, p):
        """Q (n,) of M udd = Q, for the preload computation."""
        g = self.graph(x, u, p)
        return g["M"] @ g["udd"]

    def equilibrium_function(self, plugin="fast_newton", name="car_equilibrium"):
        n, nc = self.n, self.nc
        nx, nu, npar = len(self.states), len(self.inputs), len(self.params)
        u = ca.MX.sym("u", nu)
        p = ca.MX.sym("p", npar)
        names = _CHASSIS_COORDS[self.rig]
        if self.rig == "poster":
            nw = n
        else:
            nw = 3 + 4 + 4 + 1  # z pitch roll, travels (4), alpha_lag (4), F_drive (1)
        w = ca.MX.sym("w", nw)
        x = ca.MX.zeros(nx)
        if self.rig == "poster":
            x = ca.vertcat(w, ca.MX.zeros(n))
            u_eff = u
            res_idx = list(range(n))
        else:
            k = {nm: i for i, nm in enumerate(names)}
            q = ca.MX.zeros(n)
            q[k["chassis_z"]] = w[0]
            q[k["chassis_pitch"]] = w[1]
            q[k["chassis_roll"]] = w[2]
            q[nc:] = w[3:7]
            qd = ca.MX.zeros(n)
            qd[0] = self._p(p, "v0")
            U = {v.name: i for i, v in enumerate(self.inputs)}
            s_cmd = u[U["steer"]] / self.steer_gain
            x = ca.vertcat(q, qd, w[7:11], s_cmd, 0)
            u_eff = ca.vertcat(u[: U["F_drive"]], w[11], u[U["F_drive"] + 1 :])
            res_idx = [
                k["chassis_x"],
                k["chassis_z"],
                k["chassis_pitch"],
                k["chassis_roll"],
            ] + list(range(nc, n))
        g = self.graph(x, u_eff, p)
        res = ca.vertcat(*[g["udd"][i] for i in res_idx])
        unsolved = ca.MX(0, 1)
        if self.rig == "road":
            res = ca.vertcat(res, g["xdot"][2 * n : 2 * n + 4])
            # lateral and yaw accelerations are not unknowns of the straight-line steady state
            # (a symmetric car has none), but they are reported: a left-right road height
            # difference, an asymmetric parameter set or a steer input admit no steady
            # straight-line motion, and the residual then says so
            k = {nm: i for i, nm in enumerate(names)}
            unsolved = ca.vertcat(g["udd"][k["chassis_y"]], g["udd"][k["chassis_yaw"]])
        f_res = ca.Function(f"{name}_res", [w, ca.vertcat(u, p)], [res])
        f_unsolved = ca.Function(f"{name}_unsolved", [w, ca.vertcat(u, p)], [unsolved])
        opts = {"abstol": EQ_ABSTOL, "max_iter": EQ_MAX_ITER}
        if plugin == "fast_newton":
            opts["abstolStep"] = 1e-14
        else:
            opts = {"abstol": EQ_ABSTOL, "max_iter": EQ_MAX_ITER, "error_on_fail": False}
        rf = ca.rootfinder(f"{name}_newton", plugin, f_res, opts)
        # Continuation in the post/road heights: from the design guess (level ground) plain
        # Newton diverges for uneven posts (e.g. 0, -8, -21.5, 0 mm: the soft warp mode lets the
        # first step pitch the body by 0.8 rad); solving for a fraction of the heights first
        # and starting each stage from the previous root keeps every step small.
        iz = [i for i, v in enumerate(self.inputs) if v.name.startswith("z_road_")]
        w_sol = self._equilibrium_guess(p)
        for k in range(1, EQ_CONTINUATION_STAGES + 1):
            u_k = ca.vertcat(*[u[i] * (k / EQ_CONTINUATION_STAGES) if i in iz else u[i]
                               for i in range(nu)])
            w_sol = rf(w_sol, ca.vertcat(u_k, p))
        res_sol = ca.vertcat(f_res(w_sol, ca.vertcat(u, p)), f_unsolved(w_sol, ca.vertcat(u, p)))
        x_sol = ca.substitute(x, w, w_sol)
        F_eq = w_sol[-1] if self.rig == "road" else ca.MX(0)
        return ca.Function(
            name,
            [u, p],
            [x_sol, F_eq, ca.norm_inf(res_sol)],
            ["u", "p"],
            ["x_eq", "F_drive_eq", "res"],
        )

    def _equilibrium_guess(self, p):
        if self.rig == "poster":
            return ca.DM(self.design_q())
        w0 = np.zeros(3 + 4 + 4 + 1)
        w0[0] = self.data.cog_height
        w0[-1] = 0.01 * self.data.total_mass * self.data.gravity  # rolling resistance
        return ca.DM(w0)
