"""Operating points of a plant variant: the rest (static equilibrium or straight line) and the
steady turn, for :func:`h2plant.control.linear.linearize`.

``"rest"`` is the variant's own initialisation ``spec.init(u, p)``: the static equilibrium on
the 4-poster (under the given post heights ``z_road_*`` and valve currents), the steady straight
line at ``v0`` on the road (``"straight"`` is a synonym there). ``"turn"`` (road only) is a
steady turn at lateral acceleration ``ay`` and forward speed ``vx = v0``, with ``steer`` and
``F_drive`` trimmed (:func:`operating_point`). The trim is a Gauss-Newton solve on the
non-ignorable states with every flow at 0 and the oil mass of each sub-circuit held exactly at
its straight-line value (the circuit's ``oil_mass``), continued in ``ay`` in steps of at most
1 m/s2; it is refused (RuntimeError with the residual) unless the scaled residual is below
``TRIM_TOL``. For a spec without a known circuit a PI run from the straight line (CVODES) gives
the start and carries the invariants (approximately: about 1e-4 of the oil mass).

On a flat road ``chassis_x``, ``chassis_y`` and ``chassis_yaw`` are ignorable: the dynamics are
the same at any position and heading once the world-frame velocities (``der_chassis_x/y``) are
rotated with the heading. A steady turn is therefore a relative equilibrium ``x*(t) = G(r t)
x_s`` (``G`` rotates positions and world velocities and adds to the yaw; ``r`` the yaw rate),
not an equilibrium. In deviation coordinates that co-rotate with the trim heading, ``xi = G(-r
t) dx``, the linear model is time invariant: ``A = df/dx(x_s) - r S`` with ``S`` the generator
``[[0, -1], [1, 0]]`` on the pairs ``(chassis_x, chassis_y)`` and ``(der_chassis_x,
der_chassis_y)``. The trim is stated at heading 0 and the origin; the ``x_body``/``y_body``
output rows are then deviations in that co-rotating frame. On the straight line ``r = 0``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .invariants import invariant_basis
from .plant_functions import _funs, _inputs_and_params, _linear_from_point, _spec, _vector

#: Largest scaled residual (state derivative / nominal, per second) accepted for a turn trim.
TRIM_TOL = 1e-9
#: Turn trim: ay ramp and length of the fallback PI run [s], Newton steps per stage at most.
TURN_RAMP, TURN_RUN, TURN_NEWTON_STEPS = 1.0, 4.0, 20
_IGNORABLE = ("chassis_x", "chassis_y", "chassis_yaw")


@dataclass
class OperatingPoint:
    """State, inputs, parameters and init reference values of an operating point.

    ``yaw_rate`` is the trim yaw rate ``r`` of a steady turn (0 otherwise); ``residual`` the
    scaled residual of the solve; ``info`` solver details (turn: trim steer, drive force,
    times).
    """

    kind: str
    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    ref: np.ndarray
    residual: float
    yaw_rate: float = 0.0
    info: dict = field(default_factory=dict)


def _operating_point(variant, *, currents=None, inputs_at=None, params=None, x=None,
                    operating_point="rest", ay=None, u=None, p=None) -> OperatingPoint:
    """The operating point ``linearize`` uses (same arguments); see the module docstring.

    Raises ValueError on unknown names, non-finite or out-of-range values, a kind the variant
    does not have, and RuntimeError when the equilibrium or trim does not converge.
    """
    spec = _spec(variant)
    rig = spec.extra.get("rig") if isinstance(spec.extra, dict) else None
    road = rig == "road" or "chassis_yaw" in [v.name for v in spec.states]
    kinds = ("rest", "straight", "turn") if road else ("rest",)
    if operating_point not in kinds:
        raise ValueError(f"operating_point = {operating_point!r}: expected one of "
                         f"{', '.join(map(repr, kinds))} for {spec.identifier}")
    if operating_point != "turn" and ay is not None:
        raise ValueError(f"ay = {ay!r}: only used with operating_point='turn'; expected None")
    if operating_point == "turn":
        if ay is None or not math.isfinite(float(ay)):
            raise ValueError(f"ay = {ay!r}: expected a finite lateral acceleration [m/s2] for "
                             "operating_point='turn'")
        for k in ("steer", "F_drive"):
            if inputs_at and k in inputs_at:
                raise ValueError(f"inputs_at[{k!r}] = {inputs_at[k]!r}: {k} is trimmed in a "
                                 "steady turn; expected it left out")
        if x is not None:
            raise ValueError("x: a turn's state is the trim; expected x=None")
    u, p = _inputs_and_params(spec, currents, inputs_at, params, u, p)
    x0, ref, res = spec.init(u, p)
    res = float(res)
    if not res < spec.init_tol:
        raise RuntimeError(f"{spec.identifier}: equilibrium not found (residual {res:.2e}, "
                           f"tolerance {spec.init_tol:g})")
    x0, ref = np.array(x0).ravel(), np.array(ref).ravel()
    if operating_point == "turn":
        return _turn_trim(spec, u, p, ref, x0, float(ay))
    kind = "straight" if road else "rest"
    if x is not None:
        x0 = _vector(x, spec.states, "state", spec.identifier)
    return OperatingPoint(kind, x0, u, p, ref, res)


operating_point = _operating_point


_TURNS: dict = {}


def _turn_trim(spec, u0, p, ref, x_straight, ay):
    """Steady turn (cached per spec, inputs, parameters and ay)."""
    key = (id(spec), u0.tobytes(), p.tobytes(), ay)
    hit = _TURNS.get(key)
    if hit is None or hit[0] is not spec:
        hit = _TURNS[key] = (spec, _turn_solve(spec, u0, p, ref, x_straight, ay))
    op = hit[1]
    return OperatingPoint(op.kind, op.x.copy(), op.u.copy(), op.p.copy(), op.ref.copy(),
                          op.residual, op.yaw_rate, dict(op.info))


def _oil_mass(spec):
    """``(x, u, p, ref) -> m`` oil mass per hydraulic sub-circuit: the spec's own invariants
    (``spec.extra["invariants"]`` at the strokes of ``spec.extra["invariant_geometry"]``, the
    functions the FMU's solver projects onto), or None for a spec without them."""
    extra = spec.extra if isinstance(spec.extra, dict) else {}
    inv, geo = extra.get("invariants"), extra.get("invariant_geometry")
    if inv is None or geo is None:
        return None
    xs, us, ps, rs, _, _ = _funs(spec)["sym"]
    return ca.Function("oil_mass", [xs, us, ps, rs], [inv(xs, geo(xs, ps, rs), ps, rs)])


def _turn_solve(spec, u0, p, ref, x_straight, ay):
    """Steady turn by Gauss-Newton on the non-ignorable states, steer and drive force.

    Every volume is constant in a steady state, so every flow state is 0 (no pumps): the flows
    are fixed at 0 (their rows stay as equations; this also removes the degenerate directions
    of the flow laws at zero flow). The oil mass of each sub-circuit must stay that of the
    straight line: imposed exactly with the circuit's ``oil_mass`` function and a continuation
    in ``ay`` (steps of at most 1 m/s2); a spec without a known circuit falls back to a PI run
    from the straight line (CVODES, steer on ay, drive force on vx: it carries the invariants)
    and holds the linearised invariants at its end point.
    """
    t_start = time.perf_counter()
    sx = [v.name for v in spec.states]
    su = [v.name for v in spec.inputs]
    sy = [v.name for v in spec.outputs]
    need = list(_IGNORABLE) + ["der_chassis_x", "der_chassis_y", "der_chassis_yaw"]
    for n, names, what in [(k, sx, "state") for k in need] + [
            ("steer", su, "input"), ("F_drive", su, "input"), ("ay_body", sy, "output"),
            ("vx", sy, "output")]:
        if n not in names:
            raise ValueError(f"{spec.identifier}: no {what} {n!r}; a steady turn needs it")
    pn = [v.name for v in spec.params]
    rough = {n: p[i] for i, n in enumerate(pn)
             if (n.startswith("road.") and ("height" in n or "table_h" in n)) and p[i] != 0}
    if rough:
        k, v = next(iter(rough.items()))
        raise ValueError(f"parameter {k} = {v!r}: a steady turn needs a flat road; expected 0")
    ix = {n: i for i, n in enumerate(sx)}
    i_vx, i_vy, i_r = ix["der_chassis_x"], ix["der_chassis_y"], ix["der_chassis_yaw"]
    i_st, i_fd = su.index("steer"), su.index("F_drive")
    j_ay, j_vx = sy.index("ay_body"), sy.index("vx")
    v0 = float(p[pn.index("v0")]) if "v0" in pn else float(x_straight[i_vx])
    nom = np.array([v.nominal for v in spec.states])
    unom = np.array([v.nominal for v in spec.inputs])

    flows = {i for i, v in enumerate(spec.states) if v.unit == "m3/s"}
    keep = [i for i, n in enumerate(sx) if n not in _IGNORABLE and i not in flows]
    rows = [i for i, n in enumerate(sx) if n not in _IGNORABLE]
    nw = len(keep) + 2
    wsym, ay_s = ca.MX.sym("w", nw), ca.MX.sym("ay")
    xw = ca.MX.zeros(spec.nx)
    for j, i in enumerate(keep):
        xw[i] = wsym[j]
    uw = ca.vertcat(*[wsym[nw - 2] if i == i_st else wsym[nw - 1] if i == i_fd else u0[i]
                      for i in range(spec.nu)])
    fw = spec.ode(xw, uw, p)
    r = xw[i_r]
    rel = ca.MX(fw)
    rel[i_vx] = fw[i_vx] + r * xw[i_vy]  # minus r S x on the world-velocity pair
    rel[i_vy] = fw[i_vy] - r * xw[i_vx]
    yw = spec.out(xw, uw, p, ref)
    R = ca.vertcat(rel[rows] / nom[rows], (yw[j_vx] - v0) / max(v0, 1.0), yw[j_ay] - ay_s)
    wscale = np.concatenate([nom[keep], unom[[i_st, i_fd]]])

    def pack(x, u):
        return np.concatenate([x[keep], [u[i_st], u[i_fd]]])

    def newton(FR, w, ay_k, hist):
        for _ in range(TURN_NEWTON_STEPS):
            try:
                Rk, Jk = (np.array(M) for M in FR(w, ay_k))
            except RuntimeError:  # the step left the model's domain (kinematics, ...)
                hist.append(math.inf)
                break
            Rk = Rk.ravel()
            if not (np.all(np.isfinite(Rk)) and np.all(np.isfinite(Jk))):
                hist.append(math.inf)  # left the tabulated kinematics' box: no steady turn here
                break
            hist.append(float(np.abs(Rk).max()))
            if hist[-1] < 1e-12 or (len(hist) > 2 and hist[-1] > 0.5 * hist[-2]
                                    and hist[-1] < TRIM_TOL):
                break
            w = w + np.linalg.lstsq(Jk, -Rk, rcond=None)[0] * wscale
        return w

    mass = _oil_mass(spec)
    hist, info = [], {}
    if mass is not None:
        m0 = np.array(mass(x_straight, u0, p, ref)).ravel()
        G = ca.vertcat(R, (mass(xw, uw, p, ref) - m0) / m0)
        FR = ca.Function("turn_res", [wsym, ay_s],
                         [G, ca.mtimes(ca.jacobian(G, wsym), ca.diag(wscale))])
        w = pack(x_straight, u0)
        n_steps = max(1, math.ceil(abs(ay) / 1.0))
        for k in range(1, n_steps + 1):
            hist = []
            w = newton(FR, w, ay * k / n_steps, hist)
            if not hist[-1] < TRIM_TOL:
                info["failed_at_ay"] = ay * k / n_steps
                break
        info.update(method="continuation with the circuit's oil mass", stages=n_steps)
    else:
        x_int, u_int = _turn_pi_run(spec, u0, p, ref, x_straight, ay, i_st, i_fd, j_ay, j_vx, v0)
        Aj, Bj, _, _ = (np.array(M) for M in _funs(spec)["jac"](x_int, u_int, p, ref))
        W = invariant_basis(Aj, Bj, nom, unom)["W"]
        G = ca.vertcat(R, ca.mtimes(W[keep].T, xw[keep] - x_int[keep]))
        FR = ca.Function("turn_res", [wsym, ay_s],
                         [G, ca.mtimes(ca.jacobian(G, wsym), ca.diag(wscale))])
        w = newton(FR, pack(x_int, u_int), ay, hist)
        info.update(method="PI run (CVODES) and linearised invariants",
                    time_integration=time.perf_counter() - t_start)
    res = hist[-1]
    if not res < TRIM_TOL:
        raise RuntimeError(f"{spec.identifier}: steady turn at ay = {ay} m/s2 not found: "
                           f"residual {res:.2e} (tolerance {TRIM_TOL:g}) at ay = "
                           f"{info.get('failed_at_ay', ay):g} m/s2 after {len(hist)} "
                           f"Newton steps (history {', '.join(f'{h:.1e}' for h in hist[:8])})")
    x_t = np.zeros(spec.nx)
    x_t[keep] = w[: len(keep)]
    u_t = u0.copy()
    u_t[i_st], u_t[i_fd] = w[-2], w[-1]
    if not (spec.inputs[i_st].min <= u_t[i_st] <= spec.inputs[i_st].max):
        raise RuntimeError(f"{spec.identifier}: steady turn at ay = {ay} m/s2 needs steer = "
                           f"{u_t[i_st]:.4g} rad, outside [{spec.inputs[i_st].min:.4g}, "
                           f"{spec.inputs[i_st].max:.4g}]")
    info.update(steer=float(u_t[i_st]), F_drive=float(u_t[i_fd]), ay=ay, vx=v0,
                newton_steps_last=len(hist) - 1, time_total=time.perf_counter() - t_start)
    return OperatingPoint("turn", x_t, u_t, p, ref, res, yaw_rate=float(x_t[i_r]), info=info)


def _turn_pi_run(spec, u0, p, ref, x_straight, ay, i_st, i_fd, j_ay, j_vx, v0):
    """Integrate from the straight line with PI steer (on ay_body) and PI drive force (on vx);
    return the end state rotated to heading 0 at the origin, and the inputs there."""
    xs = _funs(spec)["sym"][0]
    sx = [v.name for v in spec.states]
    i_vx, i_vy = sx.index("der_chassis_x"), sx.index("der_chassis_y")
    L = _linear_from_point(spec, OperatingPoint("straight", x_straight, u0, p, ref, 0.0))
    A, B, C, D = L["A"], L["B"], L["C"], L["D"]
    G = C[j_ay] @ np.linalg.solve(1e-3j * np.eye(spec.nx) - A, B[:, i_st]) + D[j_ay, i_st]
    k_ay = float(np.real(G))  # [m/s2 per rad], quasi-static
    b_v = float(B[i_vx, i_fd])  # [m/s2 per N]
    if not (abs(k_ay) > 0 and abs(b_v) > 0):
        raise RuntimeError(f"{spec.identifier}: steer or drive force has no effect at the "
                           "straight line; cannot trim a turn")
    tau, xi_s, xi_f = ca.MX.sym("tau"), ca.MX.sym("xi_s"), ca.MX.sym("xi_f")
    s = tau / TURN_RAMP
    ay_ref = ay * ca.if_else(s >= 1, 1, 3 * s**2 - 2 * s**3)
    vx_now = spec.out(xs, u0, p, ref)[j_vx]  # kinematic: does not depend on u
    F_cmd = u0[i_fd] + (v0 - vx_now) / b_v + xi_f
    steer_cmd = ay_ref / k_ay + xi_s
    uu = ca.vertcat(*[steer_cmd if i == i_st else F_cmd if i == i_fd else u0[i]
                      for i in range(spec.nu)])
    ay_now = spec.out(xs, uu, p, ref)[j_ay]
    rhs = ca.vertcat(spec.ode(xs, uu, p), 1, (ay_ref - ay_now) / k_ay, 0.25 * (v0 - vx_now) / b_v)
    X = ca.vertcat(xs, tau, xi_s, xi_f)
    integ = ca.integrator("turn_pi", "cvodes", {"x": X, "ode": rhs}, 0.0, TURN_RUN,
                          {"abstol": 1e-7, "reltol": 1e-7, "max_num_steps": 100000})
    try:
        Xe = np.array(integ(x0=np.concatenate([x_straight, [0.0, 0.0, 0.0]]))["xf"]).ravel()
    except RuntimeError as err:
        raise RuntimeError(f"{spec.identifier}: turn at ay = {ay} m/s2: the PI run from the "
                           f"straight line failed ({err})") from None
    xe = Xe[: spec.nx].copy()
    ue = np.array(ca.Function("u", [X], [uu])(Xe)).ravel()
    psi = xe[sx.index("chassis_yaw")]
    c, sn = math.cos(psi), math.sin(psi)
    xe[i_vx], xe[i_vy] = c * Xe[i_vx] + sn * Xe[i_vy], -sn * Xe[i_vx] + c * Xe[i_vy]
    for k in _IGNORABLE:
        xe[sx.index(k)] = 0.0
    return xe, ue
