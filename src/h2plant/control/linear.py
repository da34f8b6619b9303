"""Exact linearisation (CasADi AD, or an FMU's directional derivatives) of a plant variant at a
named operating point, as a python-control ``StateSpace`` with named inputs and outputs.

Operating points
----------------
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

Why the valve-current columns of ``B`` are exactly zero at rest
--------------------------------------------------------------
A valve's pressure drop is ``c(I) * (flow law)``: the current only scales a resistance. At rest
(poster equilibrium, straight line) every flow is zero, so ``d(drop)/dI = c'(I) * 0 = 0`` and
the ``I_valve_*`` columns of ``B`` vanish identically; the currents act only through the
product with the flows, i.e. bilinearly. Use the bilinear terms ``N_k = d2f/(dx dI_k)``
(:func:`bilinear_terms`, LPV or bilinear designs: ``dx = A x + B u + sum_k N_k x dI_k``) or a
virtual force input in parallel with the cylinders (``F_act_*``, where the variant has it).
Where the variant models valve lags (states ``I_ces_*``, unit A) the commanded current reaches
the lag state, but the lag state's column of ``A`` is zero at rest for the same reason, so the
transfer from ``I_valve_*`` to every other state and output is still zero;
:func:`bilinear_terms` then differentiates with respect to the lag states.

Invariants
----------
A closed hydraulic sub-circuit keeps its oil mass, and junction flow constraints tie flows
together: there are vectors ``w`` with ``w^T A = 0`` and ``w^T B = 0`` (exact zero eigenvalues
that no input reaches; numerically they appear as +-3e-6). With ``remove_invariants=True`` they
are found as the left null space of ``[A B]`` scaled by the state and input nominals
(``As = Dx^-1 A Dx``, ``Bs = Dx^-1 B Du``): the left singular vectors whose singular value is
below ``INVARIANT_RTOL`` times the largest (the gap is wide: 1e-5 against 1e-17 for all four
variants). The model is then restricted exactly to the invariant hyperplane ``W^T x = 0``:
with ``Vs`` the remaining left singular vectors (orthonormal, orthogonal to ``Ws``),
``x = T z``, ``T = Dx Vs`` (``sys.state_basis``) and ``z = P x``, ``P = Vs^T Dx^-1``
(``sys.state_projection``, ``P T = I``); ``A_r = P A T``, ``B_r = P B``, ``C_r = C T``, ``D``
unchanged. The basis is orthonormal in nominal-scaled coordinates (an orthonormal basis in SI
units would mix Pa with m). This is exact: ``W^T (A T z + B u) = 0``, so the flow stays in the
hyperplane, and every transfer function is unchanged. States are named ``z1 .. zn``.
"""

from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import casadi as ca
import numpy as np

#: Relative singular-value threshold of the invariant (left null space) detection.
INVARIANT_RTOL = 1e-10
#: Largest scaled residual (state derivative / nominal, per second) accepted for a turn trim.
TRIM_TOL = 1e-9
#: Turn trim: ay ramp and length of the fallback PI run [s], Newton steps per stage at most.
TURN_RAMP, TURN_RUN, TURN_NEWTON_STEPS = 1.0, 4.0, 20
CORNERS = ("fl", "fr", "rl", "rr")
MODAL_NAMES = ("heave", "pitch_m", "roll_m", "warp")
_IGNORABLE = ("chassis_x", "chassis_y", "chassis_yaw")


# -- names and values ----------------------------------------------------------------
def _spec(variant):
    if isinstance(variant, str):
        from ..plant import VARIANTS

        if variant not in VARIANTS:
            raise ValueError(f"variant = {variant!r}: expected one of {', '.join(VARIANTS)}")
        return VARIANTS[variant]()
    return getattr(variant, "spec", variant)


def _few(names, n=8):
    names = list(names)
    more = f", ... ({len(names)} in all)" if len(names) > n else ""
    return ", ".join(names[:n]) + more


def _select(names_all, wanted, what):
    if wanted is None:
        return list(range(len(names_all)))
    if isinstance(wanted, str):
        wanted = [wanted]
    idx = []
    for n in wanted:
        if n not in names_all:
            raise ValueError(f"{what} {n!r}: expected one of {', '.join(names_all)}")
        idx.append(names_all.index(n))
    return idx


def _set_values(vec, vars_, values, what, ident):
    """Write ``{name: value}`` into ``vec`` after checking names, finiteness and ranges."""
    names = [v.name for v in vars_]
    for name, value in values.items():
        if name not in names:
            raise ValueError(f"{what} {name!r}: not a {what} of {ident}; expected one of "
                             f"{_few(names)}")
        v = vars_[names.index(name)]
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{what} {name} = {value!r}: expected a number in "
                             f"[{v.min:g}, {v.max:g}] {v.unit}") from None
        if not (math.isfinite(value) and v.min <= value <= v.max):
            raise ValueError(f"{what} {name} = {value!r}: expected a finite value in "
                             f"[{v.min:g}, {v.max:g}] {v.unit}")
        vec[names.index(name)] = value


def _vector(given, vars_, what, ident):
    start = np.array([v.start for v in vars_], float)
    if given is None:
        return start
    vec = np.asarray(given, float).ravel()
    if vec.size != len(vars_):
        raise ValueError(f"{what} vector of {ident}: {vec.size} values, expected {len(vars_)} "
                         f"({_few([v.name for v in vars_], 4)})")
    _set_values(vec.copy(), vars_, dict(zip([v.name for v in vars_], vec)), what, ident)
    return vec.copy()


def _current_names(spec):
    return [v.name for v in spec.inputs if v.name.startswith("I_valve")]


def _inputs_and_params(spec, currents, inputs_at, params, u, p):
    ident = spec.identifier
    u = _vector(u, spec.inputs, "input", ident)
    p = _vector(p, spec.params, "parameter", ident)
    cur = _current_names(spec)
    if currents is not None:
        if not cur:
            raise ValueError(f"currents = {currents!r}: {ident} has no valve-current inputs "
                             "(I_valve_*); expected None")
        if isinstance(currents, dict):
            bad = [k for k in currents if k not in cur]
            if bad:
                raise ValueError(f"currents: {bad[0]!r} is not a valve current of {ident}; "
                                 f"expected one of {_few(cur)}")
            cvals = dict(currents)
        else:
            try:
                c = float(currents)
            except (TypeError, ValueError):
                raise ValueError(f"currents = {currents!r}: expected a number (all valves) or a "
                                 f"dict {{name: value}} of {_few(cur, 3)}") from None
            cvals = {k: c for k in cur}
        _set_values(u, spec.inputs, cvals, "input", ident)
    if inputs_at is not None:
        _set_values(u, spec.inputs, dict(inputs_at), "input", ident)
    if params is not None:
        _set_values(p, spec.params, dict(params), "parameter", ident)
    return u, p


# -- CasADi functions, built once per spec ---------------------------------------------
_FUNS: dict[int, tuple] = {}


def _funs(spec):
    """``{name: ca.Function}`` of the spec (cached): the Jacobians in one function."""
    hit = _FUNS.get(id(spec))
    if hit is not None and hit[0] is spec:
        return hit[1]
    xs, us = ca.MX.sym("x", spec.nx), ca.MX.sym("u", spec.nu)
    ps, rs = ca.MX.sym("p", spec.np), ca.MX.sym("ref", spec.nref)
    f = spec.ode(xs, us, ps)
    y = spec.out(xs, us, ps, rs)
    funs = {
        "jac": ca.Function("lin_jac", [xs, us, ps, rs],
                           [ca.jacobian(f, xs), ca.jacobian(f, us), ca.jacobian(y, xs),
                            ca.jacobian(y, us)]),
        "f": ca.Function("lin_f", [xs, us, ps], [f]),
        "y": ca.Function("lin_y", [xs, us, ps, rs], [y]),
        "sym": (xs, us, ps, rs, f, y),
    }
    _FUNS[id(spec)] = (spec, funs)
    return funs


# -- operating points ------------------------------------------------------------------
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


# -- invariants ------------------------------------------------------------------------
@dataclass
class Invariants:
    """Left null space of ``[A B]``: ``W`` (nx, k) with ``W^T A = 0``, ``W^T B = 0``.

    ``names[j]`` names invariant ``j`` after its pivot state; ``weights[j]`` lists the states it
    weights (``|w_i| nominal_i`` above 1e-6 of the largest); ``stage[j]`` is 1 for an invariant
    of ``[A B]`` itself, 2 for one of the first restriction, ... Columns are normalised so that
    the pivot state has weight 1 (nominal-scaled) and the other pivots of its stage weight 0.
    """

    W: np.ndarray
    names: list
    weights: list
    stage: list
    singular_values: np.ndarray


def invariant_basis(A, B, x_nominal=None, u_nominal=None, rtol=INVARIANT_RTOL, state_names=None):
    """Invariants and the reduction basis of ``dx = A x + B u``.

    Left null space of the nominal-scaled ``[A B]`` (singular values below ``rtol`` times the
    largest), repeated on the restriction until none is left: an oil mass is conserved only
    where the junction flow constraints hold (its rate is the junctions' flow sum), so it shows
    up as an invariant of the first restriction. Returns a dict: ``W`` (nx, k) physical
    invariants (``W^T x``), ``T`` (nx, nx-k) with ``x = T z``, ``P`` (nx-k, nx) with ``z = P x``
    and ``P T = I``, ``names``/``weights``/``stage`` per invariant (see :class:`Invariants`),
    ``sv`` the scaled singular values of ``[A B]`` (descending).
    """
    import scipy.linalg

    A, B = np.asarray(A, float), np.asarray(B, float)
    nx = A.shape[0]
    dx = np.ones(nx) if x_nominal is None else np.asarray(x_nominal, float)
    du = np.ones(B.shape[1]) if u_nominal is None else np.asarray(u_nominal, float)
    As = A * dx[None, :] / dx[:, None]
    Bs = B * du[None, :] / dx[:, None]
    sn = list(state_names) if state_names is not None else [f"x{i}" for i in range(nx)]
    Vs = np.eye(nx)
    blocks, names, weights, stage, sv0, scale = [], [], [], [], None, None
    for level in range(1, nx + 1):
        M = np.hstack([Vs.T @ As @ Vs, Vs.T @ Bs])
        U, sv, _ = np.linalg.svd(M)
        svf = np.zeros(Vs.shape[1])
        svf[: sv.size] = sv
        if sv0 is None:
            sv0, scale = svf, svf[0]
        null = svf <= rtol * scale
        if not null.any():
            break
        Wl = Vs @ U[:, null]  # scaled x coordinates, orthonormal
        _, _, piv = scipy.linalg.qr(Wl.T, pivoting=True)
        piv = piv[: Wl.shape[1]]
        Wl = Wl @ np.linalg.inv(Wl[piv, :])  # weight 1 on its own pivot, 0 on the others
        for j, i in enumerate(piv):
            col = np.abs(Wl[:, j])
            names.append(f"inv_{sn[i]}")
            weights.append([sn[k] for k in np.flatnonzero(col > 1e-6 * col.max())])
            stage.append(level)
        blocks.append(Wl)
        Vs = Vs @ U[:, ~null]
    Ws = np.hstack(blocks) if blocks else np.zeros((nx, 0))
    return {"W": Ws / dx[:, None], "T": Vs * dx[:, None], "P": Vs.T / dx[None, :],
            "names": names, "weights": weights, "stage": stage, "sv": sv0}


# -- modal coordinates ------------------------------------------------------------------
def modal_transform():
    """Corner -> modal matrix ``M`` (4x4), its inverse and the names.

    ``q_modal = M q_corner`` with ``q_corner = (fl, fr, rl, rr)`` and ``heave = (fl + fr + rl +
    rr)/4``, ``pitch_m = (fl + fr - rl - rr)/4`` (front minus rear), ``roll_m = (fl - fr + rl -
    rr)/4`` (left minus right), ``warp = (fl - fr - rl + rr)/4``. Rows are orthogonal, ``M M^T
    = I/4``, so ``M^-1 = 4 M^T``. Returns ``(M, M_inv, modal_names, corner_names)``.
    """
    H = np.array([[1, 1, 1, 1], [1, 1, -1, -1], [1, -1, 1, -1], [1, -1, -1, 1]], float)
    return H / 4.0, H.T.copy(), list(MODAL_NAMES), list(CORNERS)


def _modal_rows(out_names, prefix):
    idx = []
    for c in CORNERS:
        n = f"{prefix}_{c}"
        if n not in out_names:
            raise ValueError(f"modal = {prefix!r}: no output {n!r}; expected a prefix with four "
                             f"corner outputs such as 'stroke' or 'F_susp'")
        idx.append(out_names.index(n))
    names = list(MODAL_NAMES) if prefix == "stroke" else [f"{prefix}_{m}" for m in MODAL_NAMES]
    return idx, names


# -- linear models ---------------------------------------------------------------------
def _linear_from_point(spec, op):
    A, B, C, D = (np.array(M) for M in _funs(spec)["jac"](op.x, op.u, op.p, op.ref))
    if op.yaw_rate:
        ix = [v.name for v in spec.states]
        for a, b in (("chassis_x", "chassis_y"), ("der_chassis_x", "der_chassis_y")):
            i, j = ix.index(a), ix.index(b)
            A[i, j] += op.yaw_rate  # A - r S, S = [[0, -1], [1, 0]]
            A[j, i] -= op.yaw_rate
    return {"A": A, "B": B, "C": C, "D": D}


def _assemble(ABCD, state_vars, input_vars, output_names, inputs, outputs, modal,
              remove_invariants, return_invariants, name, op=None):
    import control

    A, B, C, D = ABCD["A"], ABCD["B"], ABCD["C"], ABCD["D"]
    in_names = [v.name for v in input_vars]
    out_names = list(output_names)
    if modal:
        prefix = "stroke" if modal is True else str(modal)
        idx, mnames = _modal_rows(out_names, prefix)
        Mt = modal_transform()[0]
        C = np.vstack([C, Mt @ C[idx]])
        D = np.vstack([D, Mt @ D[idx]])
        out_names += mnames
    iu = _select(in_names, inputs, "input")
    iy = _select(out_names, outputs, "output")
    if outputs is None:
        iy = list(range(len(out_names)))
    xs = [v.name for v in state_vars]
    xnom = np.array([float(v.nominal or 1.0) for v in state_vars])
    unom = np.array([float(v.nominal or 1.0) for v in input_vars])
    inv = None
    if remove_invariants or return_invariants:
        basis = invariant_basis(A, B, xnom, unom, state_names=xs)
        inv = Invariants(basis["W"], basis["names"], basis["weights"], basis["stage"], basis["sv"])
    if remove_invariants:
        T, P = basis["T"], basis["P"]
        A, B, C = P @ A @ T, P @ B, C @ T
        xs = [f"z{i + 1}" for i in range(T.shape[1])]
    sys = control.ss(A, B[:, iu], C[iy, :], D[np.ix_(iy, iu)], states=xs,
                     inputs=[in_names[i] for i in iu], outputs=[out_names[i] for i in iy],
                     name=name)
    nx = len(state_vars)
    sys.state_basis = basis["T"] if remove_invariants else np.eye(nx)
    sys.state_projection = basis["P"] if remove_invariants else np.eye(nx)
    sys.full_state_names = [v.name for v in state_vars]
    sys.invariants = inv
    sys.operating_point = op
    return (sys, inv) if return_invariants else sys


def linearize(variant, inputs=None, outputs=None, *, currents=None, inputs_at=None, params=None,
              x=None, operating_point="rest", ay=None, remove_invariants=True,
              return_invariants=False, modal=False, u=None, p=None):
    """Linear model ``dx = A x + B u, y = C x + D u`` in deviation variables.

    Parameters
    ----------
    variant : variant name (``"H2Poster"``, ...), :class:`h2plant.plant.Plant` or PlantSpec.
    inputs, outputs : names to keep (default all; modal outputs may be named when ``modal``).
    currents : float (every ``I_valve_*``) or ``{name: A}``.
    inputs_at : ``{input name: value}``, e.g. static post heights ``z_road_fl``.
    params : ``{parameter name: value}``.
    x : operating state (rest/straight only); default the equilibrium.
    operating_point : ``"rest"``, road also ``"straight"`` (same) or ``"turn"`` (needs ``ay``
        [m/s2]; steer and drive force trimmed, vx = v0), see the module docstring.
    remove_invariants : restrict to the invariant hyperplane (states ``z1..zn``; ``x = T z``
        with ``sys.state_basis``, ``z = P x`` with ``sys.state_projection``).
    return_invariants : also return the :class:`Invariants` (``(sys, inv)``).
    modal : True appends ``heave, pitch_m, roll_m, warp`` of the strokes (:func:`modal_transform`)
        as output rows; a prefix such as ``"F_susp"`` uses those corner outputs instead.
    u, p : full input / parameter vectors (legacy; dicts above override them).

    Returns
    -------
    control.StateSpace named after the variables (SI units), with attributes ``state_basis``,
    ``state_projection``, ``full_state_names``, ``invariants`` and ``operating_point``.
    """
    spec = _spec(variant)
    op = _operating_point(spec, currents=currents, inputs_at=inputs_at,
                                      params=params, x=x, operating_point=operating_point,
                                      ay=ay, u=u, p=p)
    return _assemble(_linear_from_point(spec, op), spec.states, spec.inputs,
                     [v.name for v in spec.outputs], inputs, outputs, modal, remove_invariants,
                     return_invariants, spec.identifier, op)


def bilinear_terms(variant, wrt=None, *, currents=None, inputs_at=None, params=None, x=None,
                   operating_point="rest", ay=None, reduce=False):
    """``{name: N_k}`` with ``N_k = d2f/(dx du_k)`` (nx, nx) at the operating point (CasADi AD).

    ``wrt``: input or state names; with a state name ``N = dA/dx_k``. Default: the valve
    currents the circuit sees, i.e. the valve-lag states (unit A, e.g. ``I_ces_*``) where the
    variant models the lag (the commanded ``I_valve_*`` then act linearly on those states and
    have zero ``N``), else the ``I_valve_*`` inputs. Bilinear model ``dx = A x + B u + sum_k
    N_k x du_k``. ``reduce=True`` returns ``P N_k T`` in the coordinates of ``linearize(...,
    remove_invariants=True)`` (exact: the invariants do not depend on the inputs, so ``W^T N_k
    = 0``).
    """
    spec = _spec(variant)
    op = _operating_point(spec, currents=currents, inputs_at=inputs_at,
                                      params=params, x=x, operating_point=operating_point, ay=ay)
    su, sx = [v.name for v in spec.inputs], [v.name for v in spec.states]
    if wrt is None:
        wrt = [v.name for v in spec.states if v.unit == "A"] or _current_names(spec)
        if not wrt:
            raise ValueError(f"wrt = None: {spec.identifier} has no valve currents; expected "
                             f"input or state names such as {_few(su, 4)}")
    if isinstance(wrt, str):
        wrt = [wrt]
    for n in wrt:
        if n not in su and n not in sx:
            raise ValueError(f"wrt {n!r}: expected input or state names of {spec.identifier}: "
                             f"{_few(su + sx)}")
    xs, us, ps, rs, f, _ = _funs(spec)["sym"]
    Jx = ca.jacobian(f, xs)
    by_u = any(n in su for n in wrt)
    by_x = any(n not in su for n in wrt)
    H = ca.Function("bilin", [xs, us, ps],
                    [ca.jacobian(ca.vec(Jx), us) if by_u else ca.DM(0, 0),
                     ca.jacobian(ca.vec(Jx), xs) if by_x else ca.DM(0, 0)])
    Hu, Hx = (np.array(M) for M in H(op.x, op.u, op.p))
    out = {}
    for n in wrt:
        col = Hu[:, su.index(n)] if n in su else Hx[:, sx.index(n)]
        out[n] = col.reshape(spec.nx, spec.nx, order="F")
    if reduce:
        L = _linear_from_point(spec, op)
        b = invariant_basis(L["A"], L["B"], [v.nominal for v in spec.states],
                            [v.nominal for v in spec.inputs])
        out = {n: b["P"] @ N @ b["T"] for n, N in out.items()}
    return out


# -- from an FMU -----------------------------------------------------------------------
@dataclass
class _FmuVar:
    name: str
    nominal: float
    min: float
    max: float
    unit: str = ""
    start: float = 0.0


def linearize_fmu(path, inputs=None, outputs=None, *, currents=None, inputs_at=None, params=None,
                  remove_invariants=True, return_invariants=False, modal=False):
    """:func:`linearize` at the FMU's initial equilibrium, from its Model Exchange interface.

    The FMU is instantiated, parameters and inputs set by name, initialised, and ``A, B, C, D``
    built column by column with ``fmi2GetDirectionalDerivative`` (knowns: one state or input;
    unknowns: the state derivatives and outputs of ``<ModelStructure>``). The instance is freed
    and the extracted folder deleted. States are named without the ``state.`` prefix.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model

    md = read_model_description(str(path))
    if md.modelExchange is None:
        raise ValueError(f"path = {str(path)!r}: the FMU has no Model Exchange interface")
    if not md.modelExchange.providesDirectionalDerivative:
        raise ValueError(f"path = {str(path)!r}: the FMU does not provide directional "
                         "derivatives (providesDirectionalDerivative)")

    def fvar(v):
        def num(a, d):
            return float(a) if a not in (None, "") else d
        return _FmuVar(v.name.removeprefix("state."), num(v.nominal, 1.0), num(v.min, -math.inf),
                       num(v.max, math.inf), v.unit or "", num(v.start, 0.0))

    in_v = [v for v in md.modelVariables if v.causality == "input"]
    par_v = [v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"]
    out_v = [u.variable for u in md.outputs]
    der_v = [u.variable for u in md.derivatives]
    st_v = [d.derivative for d in der_v]

    _S = SimpleNamespace(identifier=md.modelName, inputs=[fvar(v) for v in in_v],
                         params=[fvar(v) for v in par_v])  # enough of a spec for the checks

    u, p = _inputs_and_params(_S, currents, inputs_at, params, None, None)
    set_vr, set_val = [], []
    for vars_, vals, start in ((par_v, p, _S.params), (in_v, u, _S.inputs)):
        for v, val, s in zip(vars_, vals, start):
            if val != s.start:
                set_vr.append(v.valueReference)
                set_val.append(float(val))
    unzipdir = extract(str(path))
    fmu = None
    try:
        fmu = FMU2Model(guid=md.guid, unzipDirectory=unzipdir,
                        modelIdentifier=md.modelExchange.modelIdentifier,
                        instanceName="linearize")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        if set_vr:
            fmu.setReal(set_vr, set_val)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.enterContinuousTimeMode()
        unk = [v.valueReference for v in der_v] + [v.valueReference for v in out_v]
        nx, ny = len(der_v), len(out_v)

        def cols(knowns):
            M = np.zeros((nx + ny, len(knowns)))
            for j, v in enumerate(knowns):
                M[:, j] = fmu.getDirectionalDerivative(unk, [v.valueReference], [1.0])
            return M

        AC, BD = cols(st_v), cols(in_v)
        fmu.terminate()
    finally:
        if fmu is not None:
            fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)
    ABCD = {"A": AC[:nx], "C": AC[nx:], "B": BD[:nx], "D": BD[nx:]}
    return _assemble(ABCD, [fvar(v) for v in st_v], _S.inputs, [v.name for v in out_v], inputs,
                     outputs, modal, remove_invariants, return_invariants, md.modelName)
