"""Violent inputs on the H2 FMUs: every case completes or is refused/discarded with a message.

The matrix is :func:`benchmarks/violent_inputs.fmu_cases` (``--brief``: one point per mode of the
roll/bounce/warp grid, one road-table parameter, four road bumps): road/post steps, a bump at
30 m/s (road 0.12 m, posts 0.2 m), valve-current steps between the limits every 10 ms, posts at
2 m/s into the stops, uneven posts at initialisation, roll/bounce/warp at 2 m/s, every
parameter at its range limits (low and high, one at a time, from the FMU's own
modelDescription), and (road) the bump and the dip at the limits of the declared height range,
driven over and out of (issue 27). The outcome table is printed and written to
``violent_inputs.md`` in the test's temporary folder. Also here: the stall guard
(``max_step_wall_time``) and a shortened soak (``benchmarks/soak.py``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import soak as soak_bench  # noqa: E402
import violent_inputs as vi  # noqa: E402

H2_VARIANTS = ("H2Poster", "H2Road")
# Known solver defects (strict: a fix makes the tests below fail until these sets are emptied).
# At the former default rtol = atol = 1e-4, ROS34PW2 reusing one Jacobian for up to 30 steps
# accepted steps that put a pressure deep below the vapour pressure (-11 to -103 kPa measured on
# 2026-12-20) in three cases: ("H2Poster", "posts follow the bump"), ("H2Poster", "warp 0.15 m"),
# ("H2Road", "warp 0.15 m"). They still do when a user sets rtol = 1e-4 with solver = 1; at the
# defaults (issue 9: AUTO at 1e-6 on these variants) no case does, so no negative-pressure case
# is expected here.
KNOWN_SOLVER_DEFECTS: set = set()
# Cases expected to end discarded (with a message) instead of completed: none. Before the
# cylinders had an end stop (<axle>.end_stop_stiffness, src/h2plant/vehicle/forces.py), a
# piston driven past full compression met only the compression chamber's volume floor
# (V_FLOOR_MIN, src/h2plant/hydraulics/volumes.py, at -14.6 mm), a cavity opened there and the
# step collapsed ("step size ... below the minimum"); whether a run got through depended on
# where its steps fell. Five cases ended so: the 0.15 m warp at 2 m/s (poster and road), the
# poster's 0.2 m bump at 30 m/s (-40.5 mm at the discard), and the road's 0.12 m bump and dip
# with 5 mm slopes and 0.1 mm corners at 10 m/s (-18.7 and -26.1 mm; two cases inside the
# declared bump height range, issue 27). With the end stop they complete, the pistons held
# within 6.2 mm of their ends (measured 2026-12-22: -6.12, -2.55, -3.31, -4.67 and -2.50 mm),
# checked by test_end_stops_hold_every_piston_off_the_chamber_floor.
EITHER_OUTCOME: set = set()
KNOWN_DISCARDS: set = set()


def _last_strokes(record):
    """``{"stroke_min", "stroke_max"}`` [m] over the corners at the last communication point a
    run reached (``record`` of :func:`violent_inputs.run_fmu_case`: a discarded step is rolled
    back to it), or ``{}``."""
    if len(record) < 2:
        return {}
    idx = [record[0].index(f"stroke_{c}") for c in vi.CORNERS if f"stroke_{c}" in record[0]]
    if not idx:
        return {}
    z = np.asarray(record[-1])[idx]
    return {"stroke_min": float(z.min()), "stroke_max": float(z.max())}


def _lowest_stroke(record):
    """``{"stroke_low": m}``, the lowest stroke of any corner at any communication point of
    ``record`` (full compression is 0 m), or ``{}``."""
    if len(record) < 2:
        return {}
    idx = [record[0].index(f"stroke_{c}") for c in vi.CORNERS if f"stroke_{c}" in record[0]]
    if not idx:
        return {}
    return {"stroke_low": float(np.asarray(record[1:], float)[:, idx].min())}


def _cylinder_past_its_end(detail, fig):
    """The discard of the EITHER_OUTCOME cases as diagnosed: a cylinder outside its stroke
    (below full compression, 0 m, or above cylinder.stroke = 0.16 m) where the run stopped, and
    the discard for the step size or the pressure floor, not the stall guard or anything
    else."""
    outside = fig.get("stroke_min", 0.0) < 0.0 or fig.get("stroke_max", 0.0) > 0.16
    return outside and ("below the minimum" in detail or "below its physical bound" in detail)


@pytest.fixture(scope="module")
def matrix(built_fmus, tmp_path_factory):
    from fmpy import extract, read_model_description

    results = []
    for variant in H2_VARIANTS:
        path = built_fmus[variant]
        md = read_model_description(str(path))
        unzip = extract(str(path))
        for case in vi.fmu_cases(variant, md.modelVariables, brief=True):
            record = []
            outcome, detail, fig = vi.run_fmu_case(path, unzip, case, wall_limit=1.0,
                                                   record=record)
            if outcome != "completed":
                fig = {**fig, **_last_strokes(record)}
            fig = {**fig, **_lowest_stroke(record)}
            results.append((variant, case, outcome, detail, fig, 0.0))
    out = tmp_path_factory.mktemp("violent") / "violent_inputs.md"
    with open(out, "w") as f:
        vi.summarise(results, out=f)
    print("\n" + out.read_text())
    return results


def test_no_case_fails(matrix):
    bad = {(v, c.name): d for v, c, o, d, *_ in matrix if o == "FAILURE"}
    assert set(bad) == KNOWN_SOLVER_DEFECTS, bad
    for d in bad.values():
        assert d.startswith("negative pressure"), d
    # every non-completed case says why
    for v, c, o, d, *_ in matrix:
        if o != "completed":
            assert len(d) > 20, (v, c.name, o, d)


def test_the_matrix_covers_every_parameter_at_both_limits(matrix, built_fmus):
    from fmpy import read_model_description

    for variant in H2_VARIANTS:
        md = read_model_description(str(built_fmus[variant]))
        params = {v.name for v in md.modelVariables if v.causality == "parameter"
                  and not ("table_h[" in v.name and not v.name.endswith("[0]"))}
        swept = {c.name.split(" = ")[0] for v, c, *_ in matrix
                 if v == variant and c.group == "parameter at its limit"}
        assert params == swept


def _outcome(matrix, variant, group, name_start=""):
    return [(o, d, f) for v, c, o, d, f, _ in matrix
            if v == variant and c.group == group and c.name.startswith(name_start)]


@pytest.mark.parametrize("variant", H2_VARIANTS)
def test_violent_motion_cases_complete_with_pressures_above_zero(matrix, variant):
    """Steps, the 30 m/s bump, current steps, 2 m/s into the stops, the 2 m/s
    roll/bounce/warp grid and (road) the bump and the dip at the limits of the declared
    height range all complete (none needs a discard) and keep every pressure >= 0, except the
    KNOWN_SOLVER_DEFECTS and the KNOWN_DISCARDS (discarded with a message)."""
    groups = ("road step", "bump at 30 m/s", "current steps every 10 ms",
              "posts at 2 m/s into the stops", "roll/bounce/warp grid")
    if variant.endswith("Road"):
        groups += ("bump at the declared limits",)
    for group in groups:
        got = _outcome(matrix, variant, group)
        assert got, group
        for (o, d, f), name in zip(got, [c.name for v, c, *_ in matrix
                                         if v == variant and c.group == group]):
            if (variant, name) in KNOWN_SOLVER_DEFECTS:
                continue
            if (variant, name) in KNOWN_DISCARDS or (
                (variant, name) in EITHER_OUTCOME and o == "discarded"
            ):
                assert o == "discarded" and _cylinder_past_its_end(d, f), (group, name, d)
                continue
            assert o == "completed", (group, name, o, d)
            assert f["p_min"] >= 0.0


def _chamber_empty_stroke(md_vars):
    """The stroke [m] at which the compression chamber's volume is 0: its end clearance
    (cylinder.l_comp0 - cylinder.stroke) and its port volume over the bore's area, past full
    compression (-14.5 mm at the defaults; its volume floor V_FLOOR_MIN lies just above)."""
    v = {m.name: float(m.start) for m in md_vars if m.name.startswith("cylinder.")}
    area = math.pi * v["cylinder.bore"] ** 2 / 4
    return -(v["cylinder.l_comp0"] - v["cylinder.stroke"]) - v["cylinder.dead_volume_comp"] / area


def test_end_stops_hold_every_piston_off_the_chamber_floor(matrix, built_fmus):
    """The cylinders' end stops (quadratic, 1e10 N/m2 past full compression) act in the most
    violent cases of the matrix, and hold every piston, in every case, well above the stroke
    where the compression chamber's volume reaches its floor: at most 10 mm past full
    compression (6.2 mm measured, the poster's 0.2 m bump at 30 m/s). An end stop that did not
    act would let those cases reach the floor (-18.7 to -40.5 mm before it existed)."""
    lows = {(v, c.name): f["stroke_low"] for v, c, o, d, f, _ in matrix if "stroke_low" in f}
    assert len(lows) >= 60
    assert min(lows.values()) < -1e-3, min(lows.values())  # some piston passed its end ...
    deep = {k: z for k, z in lows.items() if not z > -0.010}
    assert not deep, deep  # ... and none went far: the stop held it
    from fmpy import read_model_description

    md = read_model_description(str(built_fmus["H2Poster"]))
    empty = _chamber_empty_stroke(md.modelVariables)
    assert -0.016 < empty < -0.012, empty  # 10 mm leaves a third of the chamber's end volume


def test_oil_mass_is_held_in_every_completed_case(matrix):
    """The FMU's solver restores each sub-circuit's oil mass at the end of every doStep
    (project_invariants = 1, the default): every default-parameter case that completes ends
    with it within 1e-10 of its start, cavitating ones included (largest 2.9e-14 measured;
    before the projection the poster bump ended 9.6, relative, off)."""
    got = [(v, c.name, f["mass_change"]) for v, c, o, d, f, _ in matrix
           if o == "completed" and "mass_change" in f]
    assert len(got) >= 30  # 31 in the brief matrix
    bad = [g for g in got if not g[2] < 1e-10]
    assert not bad, bad


#: The former data (``--params assumed_2026_12``), start values of the cavitation runs below.
#: On the calibrated data no poster case of the matrix that completes cavitates (lowest
#: pressures 12-26 kPa: the 25 mm lines feed the growing chambers), and the bump that does,
#: 0.2 m at 30 m/s, drives a piston to its end stop (1.6 kPa with the stop; discarded past the
#: cylinder's end before the stop existed); a 0.12 m bump
#: cavitates (1.9 kPa) only where the stroke reaches the chamber's volume floor (-14.9 mm), at
#: 0.1-0.115 m the lowest pressure is 113-237 kPa (measured 2026-12-22). The former data (1.5 m
#: x 16 mm lines) take the 0.2 m bump through to its end with cavities (1.5 kPa).
FORMER_SET = "assumed_2026_12"


def _former_data():
    from h2plant.paramfile import load_params, resolve

    return load_params(resolve(FORMER_SET))


def test_projection_holds_the_oil_mass_through_a_cavity(built_fmus):
    """The poster bump (0.2 m at 30 m/s, pressures down to about 1.5 kPa: vapour cavities) on
    the former data (:data:`FORMER_SET`) with project_invariants = 0, 1 and 2. Without the
    projection the oil mass ends off by the solver's error (a cavity's volume changes by about
    0.6 L per Pa of its pressure state, so pressure errors within atol are litres of oil: 9.6
    relative under ROS34PW2 at rtol 1e-4, 2.7e-4 under the AUTO default at 1e-6, measured
    2026-12-21); with it, at the end of every doStep (1) or after every internal step (2), it is
    held to round-off, 1e6 times closer. The oil mass is the circuit's own ``oil_mass`` at the
    former parameters (run_fmu_case's ``mass_change`` assumes the defaults), from the first
    communication point (t = 1 ms, before the bump at 0.02 s) to the last: 2.3e-4, 2.0e-14 and
    8.4e-15 for modes 0, 1, 2, lowest pressure 1.54 kPa (measured 2026-12-22)."""
    from fmpy import extract, read_model_description

    path = built_fmus["H2Poster"]
    md = read_model_description(str(path))
    unzip = extract(str(path))
    case = next(c for c in vi.fmu_cases("H2Poster", md.modelVariables, brief=True)
                if "posts follow the bump" in c.name)
    former = _former_data()
    change = {}
    for mode in (0, 1, 2):
        record = []
        outcome, detail, fig = vi.run_fmu_case(path, unzip, case, wall_limit=5.0,
                                               settings={**former, "project_invariants": mode},
                                               record=record)
        assert outcome == "completed", (mode, detail)
        assert fig["p_min"] < 5e3  # the case does cavitate (p_vap = 1 kPa)
        mass = vi._oil_mass_of(record[0])
        c = vi._CIRCUIT[0]
        P = c.params_with(**{k.replace(".", "__"): v for k, v in former.items()
                             if k in {q.name for q in c.params}})
        assert P[c.param_index("accumulator.V0")] == 0.85e-3
        m0, m1 = mass(np.asarray(record[1]), P), mass(np.asarray(record[-1]), P)
        change[mode] = float(np.abs(m1 / m0 - 1.0).max())
    assert change[0] > 1e-5, change
    assert change[1] < 1e-11 and change[2] < 1e-11, change


# The three cases whose pressures went 11-103 kPa below zero at a user's rtol = atol = 1e-4
# (a W-method step with a reused Jacobian; measured 2026-12-20, issue 12)
LOOSE_TOLERANCE_CASES = [
    ("H2Poster", "posts follow the bump"),
    ("H2Poster", "warp 0.15 m"),
    ("H2Road", "warp 0.15 m"),
]


@pytest.mark.parametrize("variant, name", LOOSE_TOLERANCE_CASES)
def test_pressures_stay_above_the_cavity_floor_at_a_loose_tolerance(built_fmus, variant, name):
    """At rtol = atol = 1e-4 the solver rejects any step that ends with a pressure below
    oil.vapour_pressure + CAVITY_S_MIN (the pressure states' solver_floor): every pressure
    output stays at or above that floor (1010 Pa at the defaults), where they went to -11 to
    -103 kPa before."""
    from fmpy import extract, read_model_description

    from h2plant.hydraulics.volumes import CAVITY_S_MIN

    path = built_fmus[variant]
    md = read_model_description(str(path))
    p_vap = next(float(v.start) for v in md.modelVariables if v.name == "oil.vapour_pressure")
    case = next(c for c in vi.fmu_cases(variant, md.modelVariables, brief=True)
                if name in c.name)
    # The poster bump on the former data, where it completes with cavities (FORMER_SET; the
    # negative pressures were measured there); on the calibrated data it is discarded past
    # the cylinder's end at rtol 1e-4 too (t = 0.155 s, rear strokes -46 mm; measured
    # 2026-12-22).
    former = _former_data() if name == "posts follow the bump" else {}
    record = []
    outcome, detail, fig = vi.run_fmu_case(path, extract(str(path)), case, wall_limit=5.0,
                                           settings={**former, "rtol": 1e-4, "atol": 1e-4},
                                           record=record)
    if outcome != "completed":
        fig = {**fig, **_last_strokes(record)}
    # the warp drives a cylinder past its end: a discard with a message is allowed there
    assert outcome == "completed" or (
        (variant, name) in EITHER_OUTCOME and outcome == "discarded"
        and _cylinder_past_its_end(detail, fig)
    ), (outcome, detail)
    assert math.isfinite(fig["p_min"]) and fig["p_min"] >= p_vap + CAVITY_S_MIN, fig


@pytest.mark.parametrize("variant", H2_VARIANTS)
def test_uneven_posts_initialise(matrix, variant):
    """The car equilibrium for uneven posts (0, -8, -21.5, 0 mm) used to diverge to NaN. On
    the road rig a left-right height difference admits no steady straight-line start: refused,
    saying so."""
    got = _outcome(matrix, variant, "uneven posts at initialisation")
    assert len(got) == 2
    for o, d, _ in got:
        if variant == "H2Poster":
            assert o == "completed", d
        else:
            assert o == "refused" and "left-right road height difference" in d, d


def test_uneven_posts_start_at_rest(built_fmus):
    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(built_fmus["H2Poster"])
    zr = {"z_road_fl": 0.0, "z_road_fr": -0.008, "z_road_rl": -0.0215, "z_road_rr": 0.0}
    inst.initialize(values=zr)
    names = (["z_body", "roll", "pitch", "az_body"] + [f"stroke_vel_{c}" for c in vi.CORNERS]
             + [f"stroke_{c}" for c in vi.CORNERS])
    y0 = inst.get(names)
    assert np.all(np.isfinite(y0))
    assert np.all(np.abs(y0[3:8]) < 1e-6)  # at rest: no acceleration, no stroke rate
    for k in range(20):
        inst.fmu.doStep(k * 0.005, 0.005)
    y1 = inst.get(names)
    inst.free()
    assert np.abs(y1[:3] - y0[:3]).max() < 1e-6  # stays where it was put
    assert np.abs(y1[8:] - y0[8:]).max() < 1e-6
    assert np.ptp(y0[8:]) > 1e-3  # the uneven posts did load the corners unevenly


# -- stall guard ----------------------------------------------------------------------------
def test_stall_guard_discards_a_long_step_with_a_message(built_fmus):
    from fmpy.fmi1 import FMICallException

    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(built_fmus["H2Poster"])
    inst.initialize(values={"max_step_wall_time": 1e-4, "rtol": 1e-10, "atol": 1e-10,
                            "z_road_fl": 0.02})
    y0 = inst.get(["z_body", "p_acc_a"])
    with pytest.raises(FMICallException) as exc:
        inst.fmu.doStep(0.0, 2.0)
    assert exc.value.status == 2  # fmi2Discard
    msgs = inst.log.messages(min_status=2)
    assert any("stall guard" in m and "max_step_wall_time = 0.0001 s" in m
               and "rolled back to t = 0 s" in m for m in msgs), msgs
    assert np.array_equal(inst.get(["z_body", "p_acc_a"]), y0)
    inst.free()
    # the same step with the default limit completes
    inst = FmuInstance(built_fmus["H2Poster"])
    inst.initialize(values={"z_road_fl": 0.02})
    assert inst.get(["max_step_wall_time"])[0] == 60.0
    assert inst.fmu.doStep(0.0, 0.2) in (0, None)
    inst.free()


def test_stall_guard_limit_out_of_range_is_refused(built_fmus):
    from h2plant.fmu.sim import FmuError, FmuInstance

    inst = FmuInstance(built_fmus["H2Poster"])
    with pytest.raises(FmuError) as exc:
        inst.initialize(values={"max_step_wall_time": 0.0})
    assert "max_step_wall_time" in str(exc.value)
    inst.free()


# -- shortened soak -------------------------------------------------------------------------
def test_short_soak_conserves_oil_and_returns_to_equilibrium(built_fmus):
    r = soak_bench.soak(built_fmus["H2Poster"], duration=15.0, dt=0.01, speed=20.0,
                        road_class="C", seed=3, current_period=0.5, settle=6.0, window=5.0)
    soak_bench.report(r)
    assert r["discards"] == 0
    # held by the solver's projection (3.8e-7 in 20 s without it, 1e-11 with it)
    assert np.all(r["mass_drift"] < 1e-10)
    idx = {n: i for i, n in enumerate(r["names"])}
    d = {n: r["y_end"][idx[n]] - r["y0"][idx[n]] for n in idx}
    assert abs(d["z_body"]) < 1e-4  # [m]
    assert abs(d["roll"]) < 1e-4 and abs(d["pitch"]) < 1e-4  # [rad]
    for n in ("p_acc_a", "p_acc_b"):
        assert abs(d[n]) < 1e-3 * r["y0"][idx[n]]
    # the road did move the car
    assert r["first_rms"][0] > 1e-3
    assert math.isfinite(r["seconds"])
