"""The A6 car on a 4-poster rig or on the road: :func:`car` and the :class:`CarModel` it builds.

The car is built top-down: :func:`car` -> :mod:`.catalogue` (parameters) and :mod:`.assembly`
(variables, graph, equations of motion) -> :mod:`.corner` (one five-link corner block, its
forces from :mod:`.forces`) -> :mod:`h2plant.multibody`; :mod:`.equilibrium` sets the spring
preloads and builds the equilibrium solve. Chassis + four five-link corners (paper section 4).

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

from ..variables import Var, VariableSets, names
from . import equilibrium as _eq
from .assembly import CHASSIS_COORDS, REF_COORDS, CarAssembly
from .catalogue import RIGS
from .corner import CornerKinematics
from .data import CarData, load_car_data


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
    kinematics: CornerKinematics = field(default=None, repr=False)
    geometry: dict = field(default=None, repr=False)  # corner -> geometry vector (length 45)
    loop_guess: dict = field(default=None, repr=False)  # corner -> loop-closure guess (5 x 16)
    loop_pivots: dict = field(default=None, repr=False)  # corner -> static pivot order of dh/dv
    _assembly: CarAssembly = field(default=None, repr=False)

    # -- names (x_names, u_names, p_names, p0, u0 from VariableSets) --------------------------
    @property
    def y_names(self):
        return names(self.outputs)

    @property
    def n_chassis(self) -> int:
        """Number of chassis coordinates (3 poster, 6 road)."""
        return len(CHASSIS_COORDS[self.rig])

    @property
    def n_coords(self) -> int:
        return self.n_chassis + 4

    def param_index(self, name: str) -> int:
        """Position of parameter ``name`` in ``p``."""
        return self._assembly.p_index[name]

    def symbolic(self, x, u, p, ref=None):
        """Build the model graph on MX expressions: dict with ``xdot``, ``y``, ``udd``,
        ``corner_y`` (4 x 7: stroke, stroke_vel, Fz, Fy, alpha, delta, camber) and ``M``.

        ``u`` may hold expressions (the plant passes the hydraulic cylinder forces as
        ``F_susp_*``) as long as they do not depend on the corner outputs of this same call.
        """
        return self._assembly.graph(x, u, p, ref)

    def strokes(self, x, p):
        """The four suspension strokes [m] from the kinematics alone (MX or DM ``x``, ``p``):
        the values of ``corner_y[:, 0]`` of :meth:`symbolic`, without the dynamics."""
        return self._assembly.strokes(x, p)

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
        return _eq.equilibrium_function(self._assembly, plugin, name)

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
        return np.array([x_eq[names.index(k)] for k in REF_COORDS])


def car(
    rig: str = "poster",
    arb: bool = True,
    *,
    data: CarData | None = None,
    static_susp_force: dict | None = None,
    stroke_design: dict | None = None,
    kinematics: str = "table",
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
        ride height (the ``stroke_*`` outputs are Z), where the cylinder's end stop
        (``<axle>.end_stop_stiffness``) acts past Z = 0. Default: no cylinder on that axle,
        stroke_design 0 (stroke = travel of the mounts) and no end stop (its stiffness 0).
    kinematics : ``"table"`` (default, the model: the five-link kinematics tabulated at build
        time with their exact derivatives, :mod:`.kinematics_table`) or ``"closure"`` (the
        reference: the loop-closure Newton and the velocity maps in every evaluation).
    """
    if rig not in RIGS:
        raise ValueError(f"rig = {rig!r}: expected one of {', '.join(RIGS)}")
    if not isinstance(arb, bool):
        raise ValueError(f"arb = {arb!r}: expected True or False")
    data = data or load_car_data()
    static_susp_force = {"front": 0.0, "rear": 0.0, **(static_susp_force or {})}
    stroke_design = {"front": None, "rear": None, **(stroke_design or {})}
    a = CarAssembly(rig, arb, data, stroke_design, kinematics)
    preloads = _eq.spring_preloads(a, static_susp_force)
    a.params = [v.with_start(preloads[v.name]) if v.name in preloads else v for v in a.params]
    return CarModel(
        rig=rig,
        arb=arb,
        data=data,
        states=a.states,
        inputs=a.inputs,
        params=a.params,
        outputs=a.outputs,
        steer_gain=a.steer_gain,
        design_q=a.design_q(),
        kinematics=a.kin,
        geometry=a.geoms,
        loop_guess=a.guess_C,
        loop_pivots=a.pivots,
        _assembly=a,
        **a.functions(),
    )
