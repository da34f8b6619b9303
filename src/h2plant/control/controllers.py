"""Semi-active controllers of the Kinetic H2 valves, each a discrete-time object.

Every controller reads production sensors (FMU output names in :attr:`Controller.inputs`: the
four body accelerations at the top mounts ``az_corner_*`` and the stroke rates
``stroke_vel_*``; on the road also ``yaw_rate``, ``ay_body`` and ``steer``-related signals) and
writes the eight CES currents ``I_valve_1..8`` (:attr:`Controller.outputs`), always within
[0.3, 1.6] A. :func:`design` builds one by name:

``constant``
    every valve at ``current`` [A].
``skyhook``
    modal skyhook: body velocities at the mounts (leaky integrals of ``az_corner_*``) are
    resolved into heave, pitch and roll rates; the demanded modal forces ``-c v`` are spread
    over the four cylinders (least-norm, no warp force) and realised through the valve map.
``groundhook``
    each cylinder damps its wheel's absolute vertical velocity (body velocity minus the stroke
    rate over the motion ratio).
``hybrid``
    ``alpha`` skyhook + ``(1 - alpha)`` groundhook.
``lqr``
    clipped-optimal: python-control ``dlqr`` on the discretised design model
    (:mod:`h2plant.control.design_model`) with the virtual forces ``F_act_*``, a Kalman
    estimator (``dlqe``) from the production sensors, and the demanded force
    ``-c_min Zdot + F_act`` mapped to currents by the exact inverse of the valve map at the
    measured stroke rate. A demand the valves cannot make (active power) gives the softest
    setting, never a force with the motion.
``lqr_wk``
    the frequency-shaped LQR: the same clipped-optimal design whose cost adds ``w_wk`` times
    the ISO 2631-1 Wk-weighted vertical body acceleration, the campaign's comfort metric,
    through the Wk filter's states appended to the design model (:class:`WkFilter`, the
    project's own :func:`~h2plant.ride.iso2631.weighting_ss`). Why: the raw accelerations at
    the mounts weigh the 1-1.5 Hz body modes twice as much as Wk does (0.48 at 1 Hz) and the
    4-16 Hz band, where Wk is near 1 and the wheels and oil columns move, no more; the plain
    LQR therefore hardens the valves in the band that the comfort metric counts most. The
    clairvoyant bound's schedule (2026-12-22, on the bound's 5 s of the class C road at
    20 m/s) cuts the Wk-weighted power in 4-8 Hz to a third of the LQR's and in 8-16 Hz to
    0.6 of it. With the Wk term the controller softens there and keeps the tyre-load weight
    for road holding: on that stretch (reduced plant) 18.4 % more comfortable than the best
    constant current at no worse road holding, where the plain LQR is 5.9 %.

On a road variant every design adds a **handling assist**: with the steering rate or the lateral
acceleration beyond a threshold, the currents rise towards the hardest setting (production CES
systems do the same from the steering-angle sensor), so a step steer rolls no more than at
1.6 A.

``mpc``
    model-predictive (:mod:`h2plant.control.mpc`): a condensed box-constrained QP over the
    valve forces on the design model every sample, inside the valve envelope and the lag, with
    the LQR's cost and estimator; ``preview=True`` adds the road ahead (not causal).
``mpc_wk``
    the frequency-shaped MPC: the MPC with ``lqr_wk``'s cost (the Wk filter's states in the
    prediction) and the infinite-horizon cost-to-go of the car and filter as terminal cost; its
    valve force decided about a nominal damper (``c_nominal``) and, causal, the rear wheels'
    road ahead from what the front wheels have run over (``wheelbase_preview``: the Kalman
    filter's delay line of the front road heights over the wheelbase at the speed).

The default gains of each design were tuned on the H2Poster FMU, class C road at 20 m/s, by
``benchmarks/tune_controllers.py`` (a grid over the gains scored by the target metric: the least
Wk-weighted comfort gain over the constant currents with a comparable dynamic tyre load); its
output is in ``benchmarks/RESULTS_tuning.md``. On the calibrated plant, with the model-based
designs compensating the campaign's 2 ms sensor delay (2026-12-22), the MPC scored -0.006 at
its 0.1 s horizon and 0.075 at 0.2 s, which misses the 2 ms control period by its median
(benchmarks/RESULTS_closed_loop.md), so the default stays 0.1 s (real time by its median,
629 us, not by its 99th percentile, 4.6 ms, in the run of 2026-12-22); the LQR 0.030, skyhook
-0.046, groundhook and hybrid below -0.29: on the calibrated plant the softest constant current
is the most comfortable, and the designs that add damping lose to it; the MPC's nominal damper
and wheelbase preview cost it comfort (-0.018 and -0.043 at 0.1 s; the preview buys it road
holding, tyre load 0.203 against 0.226), so it keeps neither. With the Wk-weighted
acceleration in the cost, lqr_wk scored 0.144 and mpc_wk 0.217 at its defaults (w_wk 1024,
c_nominal 4000 N s/m, the wheelbase preview; 0.164 as it was before, w_wk 512 with the force
as decision and no preview; 20 s on the FMU, run of 2026-12-22 after the campaign). Rerun it
when the model data change.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..vehicle import CORNERS
from .valve_map import I_MAX, I_MIN

ACC = [f"az_corner_{c}" for c in CORNERS]
VEL = [f"stroke_vel_{c}" for c in CORNERS]
VALVES = [f"I_valve_{k}" for k in range(1, 9)]
HANDLING = ["yaw_rate", "ay_body", "delta_fl", "delta_fr"]
#: Variants each controller design accepts, and the poster model its design uses.
POSTER_OF = {"H2Poster": "H2Poster", "H2Road": "H2Poster"}

#: Tuned defaults (see the module docstring and benchmarks/tune_controllers.py).
DEFAULTS = {
    "constant": {"current": 1.0},
    "skyhook": {"c_heave": 60000.0, "c_pitch": 60000.0, "c_roll": 60000.0, "highpass": 0.3},
    "groundhook": {"c_ground": 7000.0, "highpass": 0.3},
    "hybrid": {"alpha": 0.3, "c_heave": 30000.0, "c_pitch": 60000.0, "c_roll": 60000.0,
               "c_ground": 10000.0, "highpass": 0.3},
    "lqr": {"w_acc": 1.0, "w_tyre": 16.0, "w_travel": 1.0, "r_force": 3.0,
            "accel_noise": 0.05, "vel_noise": 0.005},
    "lqr_wk": {"w_wk": 128.0, "w_acc": 0.25, "w_tyre": 1.0, "w_travel": 1.0, "r_force": 5.0,
               "accel_noise": 0.05, "vel_noise": 0.005},
    "mpc": {"w_acc": 1.0, "w_tyre": 16.0, "w_travel": 1.0, "r_force": 3.0,
            "accel_noise": 0.05, "vel_noise": 0.005, "horizon": 0.1, "step": 0.01,
            "preview": False, "solver": "daqp", "lag_compensation": True, "w_wk": 0.0,
            "c_nominal": 0.0, "wheelbase_preview": False, "rear_road_noise": 1.0},
    "mpc_wk": {"w_wk": 1024.0, "w_acc": 0.25, "w_tyre": 1.0, "w_travel": 1.0, "r_force": 10.0,
               "accel_noise": 0.05, "vel_noise": 0.005, "horizon": 0.1, "step": 0.01,
               "preview": False, "solver": "daqp", "lag_compensation": True,
               "c_nominal": 4000.0, "wheelbase_preview": True, "rear_road_noise": 1.0},
}
HANDLING_DEFAULTS = {"steer_rate_full": 0.05, "ay_full": 3.0}


def _check_positive(name, value, allow_zero=True):
    try:
        ok = (not isinstance(value, (bool, str)) and np.isfinite(float(value))
              and (value >= 0 if allow_zero else value > 0))
    except (TypeError, ValueError):  # None, a list, an object: not a number
        ok = False
    if not ok:
        raise ValueError(f"{name} = {value!r}: expected a finite number "
                         f"{'>= 0' if allow_zero else '> 0'}")
    return float(value)


class Controller:
    """Base: ``dt`` [s], ``inputs`` (FMU outputs read), ``outputs`` (FMU inputs written)."""

    name = "controller"

    def __init__(self, dt: float, inputs: list[str], *, handling: bool = False,
                 steer_rate_full: float = HANDLING_DEFAULTS["steer_rate_full"],
                 ay_full: float = HANDLING_DEFAULTS["ay_full"]):
        self.dt = _check_positive("dt", dt, allow_zero=False)
        self.handling = bool(handling)
        self.steer_rate_full = _check_positive("steer_rate_full", steer_rate_full, False)
        self.ay_full = _check_positive("ay_full", ay_full, False)
        self.inputs = list(inputs) + (HANDLING if handling else [])
        self.outputs = list(VALVES)
        self._ix = {n: i for i, n in enumerate(self.inputs)}
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (estimator, filters, previous samples)."""
        self._steer_prev = None

    def _assist(self, y) -> float:
        """Handling assist level in [0, 1] from the steering rate and lateral acceleration."""
        if not self.handling:
            return 0.0
        steer = 0.5 * (y[self._ix["delta_fl"]] + y[self._ix["delta_fr"]])
        rate = 0.0 if self._steer_prev is None else (steer - self._steer_prev) / self.dt
        self._steer_prev = steer
        level = max(abs(rate) / self.steer_rate_full, abs(y[self._ix["ay_body"]]) / self.ay_full)
        return min(level, 1.0)

    def step(self, t: float, y) -> np.ndarray:
        """Currents ``I_valve_1..8`` [A] from the sensor sample ``y`` (order of ``inputs``)."""
        y = np.asarray(y, float)
        if y.shape != (len(self.inputs),):
            raise ValueError(f"{self.name}.step: y has shape {y.shape}: expected "
                             f"({len(self.inputs)},) in the order of .inputs")
        I = self._currents(t, y)
        a = self._assist(y)
        if a > 0:
            I = I + a * (I_MAX - I)
        return np.minimum(np.maximum(I, I_MIN), I_MAX)  # (np.clip is slower on 8 values)

    def _currents(self, t, y) -> np.ndarray:
        raise NotImplementedError


class ConstantCurrent(Controller):
    name = "constant"

    def __init__(self, dt, current=DEFAULTS["constant"]["current"], **kw):
        current = float(current)
        if not (I_MIN <= current <= I_MAX):
            raise ValueError(f"current = {current!r}: expected a valve current in "
                             f"[{I_MIN}, {I_MAX}] A")
        self.current = current
        super().__init__(dt, [], **kw)

    def _currents(self, t, y):
        return np.full(8, self.current)


class _ForceController(Controller):
    """Common parts: the valve map, the valve layout, body velocities at the mounts."""

    def __init__(self, dt, model, vmap, *, highpass=0.3, extra_inputs=(), **kw):
        self.model, self.vmap = model, vmap
        self.highpass = _check_positive("highpass", highpass, allow_zero=False)
        self._leak = math.exp(-2 * math.pi * self.highpass * dt)
        order = {name: k for k, name in enumerate(VALVES)}
        self._valve_of = [(order[r], order[c]) for r, c in (vmap.layout[k] for k in CORNERS)]
        m = model.mounts
        mr = model.motion_ratio
        # modal -> corner velocity: v_c = vz - x_c pitch_rate + y_c roll_rate
        self._T = np.column_stack([np.ones(4), -m[:, 0], m[:, 1]])
        self._T_pinv = np.linalg.pinv(self._T)
        # corner forces -> body generalised forces (heave, pitch, roll) through the motion ratio
        self._G = (self._T * mr[:, None]).T  # (3, 4)
        self._G_pinv = np.linalg.pinv(self._G)
        self._mr = mr
        super().__init__(dt, ACC + VEL + list(extra_inputs), **kw)

    def reset(self):
        super().reset()
        self._v_body = np.zeros(4)

    def _sense(self, y):
        acc, vel = y[:4], y[4:8]
        self._v_body = self._leak * self._v_body + self.dt * acc
        return self._v_body, vel

    def _realise(self, F, vel):
        """Currents making the corner forces ``F`` [N] at stroke rates ``vel``."""
        I_c = self.vmap.currents_for_forces(vel, F)
        I = [0.0] * 8
        for k, (ir, ic) in enumerate(self._valve_of):
            I[ir] = I[ic] = I_c[k]
        return np.array(I)

    def _skyhook_forces(self, v_body, c_heave, c_pitch, c_roll):
        modal = self._T_pinv @ v_body  # heave, pitch rate, roll rate
        Q = -np.array([c_heave, c_pitch, c_roll]) * modal
        return self._G_pinv @ Q

    def _groundhook_forces(self, v_body, vel, c_ground):
        v_wheel = v_body - vel / self._mr
        return c_ground * v_wheel


class Skyhook(_ForceController):
    name = "skyhook"

    def __init__(self, dt, model, vmap, *, c_heave, c_pitch, c_roll, highpass, **kw):
        self.c = tuple(_check_positive(n, v) for n, v in
                       (("c_heave", c_heave), ("c_pitch", c_pitch), ("c_roll", c_roll)))
        super().__init__(dt, model, vmap, highpass=highpass, **kw)

    def _currents(self, t, y):
        v_body, vel = self._sense(y)
        return self._realise(self._skyhook_forces(v_body, *self.c), vel)


class Groundhook(_ForceController):
    name = "groundhook"

    def __init__(self, dt, model, vmap, *, c_ground, highpass, **kw):
        self.c_ground = _check_positive("c_ground", c_ground)
        super().__init__(dt, model, vmap, highpass=highpass, **kw)

    def _currents(self, t, y):
        v_body, vel = self._sense(y)
        return self._realise(self._groundhook_forces(v_body, vel, self.c_ground), vel)


class Hybrid(_ForceController):
    name = "hybrid"

    def __init__(self, dt, model, vmap, *, alpha, c_heave, c_pitch, c_roll, c_ground, highpass,
                 **kw):
        self.alpha = _check_positive("alpha", alpha)
        if self.alpha > 1:
            raise ValueError(f"alpha = {alpha!r}: expected a blend in [0, 1]")
        self.c = tuple(_check_positive(n, v) for n, v in
                       (("c_heave", c_heave), ("c_pitch", c_pitch), ("c_roll", c_roll)))
        self.c_ground = _check_positive("c_ground", c_ground)
        super().__init__(dt, model, vmap, highpass=highpass, **kw)

    def _currents(self, t, y):
        v_body, vel = self._sense(y)
        F = (self.alpha * self._skyhook_forces(v_body, *self.c)
             + (1 - self.alpha) * self._groundhook_forces(v_body, vel, self.c_ground))
        return self._realise(F, vel)


class KalmanEstimator:
    """Current estimator of the design model's state from the production sensors.

    The design model (:mod:`h2plant.control.design_model`, car and road states) discretised at
    ``dt`` (zero-order hold on its force input ``F_act``); the road-velocity white noise of the
    ISO 8608 class at the speed, intensity ``v (2 pi n0)^2 Gd(n0)`` (one-sided PSD of dz/dt per
    Hz), per step ``q / dt``; the sensors ``az_corner_*`` and ``stroke_vel_*`` with white noise
    of the given standard deviations. python-control's ``dlqe`` gives the a-priori covariance;
    :meth:`update` is the measurement update ``x_k|k = x_k|k-1 + L (y_k - C x_k|k-1 - D u)``
    and :meth:`predict` the time update with the force the valves made.

    With ``wheelbase_delay`` [s] (the wheelbase over the speed, rounded to whole steps ``n``)
    the road model knows that the rear wheels run in the front wheels' tracks: each side's
    front road height enters a delay line of ``n`` samples whose end is that side's rear road
    height, and :meth:`road_ahead` gives the rear wheels' road up to that delay ahead from the
    line: a preview that is causal. The road-velocity noise drives the front heights; the rear
    heights get a noise of their own, each step of variance ``rear_road_noise`` times ``q /
    dt`` (the road-velocity noise's per-step variance, read as m^2):

    * ``rear_road_noise = 0``: the rear exactly in the front's tracks; the filter is then a
      fixed-lag smoother of the front road from the front and, later, the rear sensors;
    * large (the MPC's default 1: a step's standard deviation of 0.71 m on class C at 20 m/s):
      the rear heights are left to the rear sensors as if free, and the delay line holds the
      front road's estimates for the preview ahead. In closed loop that did better than the
      exact line (``benchmarks/RESULTS_mpc_wk_sensitivity.md``).
    """

    #: the longest delay line [steps] (2 ms steps: 2.76 m of wheelbase above 5.52 m/s)
    MAX_WHEELBASE_STEPS = 250

    def __init__(self, model, dt, *, road_class="C", speed=20.0, accel_noise, vel_noise,
                 sensor_delay=0.0, wheelbase_delay=0.0, rear_road_noise=0.0):
        import control

        from ..ride.iso8608 import road_psd

        out = model.outputs
        rows = [out.index(n) for n in ACC + VEL]
        sys_d = control.c2d(control.ss(model.A, np.hstack([model.B, model.G]), model.C[rows],
                                       np.zeros((8, 8))), dt, method="zoh")
        self.Ad, self.Bd, self.Gd = sys_d.A, sys_d.B[:, :4], sys_d.B[:, 4:]
        self.Cm, self.Dm = model.C[rows], model.D[rows]
        n0 = 0.1
        q = speed * (2 * math.pi * n0) ** 2 * float(road_psd(n0, road_class)) / 2.0
        QN = q / dt * np.eye(4)
        self.QN = QN  # the road-velocity noise covariance per step [(m/s)^2]
        self.RN = np.diag([accel_noise**2] * 4 + [vel_noise**2] * 4)
        self.dt = float(dt)
        self.n = n = self.Ad.shape[0]  # the design model's states (car, then 4 road heights)
        self.n_car = n - 4
        self.road_leak = -float(model.A[self.n_car, self.n_car])  # [1/s]
        wheelbase_delay = _check_positive("wheelbase_delay", wheelbase_delay)
        rear_road_noise = _check_positive("rear_road_noise", rear_road_noise)
        self.wheelbase_steps = nd = int(round(wheelbase_delay / dt))
        if nd > self.MAX_WHEELBASE_STEPS:
            raise ValueError(f"wheelbase_delay = {wheelbase_delay!r}: expected at most "
                             f"{self.MAX_WHEELBASE_STEPS} control steps of {dt} s (a delay "
                             "line that long is not worth its states; a higher speed or 0)")
        self._A, self._B, G, self._C = self.Ad, self.Bd, self.Gd, self.Cm
        Q = QN
        if nd:
            self._A, self._B, G, self._C, Q = self._wheelbase_augment(nd, QN, rear_road_noise)
        _, P, _ = control.dlqe(self._A, G, self._C, Q, self.RN)  # a-priori covariance
        self._L = P @ self._C.T @ np.linalg.inv(self._C @ P @ self._C.T + self.RN)
        self.L = self._L[:n]  # the gain of the design model's states
        sensor_delay = _check_positive("sensor_delay", sensor_delay)
        n = sensor_delay / dt
        if abs(n - round(n)) > 1e-6:
            raise ValueError(f"sensor_delay = {sensor_delay!r}: expected a whole number of "
                             f"control steps dt = {dt} s (0 for none)")
        self.delay_steps = int(round(n))
        self.reset()

    def _wheelbase_augment(self, nd, QN, rear_share):
        """The discretised model with each side's delay line from front to rear road height:
        states ``[x; c_l1..c_l(nd-1); c_r1..c_r(nd-1)]``, ``c_j`` the front height ``j``
        steps ago, and the rear height the front's ``nd`` steps ago."""
        n, nc = self.n, self.n_car
        m = nd - 1  # delay-line states per side
        na = n + 2 * m
        A = np.zeros((na, na))
        A[:n, :n] = self.Ad
        G = np.zeros((na, 4))
        G[:n] = self.Gd
        for side in (0, 1):  # fl -> rl, fr -> rr
            f, r = nc + side, nc + 2 + side
            first = n + side * m
            A[r, :] = 0.0
            if m:
                A[first, f] = 1.0
                for j in range(1, m):
                    A[first + j, first + j - 1] = 1.0
                A[r, first + m - 1] = 1.0
            else:
                A[r, f] = 1.0
            G[r] = 0.0
            G[r, 2 + side] = 1.0  # the rear's own noise, variance rear_share q / dt a step
        Q = QN.copy()
        Q[2:, 2:] *= rear_share
        B = np.vstack([self.Bd, np.zeros((2 * m, self.Bd.shape[1]))])
        C = np.hstack([self.Cm, np.zeros((self.Cm.shape[0], 2 * m))])
        return A, B, G, C, Q

    def reset(self) -> None:
        self._xa = np.zeros(self._A.shape[0])  # a-priori estimate x_k|k-1 (with delay lines)
        self.u = np.zeros(4)  # the force input of the last step [N]
        # with a sensor delay of n steps: x is the estimate at the measured instant k - n, and
        # the forces applied since then wait here to carry it to the present
        self._since = deque([np.zeros(4)] * self.delay_steps)
        self._xa_post = self._xa  # a-posteriori at the measured instant
        self._xa_now = self._xa  # a-posteriori carried to the present

    @property
    def x(self) -> np.ndarray:
        """The a-priori estimate of the design model's state."""
        return self._xa[:self.n]

    def update(self, ym) -> np.ndarray:
        """The a-posteriori estimate from the sensor sample ``ym`` (8: accelerations, rates).

        With ``sensor_delay`` (n steps), ``ym`` was measured n steps ago: the measurement
        update is made at that instant and the estimate carried to the present through the
        model with the forces applied since (the standard treatment of a known delay)."""
        xa = self._xa + self._L @ (ym - self._C @ self._xa - self.Dm @ self.u)
        self._xa_post = xa
        for u in self._since:
            xa = self._A @ xa + self._B @ u
        self._xa_now = xa
        return xa[:self.n].copy()

    def road_ahead(self, s) -> np.ndarray:
        """The corners' road heights ``s`` [s] ahead (array), ``(len(s), 4)`` [m], as the last
        :meth:`update` knows them: each height's estimate faded with the design model's leak
        (the best guess of a road whose velocity is white noise); with the wheelbase delay
        ``T`` the rear heights up to ``T`` ahead are the front's that the delay line holds
        (linear between its samples), and later the front's present estimate faded."""
        s = np.atleast_1d(np.asarray(s, float))
        nc, xa = self.n_car, self._xa_now
        z0 = xa[nc:nc + 4]
        Z = np.exp(-self.road_leak * s)[:, None] * z0[None, :]
        nd = self.wheelbase_steps
        if nd:
            m = nd - 1
            lag = nd - s / self.dt  # how many steps ago the front wheel was there
            for side in (0, 1):
                f, r = nc + side, nc + 2 + side
                line = np.concatenate([[xa[f]], xa[self.n + side * m:self.n + (side + 1) * m],
                                       [xa[r]]])  # the front height 0..nd steps ago
                past = lag >= 0
                Z[past, 2 + side] = np.interp(lag[past], np.arange(nd + 1), line)
                Z[~past, 2 + side] = xa[f] * np.exp(self.road_leak * lag[~past] * self.dt)
        return Z

    def stroke_rates(self, x, y) -> np.ndarray:
        """The stroke rates [m/s] a controller acts on: the measured ``y[4:8]``, or with a
        sensor delay the estimate ``x`` carried to the present (the measured ones are a delay
        old; on the bound's stretch of class C at 20 m/s with the campaign's 2 ms this moves
        ``mpc_wk`` as far as removing the delay does, ``benchmarks/RESULTS_mpc_gap.md``)."""
        if not self.delay_steps:
            return y[4:8]
        return self.Cm[4:8] @ x[:self.n] + self.Dm[4:8] @ self._since[-1]

    def predict(self, x_post, F_act) -> None:
        """Time update with the design-model force ``F_act`` [N] held over the step (with a
        sensor delay: ``F_act`` joins the forces to carry, the delayed estimate advances).
        ``x_post`` is the design-model state :meth:`update` returned (the delay lines are
        kept here)."""
        F_act = np.asarray(F_act, float)
        if not self.delay_steps:
            self.u = F_act
            xa = self._xa_post.copy()
            xa[:self.n] = x_post
            self._xa = self._A @ xa + self._B @ self.u
            return
        self.u = self._since.popleft()
        self._xa = self._A @ self._xa_post + self._B @ self.u
        self._since.append(F_act)


class ClippedLQR(_ForceController):
    """Clipped-optimal LQR with a Kalman estimator (see the module docstring); with
    ``w_wk > 0`` the frequency-shaped design :class:`WkLQR`."""

    name = "lqr"

    def __init__(self, dt, model, vmap, *, w_acc, w_tyre, w_travel, r_force, accel_noise,
                 vel_noise, w_wk=0.0, road_class="C", speed=20.0, sensor_delay=0.0, **kw):
        import control

        w_acc, w_tyre, w_travel, w_wk = (_check_positive(n, v) for n, v in
                                         (("w_acc", w_acc), ("w_tyre", w_tyre),
                                          ("w_travel", w_travel), ("w_wk", w_wk)))
        r_force = _check_positive("r_force", r_force, allow_zero=False)
        accel_noise = _check_positive("accel_noise", accel_noise, allow_zero=False)
        vel_noise = _check_positive("vel_noise", vel_noise, allow_zero=False)
        speed = _check_positive("speed", speed, allow_zero=False)
        Cz, Dz = cost_outputs(model, w_acc, w_tyre, w_travel)
        Ru = (r_force / 1000.0) ** 2 * np.eye(4)  # 1 kN of force weighs as 1 m/s2 (r = 1)
        self.est = KalmanEstimator(model, dt, road_class=road_class, speed=speed,
                                   accel_noise=accel_noise, vel_noise=vel_noise,
                                   sensor_delay=sensor_delay)
        Ad, Bd = self.est.Ad, self.est.Bd
        self.w_wk = w_wk
        if w_wk > 0:
            # the design model with the ISO 2631-1 Wk filter of the body's vertical
            # acceleration appended (WkFilter); the cost gains the weighted acceleration
            self.wk = WkFilter(model, dt)
            A, B = self.wk.augment(Ad, Bd)
            nw = self.wk.n
            Cz = np.vstack([np.hstack([Cz, np.zeros((Cz.shape[0], nw))]),
                            np.hstack([np.zeros((1, Ad.shape[0])),
                                       math.sqrt(w_wk) * self.wk.Cw])])
            Dz = np.vstack([Dz, np.zeros((1, Dz.shape[1]))])
        else:
            self.wk, A, B = None, Ad, Bd
        K, _, _ = control.dlqr(A, B, Cz.T @ Cz, Dz.T @ Dz + Ru, Cz.T @ Dz)
        self.K, self.L, self.Ad, self.Bd = K, self.est.L, Ad, Bd
        self.Cm, self.Dm = self.est.Cm, self.est.Dm
        self.c_min = model.c_min
        super().__init__(dt, model, vmap, highpass=0.3, **kw)

    def reset(self):
        super().reset()
        self.est.reset()
        if self.wk is not None:
            self.wk.reset()

    def _currents(self, t, y):
        x = self.est.update(y[:8])  # a-priori x_k|k-1 corrected with y_k
        vel = self.est.stroke_rates(x, y)
        xa = x if self.wk is None else np.concatenate([x, self.wk.w])
        F_dem = -self.c_min * vel - self.K @ xa
        I = self._realise(F_dem, vel)
        # what the valves actually make, for the estimator's input (the valve lag left out:
        # modelling it here and pre-compensating the command, as the MPC does, moved the Wk
        # RMS of the bound's stretch by 0.15 %, 2026-12-22)
        F_act = np.array(self.vmap.forces(vel, [I[i] for i, _ in self._valve_of])) \
            + self.c_min * vel
        if self.wk is not None:
            self.wk.update(x, F_act)
        self.est.predict(x, F_act)
        return I


class WkFilter:
    """The ISO 2631-1 Wk weighting of the design model's body acceleration ``az_body`` as
    filter states, for a cost on the weighted acceleration (the campaign's comfort metric).

    The filter :func:`h2plant.ride.iso2631.weighting_ss` (``"Wk"``, continuous, strictly
    proper: ``aw = Cw w``) discretised at ``dt`` with the acceleration held over the step
    (zero-order hold, as the estimator's force): ``w_{k+1} = Phi w_k + Gw az_k`` with
    ``az_k = Caz x_k + Daz F_act,k`` of the design model. :meth:`augment` appends it to the
    discretised design model; :meth:`update` runs it on the estimated state, so that the
    controller knows its states exactly (they are a function of the past estimates).
    """

    def __init__(self, model, dt):
        import scipy.linalg

        from ..ride.iso2631 import weighting_ss

        Aw, Bw, Cw, Dw = weighting_ss("Wk")
        if np.abs(Dw).max() > 0:
            raise RuntimeError("the Wk filter is expected strictly proper")
        n = Aw.shape[0]
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n:] = Aw * dt, Bw * dt
        E = scipy.linalg.expm(M)
        self.n, self.dt = n, float(dt)
        self.Phi, self.Gw, self.Cw = E[:n, :n], E[:n, n:], np.asarray(Cw, float)
        i_az = model.outputs.index("az_body")
        self.Caz, self.Daz = model.C[i_az], model.D[i_az]
        self.reset()

    def reset(self) -> None:
        self.w = np.zeros(self.n)

    def augment(self, Ad, Bd):
        """``(A, B)`` of the discretised design model ``(Ad, Bd)`` with the filter appended:
        state ``[x; w]``."""
        nx = Ad.shape[0]
        A = np.block([[Ad, np.zeros((nx, self.n))],
                      [self.Gw @ self.Caz[None, :], self.Phi]])
        B = np.vstack([Bd, self.Gw @ self.Daz[None, :]])
        return A, B

    def update(self, x, F_act) -> None:
        """Step the filter with the acceleration of state ``x`` and force ``F_act`` [N]."""
        az = float(self.Caz @ x + self.Daz @ F_act)
        self.w = self.Phi @ self.w + self.Gw[:, 0] * az

    def response(self, f):
        """Frequency response of the discretised filter at ``f`` [Hz] (from ``az`` to ``aw``,
        ``z = exp(j 2 pi f dt)``)."""
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * self.dt)
        eye = np.eye(self.n)
        return np.array([(self.Cw @ np.linalg.solve(zk * eye - self.Phi, self.Gw))[0, 0]
                         for zk in z])


class WkLQR(ClippedLQR):
    """The frequency-shaped LQR (``lqr_wk``): :class:`ClippedLQR` whose cost adds the
    Wk-weighted body acceleration through the Wk filter states (:class:`WkFilter`); see the
    module docstring."""

    name = "lqr_wk"


def cost_outputs(model, w_acc, w_tyre, w_travel):
    """``(Cz, Dz)``: the weighted outputs of the ride cost on the design model: the body
    accelerations at the mounts (1 m/s2 weighs 1), the dynamic tyre loads (10 % of the static
    load weighs 1) and the strokes (20 mm weighs 1), times the square roots of the weights."""
    out = model.outputs
    rows = {n: out.index(n) for n in out}
    zc = ([rows[f"az_corner_{c}"] for c in CORNERS], [rows[f"Fz_tyre_{c}"] for c in CORNERS],
          [rows[f"stroke_{c}"] for c in CORNERS])
    scale = [np.full(4, math.sqrt(w_acc)),
             math.sqrt(w_tyre) * 10.0 / model.static_tyre_load,  # 10 % of static: 1 m/s2
             np.full(4, math.sqrt(w_travel) / 0.02)]  # 20 mm of travel: 1 m/s2
    Cz = np.vstack([model.C[i] * s[:, None] for i, s in zip(zc, scale)])
    Dz = np.vstack([model.D[i] * s[:, None] for i, s in zip(zc, scale)])
    return Cz, Dz


NAMES = ("constant", "skyhook", "groundhook", "hybrid", "lqr", "lqr_wk", "mpc", "mpc_wk")
#: Designs built on the design model with its Kalman estimator (they take ``road_class`` and
#: ``speed``).
MODEL_BASED = ("lqr", "lqr_wk", "mpc", "mpc_wk")


def design(name: str, variant: str = "H2Poster", dt: float = 0.002, **options) -> Controller:
    """A discrete-time semi-active controller for an H2 variant.

    Parameters
    ----------
    name : one of :data:`NAMES` (``constant``, ``skyhook``, ``groundhook``, ``hybrid``,
        ``lqr``, ``lqr_wk``, ``mpc``, ``mpc_wk``).
    variant : ``"H2Poster"`` or ``"H2Road"`` (the road variant adds the handling assist).
    dt : sample time [s] (> 0).
    options : the design's gains (defaults in :data:`DEFAULTS`), plus ``handling`` (bool),
        ``steer_rate_full`` [rad/s] and ``ay_full`` [m/s2] for the handling assist, for
        ``lqr`` and ``mpc`` the ``road_class`` and ``speed`` [m/s] their Kalman filter assumes
        (the speed also sets the MPC's wheelbase preview) and the ``sensor_delay`` [s, whole
        control steps; default 0] it compensates,
        for ``mpc`` the valve lag ``time_constant`` [s] (default the plant's) and the
        ``wheelbase`` [m] of its wheelbase preview (default the car's), and
        ``plant_params`` ``{parameter: value}`` of the plant the model-based designs are built
        on (default the nominal one).
    """

    if name not in NAMES:
        raise ValueError(f"controller {name!r}: expected one of {', '.join(NAMES)}")
    if variant not in POSTER_OF:
        raise ValueError(f"variant = {variant!r}: expected one of {', '.join(POSTER_OF)} "
                         "(semi-active control needs the H2 valves)")
    _check_positive("dt", dt, allow_zero=False)
    # the handling assist is on by default on the road, except for a constant current
    kw = {"handling": options.pop("handling", variant.endswith("Road") and name != "constant")}
    for k in ("steer_rate_full", "ay_full"):
        if k in options:
            kw[k] = options.pop(k)
    plant_params = options.pop("plant_params", None)
    extra = {k: options.pop(k) for k in ("road_class", "speed", "time_constant",
                                         "sensor_delay", "wheelbase")
             if k in options and name in MODEL_BASED and (
                 k not in ("time_constant", "wheelbase") or name in ("mpc", "mpc_wk"))}
    allowed = DEFAULTS[name]
    unknown = [k for k in options if k not in allowed]
    if unknown:
        raise ValueError(f"controller {name!r}: unknown option {unknown[0]!r}; expected "
                         f"{', '.join(allowed) or 'no gains'}")
    gains = {**allowed, **options}
    if name == "constant":
        return ConstantCurrent(dt, gains["current"], **kw)
    model = _design_model_cached(POSTER_OF[variant], plant_params)
    if name in ("mpc", "mpc_wk") and "time_constant" not in extra and plant_params \
            and "ces.time_constant" in plant_params:
        extra["time_constant"] = float(plant_params["ces.time_constant"])
    vmap = _valve_map_cached()
    from .mpc import MPC, WkMPC

    cls = {"skyhook": Skyhook, "groundhook": Groundhook, "hybrid": Hybrid,
           "lqr": ClippedLQR, "lqr_wk": WkLQR, "mpc": MPC,
           "mpc_wk": WkMPC}[name]
    return cls(dt, model, vmap, **gains, **extra, **kw)


_CACHE: dict = {}


def _design_model_cached(variant, params=None):
    from .design_model import design_model

    key = ("model", variant, tuple(sorted((params or {}).items())))
    if key not in _CACHE:
        _CACHE[key] = design_model(variant, params=params)
    return _CACHE[key]


def _valve_map_cached():
    from .valve_map import ValveForceMap

    if "vmap" not in _CACHE:
        _CACHE["vmap"] = ValveForceMap()
    return _CACHE["vmap"]
