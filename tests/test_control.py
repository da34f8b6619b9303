"""Linearisations for controller design, against exact statics and the nonlinear FMU."""

from __future__ import annotations

import numpy as np
import pytest

from h2plant.control import linearize

POSTS = ["z_road_fl", "z_road_fr", "z_road_rl", "z_road_rr"]


@pytest.mark.parametrize("variant", ["H2Poster", "RefPoster"])
def test_heave_gain_is_one_at_low_frequency(variant):
    """Raising all four posts by 1 mm raises the body by 1 mm once it has settled."""
    sys = linearize(variant, inputs=POSTS, outputs=["z_body", "roll", "pitch"])
    G = sys(2j * np.pi * 1e-4)  # far below every mode; exact DC is singular (oil invariants)
    assert np.real(G[0].sum()) == pytest.approx(1.0, abs=1e-4)
    assert abs(G[1].sum()) < 1e-6 and abs(G[2].sum()) < 1e-6  # no roll, no pitch


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match="input 'z_road_xx'.*z_road_fl"):
        linearize("H2Poster", inputs=["z_road_xx"])
    with pytest.raises(ValueError, match="variant = 'H3Poster'"):
        linearize("H3Poster")


def test_linear_step_response_matches_the_fmu(built_fmus):
    """A 10 um step of the front-left post: FMU (nonlinear, CS) vs the linear model.

    The damper valves leave their linear (bleed) range within a few mm/s, so the step must be
    small: the difference shrinks with the amplitude (8 % of the peak at 1 mm, 2 % at 0.1 mm,
    0.25 % at 10 um), which is what a correct linearisation does."""
    import control

    from h2plant.fmu.sim import simulate_cs

    sys = linearize("RefPoster", inputs=["z_road_fl"], outputs=["z_body", "roll", "pitch"])
    t = np.arange(0.0, 1.5 + 1e-9, 1e-3)
    fmu = built_fmus["RefPoster"]
    from fmpy import read_model_description

    names = [v.name for v in read_model_description(str(fmu)).modelVariables
             if v.causality == "input"]
    u = np.zeros((t.size - 1, len(names)))
    u[1:, names.index("z_road_fl")] = 1e-5  # row 0 (initialisation: equilibrium) stays level
    r = simulate_cs(fmu, t, u, {"rtol": 1e-7, "atol": 1e-7}, outputs=["z_body", "roll", "pitch"])
    step = np.where(t >= t[1] - 1e-12, 1e-5, 0.0)  # held from the second communication point
    lin = control.forced_response(sys, t, step).outputs
    for i in range(3):
        peak = np.abs(r.y[:, i]).max()
        assert peak > 1e-7
        assert np.abs(r.y[:, i] - lin[i]).max() < 0.01 * peak, i
