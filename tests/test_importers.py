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
    assert 0.06 < peak < 0.075  # 0.0684 m (H2Road), 0.0656 m (RefRoad)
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
