"""The FMU's Co-Simulation solver at its defaults against the accuracy promise of issue 9.

Against an independent reference (CVODES on the CasADi model, ``benchmarks/accuracy.py``) that
sees the same held inputs, on short slices of the issue's scenarios placed where things happen
(wrap 5 Hz with its input steps, the front wheels climbing the bump, the steer ramp, an ISO 8608
class C road at 20 m/s on the poster and, at 10 ms, on the road), at 1 ms and 10 ms
communication steps:

* body outputs (z_body, roll, pitch, strokes): error <= 1e-3 of max(max |y_ref|, nominal);
* pressures and az_body: error <= 1e-2 of their swing.

The FMU runs with nothing set but the scenario's parameters: its defaults. The bounds are the
issue's and are not loosened to what a solver achieves.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import accuracy as A  # noqa: E402

# The reference's rtol = atol. Measured on these slices: a reference at 1e-8 differs from this
# one by at most 4e-7 on the body outputs and 3e-4 of the swing (az_body on curving at 10 ms),
# and 1e-9 takes 1.3-1.5x the steps of 1e-8, so this one's own error is below those, 30x and
# more inside the bounds. CPU of all the references here: about 30 s.
REF_RTOL = 1e-9
FRONT_AXLE = 1.17  # [m] front wheels ahead of the CoG (model/scenarios/bump.toml comment)


def _slices() -> dict[str, A.Case]:
    from h2plant.control.manoeuvres import load_campaign

    base = A.cases()
    out = {"wrap_5Hz": base["wrap_5Hz"].sliced(0.2)}
    bump = base["bump"]
    # the front wheels reach the bump after 0.05 s at 10 m/s, climb its 1 m slope by 0.15 s
    values = {**bump.values, "road.bump_start": FRONT_AXLE + 0.5}
    out["bump"] = dataclasses.replace(bump, values=values, duration=0.3)
    curving = base["curving_5deg"]
    steer_exp = A._scenario_signals("curving", "curving_5deg")[0]
    (steer,) = steer_exp.inputs
    steer = dataclasses.replace(steer, start=0.02)
    out["curving_5deg"] = dataclasses.replace(curving, duration=0.3,
                                              signals=lambda t: {"steer": steer(t)})
    iso = dataclasses.replace(load_campaign()["excitations"]["iso_C_20"], taper=0.05)
    for name, variant in (("iso_C_poster", "H2Poster"), ("iso_C_road", "H2Road")):
        rig = "road" if variant.endswith("Road") else "poster"
        out[name] = dataclasses.replace(base[name], duration=0.2, signals=iso.inputs,
                                        values=iso.start_values(rig))
    return out


SLICES = _slices()
# (case, communication step, slice length [s]): at 1 ms 100-200 steps, at 10 ms 20-30 steps;
# the reference restarts at every input change, which sets its cost
CASES = [("wrap_5Hz", 1e-3, 0.1), ("wrap_5Hz", 1e-2, 0.2),
         ("bump", 1e-3, 0.2), ("bump", 1e-2, 0.3),
         ("curving_5deg", 1e-3, 0.1), ("curving_5deg", 1e-2, 0.3),
         ("iso_C_poster", 1e-3, 0.1), ("iso_C_poster", 1e-2, 0.2),
         ("iso_C_road", 1e-2, 0.2)]
# At the defaults (Kinetic H2 variants: solver AUTO, DOPRI5 with ROS34PW2 while stiff, rtol =
# atol = 1e-6, h2plant.plant.SOLVER_DEFAULTS) every slice meets both bounds. Under the former
# defaults (ROS34PW2 at 3e-6) entry curving at 10 ms missed (az_body 1.9e-2 of a 0.016 m/s2
# swing). Cases listed here are expected to miss (strict xfail: a change that meets the bound
# turns the xfail into a failure, to be removed here).
MISSED_AT_DEFAULTS: set = set()
_MISS = pytest.mark.xfail(strict=True, reason="issue 9: misses its bound at the defaults")


def _params():
    for n, dt, d in CASES:
        cid = f"{n}-{dt * 1e3:g}ms"
        yield pytest.param(n, dt, d, id=cid, marks=[_MISS] if cid in MISSED_AT_DEFAULTS else [])


@pytest.mark.slow
@pytest.mark.parametrize("name, dt, duration", list(_params()))
def test_defaults_meet_the_bounds_against_a_tight_reference(built_fmus, name, dt, duration):
    case = SLICES[name].sliced(duration)
    res = A.check_case(case, built_fmus[case.variant], dt, ref_rtol=REF_RTOL)
    assert res.body[0] <= A.BODY_BOUND, (name, dt, res.body, res.stats)
    assert res.swing[0] <= A.SWING_BOUND, (name, dt, res.swing, res.stats)


def test_the_reference_sees_the_fmu_inputs_and_converges(built_fmus):
    """Not the FMU against itself: at rtol 1e-8 the FMU meets the reference 100x inside the
    bounds (so the reference is the same problem, feedthrough samples aligned), and its
    error falls with rtol."""
    case = SLICES["wrap_5Hz"].sliced(0.05)
    fmu = built_fmus[case.variant]
    tight = A.check_case(case, fmu, 1e-3, values={"rtol": 1e-8, "atol": 1e-8},
                         ref_rtol=REF_RTOL, sweep=(1e-4, 1e-6))
    assert tight.body[0] < A.BODY_BOUND / 100 and tight.swing[0] < A.SWING_BOUND / 100, tight
    (_, b4, s4, _, _), (_, b6, s6, _, _) = tight.sweep
    assert b6 < b4 and s6 < s4
    assert tight.slopes["swing"] > 0.3


def test_bad_arguments_are_refused_with_the_field_named(built_fmus):
    case = SLICES["wrap_5Hz"]
    with pytest.raises(ValueError, match="dt = 0.003"):
        A.check_case(case.sliced(0.01), built_fmus[case.variant], 0.003)
    with pytest.raises(ValueError, match="inputs = 'smooth'"):
        A.held_and_slopes(np.zeros((3, 1)), np.arange(3.0), "smooth")
    bad = dataclasses.replace(case, values={"no_such": 1.0})
    with pytest.raises(ValueError, match="no_such"):
        A.check_case(bad.sliced(0.01), built_fmus[case.variant], 1e-3)


@pytest.mark.slow
def test_ramped_inputs_meet_the_bounds_or_are_refused(built_fmus):
    """With ``canInterpolateInputs`` the FMU takes the wrap as ramps and meets the bounds
    against a reference integrating the same ramps; without it, ramps are refused by name."""
    from fmpy import read_model_description

    case = SLICES["wrap_5Hz"].sliced(0.2)
    fmu = built_fmus[case.variant]
    if not read_model_description(str(fmu)).coSimulation.canInterpolateInputs:
        with pytest.raises(ValueError, match="canInterpolateInputs"):
            A.check_case(case.sliced(0.02), fmu, 1e-2, mode="ramp", ref_rtol=1e-6)
        return
    res = A.check_case(case, fmu, 1e-2, mode="ramp", ref_rtol=REF_RTOL)
    assert res.body[0] <= A.BODY_BOUND, (res.body, res.stats)
    assert res.swing[0] <= A.SWING_BOUND, (res.swing, res.stats)
