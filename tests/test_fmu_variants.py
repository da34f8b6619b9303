"""The four plant FMUs (H2Poster, H2Road, RefPoster, RefRoad) against independent truths.

The acceptance list of the FMU issue, on the real variants built by the session fixture
``built_fmus`` (the generic FMI layer is tested on small models in ``test_fmu_api.py`` and
``test_fmu_sim.py``):

1. ``fmpy validate`` finds no problem; fmpy simulates each FMU as CS and as ME.
2. CS equals a tight CVODES reference of the same CasADi model (inputs held over each
   communication step exactly as ``fmi2DoStep`` holds them) within 1e-3 of each signal's peak
   deviation from its initial value: wrap on H2Poster, entry curving on H2Road.
3. ME under fmpy's CVODE agrees with CS (one H2 run, one reference-car run).
4. Started with constant inputs, the car stays at rest (poster) or in steady straight-line
   motion (road).
5. FMU states: get/set and serialise/deserialise into a fresh instance reproduce the outputs
   bitwise, on H2Road mid-manoeuvre.
6. Directional derivatives equal central finite differences to 1e-6.
7. Bad calls are refused with a message naming the cause and change nothing; instances of two
   variants side by side give the results of each alone.
8. Instantiate/initialise/simulate/free cycles leave the process RSS flat.

All comparisons with the model's own data use the parameter and input start values written in
each FMU's ``modelDescription.xml`` (what the FMU runs with), not a fresh read of ``model/``.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import math
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from fmpy.validation import validate_fmu
from fmu_models import refused, rss_kib

from h2plant.fmu.sim import FmuInstance, simulate_cs
from h2plant.plant import SOLVER_TOL, VARIANTS
from h2plant.reference import simulate_reference
from h2plant.scenarios.signals import Signal
from h2plant.scenarios.spec import load_scenario

ALL_VARIANTS = ("H2Poster", "H2Road", "RefPoster", "RefRoad")
CORNERS = ("fl", "fr", "rl", "rr")
H2_PRESSURES = ([f"p_reb_{c}" for c in CORNERS] + [f"p_comp_{c}" for c in CORNERS]
                + ["p_acc_a", "p_acc_b"])
REF_PRESSURES = [f"p_reb_{c}" for c in CORNERS] + [f"p_comp_{c}" for c in CORNERS]

# Reference solutions: CVODES (BDF) on the compiled CasADi ODE, states scaled by their nominal,
# rtol = atol = REF_TOL. Measured self-convergence (REF_TOL against 1e-10), relative to the peak
# deviation, worst signal: wrap 1.2e-6, curving 1.1e-5 (a chamber pressure), i.e. far below
# the 1e-3 being checked. Cost: about 10 s (wrap, 1000 restarts) and 4 s (curving).
REF_TOL = 1e-9
PEAK_TOL = 1e-3  # acceptance: max |y - y_ref| / max |y_ref - y_ref(0)|, per signal
# Tolerances of the CS runs compared with the reference. The FMU's former defaults (rtol = atol =
# 1e-4, atol x nominal, ROS34PW2; since issue 9 AUTO at 1e-6 on the H2 variants) were not
# enough for the 1e-3 target on the chamber
# pressures, whose peak deviation (0.1-1 MPa) is small against the 2 MPa static pressure that
# rtol scales; measured at 1e-4: wrap worst 7.2e-3 (p_reb_rl), z_body 5.5e-3, roll 4.8e-4;
# curving worst 4.0e-3 (p_reb_fl), z_body 1.3e-3, roll 9.4e-5. Tightened (CS 0.46 s and 0.76 s
# of doStep):
WRAP_TOL = 1e-6  # measured worst 2.0e-4 (p_reb_rl); roll 5.5e-6, z_body 4.0e-5, p_acc 9e-6
CURVING_TOL = 1e-7  # measured worst 1.9e-4 (p_reb_fr); roll 7e-7, z_body 1.7e-5, yaw 3e-9


# ---- helpers ---------------------------------------------------------------------------------

def _md_vars(path) -> dict:
    return {v.name: v for v in read_model_description(str(path)).modelVariables}


def _starts(path, names) -> np.ndarray:
    """Start values of ``names`` in the FMU's modelDescription.xml."""
    mv = _md_vars(path)
    return np.array([float(mv[n].start) for n in names])


def _held_inputs(path, spec, t, signals=(), values=None) -> np.ndarray:
    """Input rows (nt - 1, nu): start values, overridden by constant ``values`` and by
    ``signals`` sampled at the left end of each communication step (sample and hold)."""
    names = [v.name for v in spec.inputs]
    um = np.tile(_starts(path, names), (t.size - 1, 1))
    for name, value in (values or {}).items():
        um[:, names.index(name)] = value
    for s in signals:
        um[:, names.index(s.name)] = s(t[:-1])
    return um


def _cvodes_reference(spec, p, t, um, tol=REF_TOL):
    """States and outputs of ``spec`` on the grid ``t`` by CVODES (``rtol = atol = tol``),
    inputs ``um[k]`` held on ``[t_k, t_{k+1})``: :func:`h2plant.reference.simulate_reference`,
    the one sample-and-hold reference of the tests."""
    r = simulate_reference(spec, t, um, p, method="cvodes", rtol=tol, atol=tol)
    return r.x, r.y


def _peak_errors(y, y_ref) -> np.ndarray:
    """Per column: max |y - y_ref| over max |y_ref - y_ref[0]| (peak deviation)."""
    return np.abs(y - y_ref).max(axis=0) / np.abs(y_ref - y_ref[0]).max(axis=0)


def _step_input(path, steps: dict, t_step: float, t_end: float) -> np.ndarray:
    """fmpy input table: start values, stepped to ``steps`` at ``t_step`` (repeated time =
    discontinuity, an event for Model Exchange)."""
    names = [v.name for v in read_model_description(str(path)).modelVariables
             if v.causality == "input"]
    u0 = _starts(path, names)
    u1 = u0.copy()
    for name, value in steps.items():
        u1[names.index(name)] = value
    dtype = [("time", float)] + [(n, float) for n in names]
    rows = [(0.0, *u0), (t_step, *u0), (t_step, *u1), (t_end, *u1)]
    return np.array(rows, dtype=dtype)


def _held_steps(sig, t) -> np.ndarray:
    """The fmpy step table ``sig`` held on the CS grid ``t`` (the later value at the step)."""
    names = list(sig.dtype.names[1:])
    t_step = sig["time"][1]
    before = np.array([sig[n][0] for n in names])
    after = np.array([sig[n][-1] for n in names])
    return np.where((t[:-1] >= t_step - 1e-12)[:, None], after, before)


def _wrap_signals():
    """Wrap on the posts: FL and RR in phase, FR and RL in anti-phase, 0.02 m at 5 Hz."""
    return load_scenario("wrap").experiment("wrap_5Hz").inputs


@functools.cache
def _curving_steer(start=0.5) -> Signal:
    """The scenario's 5 deg steer ramp (1 s rise), starting at ``start``."""
    (steer,) = load_scenario("curving").experiment("curving_5deg").inputs
    assert steer.name == "steer" and steer.rise_time == 1.0
    assert steer.value == pytest.approx(math.radians(5.0))
    return dataclasses.replace(steer, start=start)


def _run(inst, t0, n, h, inputs=None, names=None) -> np.ndarray:
    """``n`` doSteps of ``h`` from ``t0``; ``inputs(t)`` -> dict set before each step; rows of
    ``names`` (default all outputs) after each step."""
    names = names or inst.outputs
    rows = []
    for k in range(n):
        t = t0 + k * h
        if inputs is not None:
            inst.set(inputs(t))
        inst.fmu.doStep(t, h)
        rows.append(inst.get(names))
    return np.array(rows)


def _step(inst, k, h, inputs) -> np.ndarray:
    """Step ``k`` of a run with steps ``h`` (the same times as ``_run(inst, 0.0, n, h)``)."""
    return _run(inst, 0.0 + k * h, 1, h, inputs)[0]


# ---- 1. validation and fmpy ------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL_VARIANTS)
def test_fmpy_validates_and_simulates_cs_and_me(built_fmus, name):
    path = str(built_fmus[name])
    assert validate_fmu(path) == []
    road = name.endswith("Road")
    step = {"steer": math.radians(2.0)} if road else {"z_road_fl": 0.01}
    sig = _step_input(path, step, 0.02, 0.2)
    outs = ["z_body", "roll", "pitch"] + (["y_body", "yaw"] if road else [])
    res = {}
    for kind in ("CoSimulation", "ModelExchange"):
        r = fmpy.simulate_fmu(path, fmi_type=kind, stop_time=0.2, output_interval=0.01,
                              input=sig, output=outs)
        assert r["time"][-1] == pytest.approx(0.2) and len(r) >= 21
        for o in outs:
            assert np.all(np.isfinite(r[o])), (kind, o)
        res[kind] = r
    # the step moved the car, and both interfaces saw it alike (fmpy's default tolerances;
    # measured agreement 1e-7 to 6e-4 relative)
    key = "yaw" if road else "roll"
    cs, me = res["CoSimulation"][key][-1], res["ModelExchange"][key][-1]
    assert abs(cs) > 3e-3
    assert me == pytest.approx(cs, rel=1e-2)


# ---- 2. Co-Simulation against a tight reference -----------------------------------------------

@pytest.mark.slow
def test_wrap_on_h2poster_matches_a_tight_cvodes_reference(built_fmus):
    """Wrap 0.02 m, 5 Hz, 1 s, 1 ms communication steps, CS at rtol = atol = WRAP_TOL."""
    path = built_fmus["H2Poster"]
    spec = VARIANTS["H2Poster"]()
    p = _starts(path, [v.name for v in spec.params])
    t = np.linspace(0.0, 1.0, 1001)
    um = _held_inputs(path, spec, t, _wrap_signals())
    _, y_ref = _cvodes_reference(spec, p, t, um)
    signals = ["roll", "z_body", *H2_PRESSURES]
    cs = simulate_cs(path, t, um, values={"rtol": WRAP_TOL, "atol": WRAP_TOL}, outputs=signals)
    names = [v.name for v in spec.outputs]
    ref = y_ref[:, [names.index(s) for s in signals]]
    # the run is a real wrap: the body rolls and the chambers see large pressure swings
    assert np.abs(ref[:, 0]).max() > 2e-4 and np.abs(ref[:, 2] - ref[0, 2]).max() > 3e5
    err = dict(zip(signals, _peak_errors(cs.y, ref)))
    assert max(err.values()) < PEAK_TOL, err


@pytest.mark.slow
def test_entry_curving_on_h2road_matches_a_tight_cvodes_reference(built_fmus):
    """10 m/s, steer ramped to 5 deg over 1 s from 0.5 s, F_drive held at its start value,
    4 s, 10 ms communication steps, CS at rtol = atol = CURVING_TOL."""
    path = built_fmus["H2Road"]
    spec = VARIANTS["H2Road"]()
    p = _starts(path, [v.name for v in spec.params])
    t = np.linspace(0.0, 4.0, 401)
    um = _held_inputs(path, spec, t, [_curving_steer()])
    assert um[0, [v.name for v in spec.inputs].index("F_drive")] > 0  # the holding force
    _, y_ref = _cvodes_reference(spec, p, t, um)
    signals = ["roll", "z_body", "y_body", "yaw", *H2_PRESSURES]
    cs = simulate_cs(path, t, um, values={"rtol": CURVING_TOL, "atol": CURVING_TOL},
                     outputs=signals)
    names = [v.name for v in spec.outputs]
    ref = y_ref[:, [names.index(s) for s in signals]]
    assert np.abs(ref[-1, 0]) > 5e-3 and np.abs(ref[-1, 3]) > 0.5  # it rolls and turns
    err = dict(zip(signals, _peak_errors(cs.y, ref)))
    assert max(err.values()) < PEAK_TOL, err


# ---- 3. Model Exchange under CVODE against Co-Simulation --------------------------------------

ME_TOL = 1e-8  # rtol of both runs (fmpy: atol = rtol x nominal, as the FMU's CS solver)
# of each signal's peak deviation; measured worst: H2Poster 2.3e-5 (pitch, a 7e-6 rad peak;
# pressures <= 1.8e-5), RefRoad 1.6e-5 (p_comp_rl, a 22 kPa peak; roll 7e-8)
ME_AGREEMENT = 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("name, steps, t_end, signals", [
    ("H2Poster", {"z_road_fl": 0.01, "z_road_rr": 0.01, "z_road_fr": -0.01,
                  "z_road_rl": -0.01}, 0.5, ["roll", "z_body", "pitch", *H2_PRESSURES]),
    ("RefRoad", {"steer": math.radians(2.0)}, 1.0,
     ["roll", "z_body", "pitch", "y_body", "yaw", "ay_body", *REF_PRESSURES]),
])
def test_model_exchange_under_cvode_agrees_with_co_simulation(built_fmus, name, steps, t_end,
                                                              signals):
    """A step at 0.05 s (a wrap step of the posts; a 2 deg steer step), 1 ms output grid."""
    path = str(built_fmus[name])
    t_step = 0.05
    sig = _step_input(path, steps, t_step, t_end)
    me = fmpy.simulate_fmu(path, fmi_type="ModelExchange", input=sig, output_interval=1e-3,
                           stop_time=t_end, relative_tolerance=ME_TOL, output=signals)
    t = np.linspace(0.0, t_end, round(t_end / 1e-3) + 1)
    cs = simulate_cs(path, t, _held_steps(sig, t), values={"rtol": ME_TOL, "atol": ME_TOL},
                     outputs=signals)
    me = me[np.r_[np.diff(me["time"]) > 0, True]]  # at the input event keep the later sample
    sel = np.abs(t - t_step) > 1e-9  # feedthrough sample at the event: conventions differ
    y_me = np.column_stack([np.interp(t, me["time"], me[s]) for s in signals])
    err = dict(zip(signals, _peak_errors(y_me[sel], cs.y[sel])))
    assert max(err.values()) < ME_AGREEMENT, err


# ---- 4. equilibrium is kept -----------------------------------------------------------------

CURRENTS = {f"I_valve_{k + 1}": c for k, c in enumerate((0.3, 0.6, 1.0, 1.6, 1.6, 1.0, 0.6, 0.3))}
DRIFT_TOL = 1e-6  # [m], [rad] over 5 s


@pytest.mark.parametrize("name", ALL_VARIANTS)
def test_started_with_constant_inputs_the_car_stays_in_equilibrium(built_fmus, name):
    """5 s at default tolerances, 10 ms steps, from the initialisation's equilibrium for
    non-default inputs: the poster on four different post heights, the road car at 15 m/s on a
    road raised at the front (left-right symmetric: on a cross slope there is no straight-line
    steady state at zero steer), valve currents all different (H2). The road car's F_drive is
    set to the holding force the initialisation reports (F_drive_eq). Measured drift: at most
    1e-14 m / 4e-15 rad, y_body 6e-14 m."""
    path = built_fmus[name]
    road = name.endswith("Road")
    inst = FmuInstance(path)
    values = ({"z_road_fl": 0.006, "z_road_fr": 0.006, "z_road_rl": -0.002, "z_road_rr": -0.002,
               "v0": 15.0} if road else
              {"z_road_fl": 0.01, "z_road_fr": -0.005, "z_road_rl": 0.003, "z_road_rr": 0.0})
    if name.startswith("H2"):
        values.update(CURRENTS)
    inst.initialize(values=values)
    if road:
        F_eq = inst.get(["F_drive_eq"])[0]
        assert 200.0 < F_eq < 600.0  # rolling resistance + aero drag at 15 m/s
        inst.set({"F_drive": F_eq})
    watch = ["z_body", "roll", "pitch"] + (["y_body", "yaw", "vx", "x_body"] if road else [])
    y0 = inst.get(watch)
    y = _run(inst, 0.0, 500, 0.01, names=watch)
    inst.free()
    drift = np.abs(y - y0).max(axis=0)
    assert np.all(drift[:3] < DRIFT_TOL), dict(zip(watch, drift))
    if road:
        assert np.all(drift[3:5] < DRIFT_TOL), dict(zip(watch, drift))  # y_body, yaw
        assert drift[5] < 1e-6  # vx stays 15 m/s
        t = 0.01 * np.arange(1, 501)
        assert np.abs(y[:, 6] - 15.0 * t).max() < 1e-6  # x_body = v0 t


# ---- 5. FMU state --------------------------------------------------------------------------------

def test_fmu_state_get_set_and_serialisation_reproduce_h2road_mid_manoeuvre(built_fmus,
                                                                          tmp_path):
    path = built_fmus["H2Road"]
    steer = _curving_steer()
    h = 0.01

    def inputs(t):  # steer ramp, an uneven road under the left front wheel, valves changing
        return {"steer": float(steer(t)), "z_road_fl": 0.004 * math.sin(9.0 * t),
                "I_valve_1": 0.3 if t < 1.2 else 1.6}

    inst = FmuInstance(path)
    inst.initialize()
    watch = inst.outputs + inst.states
    _run(inst, 0.0, 100, h, inputs)  # to t = 1 s: in the middle of the steer ramp
    st = inst.fmu.getFMUstate()
    blob = bytes(inst.fmu.serializeFMUstate(st))
    first = _run(inst, 1.0, 50, h, inputs, watch)
    assert np.abs(first[:, watch.index("roll")]).max() > 1e-3  # mid-manoeuvre indeed
    inst.fmu.setFMUstate(st)
    np.testing.assert_array_equal(_run(inst, 1.0, 50, h, inputs, watch), first)
    inst.fmu.freeFMUstate(st)

    # a fresh instance of the same unzipped FMU, initialised differently
    fresh = FmuInstance(path, unzip_dir=inst.unzip_dir, name="fresh")
    fresh.initialize(values={"v0": 20.0, **CURRENTS})
    st2 = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(st2)
    fresh.fmu.freeFMUstate(st2)
    assert fresh.get(["v0", "I_valve_2"]).tolist() == [10.0, 1.0]  # the state brings its own
    np.testing.assert_array_equal(_run(fresh, 1.0, 50, h, inputs, watch), first)
    fresh.free(unload=False)
    inst.free()

    # and an instance of a separately extracted copy (another load of the library)
    other = FmuInstance(path, unzip_dir=extract(str(path), unzipdir=str(tmp_path / "u")),
                        name="other")
    other.initialize()
    st3 = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(st3)
    other.fmu.freeFMUstate(st3)
    np.testing.assert_array_equal(_run(other, 1.0, 50, h, inputs, watch), first)
    other.free()


# ---- 6. directional derivatives --------------------------------------------------------------

FD_REL_STEP = 1e-7  # central-difference step of each known: this times its nominal
FD_TOL = 1e-6


def _wrap_inputs(t):
    s = 0.02 * math.sin(2 * math.pi * 5.0 * t)
    return {"z_road_fl": s, "z_road_rr": s, "z_road_fr": -s, "z_road_rl": -s,
            "I_valve_1": 0.6, "I_valve_6": 1.4}


def _curving_inputs(t):
    return {"steer": float(_curving_steer(start=0.2)(t)), "z_road_fl": 0.003 * math.sin(7.0 * t)}


@pytest.mark.parametrize("name, inputs, t_end, h", [
    ("H2Poster", _wrap_inputs, 0.13, 1e-3),
    ("RefRoad", _curving_inputs, 1.0, 1e-2),
])
def test_directional_derivatives_equal_central_differences(built_fmus, name, inputs, t_end, h):
    """At a state reached by running CS (H2Poster: 0.13 s of 5 Hz wrap; RefRoad: 1 s into a
    steer ramp on an uneven road), the exact directional derivatives of all derivatives and
    outputs w.r.t. every state and input equal central differences with steps of
    FD_REL_STEP x nominal, through Model Exchange's setContinuousStates/setReal.

    Norm: with S = J diag(nominal of the knowns) (the change of each unknown for a
    nominal-sized change of each known), each unknown's row must satisfy
    max_j |S_AD - S_FD| <= FD_TOL max_j |S_FD|. Measured: 1.9e-8 (H2Poster), 4.8e-8 (RefRoad);
    the error falls as step^2 (1e-4 -> 1e-6 x nominal: 1.9e-5 -> 1.9e-7, 2.7e-3 -> 2.7e-7), so
    it is the differences' truncation, not the derivatives, that is measured.
    """
    path = built_fmus[name]
    cs = FmuInstance(path)
    cs.initialize()
    _run(cs, 0.0, round(t_end / h), h, inputs, names=["roll"])
    x0, u0 = cs.get(cs.states), cs.get(cs.inputs)
    nx, nu = len(x0), len(u0)
    unknowns = [f"der({s})" for s in cs.states] + cs.outputs
    knowns = cs.states + cs.inputs
    uvr = cs.vr(unknowns)
    J_cs = np.column_stack([cs.fmu.getDirectionalDerivative(uvr, cs.vr([k]), [1.0])
                            for k in knowns])

    me = FmuInstance(path, interface="ModelExchange", unzip_dir=cs.unzip_dir, name="me")
    me.initialize()

    def at(v):
        me.fmu.setContinuousStates((ctypes.c_double * nx)(*v[:nx]), nx)
        me.fmu.setReal(me.vr(me.inputs), list(v[nx:]))
        return np.array(me.fmu.getReal(uvr))

    v0 = np.r_[x0, u0]
    xdot = at(v0)[:nx]
    x_nom = np.array([float(me.vars[s].nominal) for s in me.states])
    assert np.abs(xdot / x_nom).max() > 1.0  # far from equilibrium
    J = np.column_stack([me.fmu.getDirectionalDerivative(uvr, me.vr([k]), [1.0])
                         for k in knowns])
    np.testing.assert_array_equal(J, J_cs)  # same state, same exact derivatives in CS and ME
    nominal = np.array([float(me.vars[k].nominal or 1.0) for k in knowns])
    fd = np.empty_like(J)
    for j in range(nx + nu):
        dv = np.zeros(nx + nu)
        dv[j] = FD_REL_STEP * nominal[j]
        fd[:, j] = (at(v0 + dv) - at(v0 - dv)) / (2 * dv[j])
    me.free(unload=False)
    cs.free()
    S_ad, S_fd = J * nominal, fd * nominal
    row_max = np.abs(S_fd).max(axis=1)
    live = row_max > 0
    assert np.all(S_ad[~live] == 0.0)  # e.g. F_drive_eq, a constant of the initialisation
    err = np.abs(S_ad - S_fd).max(axis=1)[live] / row_max[live]
    worst = int(np.argmax(err))
    assert err[worst] < FD_TOL, (np.array(unknowns)[live][worst], err[worst])


# ---- 7. bad calls, side by side ----------------------------------------------------------------

def test_bad_calls_on_h2road_are_refused_with_a_message_and_change_nothing(built_fmus):
    path = built_fmus["H2Road"]
    steer = _curving_steer()

    def inputs(t):
        return {"steer": float(steer(t)), "I_valve_3": 0.6}

    inst = FmuInstance(path)
    f, vr = inst.fmu, {n: v.valueReference for n, v in inst.vars.items()}
    # wrong state: before initialisation
    msg = refused(inst, f.doStep, 0.0, 0.01)
    assert msg == "fmi2DoStep: not allowed in instantiated (allowed in: step complete, step failed)"
    f.setupExperiment(startTime=0.0)
    # parameters: not finite, outside their physical range
    msg = refused(inst, f.setReal, [vr["chassis.mass"]], [math.inf])
    assert msg == "fmi2SetReal: chassis.mass = inf: expected a finite number [kg]"
    msg = refused(inst, f.setReal, [vr["chassis.mass"]], [-1430.0])
    assert "chassis.mass = -1430 kg is outside its range" in msg and "[1, 100000] kg" in msg
    msg = refused(inst, f.setReal, [vr["cylinder.bore"]], [-0.05])
    assert "cylinder.bore = -0.05" in msg and "expected a value in [0.005, 0.3] m" in msg
    msg = refused(inst, f.setReal, [vr["v0"], vr["cylinder.bore"]], [12.0, 0.0])
    assert "cylinder.bore = 0 m" in msg  # all or nothing: v0 is not taken either
    f.enterInitializationMode()
    f.exitInitializationMode()
    defaults = _starts(path, ["chassis.mass", "cylinder.bore", "v0"])
    np.testing.assert_array_equal(inst.get(["chassis.mass", "cylinder.bore", "v0"]), defaults)

    clean = FmuInstance(path, unzip_dir=inst.unzip_dir, name="clean")
    clean.initialize()
    _run(inst, 0.0, 100, 0.01, inputs)
    expected = _run(clean, 0.0, 100, 0.01, inputs)[-1]
    kept = inst.get(inst.outputs + inst.states)
    np.testing.assert_array_equal(kept[:len(inst.outputs)], expected)

    msg = refused(inst, f.setReal, [vr["steer"]], [math.nan])
    assert msg == "fmi2SetReal: steer = nan: expected a finite number [rad]"
    msg = refused(inst, f.setReal, [vr["I_valve_3"]], [2.0])
    assert msg == ("fmi2SetReal: I_valve_3 = 2 A is outside its range: expected a value in "
                   "[0.3, 1.6] A")
    msg = refused(inst, f.setReal, [vr["chassis.mass"]], [1500.0])
    assert "chassis.mass is a fixed parameter" in msg
    assert "before fmi2ExitInitializationMode (the instance is in step complete)" in msg
    msg = refused(inst, f.setReal, [vr["rtol"]], [1e-6])
    assert "rtol is a fixed parameter" in msg
    for h in (0.0, -0.01, math.nan):
        msg = refused(inst, f.doStep, 1.0, h)
        assert f"communicationStepSize = {h:g} s: expected a positive, finite step" in msg
    t_now = inst.fmu.getRealStatus(fmi2LastSuccessfulTime)
    assert t_now == pytest.approx(1.0, abs=1e-12)
    for t_wrong in (1.5, 0.99):  # ahead, and a step that was already done
        msg = refused(inst, f.doStep, t_wrong, 0.01)
        assert msg == f"Expected currentCommunicationPoint = {t_now:.16g} but was {t_wrong:.16g}."
    n_vr = len(inst.vars)
    msg = refused(inst, f.setReal, [n_vr + 7], [1.0])
    assert msg == (f"fmi2SetReal: unknown value reference {n_vr + 7} (this FMU has value "
                   f"references 0 to {n_vr - 1})")
    msg = refused(inst, f.getReal, [n_vr])
    assert f"unknown value reference {n_vr}" in msg
    msg = refused(inst, f.enterInitializationMode)
    assert "not allowed in step complete (allowed in: instantiated)" in msg
    msg = refused(inst, f.getDirectionalDerivative, [vr["roll"]], [vr["chassis.mass"]], [1.0])
    assert "known chassis.mass is not a state or an input" in msg

    # nothing changed: the same values, and it runs on exactly as the clean instance
    np.testing.assert_array_equal(inst.get(inst.outputs + inst.states), kept)
    np.testing.assert_array_equal(inst.get(["steer", "I_valve_3", "chassis.mass", "rtol"]),
                                  [steer(0.99), 0.6, defaults[0], SOLVER_TOL])
    np.testing.assert_array_equal(_run(inst, 1.0, 50, 0.01, inputs),
                                  _run(clean, 1.0, 50, 0.01, inputs))
    clean.free(unload=False)
    inst.free()


def test_two_variants_side_by_side_equal_each_alone(built_fmus):
    """H2Poster (wrap, 1 ms steps) and RefRoad (steer ramp, 10 ms steps) interleaved in one
    process give bitwise the results of each run alone."""
    cases = {"H2Poster": (_wrap_inputs, 1e-3, 300), "RefRoad": (_curving_inputs, 1e-2, 150)}
    alone = {}
    for name, (fn, h, n) in cases.items():
        inst = FmuInstance(built_fmus[name])
        inst.initialize()
        alone[name] = _run(inst, 0.0, n, h, fn)
        inst.free()
    a, b = (FmuInstance(built_fmus[n], name=n) for n in cases)
    a.initialize()
    b.initialize()
    ya, yb = [], []
    for k in range(150):  # per 10 ms: one RefRoad step, two H2Poster steps
        yb.append(_step(b, k, 1e-2, _curving_inputs))
        ya.extend(_step(a, j, 1e-3, _wrap_inputs) for j in (2 * k, 2 * k + 1))
    a.free()
    b.free()
    np.testing.assert_array_equal(np.array(ya), alone["H2Poster"])
    np.testing.assert_array_equal(np.array(yb), alone["RefRoad"])


# ---- 8. memory -----------------------------------------------------------------------------------

RSS_CYCLES = 400
RSS_BOUND_KIB = 128  # over RSS_CYCLES: catches any leak of 330 bytes or more per cycle


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc")
def test_instantiate_initialise_simulate_free_cycles_leave_memory_flat(built_fmus):
    """Each cycle: instantiate H2Poster, set parameters and inputs, initialise (equilibrium
    Newton), 5 doSteps, a refused call, get/serialise/free an FMU state, terminate, free."""
    inst = FmuInstance(built_fmus["H2Poster"])
    f = inst.fmu
    f.fmi2FreeInstance(f.component)
    vr_in = inst.vr(["z_road_fl", "z_road_rr", "I_valve_1"])
    vr_p = inst.vr(["chassis.mass"])
    vr_out = inst.vr(["roll", "z_body", "p_acc_a"])

    def cycle(k):
        f.instantiate(callbacks=inst.log.callbacks)
        f.setupExperiment(startTime=0.0)
        f.setReal(vr_p, [1400.0 + k % 7])
        f.enterInitializationMode()
        f.exitInitializationMode()
        for j in range(5):
            f.setReal(vr_in, [0.002 * j, -0.002 * j, 0.6])
            f.doStep(0.01 * j, 0.01)
        with pytest.raises(FMICallException):
            f.setReal(vr_in[:1], [math.nan])
        y = f.getReal(vr_out)
        st = f.getFMUstate()
        blob = f.serializeFMUstate(st)
        f.freeFMUstate(st)
        f.terminate()
        f.fmi2FreeInstance(f.component)
        return y, len(blob)

    for k in range(50):  # warm-up: allocator pools, ctypes caches, the logger's records
        cycle(k)
    inst.log.clear()
    before = rss_kib()
    for k in range(RSS_CYCLES):
        y, size = cycle(k)
        inst.log.clear()  # the Python-side log (one refused call per cycle) is not the FMU's
    grown = rss_kib() - before
    f.freeLibrary()
    assert np.all(np.isfinite(y)) and size > 36 * 36 * 8
    assert grown < RSS_BOUND_KIB, f"RSS grew by {grown} KiB over {RSS_CYCLES} cycles"


@pytest.mark.parametrize("name, values, relation", [
    ("H2Poster", {"cylinder.rod_diameter": 0.06}, "cylinder.rod_diameter < cylinder.bore"),
    ("H2Poster", {"accumulator.p0": 2.5e6}, "accumulator.p0 < circuit.p_static"),
    ("RefRoad", {"road.bump_slope_length": 2.0},
     "road.bump_slope_length <= road.bump_length / 2"),
    ("RefPoster", {"damper.l_comp0": 0.1}, "damper.l_comp0 >= damper.stroke"),
])
def test_parameters_violating_a_relation_are_refused_at_initialisation(built_fmus, name, values,
                                                                       relation):
    """Each value within its own range, the pair physically impossible: initialisation is
    refused naming the relation (not a NaN at the first step), and the instance can be fixed
    and initialised."""
    inst = FmuInstance(built_fmus[name])
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    inst.set(values)
    f.enterInitializationMode()
    msg = refused(inst, f.exitInitializationMode)
    assert f"violate the relation '{relation}'" in msg
    inst.set({k: _starts(built_fmus[name], [k])[0] for k in values})  # correct it
    f.exitInitializationMode()
    assert np.all(np.isfinite(inst.get(inst.outputs)))
    inst.free()


def test_road_start_without_a_straight_line_steady_state_isrefused(built_fmus):
    """A left-right road height difference admits no steady straight-line motion at zero
    steer: the lateral/yaw residual makes initialisation refuse instead of starting a car that
    drifts sideways."""
    inst = FmuInstance(built_fmus["RefRoad"])
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    inst.set({"z_road_fl": 0.01, "z_road_fr": -0.005, "z_road_rl": 0.003})
    f.enterInitializationMode()
    msg = refused(inst, f.exitInitializationMode)
    assert "static equilibrium not found" in msg and "straight-line" in msg
    inst.set({"z_road_fl": 0.01, "z_road_fr": 0.01, "z_road_rl": 0.0})  # front-rear only: fine
    f.exitInitializationMode()
    inst.free()
