"""Model-predictive semi-active control: a condensed QP on the design model, every sample.

Every control step (``dt``, 2 ms in the campaign) the controller

1. estimates the design model's state (car and road states) from the production sensors with
   the LQR's Kalman filter (:class:`~h2plant.control.controllers.KalmanEstimator`), driven by
   the force the valves made, and keeps the valves' effective currents (their first-order lag
   ``ces.time_constant`` of the commands, a known filter);
2. predicts the car over ``horizon`` [s] in ``N = horizon / step`` steps of ``step`` [s]
   (exact zero-order-hold discretisation; the decision held over each step, the road linear
   between steps: without preview the estimated road heights, which the design model lets fade
   with its slow leak, and with ``wheelbase_preview`` the rear wheels' road up to the
   wheelbase over the speed ahead, which the front wheels have run over and the estimator
   has kept (causal: the rear wheels run in the front wheels' tracks); with ``preview=True``
   the road ahead as it is, as from a preview sensor: that variant is not causal, and the
   campaign reports it apart);
3. minimises the ride cost of the LQR (body accelerations at the mounts, dynamic tyre loads,
   strokes, and the force the valves add to the softest setting, with the same weights; with
   ``w_wk > 0`` also the ISO 2631-1 Wk-weighted body acceleration through the Wk filter's
   states, appended to the prediction model, and the infinite-horizon LQR cost-to-go of the
   car and filter, ``x_N' P x_N``, as terminal cost, so that the 0.1 s horizon does not cut off
   the weighted body motion below 1.5 Hz; that is ``mpc_wk``) over
   ``4 N`` decisions ``u = F + c_nominal v``, the valve force ``F`` about a nominal damper of
   ``c_nominal`` [N s/m] (the prediction model carries that damper, so the part ``-c_nominal
   v`` of each force follows the predicted rate within the step), each inside what the valves
   can make over its step: the valve envelope ``[F(v, I_lo), F(v, I_hi)] + c_nominal v`` at
   the stroke rate ``v`` (the measured one for the first step, the last prediction's for later
   steps) and the currents the lag lets the valves reach by the middle of the step from their
   present state. A box-constrained QP with a constant Hessian (condensed once at design),
   solved by ``solver``;
4. applies the first step's force: the effective current that makes it at the measured rate
   (the inverse valve map), and the command that brings the lagged current there by the middle
   of the step (``lag_compensation``), clipped to [0.3, 1.6] A.

Why the nominal damper (``c_nominal``): with the force itself as the decision
(``c_nominal = 0``) the envelopes of the later steps sit at the last prediction's rates, and
where the motion's sign turns out otherwise the plan counts on forces that push with it: for
mpc_wk at full information and a 0.3 s horizon 51.7 % of the planned later forces did, and
its comfort gain was 2.4 %. About a damper only the deviation ``u`` depends on the stale rate;
2.5 % of the planned forces push, and the gain at 0.3 s is 32.5 %
(``benchmarks/RESULTS_mpc_gap.md``; tests/test_wheelbase_preview.py holds the gain).

Solver choice by measurement (``benchmarks/closed_loop_speed.py`` states the CPU per step):
CasADi's ``daqp`` (dual active set; the default, the fastest here), ``qpoases``, ``osqp``,
``proxqp`` or ``piqp`` (``conic``); HPIPM needs the OCP's stage structure, which the condensed
QP no longer has.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import scipy.linalg

from ..vehicle import CORNERS
from .controllers import (
    VEL,
    KalmanEstimator,
    WkFilter,
    _check_positive,
    _ForceController,
    cost_outputs,
)
from .valve_map import I_MAX, I_MIN

#: QP solvers of CasADi's ``conic`` that take this dense box-constrained QP.
SOLVERS = ("daqp", "qpoases", "osqp", "proxqp", "piqp")


def _discretise(A, B, R, h):
    """``x+ = Ad x + Bd u + R0 r + R1 r+``: ``u`` held, ``r`` linear over ``h``."""
    n, m, q = A.shape[0], B.shape[1], R.shape[1]
    M = np.zeros((n + m + 2 * q, n + m + 2 * q))
    M[:n, :n], M[:n, n:n + m], M[:n, n + m:n + m + q] = A * h, B * h, R * h
    M[n + m:n + m + q, n + m + q:] = np.eye(q)
    E = scipy.linalg.expm(M)
    Ad, Bd, Rz, Rl = E[:n, :n], E[:n, n:n + m], E[:n, n + m:n + m + q], E[:n, n + m + q:]
    return Ad, Bd, Rz - Rl, Rl


class MPC(_ForceController):
    """Model-predictive semi-active control (see the module docstring).

    Parameters (besides the LQR's ``w_acc``, ``w_tyre``, ``w_travel``, ``r_force``,
    ``accel_noise``, ``vel_noise``, ``road_class``, ``speed``)
    ----------
    horizon : prediction horizon [s] (0.05-0.5).
    step : prediction step [s], a multiple of ``dt`` dividing ``horizon``.
    preview : predict with the road ahead as it is (needs :meth:`attach_preview`).
    solver : one of :data:`SOLVERS` (CasADi ``conic`` plugins).
    time_constant : valve lag [s] (default the plant's ``ces.time_constant``).
    lag_compensation : command the current that reaches the wanted one by mid-step.
    w_wk : weight of the Wk-weighted body acceleration [1/(m/s2)^2 as ``w_acc``] (0: none).
    c_nominal : the nominal damper [N s/m] about which the valve force is decided (0: the force
        itself).
    wheelbase_preview : the rear wheels' road ahead from the front wheels' (causal; the
        estimator's delay line of ``wheelbase / speed``, whole control steps, at most
        :attr:`KalmanEstimator.MAX_WHEELBASE_STEPS`).
    wheelbase : [m] (default the car's, ``model/vehicle``).
    rear_road_noise : the rear road heights' own noise in the estimator's model with the
        delay line, each step's variance this times the road-velocity noise's ``q / dt`` read
        as m^2 (0: the rear exactly in the front's tracks; the default 1 leaves the rear
        heights to the rear sensors: :class:`KalmanEstimator`).
    """

    name = "mpc"

    def __init__(self, dt, model, vmap, *, w_acc, w_tyre, w_travel, r_force, accel_noise,
                 vel_noise, horizon, step, preview=False, solver="daqp",
                 time_constant=None, lag_compensation=True, w_wk=0.0, road_class="C",
                 speed=20.0, sensor_delay=0.0, c_nominal=0.0, wheelbase_preview=False,
                 wheelbase=None, rear_road_noise=1.0, **kw):
        w_acc, w_tyre, w_travel = (_check_positive(n, v) for n, v in
                                   (("w_acc", w_acc), ("w_tyre", w_tyre), ("w_travel", w_travel)))
        r_force = _check_positive("r_force", r_force, allow_zero=False)
        horizon = _check_positive("horizon", horizon, allow_zero=False)
        step = _check_positive("step", step, allow_zero=False)
        if not 0.05 <= horizon <= 0.5:
            raise ValueError(f"horizon = {horizon!r}: expected a prediction horizon in "
                             "[0.05, 0.5] s")
        ratio, n_pred = step / dt, horizon / step
        if abs(ratio - round(ratio)) > 1e-9 or abs(n_pred - round(n_pred)) > 1e-9 \
                or round(n_pred) < 2:
            raise ValueError(f"step = {step!r}: expected a multiple of dt = {dt} s that divides "
                             f"the horizon {horizon} s into at least 2 steps")
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r}: expected one of {', '.join(SOLVERS)}")
        if time_constant is None:
            from ..plant import variant

            starts = {v.name: v.start for v in variant("H2Poster").spec.params}
            time_constant = float(starts.get("ces.time_constant", 0.0))
        time_constant = _check_positive("time_constant", time_constant)
        self.horizon, self.step_p, self.N = float(horizon), float(step), int(round(n_pred))
        self.preview, self.solver = bool(preview), solver
        self.time_constant, self.lag_compensation = time_constant, bool(lag_compensation)
        speed = _check_positive("speed", speed, allow_zero=False)
        self.c_nominal = _check_positive("c_nominal", c_nominal)
        if not isinstance(wheelbase_preview, (bool, np.bool_)):
            raise ValueError(f"wheelbase_preview = {wheelbase_preview!r}: expected True or "
                             "False")
        self.wheelbase_preview = bool(wheelbase_preview)
        delay_wb = 0.0
        if wheelbase is None:
            from ..vehicle.data import load_car_data

            wheelbase = load_car_data().wheelbase
        wheelbase = _check_positive("wheelbase", wheelbase, allow_zero=False)
        rear_road_noise = _check_positive("rear_road_noise", rear_road_noise)
        if self.wheelbase_preview:
            delay_wb = wheelbase / speed
            if round(delay_wb / dt) > KalmanEstimator.MAX_WHEELBASE_STEPS:
                import warnings

                warnings.warn(f"mpc: no wheelbase preview at {speed:g} m/s (the rear wheels "
                              f"{delay_wb:.3g} s behind the front need a delay line of more "
                              f"than {KalmanEstimator.MAX_WHEELBASE_STEPS} steps of {dt:g} "
                              "s)", stacklevel=2)
                delay_wb = 0.0
        self.est = KalmanEstimator(model, dt, road_class=road_class, speed=speed,
                                   accel_noise=_check_positive("accel_noise", accel_noise, False),
                                   vel_noise=_check_positive("vel_noise", vel_noise, False),
                                   sensor_delay=sensor_delay, wheelbase_delay=delay_wb,
                                   rear_road_noise=rear_road_noise)
        self.w_wk = _check_positive("w_wk", w_wk)
        self.wk = WkFilter(model, dt) if self.w_wk > 0 else None
        self._condense(model, w_acc, w_tyre, w_travel, r_force)
        n = 4 * self.N
        self._conic = ca.conic("mpc_qp", solver, {"h": ca.Sparsity.dense(n, n),
                                                  "a": ca.Sparsity(0, n)},
                               {"print_time": False, "error_on_fail": False,
                                **({"printLevel": "none"} if solver == "qpoases" else {}),
                                # OSQP's own options (CasADi's top-level "verbose" is
                                # CasADi's, and OSQP printed every solve)
                                **({"osqp": {"verbose": False}} if solver == "osqp" else {})})
        self._road = None
        super().__init__(dt, model, vmap, highpass=0.3, **kw)

    # -- design ----------------------------------------------------------------------------
    def _condense(self, model, w_acc, w_tyre, w_travel, r_force):
        nx = model.A.shape[0] - 4  # the car; the last four states are the road heights
        N, h = self.N, self.step_p
        out = model.outputs
        Cv = model.C[[out.index(n) for n in VEL], :nx]
        # the decision u = F + c_nominal v: the valve force F (the design model's F_act less
        # its passive c_min v) about a nominal damper, so F_act = u + (c_min - c_nominal) v
        cd = model.c_min - self.c_nominal
        Abar = model.A[:nx, :nx] + model.B[:nx] @ np.diag(cd) @ Cv
        Ad, Bd, R0, R1 = _discretise(Abar, model.B[:nx], model.A[:nx, nx:], h)
        Cz, Dz = cost_outputs(model, w_acc, w_tyre, w_travel)
        Czx, Czr = Cz[:, :nx] + Dz @ np.diag(cd) @ Cv, Cz[:, nx:]
        nx_car = nx
        P_term = None
        if self.wk is not None:
            # the Wk filter's states appended (the body acceleration of the design model, held
            # over the prediction step), the weighted acceleration in the cost, and the
            # infinite-horizon cost-to-go of the car and filter as terminal cost
            import control

            from ..ride.iso2631 import weighting_ss

            Aw, Bw, Cw, _ = weighting_ss("Wk")
            nw = Aw.shape[0]
            Phw, Gw = _discretise(Aw, Bw, np.zeros((nw, 1)), h)[:2]
            i_az = out.index("az_body")
            cx = model.C[i_az, :nx] + model.D[i_az] @ np.diag(cd) @ Cv
            cr, cf = model.C[i_az, nx:], model.D[i_az]
            Ad = np.block([[Ad, np.zeros((nx, nw))], [Gw @ cx[None, :], Phw]])
            Bd = np.vstack([Bd, Gw @ cf[None, :]])
            R0 = np.vstack([R0, Gw @ cr[None, :]])
            R1 = np.vstack([R1, np.zeros((nw, R1.shape[1]))])
            Czx = np.vstack([np.hstack([Czx, np.zeros((Czx.shape[0], nw))]),
                             np.hstack([np.zeros((1, nx)), math.sqrt(self.w_wk) * Cw])])
            Czr = np.vstack([Czr, np.zeros((1, Czr.shape[1]))])
            Dz = np.vstack([Dz, np.zeros((1, 4))])
            Cv = np.hstack([Cv, np.zeros((4, nw))])
            nx = nx + nw
            ru_ = (r_force / 1000.0) ** 2 * np.eye(4)
            _, P_term, _ = control.dlqr(Ad, Bd, Czx.T @ Czx, Dz.T @ Dz + ru_, Czx.T @ Dz)
        nz = Cz.shape[0] if self.wk is None else Czx.shape[0]
        # X = [x_1..x_N] = Phi x_0 + Gam F + Psi r, F = [F_0..F_{N-1}], r = [r_0..r_N]
        Phi = np.zeros((nx * N, nx))
        Gam = np.zeros((nx * N, 4 * N))
        Psi = np.zeros((nx * N, 4 * (N + 1)))
        Ak = np.eye(nx)
        powers = [Ak]
        for _ in range(N):
            Ak = Ad @ Ak
            powers.append(Ak)
        for j in range(1, N + 1):
            Phi[(j - 1) * nx:j * nx] = powers[j]
            for i in range(j):
                P = powers[j - 1 - i]
                Gam[(j - 1) * nx:j * nx, 4 * i:4 * i + 4] = P @ Bd
                Psi[(j - 1) * nx:j * nx, 4 * i:4 * i + 4] += P @ R0
                Psi[(j - 1) * nx:j * nx, 4 * i + 4:4 * i + 8] += P @ R1
        # cost outputs at the nodes 1..N with the force of the step that ends there
        Y_x = np.kron(np.eye(N), Czx)
        Y_F = np.kron(np.eye(N), Dz)
        Y_r = np.hstack([np.zeros((nz * N, 4)), np.kron(np.eye(N), Czr)])
        Gy, Phy, Psy = Y_x @ Gam + Y_F, Y_x @ Phi, Y_x @ Psi + Y_r
        # the force the valves add to the softest setting, F + c_min v = u + cd v, at the
        # steps' starts
        V_x = np.vstack([Cv, np.kron(np.eye(N - 1), Cv) @ Phi[:-nx]])
        Gv = np.vstack([np.zeros((4, 4 * N)), np.kron(np.eye(N - 1), Cv) @ Gam[:-nx]])
        Pv = np.vstack([np.zeros((4, 4 * (N + 1))), np.kron(np.eye(N - 1), Cv) @ Psi[:-nx]])
        cm = np.tile(cd, N)
        Ga = np.eye(4 * N) + cm[:, None] * Gv
        ru = (r_force / 1000.0) ** 2
        self.H = Gy.T @ Gy + ru * Ga.T @ Ga
        self.Gx = Gy.T @ Phy + ru * Ga.T @ (cm[:, None] * V_x)
        self.Gr = Gy.T @ Psy + ru * Ga.T @ (cm[:, None] * Pv)
        if P_term is not None:
            # x_N' P x_N with x_N = Phi_N x_0 + Gam_N u + Psi_N r: the car's motion about its
            # rest on the level road. About its rest on the estimated road heights of the
            # horizon's end instead (the cost-to-go a level road's P means there), the causal
            # mpc_wk lost about 5 points of the bound's share in exploratory runs (2026-12-22,
            # c_nominal 3500, the bound's 5 s, 3 noise seeds; not a committed benchmark: 54
            # against 59.6 %, 57 % with only the heights' change over the horizon); the
            # estimated heights carry the road's unobservable drift
            GN, PhN, PsN = Gam[-nx:], Phi[-nx:], Psi[-nx:]
            self.H = self.H + GN.T @ P_term @ GN
            self.Gx = self.Gx + GN.T @ P_term @ PhN
            self.Gr = self.Gr + GN.T @ P_term @ PsN
        self.H = 0.5 * (self.H + self.H.T)
        self.Vx, self.Vr, self.VF = V_x, Pv, Gv  # stroke rates at the steps' starts
        self._cho = scipy.linalg.cho_factor(self.H)
        self.nx, self.nxa, self.Cv = nx_car, nx, Cv
        s_mid = (np.arange(N) + 0.5) * h  # mid-step times [s]
        tau = self.time_constant
        self._a_mid = np.exp(-s_mid / tau) if tau > 0 else np.zeros(N)  # lag factors there

    # -- road preview ----------------------------------------------------------------------
    def attach_preview(self, excitation) -> None:
        """Give a ``preview`` controller the road ahead (its ``z_road_*`` inputs); a causal
        one ignores it."""
        if not self.preview:
            return
        t = np.arange(0.0, excitation.duration + self.horizon + 2 * self.dt, self.dt)
        z = excitation.inputs(t)
        # the road-height inputs (the ISO roads); a manoeuvre on the flat road has none, and the
        # road rig's built-in bump profile (FMU parameters) is not previewed
        self._road = (t, np.array([z.get(f"z_road_{c}", np.zeros(t.size)) for c in CORNERS]))

    # -- run -------------------------------------------------------------------------------
    def reset(self):
        super().reset()
        self.est.reset()
        if self.wk is not None:
            self.wk.reset()
        self._e = np.full(4, I_MIN)  # effective currents of the corners [A]
        self._v_pred = None  # (t0, V (N, 4)) the last prediction of the stroke rates
        self._F = np.zeros(4 * self.N)
        self.F_first = np.zeros(4)  # the first step's valve force of the last solve [N]
        #: [count, of] the plan's later forces (steps 2..N) that push with the plan's own
        #: predicted stroke rate, which no valve can make (a measure of the plan's consistency)
        self.plan_pushing = [0, 0]

    def _road_ahead(self, t):
        """The road heights at the horizon's nodes (``4 (N + 1)``): the previewed road, or the
        estimator's (:meth:`KalmanEstimator.road_ahead`, from its last update)."""
        N, h = self.N, self.step_p
        times = t + np.arange(N + 1) * h
        if self.preview:
            if self._road is None:
                raise RuntimeError("mpc with preview=True: call attach_preview(excitation) "
                                   "first (closed_loop does)")
            tg, Z = self._road
            ahead = np.array([np.interp(times, tg, Z[k]) for k in range(4)]).T  # (N+1, 4)
            return ahead.ravel()
        return self.est.road_ahead(times - t).ravel()

    def _currents(self, t, y):
        vm, N = self.vmap, self.N
        x = self.est.update(y[:8])
        vel = self.est.stroke_rates(x, y)
        r = self._road_ahead(t)
        x0 = x[:self.nx] if self.wk is None else np.concatenate([x[:self.nx], self.wk.w])
        g = self.Gx @ x0 + self.Gr @ r
        # nominal stroke rates of the steps: measured now, the last prediction later
        vbar = np.empty((N, 4))
        vbar[0] = vel
        if self._v_pred is not None:
            t0, V = self._v_pred
            tj = t + np.arange(1, N) * self.step_p
            for c in range(4):
                vbar[1:, c] = np.interp(tj, t0 + np.arange(N) * self.step_p, V[:, c])
        else:
            vbar[1:] = vel
        # the currents the lag lets each corner reach by mid-step, and the envelope there,
        # for u = F + c_nominal v
        e_lo = self._a_mid[:, None] * self._e + (1 - self._a_mid[:, None]) * I_MIN
        e_hi = self._a_mid[:, None] * self._e + (1 - self._a_mid[:, None]) * I_MAX
        f_lo, f_hi = vm.force(vbar, e_lo), vm.force(vbar, e_hi)
        cv = self.c_nominal * vbar
        lb = (np.minimum(f_lo, f_hi) + cv).ravel()
        ub = (np.maximum(f_lo, f_hi) + cv).ravel()
        U = self._solve(g, lb, ub)
        self._F = U
        V = (self.Vx @ x0 + self.VF @ U + self.Vr @ r).reshape(N, 4)
        self._v_pred = (t, V)
        # diagnostics: how many of the plan's later forces push with its own predicted motion
        F_plan = U.reshape(N, 4)[1:] - self.c_nominal * V[1:]
        self.plan_pushing[0] += int(np.count_nonzero(F_plan * V[1:] > 0))
        self.plan_pushing[1] += F_plan.size
        # the first step's force: the effective current that makes it, then the command
        self.F_first = U[:4] - self.c_nominal * vel  # the first step's valve force [N]
        e_want = np.array(vm.currents_for_forces(vel, self.F_first))
        if self.lag_compensation:
            a = self._a_mid[0]
            cmd = (e_want - a * self._e) / (1 - a)
        else:
            cmd = e_want
        cmd = np.minimum(np.maximum(cmd, I_MIN), I_MAX)
        tau = self.time_constant
        a_dt = math.exp(-self.dt / tau) if tau > 0 else 0.0
        e_next = a_dt * self._e + (1 - a_dt) * cmd
        # the estimator's input: what the valves make over this sample (mean lagged current)
        e_mean = 0.5 * (self._e + e_next)
        F_real = np.array(vm.forces(vel, e_mean))
        F_act = F_real + self.model.c_min * vel
        if self.wk is not None:
            self.wk.update(x, F_act)
        self.est.predict(x, F_act)
        self._e = e_next
        I = [0.0] * 8
        for k, (ir, ic) in enumerate(self._valve_of):
            I[ir] = I[ic] = float(cmd[k])
        return np.array(I)

    def _solve(self, g, lb, ub):
        sol = self._conic(h=self.H, g=g, lbx=lb, ubx=ub, x0=np.clip(self._F, lb, ub))
        F = np.array(sol["x"]).ravel()
        if not np.all(np.isfinite(F)):
            raise RuntimeError(f"mpc: the QP solver {self.solver!r} failed")
        return np.clip(F, lb, ub)


class WkMPC(MPC):
    """The frequency-shaped MPC (``mpc_wk``): :class:`MPC` whose cost adds ``w_wk`` times the
    Wk-weighted body acceleration through the Wk filter's states (as ``lqr_wk``), with the
    infinite-horizon cost-to-go of the car and the filter as terminal cost."""

    name = "mpc_wk"
