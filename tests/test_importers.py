"""The FMUs under masters that no one here wrote, as those masters behave (issue 27, part A).

CI cannot download the masters, so each is re-enacted from its published source:

- Reference-FMUs' ``fmusim`` 0.0.39, Model Exchange with CVODE (``tests/fmusim_like.py``): it
  re-initialises CVODE after an event only when ``fmi2NewDiscreteStates`` reports
  ``valuesOfContinuousStatesChanged`` or ``nominalsOfContinuousStatesChanged``. Before issue 27
  the road FMUs reported neither, and over the 0.1 m bump at 4 m the body did not move
  (max |z_body| 1e-15 m against 0.0684 m in Co-Simulation) at every output interval.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmusim_like import simulate_me_fmusim

# the reproduction: the paper's 0.1 m sleeping policeman (3 m long, 1 m slopes) at
# x = 4 m, so that the front wheels reach it at 0.28 s, when CVODE's steps on the flat road at
# rest have grown to a third of a second (0.038 -> 0.381 s without the restart)
BUMP = {"road.bump_height": 0.1, "road.bump_start": 4.0}
STOP = 3.0  # [s]: the body has settled again (Fig. 13's window)


@pytest.fixture(scope="module")
def cs_bump(built_fmus):
    """Co-Simulation (the FMU's own error-controlled solver) at 1 ms: the reference."""
    return {name: simulate_fmu(str(built_fmus[name]), fmi_type="CoSimulation", stop_time=STOP,
                               output_interval=1e-3, start_values=BUMP, output=["z_body"])
            for name in ("H2Road", "RefRoad")}


@pytest.mark.parametrize("name", ["H2Road", "RefRoad"])
@pytest.mark.parametrize("interval", [1e-3, 2e-3, 5e-2])
def test_fmusim_me_restarts_at_the_road_events(built_fmus, cs_bump, name, interval):
    ref = cs_bump[name]
    peak = np.abs(ref["z_body"]).max()
    assert 0.07 < peak < 0.09  # calibrated data: 0.0813 m (H2Road), 0.0794 m (RefRoad)
    r = simulate_me_fmusim(built_fmus[name], stop_time=STOP, output_interval=interval,
                           start_values=BUMP)
    # every event of this run is a breakpoint crossing: 4 wheels x 8 bump corners (wheels of
    # one axle cross together or 1e-13 s apart), and each one asked for the restart
    assert 16 <= r.events <= 40 and r.resets == r.events
    # the whole trace follows CS (measured: 1.3e-4 (H2Road), 3.4e-4 (RefRoad) of the peak)
    z_ref = np.interp(r.time, ref["time"], ref["z_body"])
    assert np.abs(r["z_body"] - z_ref).max() < 5e-3 * peak, (name, interval)
    # and so does the peak, as fmusim's output samples it (at 50 ms it misses the CS maximum
    # by 0.6 % (H2Road), 0.13 % (RefRoad): the sampling, not the solution)
    assert np.abs(r["z_body"]).max() == pytest.approx(peak, rel=1.5e-2)


def test_fmusim_like_driver_shows_a_missed_restart(built_fmus):
    """The control: the same driver that never re-initialises CVODE (what fmusim did with an
    FMU that never asked) steps over the bump, so the test above can fail."""
    r = simulate_me_fmusim(built_fmus["H2Road"], stop_time=STOP, output_interval=2e-3,
                           start_values=BUMP, honour_restart_flags=False)
    assert r.events >= 8
    assert np.abs(r["z_body"]).max() < 1e-6  # measured 4e-14 m


def _indicators(inst, nz):
    z = (ctypes.c_double * nz)()
    assert inst.fmu.fmi2GetEventIndicators(inst.fmu.component, z, nz) == 0
    return np.array(z)


def _move_to(inst, k, dx):
    """Shift the body forward by dx [m] (continuous-time mode), then handle an event: the
    flags (valuesOfContinuousStatesChanged, nominalsOfContinuousStatesChanged) of the first
    fmi2NewDiscreteStates and valuesOfContinuousStatesChanged of a second one at the point."""
    f = inst.fmu
    nx = inst.model_description.numberOfContinuousStates
    buf = (ctypes.c_double * nx)()
    assert f.fmi2GetContinuousStates(f.component, buf, nx) == 0
    x = np.array(buf)
    x[k] += dx
    f.setContinuousStates((ctypes.c_double * nx)(*x), nx)
    f.enterEventMode()
    first = f.newDiscreteStates()
    second = f.newDiscreteStates()
    f.enterContinuousTimeMode()
    assert not first[0] and not first[1] and not first[4]  # no iteration, stop or time event
    return first[3], first[2], second[3]


def test_restart_is_reported_once_per_crossing_and_travels_with_the_fmu_state(built_fmus):
    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(built_fmus["H2Road"], interface="ModelExchange")
    nz = inst.model_description.numberOfEventIndicators
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(BUMP)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    # the initial event iteration: nothing crossed since the initialisation
    assert inst.fmu.newDiscreteStates()[3] is False
    inst.fmu.enterContinuousTimeMode()
    k = inst.states.index("state.chassis_x")
    z = _indicators(inst, nz)
    lead = float(-z[:8].max())  # distance of the front left wheel to the bump's first corner
    assert 2.0 < lead < 3.0
    s0 = inst.fmu.getFMUstate()
    # a step that stays on the flat road: an event there (a master's own) asks for nothing
    assert _move_to(inst, k, 0.5 * lead) == (False, False, False)
    # crossing the first corner: restart asked once, the nominals never change
    assert _move_to(inst, k, 0.5 * lead + 0.01) == (True, False, False)
    assert _move_to(inst, k, 0.0) == (False, False, False)  # a new event at the same point
    s1 = inst.fmu.getFMUstate()
    blob = inst.fmu.serializeFMUstate(s1)
    # back to before the corner (an FMU state of that time): the same crossing asks again
    inst.fmu.setFMUstate(s0)
    assert _move_to(inst, k, lead + 0.01) == (True, False, False)
    # the state saved after the crossing, through its serialised bytes, knows it was handled
    s2 = inst.fmu.deSerializeFMUstate(blob)
    inst.fmu.setFMUstate(s2)
    assert _move_to(inst, k, 0.0) == (False, False, False)
    # and back across the corner is a crossing too
    assert _move_to(inst, k, -0.02) == (True, False, False)
    for s in (s0, s1, s2):
        inst.fmu.freeFMUstate(s)
    inst.free()


# -- issue 27, item 2: fmpy's simulate_fmu after a discarded step ------------------------------
# fmpy retries a discarded step, the very same one, for as long as
# fmi2GetBooleanStatus(fmi2Terminated) is false. Before issue 27 it always was, and each
# reproduction below printed the same "[DISCARD] ..." line 20-300 times a second without end
# (measured 2383 lines in 15 s for the stall guard at 1e-6 s: 297657).

_FMPY_RUN = """
import json, sys
from fmpy import simulate_fmu
fmu, kw = sys.argv[1], json.loads(sys.argv[2])
res = simulate_fmu(fmu, **kw)
print("END", repr(float(res["time"][-1])))
"""


def _fmpy_in_subprocess(fmu, timeout=60.0, **kw):
    """``fmpy.simulate_fmu(fmu, **kw)`` in a child process that is killed after ``timeout``
    [s] (a retry loop would never return); (exit code, last time of the result or None, lines
    of output, wall time [s])."""
    import json
    import subprocess
    import sys
    import time

    tic = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", _FMPY_RUN, str(fmu), json.dumps(kw)],
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        out = (exc.stdout or b"").decode(errors="replace")
        pytest.fail(f"simulate_fmu did not stop within {timeout} s: "
                    f"{out.count('discarded')} discards, last: {out.splitlines()[-1:]}")
    lines = (p.stdout + p.stderr).splitlines()
    end = [float(s.split()[1]) for s in lines if s.startswith("END ")]
    return p.returncode, (end[0] if end else None), lines, time.perf_counter() - tic


# the README's snippet (bump 0.1 m at 4 m, 3 s), with the settings of each reproduction; the
# fixed steps at the default currents (1.0 A), output interval = fixed_step (one substep). On
# the calibrated data (short, wide lines: faster line modes) these steps diverge within the
# first communication steps, on the flat road before the bump (measured 4.8-6.4 ms)
_README = {"road.bump_height": 0.1, "road.bump_start": 4.0}
_NOT_RETRYABLE = [
    ("stall guard", {"max_step_wall_time": 1e-6}, 1e-3, (0.0, 0.0),
     ("stall guard", "max_step_wall_time = 1e-06 s")),
    ("RK4 1.5 ms", {"solver": 6, "fixed_step": 1.5e-3}, 1.5e-3, (0.0, 0.05),
     ("fixed_step, not the communication step", "RK4 (solver = 6)", "about 2.8")),
    ("RK4 1.6 ms", {"solver": 6, "fixed_step": 1.6e-3}, 1.6e-3, (0.0, 0.05),
     ("fixed_step, not the communication step", "RK4 (solver = 6)")),
    ("DOPRI5 1.2 ms", {"solver": 4, "fixed_step": 1.2e-3}, 1.2e-3, (0.0, 0.05),
     ("fixed_step, not the communication step", "DOPRI5 (solver = 4)")),
]


@pytest.mark.parametrize("case, values, dt, stop_between, says", _NOT_RETRYABLE,
                         ids=[c[0] for c in _NOT_RETRYABLE])
def test_simulate_fmu_stops_at_a_discard_no_retry_can_help(built_fmus, case, values, dt,
                                                          stop_between, says):
    rc, end, lines, wall = _fmpy_in_subprocess(
        built_fmus["H2Road"], stop_time=3.0, output_interval=dt,
        start_values={**_README, **values}, output=["z_body"])
    discards = [s for s in lines if "discarded" in s]
    assert rc == 0 and len(discards) == 1, (case, rc, discards[-2:], lines[-3:])
    assert "Not retryable" in discards[0] and "fmi2Terminated is now true" in discards[0]
    assert all(s in discards[0] for s in says), discards[0]
    # the result ends at the last communication point the FMU completed
    assert stop_between[0] <= end <= stop_between[1], end


def test_simulate_fmu_refuses_a_bump_outside_the_declared_range(built_fmus):
    """The issue's 0.5 m bump (the car flies 0.9 s and lands nose-first on its cylinders'
    ends at 1.73 s, where the solver's step collapses) is outside road.bump_height's range
    now: refused when set, before the run."""
    rc, end, lines, wall = _fmpy_in_subprocess(
        built_fmus["H2Road"], stop_time=3.0, output_interval=1e-3,
        start_values={**_README, "road.bump_height": 0.5}, output=["z_body"])
    text = "\n".join(lines)
    assert rc != 0 and end is None
    assert "road.bump_height = 0.5" in text and "outside its range" in text, lines[-5:]
    assert "discarded" not in text


def _edge_spec():
    """x' = 1 + w on x <= 1, undefined (NaN) beyond: a model whose solution leaves the domain of
    its right-hand side at t = 1 - x0 (a cylinder past its end, in miniature). Every step that
    ends beyond fails with a non-finite f, which a shorter communication step avoids."""
    import casadi as ca

    from h2plant.plant_spec import PlantSpec
    from h2plant.variables import Var

    x, u, p = ca.SX.sym("x", 1), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    ref = ca.SX.sym("ref", 0)
    f = ca.if_else(x[0] <= 1.0, 1.0 + u[0], float("nan"))
    um, pm = ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    return PlantSpec(
        identifier="TestEdge", description="Test fixture: x' = 1 on x <= 1, NaN beyond",
        states=[Var("x", "1", "state", nominal=1.0)],
        inputs=[Var("w", "1/s", "additive forcing", start=0.0, min=-0.5, max=0.5)],
        params=[Var("x0", "1", "initial value", start=0.0, min=-10.0, max=1.0)],
        outputs=[Var("x_out", "1", "x")], ref_names=[],
        ode=ca.Function("edge_ode", [x, u, p], [f], ["x", "u", "p"], ["xdot"]),
        out=ca.Function("edge_out", [x, u, p, ref], [x[0]], ["x", "u", "p", "ref"], ["y"]),
        init=ca.Function("edge_init", [um, pm], [pm[0], ca.DM.zeros(0, 1), ca.SX(0)],
                         ["u", "p"], ["x0", "ref", "res"]),
        init_tol=1e-10, rtol=1e-6, atol=1e-6, max_step=0.1,
        extra={"stop_time": 2.0, "step_size": 0.1},
    )


@pytest.fixture(scope="module")
def small_fmus(tmp_path_factory):
    import fmu_models as M

    from h2plant.fmu.build import build_fmus

    res = build_fmus([_edge_spec(), M.blowup_spec()], tmp_path_factory.mktemp("edge"))
    return {"edge": res[0].fmu, "blowup": res[1].fmu}


def _terminated(inst):
    from fmpy.fmi2 import fmi2Terminated

    return inst.fmu.getBooleanStatus(fmi2Terminated)


def _discard(inst, t, h):
    from fmpy.fmi1 import FMICallException

    inst.log.clear()
    with pytest.raises(FMICallException) as exc:
        inst.fmu.doStep(t, h)
    assert exc.value.status == 2  # fmi2Discard
    return inst.log.messages(min_status=2)[-1]


@pytest.mark.parametrize("solver", [1, 5])  # ROS34PW2, AUTO (DOPRI5 / ROS34PW2)
def test_a_discard_a_shorter_step_can_help_may_be_retried_once(small_fmus, solver):
    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(small_fmus["edge"])
    inst.initialize(values={"solver": solver})
    inst.fmu.doStep(0.0, 0.5)
    assert _terminated(inst) is False
    msg = _discard(inst, 0.5, 1.0)  # across x = 1 at t = 1
    assert "non-finite right-hand side" in msg and "Retry with a smaller communication step" \
        in msg and "a second discard from this point sets fmi2Terminated" in msg, msg
    assert _terminated(inst) is False
    msg = _discard(inst, 0.5, 1.0)  # the same step again: it can only fail the same way
    assert "Discarded from this point 2 times" in msg and "fmi2Terminated is now true" in msg
    assert _terminated(inst) is True
    inst.fmu.doStep(0.5, 0.25)  # the flag is advice: a shorter step still completes
    assert _terminated(inst) is False and inst.get(["x_out"])[0] == pytest.approx(0.75)
    msg = _discard(inst, 0.75, 1.0)  # a new point: one retry again
    assert _terminated(inst) is False and "Retry with" in msg
    inst.free()


def test_simulate_fmu_stops_after_the_second_discard_from_one_point(small_fmus):
    rc, end, lines, wall = _fmpy_in_subprocess(small_fmus["edge"], stop_time=2.0,
                                               output_interval=0.1, output=["x_out"])
    discards = [s for s in lines if "discarded" in s]
    assert rc == 0 and len(discards) == 2, (rc, discards, lines[-3:])
    assert "Retry with" in discards[0] and "fmi2Terminated is now true" in discards[1]
    assert end == pytest.approx(1.0)  # x(1) = 1, the end of the domain


def test_a_collapsed_step_sets_terminated_at_once(small_fmus):
    """x' = x^2 through its blow-up at t = 1: the solver's own step falls to its minimum,
    which no smaller communication step can take the run past; a step that ends before the
    blow-up still completes, and clears the flag."""
    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(small_fmus["blowup"])
    inst.initialize()
    inst.fmu.doStep(0.0, 0.5)
    msg = _discard(inst, 0.5, 1.0)
    assert "step size too small" in msg and "Not retryable" in msg, msg
    assert "cannot take the run past that point" in msg
    assert _terminated(inst) is True
    inst.fmu.doStep(0.5, 0.25)
    assert _terminated(inst) is False and inst.get(["x_out"])[0] == pytest.approx(4.0, rel=1e-3)
    inst.free()


# -- issue 27, item 4 --------------------------------------------------------------------------

@pytest.mark.parametrize("name, start, method", [
    ("H2Poster", 5, "AUTO"), ("H2Road", 5, "AUTO"),
    ("RefPoster", 1, "ROS34PW2"), ("RefRoad", 1, "ROS34PW2")])
def test_the_solver_description_names_each_variants_own_default(built_fmus, name, start,
                                                                method):
    """It said "0 = default (ROS34PW2)" on every variant, while the Kinetic H2 variants start
    at 5 (AUTO); an importer's parameter dialog shows the description beside the start."""
    import xml.etree.ElementTree as ET
    import zipfile

    from h2plant.plant import SOLVER_DEFAULTS

    with zipfile.ZipFile(built_fmus[name]) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    sv = next(v for v in root.iter("ScalarVariable") if v.get("name") == "solver")
    assert int(sv.find("Integer").get("start")) == start
    assert start == SOLVER_DEFAULTS["h2" if name.startswith("H2") else "ref"]["solver"]
    text = sv.get("description")
    assert f"(this FMU starts at {start}, {method})" in text, text
    assert "0 = default" not in text and f"{start} = {method} (" in text


# -- issue 27, item 3 --------------------------------------------------------------------------

@pytest.mark.parametrize("method, solver, limit, first_failing, fails_between", [
    ("RK4", 6, 0.4e-3, 0.55e-3, (0.55, 0.65)), ("DOPRI5", 4, 0.3e-3, 0.45e-3, (0.93, 1.03))])
def test_the_stated_fixed_step_limit_holds_on_the_run_that_binds_it(built_fmus, method, solver,
                                                                    limit, first_failing,
                                                                    fails_between):
    """docs/fmu.md's fixed-step limits (``benchmarks/spectrum.py --fixed-step-limits`` over the 68
    shipped runs, RESULTS_spectrum.md, on the calibrated data) are bound by the bump at 0.3 A:
    there the limit completes, and the first failing step of the bisection fails where it
    failed there (RK4 0.55 ms at 0.609 s, the rear wheels climbing the bump; DOPRI5 0.45 ms at
    0.979 s, the rear wheels coming down), with fmi2Terminated (a fixed step diverges again at
    any communication step)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import spectrum

    run = next(r for r in spectrum.shipped_runs(currents=(0.3,)) if r[0] == "bump 0.3 A")
    folder = Path(built_fmus["H2Road"]).parent
    assert spectrum.run_fixed(folder, run, solver, limit) is None
    t, msg = spectrum.run_fixed(folder, run, solver, first_failing)
    assert fails_between[0] < t < fails_between[1], (t, msg)
    assert "Not retryable (fixed_step, not the communication step" in msg, msg
    assert f"{method} (solver = {solver})" in msg
