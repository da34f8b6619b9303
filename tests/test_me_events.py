"""Model Exchange as third-party importers run it: CVODE without a step bound.

fmpy's own ME loop caps CVODE's step at 1/50 of the run, which hides an FMU that gives the
integrator no reason to stop at the road bump: on the flat road before it the solution is
steady, so an unbounded BDF step grows to seconds and steps over the 3 m bump. The road FMUs
have event indicators at the profile's breakpoints; with them, CVODE (fmpy's wrapper, the cap
removed, fmpy's event loop) must reproduce the Co-Simulation answer at every output interval.
"""

from __future__ import annotations

import ctypes
import math
import xml.etree.ElementTree as ET
import zipfile

import fmpy.sundials
import numpy as np
import pytest
from fmpy import simulate_fmu

from h2plant.plant import road_breakpoints

# the paper's 0.1 m sleeping policeman (Fig. 13), 3 m long, moved to x = 10 m: the front wheels
# reach it at 0.88 s (10 m/s), the rear ones leave it at 1.46 s. Without event indicators
# (the FMUs before issue 10) this very run gives z_body = 0 at all three output intervals.
BUMP = {"road.bump_height": 0.1, "road.bump_start": 10.0}
STOP = 2.2  # [s]


class _UnboundedCVode(fmpy.sundials.CVodeSolver):
    """fmpy's CVODE wrapper with CVodeSetMaxStep(inf), CVODE's own default."""

    def __init__(self, *args, **kwargs):
        kwargs["maxStep"] = math.inf
        super().__init__(*args, **kwargs)


@pytest.fixture
def unbounded_cvode(monkeypatch):
    monkeypatch.setattr(fmpy.sundials, "CVodeSolver", _UnboundedCVode)


@pytest.fixture(scope="module")
def cs_reference(built_fmus):
    """Co-Simulation (the FMU's own Rosenbrock solver, max_step 0.01 s) at 1 ms."""
    out = {}
    for name in ("H2Road", "RefRoad"):
        r = simulate_fmu(str(built_fmus[name]), fmi_type="CoSimulation", stop_time=STOP,
                         output_interval=1e-3, start_values=BUMP, output=["z_body"])
        out[name] = r
    return out


def test_road_fmus_declare_event_indicators(built_fmus):
    for name, n in (("H2Road", 40), ("RefRoad", 40), ("H2Poster", 0), ("RefPoster", 0)):
        with zipfile.ZipFile(built_fmus[name]) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        assert root.get("numberOfEventIndicators") == str(n), name


def test_breakpoints_are_the_profile_kinks():
    """Independent check of the breakpoints: the road height's second derivative (first, at the
    table ends) jumps exactly there and nowhere else between them."""
    import casadi as ca

    from h2plant.vehicle.corner import ROAD_PRM
    from h2plant.vehicle.forces import RoadTable, road_height_slope

    rp = [0.1, 30.0, 3.0, 1.0, 0.05]
    table = RoadTable(0.0, 0.5, 64)
    heights = np.sin(np.arange(64))  # a rough table
    xs = ca.SX.sym("x")
    _, hx = road_height_slope(xs, ca.DM(rp), ca.SX(table.coefficients(ca.DM(heights))), table)
    d1 = ca.Function("d1", [xs], [hx])
    d2 = ca.Function("d2", [xs], [ca.jacobian(hx, xs)])
    bp = [float(b) for b in road_breakpoints(rp, table.grid)]
    assert len(ROAD_PRM) == 5 and len(bp) == 10
    assert bp[:8] == pytest.approx([29.95, 30.05, 30.95, 31.05, 31.95, 32.05, 32.95, 33.05])
    eps = 1e-7
    # bump corners: slope continuous (C1), curvature jumps from 0 to 1/(2w) * H/Ls
    H, w, Ls = rp[0], rp[4], rp[3]
    for b in bp[:8]:
        assert float(d1(b + eps)) == pytest.approx(float(d1(b - eps)), abs=1e-5)
        jump = abs(float(d2(b + 1e-4)) - float(d2(b - 1e-4)))
        assert jump == pytest.approx(H / (Ls * 2 * w), rel=0.05)  # h'' = +-H/(2 w Ls) inside
    # table ends: the slope jumps to 0 outside the grid
    for b, inside in ((bp[8], +1), (bp[9], -1)):
        assert abs(float(d1(b + inside * 1e-3))) > 1e-2  # the spline's end slope
        assert float(d1(b - inside * 1e-3)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", ["H2Road", "RefRoad"])
@pytest.mark.parametrize("interval", [1e-3, 2e-3, 5e-2])
def test_unbounded_cvode_resolves_the_bump(built_fmus, cs_reference, unbounded_cvode, name,
                                           interval):
    r = simulate_fmu(str(built_fmus[name]), fmi_type="ModelExchange", solver="CVode",
                     stop_time=STOP, output_interval=interval, start_values=BUMP,
                     output=["z_body"])
    ref = cs_reference[name]
    peak = ref["z_body"].max()
    assert 0.05 < peak < 0.1  # the body does rise over a 0.1 m bump
    z_ref = np.interp(r["time"], ref["time"], ref["z_body"])
    # before the bump the car rolls on steadily; over and after it ME follows CS
    assert np.abs(r["z_body"] - z_ref).max() < 0.02 * peak, (name, interval)
    assert r["z_body"].max() > 0.9 * peak


def _refused(inst, name, argtypes, *args) -> str:
    """Call an fmi2 function through ctypes; it must return fmi2Error; its logged message."""
    fn = getattr(inst.fmu.dll, name)
    fn.argtypes = [ctypes.c_void_p, *argtypes]
    fn.restype = ctypes.c_int
    inst.log.clear()
    assert fn(inst.fmu.component, *args) == 3  # fmi2Error
    msgs = inst.log.messages(min_status=3)
    assert msgs, "a refused call must log why"
    return msgs[-1]


def test_set_time_backwards_is_refused_and_a_blow_up_names_its_cause(built_fmus):
    from fmpy.fmi1 import FMICallException

    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(built_fmus["H2Road"], interface="ModelExchange")
    inst.initialize(values=BUMP)
    nx = inst.model_description.numberOfContinuousStates
    z = (ctypes.c_double * 40)()
    assert inst.fmu.fmi2GetEventIndicators(inst.fmu.component, z, 40) == 0
    assert max(list(z)[:8]) < 0  # every bump breakpoint lies ahead of the front left wheel
    inst.fmu.setTime(0.5)  # trial points after the last accepted time, in any order (as in
    inst.fmu.setTime(0.2)  # root finding), are fine
    inst.fmu.completedIntegratorStep()  # accepts t = 0.2
    msg = _refused(inst, "fmi2SetTime", [ctypes.c_double], 0.1)
    assert "before 0.2 s, the last accepted time" in msg
    inst.fmu.setTime(0.2)  # the accepted time itself is fine
    inst.fmu.enterEventMode()
    inst.fmu.newDiscreteStates()
    inst.fmu.enterContinuousTimeMode()
    _refused(inst, "fmi2SetTime", [ctypes.c_double], 0.19)
    # forward Euler at 20 ms, far too large a step for the stiff hydraulics, diverges
    x = (ctypes.c_double * nx)()
    inst.fmu.fmi2GetContinuousStates(inst.fmu.component, x, nx)
    x, t, h = np.array(x), 0.2, 0.02
    inst.log.clear()
    with pytest.raises(FMICallException):
        for _ in range(200):
            dx = (ctypes.c_double * nx)()
            inst.fmu.getDerivatives(dx, nx)
            x = x + h * np.array(dx)
            t += h
            inst.fmu.setTime(t)
            inst.fmu.setContinuousStates((ctypes.c_double * nx)(*x), nx)
    msg = inst.log.messages(min_status=3)[-1]
    assert "expected a finite number" in msg
    assert "integration step is too large for this stiff model" in msg
    assert "Co-Simulation" in msg and "implicit" in msg and "smaller step" in msg
    inst.free()
