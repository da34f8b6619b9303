"""Numerics of the FMUs: accuracy against known truths, work done, ME vs CS, equilibria."""

from __future__ import annotations

import functools

import fmpy
import fmu_models as M
import numpy as np
import pytest

from h2plant.fmu.sim import FmuInstance, simulate_cs
from h2plant.reference import simulate_reference


@pytest.fixture(scope="module")
def fmus():
    return M.built_fmus()


def _step_osc(path, rtol, solver=0, h=0.1, n=50, extra=None):
    """Oscillator from rest at F = 0, force stepped to 2 N at t = 0; (t, q, v, stats)."""
    inst = FmuInstance(path)
    inst.fmu.setDebugLogging(True, ["logSolver"])
    values = {"F": 0.0, "rtol": rtol, "atol": rtol, "solver": solver, **(extra or {})}
    inst.initialize(values=values)
    inst.set({"F": 2.0})
    t = np.arange(n + 1) * h
    qv = [inst.get(["q_out", "v_out"])]
    for k in range(n):
        inst.fmu.doStep(t[k], h)
        qv.append(inst.get(["q_out", "v_out"]))
    inst.fmu.terminate()
    from h2plant.fmu.sim import parse_solver_stats

    stats = parse_solver_stats(inst.log)
    inst.fmu.freeInstance()
    qv = np.array(qv)
    return t, qv[:, 0], qv[:, 1], stats


def test_oscillator_matches_the_analytic_solution(fmus):
    t, q, v, _ = _step_osc(fmus["oscillator"].fmu, rtol=1e-8)
    qe, ve = M.oscillator_exact(t, 0.0, 2.0)
    # scaled error: atol (x nominal) + rtol |x|, as the solver controls it
    assert np.max(np.abs(q - qe) / (1e-8 * 0.1 + 1e-8 * np.abs(qe))) < 100
    assert np.max(np.abs(v - ve)) < 1e-6


@pytest.mark.parametrize("solver, name, order", [(1, "ROS34PW2", 3), (2, "RODAS4", 4),
                                                 (3, "RODAS3", 3)])
def test_work_precision_error_falls_with_rtol(fmus, solver, name, order):
    """SciPy-ivp-test style: error tracks rtol, work stays bounded and grows like rtol^-1/p."""
    errs, steps, fevals = [], [], []
    for rtol in (1e-3, 1e-5, 1e-7, 1e-9):
        t, q, v, st = _step_osc(fmus["oscillator"].fmu, rtol=rtol, solver=solver)
        qe, _ = M.oscillator_exact(t, 0.0, 2.0)
        errs.append(np.max(np.abs(q - qe)) / 0.1)
        steps.append(st["steps"])
        fevals.append(st["f"])
        assert errs[-1] < 50 * rtol, (rtol, errs[-1])
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    # the error estimate is O(h^order): 100x tighter costs ~100^(1/order) more steps
    for a, b in zip(steps, steps[1:]):
        assert b <= 1.5 * a * 100 ** (1.0 / order) + 10, steps
    limits = {"ROS34PW2": 8000, "RODAS4": 1500, "RODAS3": 8000}  # measured 6208, 1025, 6310
    assert steps[-1] <= limits[name] and fevals[-1] <= 6 * limits[name], (steps, fevals)


@pytest.mark.parametrize("solver, order", [(1, 3), (2, 4), (3, 3)])
def test_fixed_step_mode_has_the_tableau_order(fmus, solver, order):
    errs = []
    for h in (0.02, 0.01, 0.005):
        t, q, _, st = _step_osc(fmus["oscillator"].fmu, rtol=1e-3, solver=solver, h=0.1, n=20,
                                extra={"fixed_step": h})
        assert st["steps"] == round(2.0 / h) and st["rejected"] == 0
        qe, _ = M.oscillator_exact(t, 0.0, 2.0)
        errs.append(np.max(np.abs(q - qe)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.35), rates


def test_w_method_may_reuse_its_jacobian(fmus):
    _, q1, _, s1 = _step_osc(fmus["oscillator"].fmu, rtol=1e-6, solver=1,
                             extra={"jacobian_reuse": 1})
    _, q5, _, s5 = _step_osc(fmus["oscillator"].fmu, rtol=1e-6, solver=1,
                             extra={"jacobian_reuse": 5})
    assert s5["J"] * 4 <= s1["J"]
    np.testing.assert_allclose(q5, q1, atol=1e-6)


STIFF = {
    "robertson": (np.concatenate([[0.0], np.logspace(-5, 5, 41)]), None, {}),
    "vanderpol": (np.linspace(0.0, 2.0, 41), None, {}),
    "quarter_car": (np.linspace(0.0, 0.5, 251), "bump", {}),
}


def _inputs(key, t):
    if STIFF[key][1] == "bump":
        tt = t[:-1]
        z = np.where((tt >= 0.05) & (tt < 0.15), 0.03, 0.0)
        cur = np.where(tt < 0.3, 1.6, 0.3)
        return np.column_stack([z, cur])
    return None


@functools.cache
def _reference(key):
    t = STIFF[key][0]
    spec = M.ALL_SPECS[key]()
    return simulate_reference(spec, t, _inputs(key, t), rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("key", list(STIFF))
@pytest.mark.parametrize("rtol", [1e-4, 1e-7])
def test_stiff_models_match_a_tight_scipy_reference(fmus, key, rtol):
    t = STIFF[key][0]
    u = _inputs(key, t)
    ref = _reference(key)
    res = simulate_cs(fmus[key].fmu, t, u, values={"rtol": rtol, "atol": rtol})
    scale = np.abs(ref.y).max(axis=0)
    err = np.max(np.abs(res.y - ref.y) / scale)
    assert err < 30 * rtol, err
    assert res.stats["rejected"] <= 0.2 * res.stats["steps"] + 20, res.stats


def test_robertson_published_values(fmus):
    """Hairer & Wanner II, sec. IV.10: y(40) = (0.7158271, 9.185535e-6, 0.2841637)."""
    res = simulate_cs(fmus["robertson"].fmu, [0.0, 40.0], values={"rtol": 1e-8, "atol": 1e-8})
    a, b_1e4, c, total = res.y[-1]
    np.testing.assert_allclose([a, b_1e4 * 1e-4, c], [0.7158270687, 9.185534764e-6,
                                                      0.2841637457], rtol=1e-6)
    assert abs(total - 1.0) < 1e-12  # mass conservation (linear invariant, kept exactly)


def test_model_exchange_under_cvode_agrees_with_co_simulation(fmus):
    path = str(fmus["quarter_car"].fmu)
    t = np.linspace(0.0, 0.5, 501)
    u = np.column_stack([np.where(t[:-1] >= 0.1 - 1e-12, 0.02, 0.0), np.ones(500)])
    sig = np.array([(0.0, 0.0, 1.0), (0.1, 0.0, 1.0), (0.1, 0.02, 1.0), (0.5, 0.02, 1.0)],
                   dtype=[("time", float), ("z_road", float), ("I_valve", float)])
    me = fmpy.simulate_fmu(path, fmi_type="ModelExchange", input=sig, output_interval=1e-3,
                           stop_time=0.5, relative_tolerance=1e-7)
    cs = simulate_cs(path, t, u, values={"rtol": 1e-7, "atol": 1e-7})
    keep = np.r_[np.diff(me["time"]) > 0, True]  # at the input event keep the later sample
    me = me[keep]
    for i, name in enumerate(cs.outputs):
        y_me = np.interp(t, me["time"], me[name])
        sel = np.abs(t - 0.1) > 1e-9  # feedthrough sample at the event: conventions differ
        err = np.max(np.abs(y_me[sel] - cs.y[sel, i])) / np.max(np.abs(cs.y[:, i]))
        assert err < 2e-5, (name, err)


@pytest.mark.parametrize("key, values", [
    ("quarter_car", {"z_road": 0.05, "I_valve": 0.3}),
    ("quarter_car", {"z_road": -0.1, "I_valve": 1.6, "k_c": 4e8}),
    ("oscillator", {"F": 7.0}),
])
def test_started_at_equilibrium_the_state_stays_there(fmus, key, values):
    inst = FmuInstance(fmus[key].fmu)
    inst.initialize(values=values)
    x0 = inst.get(inst.states)
    nominal = np.array([float(inst.vars[n].nominal or 1.0) for n in inst.states])
    for k in range(100):
        inst.fmu.doStep(k * 0.1, 0.1)
    x = inst.get(inst.states)
    inst.free()
    drift = np.abs(x - x0) / np.maximum(np.abs(x0), nominal)
    assert np.max(drift) < 1e-9, drift


def test_two_instances_side_by_side_equal_one_alone(fmus):
    path = fmus["quarter_car"].fmu
    t = np.linspace(0.0, 0.3, 61)
    u = np.column_stack([0.02 * np.sin(40 * t[:-1]), np.full(60, 1.2)])
    alone = simulate_cs(path, t, u).y
    a = FmuInstance(path, name="a")
    b = FmuInstance(path, name="b", unzip_dir=a.unzip_dir)
    a.initialize(values={"z_road": u[0, 0], "I_valve": u[0, 1]})
    b.initialize(values={"z_road": -0.05, "I_valve": 0.4, "m_s": 600.0})
    ya = [a.get(a.outputs)]
    for k in range(60):
        a.set({"z_road": u[k, 0], "I_valve": u[k, 1]})
        b.set({"z_road": 0.05 * np.cos(30 * t[k]), "I_valve": 0.4})
        b.fmu.doStep(t[k], t[k + 1] - t[k])
        a.fmu.doStep(t[k], t[k + 1] - t[k])
        ya.append(a.get(a.outputs))
    a.free(unload=False)
    b.free()
    np.testing.assert_array_equal(np.array(ya), alone)


def test_discarded_step_rolls_back_and_may_be_retried(fmus):
    inst = FmuInstance(fmus["blowup"].fmu)
    inst.initialize()
    inst.fmu.doStep(0.0, 0.5)
    x_half = inst.get(["x_out"])[0]
    assert abs(x_half - 2.0) < 1e-4  # x = 1 / (1 - t)
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2DoStepStatus, fmi2LastSuccessfulTime

    with pytest.raises(FMICallException) as exc:
        inst.fmu.doStep(0.5, 1.0)  # through the singularity at t = 1
    assert exc.value.status == 2  # fmi2Discard
    msgs = inst.log.messages(min_status=2)
    assert any("discarded" in m and "rolled back to t = 0.5 s" in m for m in msgs), msgs
    assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.5
    assert inst.fmu.getStatus(fmi2DoStepStatus) == 2
    assert inst.get(["x_out"])[0] == x_half
    inst.fmu.doStep(0.5, 0.25)  # a shorter step from the rolled-back state succeeds
    assert abs(inst.get(["x_out"])[0] - 4.0) < 1e-3
    inst.free()
