"""The linear design model of semi-active ride control: the car, the circuit's gas stiffness, a
linear passive damping at the softest setting, and the controllable force ``F_act_*``.

Why not the plant's own linearisation at rest: the valve force goes as c(I) times the flow, so
its input matrix in the currents is exactly zero at rest, and at rest the check valves' cracking
region makes the small-signal damping huge and current-independent (the valves look locked for
micrometre motions). A ride controller works at stroke rates of centimetres per second, where the
valves act as dampers whose rate the current sets. The design model therefore keeps the exact
multibody linearisation of the car (:attr:`Plant.car`, same parameters and equilibrium as the
FMU) and replaces the circuit by what governs body motion at those rates:

* the **quasi-static circuit stiffness** ``K_h`` (4 x 4, per cylinder stroke): every chamber of
  a sub-circuit at the accumulator's pressure, the accumulator an adiabatic gas spring
  ``kappa = gamma p_static / V_gas`` (roll stiff, bounce soft, wrap free: paper section 2);
* the **oil-column inertia** ``M_line`` (4 x 4) in the strokes: the oil in the chamber and
  accumulator lines moves with the pistons, a mass ``rho l A_chamber^2 / A_line`` per line in
  the stroke coordinate (5.3 kg on the calibrated data, 64 kg on the former short-bore, long
  lines: it couples body and wheel above a few hertz); the
  accumulator line of a junction carries the flows of both cylinders whose chambers meet there
  (front and rear of a side), so it couples them (:func:`line_inertia_matrix`). Without that
  coupling (``line_coupling=False``, the diagonal ``m_line`` alone) the class C road's Wk RMS at
  0.3 A came out 20 % below the FMU's; with it within 2.3 % at 0.3-1.6 A
  (:mod:`h2plant.control.reduced_plant`);
* a **linear damping** ``c_min`` per cylinder: the secant of the valve map at the softest current
  and the design stroke rate ``v_ref`` (:class:`~h2plant.control.valve_map.ValveForceMap`);
* the design input ``F_act_*`` [N], the force the controller adds in parallel; a semi-active
  controller realises ``-c_min Zdot + F_act`` through the valves where it is dissipative.

For the reference car (independent dampers and anti-roll bars) ``K_h = 0`` and ``c_min`` is the
damper's secant rate. Road states ``z_road_*`` are appended as disturbance states
``dz/dt = -a z + w`` (``w`` white road velocity, the ISO 8608 ``w = 2`` spectrum, ``a`` a small
leak so that the model is stabilisable).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..vehicle import CORNERS

ROAD_LEAK = 2 * np.pi * 0.05  # [rad/s] leak of the road-height disturbance states


@dataclass
class DesignModel:
    """``dx/dt = A x + B F_act + G w``, ``y = C x + D F_act`` (deviations from equilibrium).

    States: the car's (names from the plant) then ``z_road_*``. Outputs: ``names_y``.
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    K_h: np.ndarray  # (4, 4) circuit stiffness [N/m], F = -K_h dZ
    m_line: np.ndarray  # (4,) oil-column inertia in the stroke coordinate [kg] (diagonal)
    c_min: np.ndarray  # (4,) linear passive damping [N s/m]
    M_line: np.ndarray  # (4, 4) oil-column inertia matrix in the strokes [kg]
    motion_ratio: np.ndarray  # (4,) dZ / d(travel) at the design pose
    mounts: np.ndarray  # (4, 3) upper mount positions, chassis frame, from the CoG [m]
    static_tyre_load: np.ndarray  # (4,) [N]
    y_eq: np.ndarray | None = None  # (len(outputs),) the outputs at the equilibrium [SI]

    def ss(self, outputs=None):
        """python-control StateSpace from ``[F_act_*, w_*]`` to the chosen outputs."""
        import control

        names = list(outputs or self.outputs)
        for n in names:
            if n not in self.outputs:
                raise ValueError(f"output {n!r}: not an output of the design model (e.g. "
                                 f"{', '.join(self.outputs[:6])}, ...)")
            if names.count(n) > 1:
                raise ValueError(f"output {n!r} is given twice")
        idx = [self.outputs.index(n) for n in names]
        B = np.hstack([self.B, self.G])
        D = np.hstack([self.D[idx], np.zeros((len(idx), self.G.shape[1]))])
        return control.ss(self.A, B, self.C[idx], D, states=self.states,
                          inputs=self.inputs + [f"w_{c}" for c in CORNERS],
                          outputs=[self.outputs[i] for i in idx], name="design_model")


def circuit_stiffness(circuit, params=None) -> np.ndarray:
    """``K_h`` (4 x 4) [N/m]: ``dF_i = -K_h[i, j] dZ_j`` with the oil of each sub-circuit shared
    by its chambers at the accumulator's pressure (adiabatic gas, oil incompressible)."""
    P = dict(zip([v.name for v in circuit.params], np.array(circuit.p0, float)))
    P.update(params or {})
    A_comp = np.pi * P["cylinder.bore"] ** 2 / 4
    A_reb = A_comp - np.pi * P["cylinder.rod_diameter"] ** 2 / 4
    ps, gamma = P["circuit.p_static"], P["accumulator.gamma"]
    V_gas = P["accumulator.V0"] * (P["accumulator.p0"] / ps) ** (1 / gamma)
    kappa = gamma * ps / V_gas  # [Pa/m3]
    circuit_of = {}
    for cname, nodes in circuit.circuits.items():
        for n in nodes:
            circuit_of[n] = cname
    names = sorted(set(circuit_of.values()))
    # oil pushed into each accumulator per unit stroke of each cylinder
    E = np.zeros((len(names), 4))
    for j, c in enumerate(CORNERS):
        E[names.index(circuit_of[f"reb_{c}"]), j] += A_reb  # extension empties the rebound side
        E[names.index(circuit_of[f"comp_{c}"]), j] -= A_comp
    dp_dZ = kappa * E  # (n_circuits, 4)
    dF_dZ = np.zeros((4, 4))
    for i, c in enumerate(CORNERS):
        dF_dZ[i] = (A_comp * dp_dZ[names.index(circuit_of[f"comp_{c}"])]
                    - A_reb * dp_dZ[names.index(circuit_of[f"reb_{c}"])])
    return -dF_dZ


def line_inertia(circuit, params=None) -> np.ndarray:
    """Oil-column inertia [kg] of each cylinder's lines in its stroke coordinate: for each
    chamber, ``rho l A_chamber^2 / A_line`` of its chamber line and of the accumulator line
    (whose other chamber is taken at rest)."""
    P = dict(zip([v.name for v in circuit.params], np.array(circuit.p0, float)))
    P.update(params or {})
    A_comp = np.pi * P["cylinder.bore"] ** 2 / 4
    A_reb = A_comp - np.pi * P["cylinder.rod_diameter"] ** 2 / 4
    rho = P[f"{circuit.netlist.fluid.name}.density"]
    m = 0.0
    for line in ("chamber_line", "accumulator_line"):
        A_line = np.pi * P[f"{line}.bore"] ** 2 / 4
        m += rho * P[f"{line}.length"] * (A_comp**2 + A_reb**2) / A_line
    return np.full(4, m)


def line_inertia_matrix(circuit, params=None) -> np.ndarray:
    """Oil-column inertia matrix ``M_line`` (4 x 4) [kg] in the cylinder strokes, from the
    netlist: the kinetic energy of the oil in every line, ``1/2 L_h q^2`` with ``L_h = rho l / A``
    (paper eq. 16-17) and ``q`` the line's flow at quasi-static chambers (oil incompressible).

    A chamber line carries its chamber's displacement flow (``-A_reb Zdot`` into a rebound
    chamber, ``+A_comp Zdot`` into a compression chamber); a junction's line to a volume
    (accumulator) carries the sum of its chamber lines' flows (eq. 24). So the accumulator lines
    couple the two cylinders whose chambers share a junction (front and rear on one side in
    the Kinetic H2 circuit): ``M_line = sum_lines L_h q q^T`` with ``q`` the flow per unit
    stroke rate. Its diagonal is :func:`line_inertia`.
    """
    P = dict(zip([v.name for v in circuit.params], np.array(circuit.p0, float)))
    P.update(params or {})
    nl = circuit.netlist
    rho = P[f"{nl.fluid.name}.density"]
    corner = {c: i for i, c in enumerate(CORNERS)}
    chamber = {}  # node -> (corner index, displaced flow into the chamber per unit stroke rate)
    for cyl in nl.cylinders:
        name = cyl.component.name
        A_comp = np.pi * P[f"{name}.bore"] ** 2 / 4
        A_reb = A_comp - np.pi * P[f"{name}.rod_diameter"] ** 2 / 4
        chamber[cyl.reb_node] = (corner[cyl.name], -A_reb)
        chamber[cyl.comp_node] = (corner[cyl.name], A_comp)

    def inertance(branch):
        L = 0.0
        for e in branch.elements:
            comp = e.component
            if getattr(comp, "kind", "") == "line":
                L += rho * P[f"{comp.name}.length"] / (np.pi * P[f"{comp.name}.bore"] ** 2 / 4)
        return L

    q_junction = {j: np.zeros(4) for j in nl.junctions}  # flow out of the junction to chambers
    M = np.zeros((4, 4))
    for b in nl.branches:
        ends = [n for n in (b.a, b.c) if n in chamber]
        if ends:
            k, a = chamber[ends[0]]
            q = np.zeros(4)
            q[k] = a
            other = b.c if ends[0] == b.a else b.a
            if other in q_junction:
                q_junction[other] += q
            M += inertance(b) * np.outer(q, q)
    for b in nl.branches:
        if b.a in chamber or b.c in chamber:
            continue
        j = [n for n in (b.a, b.c) if n in q_junction]
        if len(j) != 1:
            raise ValueError(f"{circuit.name}: branch {b.name!r} joins {b.a!r} and {b.c!r}: "
                             "expected a line between one junction and a volume")
        q = q_junction[j[0]]  # the junction's other branch carries the chamber lines' sum
        M += inertance(b) * np.outer(q, q)
    return M


def design_model(variant: str = "H2Poster", *, v_ref: float = 0.1, current: float = 0.3,
                 params: dict | None = None, line_coupling: bool = True) -> DesignModel:
    """Build the design model of a poster variant (``"H2Poster"`` or ``"RefPoster"``).

    Parameters
    ----------
    variant : plant variant; the road variants' ride design uses the poster model.
    v_ref : stroke rate [m/s] of the secant damping ``c_min``.
    current : valve current [A] of ``c_min`` (H2; default the softest, 0.3 A).
    params : plant parameter overrides (name -> SI value).
    line_coupling : keep the accumulator lines' coupling of front and rear in ``M_line``
        (False: each cylinder with its own lines only, the model before that was added).
    """
    from ..plant import variant as get_variant
    from .valve_map import I_MAX, I_MIN, ValveForceMap

    if variant not in ("H2Poster", "RefPoster"):
        raise ValueError(f"variant = {variant!r}: expected 'H2Poster' or 'RefPoster' (the ride "
                         "design model is built on the poster rig)")
    if not (np.isfinite(v_ref) and 1e-3 <= v_ref <= 2.0):
        raise ValueError(f"v_ref = {v_ref!r}: expected a stroke rate in [0.001, 2] m/s")
    if not (I_MIN <= current <= I_MAX):
        raise ValueError(f"current = {current!r}: expected a valve current in "
                         f"[{I_MIN}, {I_MAX}] A")
    plant = get_variant(variant)
    car, circuit, spec = plant.car, plant.circuit, plant.spec
    params = dict(params or {})
    unknown = [k for k in params if k not in [v.name for v in spec.params]]
    if unknown:
        raise ValueError(f"params: {unknown[0]!r} is not a parameter of {variant}")
    hyd_params = {k: v for k, v in params.items() if k in [p.name for p in circuit.params]}
    p_car = np.array(car.p0, float)
    cnames = [v.name for v in car.params]
    for k, val in params.items():
        if k in cnames:
            p_car[cnames.index(k)] = val
    F_static = np.asarray(circuit.static_force(), float).ravel()
    u_car = np.array(car.u0, float)
    unames = [v.name for v in car.inputs]
    for i, c in enumerate(CORNERS):
        u_car[unames.index(f"F_susp_{c}")] = F_static[i]
    x_eq = car.equilibrium(u_car, p_car)
    ref = car.reference(x_eq)
    xs, us = ca.MX.sym("x", len(x_eq)), ca.MX.sym("u", len(u_car))
    f = car.ode(xs, us, p_car)
    y = car.y(xs, us, p_car, ref)
    J = ca.Function("J", [xs, us], [ca.jacobian(f, xs), ca.jacobian(f, us),
                                    ca.jacobian(y, xs), ca.jacobian(y, us)])
    Ac, Bc, Cc, Dc = (np.array(M) for M in J(x_eq, u_car))
    yn = car.y_names
    iF = [unames.index(f"F_susp_{c}") for c in CORNERS]
    iR = [unames.index(f"z_road_{c}") for c in CORNERS]
    iZ = [yn.index(f"stroke_{c}") for c in CORNERS]
    iZd = [yn.index(f"stroke_vel_{c}") for c in CORNERS]
    CZ, CZd = Cc[iZ], Cc[iZd]
    if np.abs(Dc[np.ix_(iZ + iZd, iF + iR)]).max() > 0:
        raise RuntimeError("strokes depend directly on the inputs: not a mechanical model")
    if plant.suspension == "h2":
        K_h = circuit_stiffness(circuit, hyd_params)
        M_line = line_inertia_matrix(circuit, hyd_params)
        if not line_coupling:
            M_line = np.diag(np.diag(M_line))
        vmap = ValveForceMap(circuit, hyd_params)
        c_min = np.full(4, -float(vmap.force(v_ref, current)) / v_ref)
    else:
        K_h = np.zeros((4, 4))
        M_line = np.zeros((4, 4))
        F0 = np.asarray(circuit.static_force(), float).ravel()
        c_min = np.array([-(circuit.steady_state({c: v_ref})[1][i] - F0[i]) / v_ref
                          for i, c in enumerate(CORNERS)])
    # F_susp = -K_h Z - c_min Zdot - M_line Zddot + F_act (deviations), with
    # Zddot = CZd dx/dt = CZd (Ac x + BF F_susp + BR z_road): an algebraic loop, solved exactly
    BF, BR = Bc[:, iF], Bc[:, iR]
    K_fb = -K_h @ CZ - np.diag(c_min) @ CZd  # (4, nx)
    Mz = M_line
    S = np.linalg.inv(np.eye(4) + Mz @ CZd @ BF)
    Fx = S @ (K_fb - Mz @ CZd @ Ac)  # F_susp = Fx x + Fa F_act + Fr z_road
    Fa = S
    Fr = -S @ Mz @ CZd @ BR
    A = Ac + BF @ Fx
    B_act = BF @ Fa
    B_road = BR + BF @ Fr
    C = Cc + Dc[:, iF] @ Fx
    D_act = Dc[:, iF] @ Fa
    D_road = Dc[:, iR] + Dc[:, iF] @ Fr
    nx = A.shape[0]
    A_aug = np.block([[A, B_road], [np.zeros((4, nx)), -ROAD_LEAK * np.eye(4)]])
    B_aug = np.vstack([B_act, np.zeros((4, 4))])
    G_aug = np.vstack([np.zeros((nx, 4)), np.eye(4)])
    C_aug = np.hstack([C, D_road])
    # motion ratio dZ/d(travel) and mount geometry
    xn = car.x_names
    mr = np.array([CZ[i, xn.index(f"travel_{c}")] for i, c in enumerate(CORNERS)])
    mounts = np.array([car.data.corners[c].coil_chassis for c in CORNERS])
    y_eq = np.array(car.y(x_eq, u_car, p_car, ref)).ravel()
    Fz0 = np.array([y_eq[yn.index(f"Fz_tyre_{c}")] for c in CORNERS])
    return DesignModel(
        A=A_aug, B=B_aug, G=G_aug, C=C_aug, D=D_act,
        states=list(xn) + [f"z_road_{c}" for c in CORNERS],
        inputs=[f"F_act_{c}" for c in CORNERS], outputs=list(yn), K_h=K_h,
        m_line=np.diag(M_line).copy(), c_min=c_min, M_line=M_line,
        motion_ratio=-mr, mounts=mounts, static_tyre_load=Fz0, y_eq=y_eq,
    )
