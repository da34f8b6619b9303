"""The reduced semi-active plant: the design model's car with the valves' own force law and lag.

The clairvoyant bound (:mod:`h2plant.control.clairvoyant`) optimises on it and the MPC
(:mod:`h2plant.control.mpc`) predicts with it. It is the linear design model
(:func:`~h2plant.control.design_model.design_model`: the car's exact linearisation, the
circuit's quasi-static gas stiffness ``K_h`` and the oil columns' inertia ``M_line`` with the
accumulator lines coupling front and rear) in which the virtual force ``F_act`` is replaced by
what the valves make::

    F_act = F_valve(Zdot, I_ces) + c_min Zdot
    F_valve_c = F_reb(Zdot_c, I_ces_reb(c)) + F_comp(Zdot_c, I_ces_comp(c))

with ``F_reb``, ``F_comp`` the rebound and compression chambers' shares of the steady-flow
valve map (:class:`~h2plant.control.valve_map.ValveForceMap`: the valve group with its checks,
the chamber line and the accumulator line in series), from the circuit's own smooth component
laws, so that an optimiser sees exact derivatives, and ``I_ces`` the eight effective currents,
each a first-order lag of its command with the plant's ``ces.time_constant``. Road heights
``z_road_*`` are known inputs (linear between samples). What it leaves out: the oil's
compressibility and the line/chamber (Helmholtz) modes at 189-268 Hz, the stops and the tyres'
lift-off.

How close it is, on the campaign's class C road at 20 m/s (20 s, ``iso_C_20``):

* constant currents 0.3 / 1.0 / 1.6 A: Wk RMS 1.327 / 1.152 / 1.208 m/s2 against the H2Poster
  FMU's 1.296 / 1.149 / 1.206, tyre-load RMS 0.359 / 0.286 / 0.309 against 0.352 / 0.284 /
  0.308, travel RMS within 2 %;
* the campaign's controllers with its noise and delay: skyhook 1.221, groundhook 1.115, hybrid
  1.105, lqr 1.112 against 1.209, 1.115, 1.105, 1.109 on the FMU.

Without the front/rear coupling of the accumulator lines in ``M_line`` the softest setting
came out 20 % too comfortable. ``tests/test_clairvoyant.py`` holds the agreement to bands.

Integration: the trapezoidal rule on the linear car over each sample ``dt`` (A-stable: the
valves' steep law below 1 mm/s, where the closed checks lock them, does not limit the step),
the valve force linear over the step and solved implicitly at its end (:data:`NEWTON_STEPS`
Newton steps from the last force, residual checked against :data:`FORCE_TOL`), the lag exact
for the command held over the step (zero-order hold, as the FMU's inputs), the road linear.
Against 0.5 ms steps the indicators agree within 0.1 %. The step is compiled to C
(:func:`h2plant.jit.compiled`, cached) when a compiler is there.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..vehicle import CORNERS
from .valve_map import I_MAX, I_MIN

#: Outputs a reduced-plant run records (as the FMU's closed loop, where the model has them).
#: Newton iterations of the implicit valve force per step (the residual is checked, see
#: :meth:`ReducedPlant.simulate`).
NEWTON_STEPS = 5
#: Largest accepted residual of the force equation [N] after NEWTON_STEPS iterations: a
#: millionth of the valve forces' kilonewton scale (a schedule switching a valve hard at a
#: check valve's cracking kink left 1.06e-6 N after five steps, which the former 1e-6 N refused).
FORCE_TOL = 1e-3
RECORD = (["z_body", "roll", "pitch", "az_body", "roll_rate", "pitch_rate"]
          + [f"{k}_{c}" for k in ("az_corner", "stroke", "stroke_vel", "Fz_tyre", "F_susp")
             for c in CORNERS])
_CACHE: dict = {}


def _compiled(f):
    """``f`` compiled to C (:func:`h2plant.jit.compiled`, cached), or ``f`` itself without a
    C compiler (CasADi's virtual machine: the same numbers, about 10x slower)."""
    from ..jit import compiled

    try:
        return compiled(f, jacobian=False)
    except RuntimeError:
        return f


def chamber_laws(circuit, params=None):
    """``(F_comp, F_reb)``: CasADi SX functions ``(v, I) -> F`` [N] of one cylinder's
    compression and rebound chambers' shares of the steady-flow damping force, from the
    circuit's own component laws (the valve group, the chamber line and the accumulator line in
    series, as :class:`~h2plant.control.valve_map.ValveForceMap` tabulates them): the truth
    that the plant's splines of the map are checked against."""
    names = [v.name for v in circuit.params]
    p = np.array(circuit.p0, float)
    for k, val in (params or {}).items():
        p[names.index(k)] = float(val)
    P = dict(zip(names, p))
    A_comp = np.pi * P["cylinder.bore"] ** 2 / 4
    A_reb = A_comp - np.pi * P["cylinder.rod_diameter"] ** 2 / 4
    comps = {e.component.name: e.component for b in circuit.netlist.branches for e in b.elements}
    fluid = circuit.netlist.fluid.name
    from ..hydraulics.numeric import FLUID_PARAM_KEYS

    fl = [P[f"{fluid}.{k}"] for k in FLUID_PARAM_KEYS]
    fl.append(P[f"{circuit.netlist.ambient.name}.p_atm"])
    v, current = ca.SX.sym("v"), ca.SX.sym("I")

    def drop(Q):
        total = 0
        for name in ("valve_group", "chamber_line", "accumulator_line"):
            comp = comps[name]
            f = circuit._fn(f"{comp.function_key}_drop", comp.drop_function)
            total += f(Q, current, [P[n] for n in comp.theta_names], fl)
        return total

    F_comp = ca.Function("F_comp", [v, current], [-A_comp * drop(A_comp * v)])
    F_reb = ca.Function("F_reb", [v, current], [A_reb * drop(-A_reb * v)])
    return F_comp, F_reb


class ReducedPlant:
    """The semi-active car of the module docstring, discretised at ``dt``.

    Parameters
    ----------
    variant : ``"H2Poster"`` (the road variants' ride design uses the poster model).
    dt : sample time [s] of the command (zero-order hold).
    params : plant parameter overrides (name -> SI value), as :func:`design_model`.
    time_constant : valve lag [s]; default the plant's ``ces.time_constant`` (0 = none).

    Attributes
    ----------
    nx : car states (the design model's, without its road states).
    outputs : output names (the design model's: ``az_corner_*``, ``stroke_vel_*``, ...).
    layout : ``corner -> (rebound valve index, compression valve index)`` (0-based).
    corner_law : CasADi ``(v, I_reb, I_comp) -> F``: one cylinder's valve force [N].
    force : CasADi ``(x, e) -> F_valve`` (4, N) from the car state and the effective currents.
    P, Qr, S : the step's matrices, ``x_{k+1} = P x_k + Qr (r_k + r_{k+1}) + S (F_k + F_{k+1})``.
    a_lag : the lag's factor over a step, ``e_{k+1} = a e_k + (1 - a) u_k``.
    Cy, Cyr, Dy : outputs ``y = Cy x + Cyr r + Dy F`` (deviations from the equilibrium).
    output : CasADi ``(x, F, r) -> y``, the same.
    y_eq : the outputs at the equilibrium (absolute strokes, static tyre loads, ...).
    """

    def __init__(self, variant: str = "H2Poster", *, dt: float = 0.002,
                 params: dict | None = None, time_constant: float | None = None):
        from ..plant import variant as get_variant
        from .design_model import design_model
        from .valve_map import ValveForceMap

        if not (math.isfinite(dt) and 0 < dt <= 0.05):
            raise ValueError(f"dt = {dt!r}: expected a sample time in (0, 0.05] s")
        params = dict(params or {})
        plant = get_variant(variant)
        spec = plant.spec
        if plant.suspension != "h2":
            raise ValueError(f"variant = {variant!r}: expected an H2 poster variant (the "
                             "reduced plant needs the valves)")
        if time_constant is None:
            starts = {v.name: v.start for v in spec.params}
            time_constant = float(params.get("ces.time_constant",
                                             starts.get("ces.time_constant", 0.0)))
        if not (math.isfinite(time_constant) and 0 <= time_constant <= 0.5):
            raise ValueError(f"time_constant = {time_constant!r}: expected a valve lag in "
                             "[0, 0.5] s")
        self.variant, self.dt = variant, float(dt)
        self.time_constant = float(time_constant)
        self.params = params
        dm = design_model(variant, params=params)
        hyd = {k: v for k, v in params.items() if k in [p.name for p in plant.circuit.params]}
        vm = ValveForceMap(plant.circuit, hyd)
        self.design_model, self.valve_map = dm, vm
        nx = dm.A.shape[0] - 4  # the design model's last four states are the road heights
        self.nx = nx
        self.outputs = list(dm.outputs)
        self.y_eq = np.asarray(dm.y_eq, float)
        self.static_tyre_load = np.asarray(dm.static_tyre_load, float)
        order = {f"I_valve_{k}": k - 1 for k in range(1, 9)}
        self.layout = {c: (order[r], order[q]) for c, (r, q) in vm.layout.items()}
        A, Br, B = dm.A[:nx, :nx], dm.A[:nx, nx:], dm.B[:nx]
        C, Cr, D = dm.C[:, :nx], dm.C[:, nx:], dm.D
        iv = [self.outputs.index(f"stroke_vel_{c}") for c in CORNERS]
        self.Cv = C[iv]
        if np.abs(Cr[iv]).max() > 0 or np.abs(D[iv]).max() > 0:
            raise RuntimeError("stroke rates depend on the road or force: not a mechanical model")
        # the valve law of one cylinder from the circuit's own (smooth) component laws:
        # F = F_reb(v, I_reb) + F_comp(v, I_comp), the two chambers' shares of ValveForceMap
        f_comp, f_reb = chamber_laws(plant.circuit, hyd)
        v1, Ir, Ic = ca.SX.sym("v"), ca.SX.sym("I_reb"), ca.SX.sym("I_comp")
        #: ``(v, I_reb, I_comp) -> F`` [N]: one cylinder's valve force at stroke rate ``v``
        #: [m/s] with its rebound and compression valves at those effective currents [A]
        self.corner_law = ca.Function("corner_law", [v1, Ir, Ic],
                                      [f_reb(v1, Ir) + f_comp(v1, Ic)],
                                      ["v", "I_reb", "I_comp"], ["F"])
        vs, e = ca.SX.sym("v", 4), ca.SX.sym("e", 8)
        F = []
        for k, c in enumerate(CORNERS):
            ir, ic = self.layout[c]
            F.append(self.corner_law(vs[k], e[ir], e[ic]))
        F = ca.vertcat(*F)
        #: ``(v, e) -> (F_valve, dF_valve/dv)``: forces [N] at stroke rates ``v`` (4, m/s) and
        #: effective currents ``e`` (8, A), and their (diagonal) slopes [N s/m]
        self.force_law = ca.Function("valve_force_law", [vs, e],
                                     [F, ca.diag(ca.jacobian(F, vs))], ["v", "e"],
                                     ["F_valve", "dF_dv"])
        x = ca.SX.sym("x", nx)
        self.force = ca.Function("valve_force", [x, e],
                                 [self.force_law(ca.mtimes(ca.DM(self.Cv), x), e)[0]],
                                 ["x", "e"], ["F_valve"])
        # trapezoidal rule on dx/dt = Abar x + Br r + B F_valve (Abar: the design model with its
        # linear damping c_min taken back out), the force and road linear over the step
        h = self.dt
        Abar = A + B @ np.diag(dm.c_min) @ self.Cv
        Minv = np.linalg.inv(np.eye(nx) - h / 2 * Abar)
        self.P = Minv @ (np.eye(nx) + h / 2 * Abar)  # x_{k+1} = P x_k + Qr (r_k + r_{k+1})
        self.Qr = Minv @ Br * (h / 2)  # + S (F_k + F_{k+1})
        self.S = Minv @ B * (h / 2)
        # the lag, exact for a command held over the step
        self.a_lag = math.exp(-h / self.time_constant) if self.time_constant > 0 else 0.0
        # outputs: y = C x + Cr r + D (F_valve + c_min v)
        self.Cy = C + D @ np.diag(dm.c_min) @ self.Cv
        self.Cyr, self.Dy = Cr, D
        xs, Fs, rs = ca.SX.sym("x", nx), ca.SX.sym("F", 4), ca.SX.sym("r", 4)
        y = (ca.mtimes(ca.DM(self.Cy), xs) + ca.mtimes(ca.DM(Cr), rs)
             + ca.mtimes(ca.DM(D), Fs))
        self.output = ca.Function("output", [xs, Fs, rs], [y], ["x", "F", "r"], ["y"])
        # one step: the new force solves F1 = F_valve(x1(F1), e1), x1 = xh + S F1, by Newton
        # from the old force (dF/dv < 0 and the step's compliance keep it well posed even where
        # the closed checks lock the valve); NEWTON_STEPS fixed iterations, checked in the tests
        xs, Fk, ek, uk = (ca.SX.sym(n_, k_) for n_, k_ in (("x", nx), ("F", 4), ("e", 8),
                                                              ("u", 8)))
        r0, r1 = ca.SX.sym("r0", 4), ca.SX.sym("r1", 4)
        e1 = self.a_lag * ek + (1 - self.a_lag) * uk
        xh = (ca.mtimes(ca.DM(self.P), xs) + ca.mtimes(ca.DM(self.Qr), r0 + r1)
              + ca.mtimes(ca.DM(self.S), Fk))
        CvS = self.Cv @ self.S  # stroke rates per unit force over the step [m/s / N]
        vh = ca.mtimes(ca.DM(self.Cv), xh)
        F1 = Fk
        for _ in range(NEWTON_STEPS):
            Fv, dFv = self.force_law(vh + ca.mtimes(ca.DM(CvS), F1), e1)
            F1 = F1 - ca.solve(ca.DM.eye(4) - ca.diag(dFv) @ ca.DM(CvS), F1 - Fv)
        x1 = xh + ca.mtimes(ca.DM(self.S), F1)
        residual = ca.norm_inf(F1 - self.force_law(vh + ca.mtimes(ca.DM(CvS), F1), e1)[0])
        step = ca.Function("rp_step", [xs, Fk, ek, uk, r0, r1],
                           [x1, F1, e1, self.output(x1, F1, r1), residual])
        self._step_out = _compiled(step)

    def _check(self, res, t=None):
        worst = float(np.max(res)) if np.size(res) else 0.0
        if not worst < FORCE_TOL:  # NaN fails too
            where = f" at t = {t:.4f} s" if t is not None else ""
            raise RuntimeError(f"reduced plant: the valve-force equation did not converge"
                               f"{where} (residual {worst:.3g} N after {NEWTON_STEPS} Newton "
                               "steps)")

    # -- runs ------------------------------------------------------------------------------
    def road(self, excitation, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(t, Z)``: sample times (n + 1,) [s] and road heights (4, n + 1) [m] of an
        excitation (an :class:`~h2plant.control.manoeuvres.IsoRoad` or any with
        ``z_road_*`` inputs) at this plant's ``dt``."""
        if n is None:
            n = int(round(excitation.duration / self.dt))
            if n < 1 or abs(n * self.dt - excitation.duration) > 1e-9 * max(
                    1.0, excitation.duration):
                raise ValueError(f"excitation {excitation.name!r}: duration "
                                 f"{excitation.duration} s is not a whole number of steps of "
                                 f"{self.dt} s")
        t = np.arange(n + 1) * self.dt
        z = excitation.inputs(t)
        missing = [f"z_road_{c}" for c in CORNERS if f"z_road_{c}" not in z]
        if missing:
            raise ValueError(f"excitation {excitation.name!r} gives no {missing[0]}: the "
                             "reduced plant runs on road heights (an ISO road)")
        return t, np.array([np.asarray(z[f"z_road_{c}"], float) for c in CORNERS])

    def _result(self, case, controller, excitation, t, Y, U, cpu, names=None):
        from .closed_loop import ClosedLoopResult

        names = names or [n for n in RECORD if n in self.outputs]
        idx = [self.outputs.index(n) for n in names]
        Yabs = Y[:, idx] + self.y_eq[idx]
        return ClosedLoopResult(case=case, controller=controller, excitation=excitation,
                                variant=f"reduced {self.variant}", t=t, names=list(names),
                                y=Yabs, u=U, cpu=cpu)

    def simulate(self, U, Z):
        """States of an open-loop run: commands ``U`` (n, 8) [A], road ``Z`` (4, n + 1) [m];
        the car starts at rest and the effective currents at ``U[0]``. Returns ``(X, F, E, Y)``:
        car states (nx, n + 1), valve forces (4, n + 1) [N], effective currents (8, n + 1)
        [A] and output deviations (len(outputs), n + 1)."""
        n = U.shape[0]
        sim = self._step_out.mapaccum("sim", n, [0, 1, 2], [0, 1, 2])
        X, F, E, Y, res = sim(np.zeros(self.nx), np.zeros(4), U[0], U.T, Z[:, :-1], Z[:, 1:])
        self._check(np.array(res))
        y0 = np.array(self.output(np.zeros(self.nx), np.zeros(4), Z[:, 0])).ravel()
        X = np.hstack([np.zeros((self.nx, 1)), np.array(X)])
        F = np.hstack([np.zeros((4, 1)), np.array(F)])
        E = np.hstack([U[0][:, None], np.array(E)])
        return X, F, E, np.hstack([y0[:, None], np.array(Y)])

    def run_schedule(self, excitation, currents, *, case: str | None = None):
        """Open-loop run of a current schedule ``currents`` (n, 8) [A] (row k held over
        [t_k, t_k+1); one row or a scalar: held throughout) on the excitation's road;
        the effective currents start at the first command. Returns a
        :class:`~h2plant.control.closed_loop.ClosedLoopResult` (absolute outputs)."""
        t, Z = self.road(excitation)
        n = t.size - 1
        U = np.broadcast_to(np.asarray(currents, float), (n, 8)) if np.ndim(currents) < 2 \
            else np.asarray(currents, float)
        if U.shape != (n, 8):
            raise ValueError(f"currents: shape {U.shape}: expected ({n}, 8) for "
                             f"{excitation.name!r} at dt = {self.dt} s")
        if not np.all(np.isfinite(U)) or U.min() < I_MIN - 1e-12 or U.max() > I_MAX + 1e-12:
            raise ValueError(f"currents: expected finite values in [{I_MIN}, {I_MAX}] A")
        tic = time.process_time()
        X, F, E, Y = self.simulate(U, Z)
        Y = Y.T
        Uf = np.vstack([U, U[-1:]])
        return self._result(case or f"schedule/{excitation.name}", "schedule",
                            excitation.name, t, Y, Uf, time.process_time() - tic)

    def closed_loop(self, controller, excitation, *, noise=None, delay: float = 0.0,
                    seed: int = 0, case: str | None = None):
        """:func:`h2plant.control.closed_loop.closed_loop` on this plant instead of the FMU:
        the same sampling, noise (same generator and order), delay and zero-order hold."""
        from .closed_loop import _check_noise, _delay_steps, _delayed

        if abs(controller.dt - self.dt) > 1e-12:
            raise ValueError(f"controller dt = {controller.dt} s: expected the plant's "
                             f"dt = {self.dt} s")
        missing = [s for s in controller.inputs if s not in self.outputs]
        if missing:
            raise ValueError(f"controller {controller.name!r} reads {missing[0]!r}, which the "
                             "reduced plant does not have (a road-rig sensor?)")
        n_delay, frac = _delay_steps(delay, self.dt)
        noise = _check_noise(noise, controller.inputs)
        t, Z = self.road(excitation)
        n = t.size - 1
        names = list(dict.fromkeys([m for m in RECORD if m in self.outputs]
                                   + list(controller.inputs)))
        i_sens = np.array([self.outputs.index(s) for s in controller.inputs], int)
        sd = np.array([noise.get(s, 0.0) for s in controller.inputs])
        rng = np.random.default_rng(seed)
        if hasattr(controller, "attach_preview"):
            controller.attach_preview(excitation)
        controller.reset()
        I0 = np.asarray(controller.step(0.0, np.zeros(len(controller.inputs))), float)
        controller.reset()
        x, F, e = np.zeros(self.nx), np.zeros(4), I0.copy()
        Y = np.empty((n + 1, len(self.outputs)))
        U = np.empty((n + 1, 8))
        Y[0] = np.array(self.output(x, F, Z[:, 0])).ravel()
        yeq = self.y_eq[i_sens]
        hist = [Y[0, i_sens] + yeq] * (n_delay + 1 + (frac > 0))
        tic = time.process_time()
        for k in range(n):
            sample = Y[k, i_sens] + yeq + (sd * rng.standard_normal(sd.size) if noise else 0.0)
            hist.append(sample)
            y_ctrl = _delayed(hist, n_delay, frac)
            I = np.asarray(controller.step(t[k], y_ctrl), float)
            U[k] = I
            xn, Fn, en, yn, res = self._step_out(x, F, e, I, Z[:, k], Z[:, k + 1])
            x, F, e = np.array(xn).ravel(), np.array(Fn).ravel(), np.array(en).ravel()
            if not float(res) < FORCE_TOL:
                self._check(np.array([float(res)]), t[k])
            Y[k + 1] = np.array(yn).ravel()
        U[n] = U[n - 1]
        return self._result(case or f"{controller.name}/{excitation.name}", controller.name,
                            excitation.name, t, Y, U, time.process_time() - tic, names)


def reduced_plant(variant: str = "H2Poster", dt: float = 0.002, **kw) -> ReducedPlant:
    """:class:`ReducedPlant`, cached per arguments (building one takes about a second)."""
    key = (variant, float(dt), tuple(sorted((k, repr(v)) for k, v in kw.items())))
    if key not in _CACHE:
        _CACHE[key] = ReducedPlant(variant, dt=dt, **kw)
    return _CACHE[key]
