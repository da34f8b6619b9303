"""The model-predictive controller: its condensed prediction against a step-by-step simulation,
its QP against an independent solver and the unconstrained optimum, the valve envelope and the
lag it respects, road preview, the CPU per step, and refusals of bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from h2plant.control.controllers import design
from h2plant.control.mpc import SOLVERS, _discretise
from h2plant.control.valve_map import I_MAX, I_MIN


@pytest.fixture(scope="module", params=[0.0, 3500.0], ids=["force", "about_damper"])
def mpc(request):
    """The plain mpc with its force as the decision (its default) and about a nominal
    damper (``c_nominal``, as mpc_wk)."""
    return design("mpc", "H2Poster", 0.002, c_nominal=request.param)


def test_discretisation_is_exact_for_a_ramp():
    """``x+ = Ad x + Bd u + R0 r + R1 r+`` against a fine explicit integration of a random
    stable system with the input held and the disturbance linear over the step."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 4)) - 3 * np.eye(4)
    B, R = rng.standard_normal((4, 2)), rng.standard_normal((4, 1))
    h = 0.01
    Ad, Bd, R0, R1 = _discretise(A, B, R, h)
    x0, u, r0, r1 = rng.standard_normal(4), rng.standard_normal(2), 0.3, -0.7
    n = 20000
    x, dt = x0.copy(), h / n
    for k in range(n):  # midpoint rule, second order: error about (h/n)^2
        t = (k + 0.5) * dt
        xm = x + 0.5 * dt * (A @ x + B @ u + R[:, 0] * (r0 + (r1 - r0) * k * dt / h))
        x = x + dt * (A @ xm + B @ u + R[:, 0] * (r0 + (r1 - r0) * t / h))
    np.testing.assert_allclose(Ad @ x0 + Bd @ u + R0[:, 0] * r0 + R1[:, 0] * r1, x,
                               rtol=0, atol=1e-9)


def test_condensed_prediction_equals_the_simulation(mpc):
    """Stroke rates of the condensed prediction (``Vx x0 + VF F + Vr r``) against the
    discretised car stepped one prediction step at a time."""
    from h2plant.control.controllers import _design_model_cached

    dm = _design_model_cached("H2Poster")
    nx, N = mpc.nx, mpc.N
    Cv = mpc.Cv
    Abar = dm.A[:nx, :nx] + dm.B[:nx] @ np.diag(dm.c_min - mpc.c_nominal) @ Cv
    Ad, Bd, R0, R1 = _discretise(Abar, dm.B[:nx], dm.A[:nx, nx:], mpc.step_p)
    rng = np.random.default_rng(1)
    x0 = 1e-3 * rng.standard_normal(nx)
    F = 300.0 * rng.standard_normal(4 * N)
    r = 1e-2 * rng.standard_normal(4 * (N + 1))
    x, V = x0.copy(), []
    for j in range(N):
        V.append(Cv @ x)
        x = Ad @ x + Bd @ F[4 * j:4 * j + 4] + R0 @ r[4 * j:4 * j + 4] \
            + R1 @ r[4 * j + 4:4 * j + 8]
    np.testing.assert_allclose(mpc.Vx @ x0 + mpc.VF @ F + mpc.Vr @ r, np.concatenate(V),
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("c_nominal", [0.0, 3500.0])
def test_prediction_about_a_nominal_damper_is_the_car_with_that_damper(c_nominal):
    """The decision ``u = F + c_nominal v`` held over each prediction step: the condensed
    stroke rates against the design model integrated finely (midpoint rule, 400 substeps per
    step) with the valve force ``F(t) = u_k - c_nominal v(t)`` acting within the step and the
    road linear between the steps (the car's own matrices, not the condensation's)."""
    from h2plant.control.controllers import _design_model_cached

    c = design("mpc", "H2Poster", 0.002, c_nominal=c_nominal, horizon=0.05, step=0.01)
    dm = _design_model_cached("H2Poster")
    nx, N, h = c.nx, c.N, c.step_p
    A, B, Ar, Cv = dm.A[:nx, :nx], dm.B[:nx], dm.A[:nx, nx:], c.Cv
    rng = np.random.default_rng(3)
    x0 = 1e-3 * rng.standard_normal(nx)
    U = 300.0 * rng.standard_normal(4 * N)
    r = 1e-2 * rng.standard_normal(4 * (N + 1))

    def f(x, j, s):
        F = U[4 * j:4 * j + 4] - c_nominal * (Cv @ x)  # the valve force
        z = r[4 * j:4 * j + 4] + (r[4 * j + 4:4 * j + 8] - r[4 * j:4 * j + 4]) * s / h
        return A @ x + B @ (F + dm.c_min * (Cv @ x)) + Ar @ z  # F_act = F + c_min v

    x, V, n = x0.copy(), [], 400
    for j in range(N):
        V.append(Cv @ x)
        d = h / n
        for k in range(n):
            xm = x + 0.5 * d * f(x, j, k * d)
            x = x + d * f(xm, j, (k + 0.5) * d)
    V = np.concatenate(V)
    np.testing.assert_allclose(c.Vx @ x0 + c.VF @ U + c.Vr @ r, V, rtol=0,
                               atol=2e-4 * np.abs(V).max())


def test_qp_solvers_agree_and_match_the_unconstrained_optimum(mpc):
    rng = np.random.default_rng(2)
    n = mpc.H.shape[0]
    g = 50.0 * rng.standard_normal(n)
    F_free = -scipy.linalg.solve(mpc.H, g, assume_a="pos")
    mpc._F = np.zeros(n)
    np.testing.assert_allclose(mpc._solve(g, np.full(n, -1e9), np.full(n, 1e9)), F_free,
                               rtol=1e-6, atol=1e-6 * np.abs(F_free).max())
    lb, ub = -np.abs(F_free) * 0.3, np.abs(F_free) * 0.3  # many active bounds
    sols = {}
    for s in ("daqp", "qpoases"):
        c = design("mpc", solver=s, c_nominal=mpc.c_nominal)
        c._F = np.zeros(n)
        sols[s] = c._solve(g, lb, ub)
    np.testing.assert_allclose(sols["daqp"], sols["qpoases"], rtol=0,
                               atol=1e-6 * np.abs(ub).max())
    # KKT: free variables have zero gradient, bound ones the sign that keeps them there
    F = sols["daqp"]
    w = mpc.H @ F + g
    tol = 1e-6 * np.abs(g).max()
    free = (F > lb + 1e-6) & (F < ub - 1e-6)
    assert np.abs(w[free]).max() < tol
    assert np.all(w[F <= lb + 1e-6] >= -tol) and np.all(w[F >= ub - 1e-6] <= tol)


def test_first_force_inside_the_envelope_and_lag(mpc):
    """The applied effective current makes a force within the valves' envelope at the measured
    rate, and the command is what the lag needs to get there by mid-step."""
    mpc.reset()
    vm = mpc.vmap
    y = np.r_[np.full(4, 1.5), np.array([0.08, -0.05, 0.02, -0.12])]
    for k in range(30):
        e_before = mpc._e.copy()
        I = mpc.step(0.002 * k, y)
        assert I.shape == (8,) and np.all((I >= I_MIN) & (I <= I_MAX))
        cmd = I[[i for i, _ in mpc._valve_of]]
        F0 = mpc.F_first
        f_lo, f_hi = vm.force(y[4:], np.full(4, I_MIN)), vm.force(y[4:], np.full(4, I_MAX))
        assert np.all(F0 >= np.minimum(f_lo, f_hi) - 1e-6)
        assert np.all(F0 <= np.maximum(f_lo, f_hi) + 1e-6)
        a = mpc._a_mid[0]
        want = np.array(vm.currents_for_forces(y[4:], F0))
        np.testing.assert_allclose(cmd, np.clip((want - a * e_before) / (1 - a), I_MIN, I_MAX),
                                   atol=1e-12)


def test_preview_needs_the_road_and_uses_it():
    from h2plant.control.manoeuvres import IsoRoad

    c = design("mpc", preview=True)
    with pytest.raises(RuntimeError, match="attach_preview"):
        c.step(0.0, np.zeros(8))
    road = IsoRoad(name="r", rig="any", duration=1.0, speed=20.0, road_class="C", seed=4,
                   taper=0.2)
    c.attach_preview(road)
    c.reset()
    r = c._road_ahead(0.5)
    times = 0.5 + np.arange(c.N + 1) * c.step_p
    z = road.inputs(times)
    np.testing.assert_allclose(r.reshape(c.N + 1, 4)[:, 0], z["z_road_fl"], atol=2e-5)


def test_cpu_per_step_is_real_time(mpc):
    """The campaign's MPC at its 2 ms control step: median CPU per step below the step (stated
    in benchmarks/RESULTS_closed_loop.md; this machine is shared, hence the median)."""
    from control_timing import median_step_cpu

    mpc.reset()
    assert mpc.dt == 0.002
    assert median_step_cpu(mpc, 400) < mpc.dt


@pytest.mark.parametrize("opts, text", [
    ({"horizon": 1.0}, "horizon = 1.0: expected"),
    ({"step": 0.003}, "step = 0.003: expected a multiple"),
    ({"solver": "cplex"}, "solver = 'cplex': expected one of"),
    ({"r_force": 0.0}, "r_force = 0.0"),
    ({"gain": 1.0}, "unknown option 'gain'"),
])
def test_bad_options_are_refused_by_name(opts, text):
    with pytest.raises(ValueError) as exc:
        design("mpc", **opts)
    assert text in str(exc.value)
    assert set(SOLVERS) >= {"daqp", "qpoases"}
