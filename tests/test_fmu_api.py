"""The FMI 2.0 API of the generic layer: refused calls, FMU states, derivatives, memory."""

from __future__ import annotations

import ctypes
import math
import subprocess
from pathlib import Path

import fmu_models as M
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Error
from required_tools import require_tool

from h2plant.fmu.build import fmi_headers_dir
from h2plant.fmu.sim import FmuInstance

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fmus():
    return M.built_fmus()


@pytest.fixture
def qc(fmus):
    """An initialised Co-Simulation instance of the quarter car."""
    inst = FmuInstance(fmus["quarter_car"].fmu)
    inst.initialize(values={"z_road": 0.0, "I_valve": 1.0})
    yield inst
    inst.free()


def raw_refused(inst, name, argtypes, *args) -> str:
    """Call an fmi2 function through ctypes (also one that fmpy does not bind for this
    interface); it must return fmi2Error; return its logged message."""
    fn = getattr(inst.fmu.dll, name)
    fn.argtypes = [ctypes.c_void_p, *argtypes]
    fn.restype = ctypes.c_int
    inst.log.clear()
    assert fn(inst.fmu.component, *args) == fmi2Error
    msgs = inst.log.messages(min_status=fmi2Error)
    assert msgs, "a refused call must log why"
    return msgs[-1]


def _run(inst, t0, n=10, h=0.01):
    for k in range(n):
        inst.fmu.doStep(t0 + k * h, h)
    return inst.get(inst.outputs)


# ---- refused calls --------------------------------------------------------------------------

def test_bad_calls_are_refused_with_a_message_and_change_nothing(fmus, qc):
    f, vr = qc.fmu, qc.vars
    state0 = qc.get(qc.states)

    msg = M.refused(qc, f.setReal, [vr["I_valve"].valueReference], [float("nan")])
    assert "I_valve = nan" in msg and "finite" in msg
    msg = M.refused(qc, f.setReal, [vr["I_valve"].valueReference], [2.0])
    assert "I_valve = 2" in msg and "[0.3, 1.6] A" in msg
    msg = M.refused(qc, f.setReal, [vr["I_valve"].valueReference], [0.1])
    assert "outside its range" in msg
    msg = M.refused(qc, f.setReal, [vr["I_valve"].valueReference], [1.6 + 1e-9])
    assert "1.600000001" in msg
    # an interpolating master's rounding past a limit is taken as the limit
    f.setReal([vr["I_valve"].valueReference], [np.nextafter(1.6, 2.0)])
    assert qc.get(["I_valve"])[0] == 1.6
    f.setReal([vr["I_valve"].valueReference], [1.0])
    # all or nothing: a good value next to a bad one is not applied either
    msg = M.refused(qc, f.setReal, [vr["z_road"].valueReference, vr["I_valve"].valueReference],
                  [0.01, 5.0])
    assert qc.get(["z_road"])[0] == 0.0
    msg = M.refused(qc, f.setReal, [vr["m_s"].valueReference], [500.0])
    assert "m_s is a fixed parameter" in msg and "step complete" in msg
    msg = M.refused(qc, f.setReal, [vr["state.z_s"].valueReference], [0.0])
    assert "state.z_s" in msg and "cannot be set" in msg
    msg = M.refused(qc, f.setReal, [vr["z_body"].valueReference], [0.0])
    assert "z_body is an output" in msg
    msg = M.refused(qc, f.setReal, [vr["time"].valueReference], [1.0])
    assert "independent variable" in msg
    msg = M.refused(qc, f.setReal, [123456], [1.0])
    assert "unknown value reference 123456" in msg
    msg = M.refused(qc, f.getReal, [123456])
    assert "unknown value reference" in msg
    msg = M.refused(qc, f.setInteger, [vr["rtol"].valueReference], [1])
    assert "rtol" in msg and "Real variable" in msg
    msg = M.refused(qc, f.getBoolean, [vr["rtol"].valueReference])
    assert "no Boolean variables" in msg
    msg = M.refused(qc, f.doStep, 0.0, 0.0)
    assert "communicationStepSize = 0" in msg and "positive" in msg
    msg = M.refused(qc, f.doStep, 0.0, -0.01)
    assert "expected a positive" in msg
    msg = M.refused(qc, f.doStep, 0.0, float("inf"))
    assert "finite" in msg
    msg = M.refused(qc, f.doStep, 0.5, 0.01)
    assert msg == "Expected currentCommunicationPoint = 0 but was 0.5."
    msg = M.refused(qc, f.enterInitializationMode)
    assert "not allowed in step complete" in msg and "instantiated" in msg
    msg = M.refused(qc, f.exitInitializationMode)
    assert "not allowed in step complete (allowed in: initialization mode)" in msg
    msg = M.refused(qc, f.setDebugLogging, True, ["logEverything"])
    assert "unknown log category logEverything" in msg
    msg = M.refused(qc, f.getRealOutputDerivatives, [vr["z_body"].valueReference], [1])
    assert "maxOutputDerivativeOrder = 0" in msg
    msg = M.refused(qc, f.setRealInputDerivatives, [vr["z_road"].valueReference], [2], [0.0])
    assert "order 2 for z_road" in msg and "only order 1" in msg
    msg = M.refused(qc, f.getDirectionalDerivative, [vr["z_body"].valueReference],
                  [vr["m_s"].valueReference], [1.0])
    assert "known m_s is not a state or an input" in msg
    # nothing changed: the instance still runs as if no bad call had been made
    np.testing.assert_array_equal(qc.get(qc.states), state0)
    other = FmuInstance(fmus["quarter_car"].fmu, unzip_dir=qc.unzip_dir)
    other.initialize(values={"z_road": 0.0, "I_valve": 1.0})
    qc.set({"z_road": 0.01})
    other.set({"z_road": 0.01})
    np.testing.assert_array_equal(_run(qc, 0.0), _run(other, 0.0))
    other.free(unload=False)


def test_calls_in_the_wrong_state_are_refused(fmus):
    inst = FmuInstance(fmus["quarter_car"].fmu)
    msg = M.refused(inst, inst.fmu.doStep, 0.0, 0.01)
    assert "fmi2DoStep: not allowed in instantiated" in msg
    msg = M.refused(inst, inst.fmu.getReal, [inst.vars["z_body"].valueReference])
    assert "not allowed in instantiated" in msg
    msg = M.refused(inst, inst.fmu.exitInitializationMode)
    assert "allowed in: initialization mode" in msg
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    # initial unknowns can be inquired in initialisation mode (computed on demand)
    z = inst.get(["state.z_s", "Fz_tyre"])
    assert z[0] < 0 and abs(z[1] - 440 * M.G) < 1e-6
    inst.fmu.exitInitializationMode()
    # Model Exchange functions on a Co-Simulation instance
    msg = raw_refused(inst, "fmi2SetTime", [ctypes.c_double], 1.0)
    assert "instantiated for Co-Simulation" in msg
    inst.fmu.terminate()
    msg = M.refused(inst, inst.fmu.doStep, 0.0, 0.01)
    assert "not allowed in terminated" in msg
    inst.fmu.reset()  # back to instantiated, defaults restored
    inst.initialize()
    inst.fmu.doStep(0.0, 0.01)
    inst.free()


def test_model_exchange_refuses_bad_states(fmus):
    inst = FmuInstance(fmus["quarter_car"].fmu, interface="ModelExchange")
    inst.initialize()
    x = (ctypes.c_double * 5)(*([float("nan")] * 5))
    arr = [ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
    msg = raw_refused(inst, "fmi2SetContinuousStates", arr, x, 5)
    assert "x[0] = nan" in msg
    msg = raw_refused(inst, "fmi2GetDerivatives", arr, x, 4)
    assert "nx = 4, expected 5" in msg
    msg = raw_refused(inst, "fmi2DoStep", [ctypes.c_double, ctypes.c_double, ctypes.c_int],
                      0.0, 0.01, 1)
    assert "instantiated for Model Exchange" in msg
    msg = raw_refused(inst, "fmi2GetEventIndicators", arr, x, 1)
    assert "expected 0" in msg
    inst.free()


def test_initialisation_is_refused_when_the_equilibrium_is_not_found(fmus):
    inst = FmuInstance(fmus["blowup"].fmu)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set({"a": 2.0})  # the capped Newton does not converge for a = 2
    inst.fmu.enterInitializationMode()
    msg = M.refused(inst, inst.fmu.exitInitializationMode)
    assert "static equilibrium not found" in msg and "init_tol = 1e-10" in msg
    inst.set({"a": 1.0})  # still in initialisation mode: fix the parameter and retry
    inst.fmu.exitInitializationMode()
    assert inst.get(["x_out"])[0] == 1.0
    inst.free()


def test_wrong_guid_is_refused(fmus):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from h2plant.fmu.sim import LogRecorder

    path = str(fmus["oscillator"].fmu)
    md = read_model_description(path)
    log = LogRecorder()
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=log.callbacks)
    assert any("but this binary of TestOscillator has GUID" in m for m in log.messages())
    fmu.freeLibrary()


# ---- FMU state -------------------------------------------------------------------------------

def test_get_set_fmu_state_gives_identical_outputs(qc):
    qc.set({"z_road": 0.02, "I_valve": 0.6})
    _run(qc, 0.0, n=5)
    st = qc.fmu.getFMUstate()
    first = [_run(qc, 0.05 + 0.01 * k, n=1) for k in range(10)]
    qc.fmu.setFMUstate(st)
    again = [_run(qc, 0.05 + 0.01 * k, n=1) for k in range(10)]
    np.testing.assert_array_equal(np.array(again), np.array(first))
    qc.fmu.freeFMUstate(st)


def test_serialised_state_survives_a_fresh_instance_and_bad_blobs_are_refused(fmus, qc):
    qc.set({"z_road": 0.02, "I_valve": 1.6})
    _run(qc, 0.0, n=5)
    st = qc.fmu.getFMUstate()
    blob = bytes(qc.fmu.serializeFMUstate(st))
    qc.fmu.freeFMUstate(st)
    expected = [_run(qc, 0.05 + 0.01 * k, n=1) for k in range(5)]

    fresh = FmuInstance(fmus["quarter_car"].fmu, unzip_dir=qc.unzip_dir, name="fresh")
    fresh.initialize()  # different inputs; the state brings its own
    st2 = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(st2)
    got = [_run(fresh, 0.05 + 0.01 * k, n=1) for k in range(5)]
    np.testing.assert_array_equal(np.array(got), np.array(expected))
    assert fresh.get(["I_valve"])[0] == 1.6

    corrupted = bytearray(blob)
    corrupted[len(blob) // 2] ^= 0x01
    msg = M.refused(fresh, fresh.fmu.deSerializeFMUstate, bytes(corrupted))
    assert "checksum" in msg
    msg = M.refused(fresh, fresh.fmu.deSerializeFMUstate, blob[:100])
    assert "bytes" in msg
    msg = M.refused(fresh, fresh.fmu.deSerializeFMUstate, b"\0" * len(blob))
    assert "bad magic" in msg
    # a state of another FMU (other GUID) is refused
    osc = FmuInstance(fmus["oscillator"].fmu)
    osc.initialize()
    so = osc.fmu.getFMUstate()
    foreign = bytes(osc.fmu.serializeFMUstate(so))
    osc.fmu.freeFMUstate(so)
    osc.free()
    msg = M.refused(fresh, fresh.fmu.deSerializeFMUstate, foreign)
    assert "belongs to GUID" in msg
    fresh.fmu.freeFMUstate(st2)
    fresh.free(unload=False)


def test_state_of_a_model_exchange_instance_is_refused_by_co_simulation(fmus, qc):
    me = FmuInstance(fmus["quarter_car"].fmu, interface="ModelExchange", unzip_dir=qc.unzip_dir)
    me.initialize()
    st = me.fmu.getFMUstate()
    blob = bytes(me.fmu.serializeFMUstate(st))
    me.fmu.freeFMUstate(st)
    me.free(unload=False)
    msg = M.refused(qc, qc.fmu.deSerializeFMUstate, blob)
    assert "Model Exchange instance" in msg


def test_rk4_without_fixed_steps_is_fine_for_model_exchange_and_its_terminated_state(fmus, qc):
    """Model Exchange does not use the Co-Simulation solver: solver = 6 with fixed_step = 0
    initialises there. The state of such an instance after fmi2Terminate is accepted by a
    Co-Simulation instance (found by review: the RK4 check ran in the state restore and refused
    it after the state had been applied)."""
    me = FmuInstance(fmus["quarter_car"].fmu, interface="ModelExchange", unzip_dir=qc.unzip_dir)
    me.initialize(values={"solver": 6})
    me.fmu.terminate()
    st = me.fmu.getFMUstate()
    blob = bytes(me.fmu.serializeFMUstate(st))
    me.fmu.freeFMUstate(st)
    me.free(unload=False)
    cs = FmuInstance(fmus["quarter_car"].fmu, unzip_dir=qc.unzip_dir)
    cs.initialize()
    st = cs.fmu.deSerializeFMUstate(blob)
    cs.fmu.setFMUstate(st)  # fmi2OK: a terminated state, no step can follow
    cs.fmu.freeFMUstate(st)
    cs.free(unload=False)


# ---- directional derivatives ---------------------------------------------------------------

def test_directional_derivatives_equal_central_differences(fmus):
    inst = FmuInstance(fmus["quarter_car"].fmu, interface="ModelExchange")
    inst.initialize(values={"z_road": 0.01, "I_valve": 0.8})
    f = inst.fmu
    x0 = inst.get(inst.states) + np.array([0.01, 0.2, 0.002, -0.3, 80.0])

    def set_x(x):
        f.setContinuousStates((ctypes.c_double * 5)(*x), 5)

    set_x(x0)
    ders = [f"der({s})" for s in inst.states]
    unknowns = ders + inst.outputs
    uvr = inst.vr(unknowns)
    knowns = inst.states + inst.inputs
    nominal = np.array([float(inst.vars[n].nominal or 1.0) for n in knowns])

    def values(x, u):
        set_x(x)
        inst.set(dict(zip(inst.inputs, u)))
        return inst.get(unknowns)

    u0 = inst.get(inst.inputs)
    for j, name in enumerate(knowns):
        d = np.array(f.getDirectionalDerivative(uvr, inst.vr([name]), [1.0]))
        h = 1e-5 * nominal[j]
        dx, du = np.zeros(5), np.zeros(2)
        (dx if j < 5 else du)[j % 5 if j < 5 else j - 5] = h
        fd = (values(x0 + dx, u0 + du) - values(x0 - dx, u0 - du)) / (2 * h)
        values(x0, u0)
        scale = np.maximum(np.abs(fd), 1e-6 * np.abs(fd).max())
        assert np.max(np.abs(d - fd) / scale) < 1e-6, (name, d, fd)
    # several knowns at once: a linear combination
    seed = [0.3, -1.0]
    d2 = np.array(f.getDirectionalDerivative(uvr, inst.vr(["state.z_s", "z_road"]), seed))
    d_a = np.array(f.getDirectionalDerivative(uvr, inst.vr(["state.z_s"]), [1.0]))
    d_b = np.array(f.getDirectionalDerivative(uvr, inst.vr(["z_road"]), [1.0]))
    np.testing.assert_allclose(d2, 0.3 * d_a - d_b, rtol=1e-12, atol=1e-9)
    inst.free()


# ---- memory ----------------------------------------------------------------------------------

@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc")
def test_thousand_instantiate_simulate_free_cycles_leave_memory_flat(fmus):
    inst = FmuInstance(fmus["quarter_car"].fmu)
    f = inst.fmu
    f.fmi2FreeInstance(f.component)
    vr_in = inst.vr(["z_road"])

    def cycle():
        f.instantiate(callbacks=inst.log.callbacks)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        for k in range(5):
            f.setReal(vr_in, [0.01 * k])
            f.doStep(0.01 * k, 0.01)
        st = f.getFMUstate()
        f.freeFMUstate(st)
        f.terminate()
        f.fmi2FreeInstance(f.component)

    for _ in range(200):  # warm-up: allocator pools, ctypes caches
        cycle()
    before = M.rss_kib()
    for _ in range(1000):
        cycle()
    grown = M.rss_kib() - before
    f.freeLibrary()
    assert grown < 512, f"RSS grew by {grown} KiB over 1000 cycles"


def test_valgrind_memcheck_on_a_c_driver(fmus, tmp_path):
    require_tool("valgrind")
    driver = tmp_path / "fmu_driver"
    subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror",
                    "-I", str(fmi_headers_dir()), str(ROOT / "benchmarks" / "fmu_driver.c"),
                    "-ldl", "-o", str(driver)], check=True, capture_output=True)
    r = fmus["quarter_car"]
    inst_dir = r.work_dir / "fmu"
    vr = {v.name: v.valueReference
          for v in __import__("fmpy").read_model_description(str(r.fmu)).modelVariables}
    cmd = ["valgrind", "--leak-check=full", "--show-leak-kinds=all",
           "--errors-for-leak-kinds=all", "--error-exitcode=9", "-q", str(driver),
           str(inst_dir), "TestQuarterCar", r.guid, "--stop", "0.05", "--step", "0.01",
           "--cycles", "3", "--exercise", "--me", "5", "--quiet",
           "--set", f"{vr['z_road']}=0.02", "--get", str(vr["z_body"])]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "logged_errors=21" in proc.stdout  # the refused calls of --exercise, 7 per cycle
    z = float(proc.stdout.split("=")[-1])
    assert math.isfinite(z)


# ---- logging and solver defaults ---------------------------------------------------------------

def test_log_categories_are_honoured(fmus):
    inst = FmuInstance(fmus["oscillator"].fmu)  # loggingOn = false
    inst.initialize()
    inst.fmu.doStep(0.0, 0.1)
    assert inst.log.records == []  # nothing but errors is logged by default
    inst.fmu.setDebugLogging(True, ["logSolver"])
    inst.fmu.doStep(0.1, 0.1)
    cats = {c for _, c, _ in inst.log.records}
    assert cats == {"logSolver"}
    assert "steps" in inst.log.messages(category="logSolver")[-1]
    inst.fmu.setDebugLogging(True, ["logFmiCall"])
    inst.log.clear()
    inst.fmu.getReal([inst.vars["q_out"].valueReference])
    assert inst.log.messages(category="logFmiCall") == ["fmi2GetReal"]
    inst.fmu.setDebugLogging(False, [])  # all debug categories off; errors stay on
    inst.log.clear()
    M.refused(inst, inst.fmu.doStep, 5.0, 0.1)
    inst.fmu.setDebugLogging(False, ["logStatusError"])  # errors can be silenced explicitly
    inst.log.clear()
    with pytest.raises(FMICallException):
        inst.fmu.doStep(5.0, 0.1)
    assert inst.log.records == []
    inst.free()


@pytest.mark.parametrize("values, expected", [
    ({}, "solver ROS34PW2, jacobian reuse 30,"),
    ({"fixed_step": 0.01}, "solver ROS34PW2, jacobian reuse 1,"),
    ({"fixed_step": 0.01, "jacobian_reuse": 10}, "solver ROS34PW2, jacobian reuse 10,"),
    ({"solver": 2}, "solver RODAS4, jacobian reuse 1,"),  # not a W-method: fresh every step
    ({"solver": 3}, "solver RODAS3, jacobian reuse 1,"),
    ({"solver": 4}, "solver DOPRI5,"),
    ({"solver": 5}, "solver AUTO (DOPRI5 / ROS34PW2), jacobian reuse 30,"),
    ({"solver": 6, "fixed_step": 0.01}, "solver RK4 (fixed steps),"),
])
def test_measured_defaults_of_tableau_and_jacobian_reuse(fmus, values, expected):
    inst = FmuInstance(fmus["oscillator"].fmu)
    inst.fmu.setDebugLogging(True, ["logSolver"])
    inst.initialize(values=values)
    assert expected in inst.log.messages(category="logSolver")[0]
    inst.fmu.doStep(0.0, 1.0)
    inst.fmu.terminate()
    last = inst.log.messages(category="logSolver")[-1]
    assert last.startswith("solver statistics")
    # RK4 estimates no error, so it reports no share of it
    assert ("largest error share: state." in last) == (values.get("solver") != 6), last
    inst.free()


@pytest.mark.parametrize("values, steps, f, jac, explicit", [
    # DOPRI5: first same as last, and the call's last step without its last stage
    ({"solver": 4, "fixed_step": 0.01}, 100, 100 * 6, 0, 100),
    ({"solver": 5, "fixed_step": 0.01}, 100, 100 * 4, 100, 0),  # AUTO's fixed steps: ROS34PW2
    ({"solver": 6, "fixed_step": 0.01}, 100, 100 * 4, 0, 100),  # RK4: 4 per step, no FSAL
])
def test_fixed_steps_of_the_explicit_and_auto_methods(fmus, values, steps, f, jac, explicit):
    """One doStep of 1 s in fixed 10 ms steps on the oscillator: the counts of each method, and
    the explicit-step count and method switches that fmi2Terminate reports."""
    import re

    inst = FmuInstance(fmus["oscillator"].fmu)
    inst.fmu.setDebugLogging(True, ["logSolver"])
    inst.initialize(values=values)
    inst.fmu.doStep(0.0, 1.0)
    inst.fmu.terminate()
    last = inst.log.messages(category="logSolver")[-1]
    st = {k: int(v) for v, k in re.findall(r"(\d+) (steps|f|J)\b", last)}
    assert (st["steps"], st["f"], st["J"]) == (steps, f, jac), last
    assert f"of the steps {explicit} explicit (DOPRI5 or RK4), 0 method switches" in last, last
    inst.free()


def test_auto_on_a_non_stiff_model_takes_only_explicit_steps(fmus):
    """AUTO on the oscillator (not stiff at rtol 1e-6): every step DOPRI5, no Jacobian, no switch,
    and the same solution as DOPRI5 alone, to the bit."""
    import re

    out = {}
    for solver in (4, 5):
        inst = FmuInstance(fmus["oscillator"].fmu)
        inst.fmu.setDebugLogging(True, ["logSolver"])
        inst.initialize(values={"solver": solver, "rtol": 1e-6, "atol": 1e-6})
        for k in range(20):
            inst.fmu.doStep(0.1 * k, 0.1)
        y = inst.get(inst.states)
        inst.fmu.terminate()
        last = inst.log.messages(category="logSolver")[-1]
        steps = int(re.search(r"(\d+) steps", last).group(1))
        assert f"of the steps {steps} explicit (DOPRI5 or RK4), 0 method switches" in last, last
        assert " 0 J," in last, last
        out[solver] = y
    np.testing.assert_array_equal(out[4], out[5])


def test_an_unknown_solver_is_refused_by_name_and_range(fmus):
    """`solver` = 7 (there are 0-6) is refused at setting, naming the value and the range; a
    dimensionless unit is not printed after the numbers."""
    from h2plant.fmu.sim import FmuError

    inst = FmuInstance(fmus["oscillator"].fmu)
    with pytest.raises(FmuError, match=r"solver = 7 is outside its range: expected a value in "
                                       r"\[0, 6\]$"):
        inst.set({"solver": 7})
    inst.set({"solver": 5})  # the instance is still usable
    inst.initialize()
    inst.fmu.doStep(0.0, 0.1)
    inst.free()


def test_rk4_without_fixed_steps_is_refused_at_initialisation_with_what_to_set(fmus):
    """RK4 (solver = 6) has no error estimate: with fixed_step = 0 fmi2ExitInitializationMode
    refuses it, naming both values and the alternatives. After fmi2Reset the same instance runs
    with fixed steps: the oscillator's step response (F from 1 to 3 N) against the analytic
    solution over 1 s, with one fixed step per doStep, falls 16x when the step halves (order
    4)."""
    inst = FmuInstance(fmus["oscillator"].fmu)
    with pytest.raises(FMICallException):
        inst.initialize(values={"solver": 6})
    msg = inst.log.messages()[-1]
    assert "solver = 6 (RK4) takes fixed steps only and fixed_step = 0" in msg, msg
    assert "expected fixed_step > 0" in msg and "solver = 4 (DOPRI5)" in msg, msg
    inst.fmu.reset()
    errs = []
    for h in (0.02, 0.01):
        if errs:
            inst = FmuInstance(fmus["oscillator"].fmu)
        inst.initialize(values={"solver": 6, "fixed_step": h})
        inst.set({"F": 3.0})
        n = int(round(1.0 / h))
        for k in range(n):
            inst.fmu.doStep(h * k, h)
        q, v = M.oscillator_exact(1.0, 1.0, 3.0)
        y = np.array(inst.get(inst.states))
        errs.append(np.abs(y - [q, v]).max())
        inst.free()
    assert errs[0] < 1e-4 and 14.0 < errs[0] / errs[1] < 18.0, errs


@pytest.mark.parametrize("solver, says", [
    (4, ("stable only while fixed_step times the largest", "solver = 6 (RK4", "solver = 1")),
    (6, ("RK4 (solver = 6)", "about 2.8", "solver = 1")),
])
def test_an_unstable_explicit_fixed_step_is_discarded_with_the_reason(fmus, solver, says):
    """DOPRI5 (solver = 4) and RK4 (6) on fixed steps far beyond their stability boundaries (the
    stiff Robertson model, 1 s steps): the step is discarded, the states roll back to the
    communication point, and the message says why and what to change."""
    inst = FmuInstance(fmus["robertson"].fmu)
    inst.initialize(values={"solver": solver, "fixed_step": 1.0})
    with pytest.raises(FMICallException):
        for k in range(100):
            before = inst.get(inst.states)
            inst.fmu.doStep(10.0 * k, 10.0)
    msg = inst.log.messages()[-1]
    assert "discarded" in msg and all(s in msg for s in says), msg
    np.testing.assert_array_equal(inst.get(inst.states), before)
    inst.free()


# ---- solver presets ---------------------------------------------------------------------------

SOLVER_NAMES = ("solver", "rtol", "atol", "jacobian_reuse", "max_step", "fixed_step")


def _solver_values(inst) -> dict:
    """The solver parameters as the FMU reports them (after initialisation: in effect)."""
    out = {}
    for n in SOLVER_NAMES:
        v = inst.vars[n]
        vr = [v.valueReference]
        out[n] = (inst.fmu.getInteger(vr)[0] if v.type == "Integer" else inst.fmu.getReal(vr)[0])
    return out


def _preset_run(fmus, values=None, tolerance=None, n=50):
    """Outputs after n steps of 1 ms on a 1 cm road step and the solver values in effect."""
    inst = FmuInstance(fmus["quarter_car"].fmu)
    try:
        inst.initialize(values={"z_road": 0.0, "I_valve": 1.0, **(values or {})},
                        tolerance=tolerance)
        eff = _solver_values(inst)
        inst.set({"z_road": 0.01})
        y = _run(inst, 0.0, n=n, h=1e-3)
        return eff, y
    finally:
        inst.free()


def test_the_task_preset_fills_in_what_the_master_does_not_set(fmus):
    task = M.QC_PRESETS["task"]["values"]
    md = fmus["quarter_car"]
    inst = FmuInstance(md.fmu)
    var = inst.vars["solver_preset"]
    assert var.type == "Integer" and int(var.start) == 0 and int(var.max) == 1
    assert "1 = task (solver = 1, rtol = 0.001, atol = 0.002, jacobian_reuse = 7" in \
        var.description
    before = {n: (int if inst.vars[n].type == "Integer" else float)(inst.vars[n].start)
              for n in SOLVER_NAMES}  # the start values
    inst.free()
    # preset 0 (the default): the start values stay in effect
    eff0, y0 = _preset_run(fmus)
    assert eff0 == before
    # preset 1: its four values in effect, the others kept; the same numbers as setting them
    eff1, y1 = _preset_run(fmus, {"solver_preset": 1})
    assert eff1 == {**before, **task}
    _, y_explicit = _preset_run(fmus, dict(task))
    np.testing.assert_array_equal(y1, y_explicit)
    assert not np.array_equal(y1, y0)  # and it is another setting than trace
    # an explicit setting overrides the preset, the rest of the preset still applies
    eff2, _ = _preset_run(fmus, {"solver_preset": 1, "rtol": 1e-5, "solver": 4})
    assert eff2 == {**before, **task, "rtol": 1e-5, "solver": 4}
    # explicit at its start value is still explicit
    eff3, _ = _preset_run(fmus, {"solver_preset": 1, "atol": before["atol"]})
    assert eff3["atol"] == before["atol"] and eff3["rtol"] == task["rtol"]
    # fmi2SetupExperiment's tolerance is rtol unless the master chose a preset that sets it
    eff4, _ = _preset_run(fmus, tolerance=1e-7)
    assert eff4["rtol"] == 1e-7
    eff5, _ = _preset_run(fmus, {"solver_preset": 1}, tolerance=1e-7)
    assert eff5["rtol"] == task["rtol"]


def test_a_preset_survives_fmu_state_and_reset_and_a_bad_one_is_refused(fmus):
    task = M.QC_PRESETS["task"]["values"]
    inst = FmuInstance(fmus["quarter_car"].fmu)
    try:
        inst.initialize(values={"z_road": 0.0, "I_valve": 1.0, "solver_preset": 1,
                                "rtol": 1e-5})
        _run(inst, 0.0, n=5, h=1e-3)
        blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
        y_a = _run(inst, 0.005, n=20, h=1e-3)
        # a fresh instance at trace takes the preset and the explicit rtol from the state
        other = FmuInstance(fmus["quarter_car"].fmu)
        try:
            other.initialize(values={"z_road": 0.0, "I_valve": 1.0})
            other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
            assert _solver_values(other) == {**_solver_values(inst), **task, "rtol": 1e-5}
            np.testing.assert_array_equal(_run(other, 0.005, n=20, h=1e-3), y_a)
        finally:
            other.free()
        # fmi2Reset forgets both: trace again
        inst.fmu.reset()
        inst.initialize(values={"z_road": 0.0, "I_valve": 1.0})
        assert _solver_values(inst)["rtol"] == float(inst.vars["rtol"].start)
        assert _solver_values(inst)["solver"] == int(inst.vars["solver"].start)
    finally:
        inst.free()
    bad = FmuInstance(fmus["quarter_car"].fmu)
    try:
        msg = M.refused(bad, bad.fmu.setInteger, [bad.vars["solver_preset"].valueReference], [2])
        assert "solver_preset" in msg
    finally:
        bad.free()
