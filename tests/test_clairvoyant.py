"""The clairvoyant bound and its plant: the Wk filter states against the standard's response,
the exact discretisation, the oil-column inertia matrix against its closed form, the reduced
plant against the valve map, a tight-step reference and the FMU, and the bound against the
constant currents and every controller on its own road."""

from __future__ import annotations

import numpy as np
import pytest

from h2plant.control.clairvoyant import _foh, clairvoyant_bound
from h2plant.control.controllers import design
from h2plant.control.manoeuvres import IsoRoad
from h2plant.control.reduced_plant import ReducedPlant, reduced_plant
from h2plant.control.report import bound_gain, kpis_of
from h2plant.ride.iso2631 import weighting_response, weighting_ss
from h2plant.vehicle import CORNERS

NOISE = {**{f"az_corner_{c}": 0.02 for c in CORNERS}, **{f"stroke_vel_{c}": 0.002 for c in CORNERS}}


@pytest.mark.parametrize("name", ["Wk", "We", "Wd"])
def test_weighting_state_space_is_the_standards_response(name):
    A, B, C, D = weighting_ss(name)
    f = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 31.5, 80.0])
    H = [(C @ np.linalg.solve(2j * np.pi * fi * np.eye(A.shape[0]) - A, B) + D)[0, 0] for fi in f]
    np.testing.assert_allclose(H, weighting_response(name, f), rtol=1e-12)
    if name == "Wk":  # SPEC section 8's table: 1 Hz 0.482, 8 Hz 1.036, 16 Hz 0.768
        assert abs(H[2]) == pytest.approx(0.482, abs=1e-3)
        assert abs(H[5]) == pytest.approx(1.036, abs=1e-3)


def test_first_order_hold_discretisation_is_exact():
    """A ramp input through a damped oscillator: the discrete map against the closed-form
    response (the particular solution of a linear input plus the decaying homogeneous one)."""
    w, z, h = 2 * np.pi * 3.0, 0.2, 0.004
    A = np.array([[0.0, 1.0], [-w**2, -2 * z * w]])
    B = np.array([[0.0], [1.0]])
    Phi, G0, G1 = _foh(A, B, h)
    u0, u1, x0 = 0.7, -1.3, np.array([0.01, -0.2])
    # u(t) = u0 + s t: x_p(t) = -A^-1 B u(t) - A^-2 B s (exact for a linear input)
    s = (u1 - u0) / h
    Ai = np.linalg.inv(A)

    def xp(t):
        return (-Ai @ B * (u0 + s * t) - Ai @ Ai @ B * s).ravel()

    from scipy.linalg import expm

    exact = xp(h) + expm(A * h) @ (x0 - xp(0.0))
    np.testing.assert_allclose(Phi @ x0 + G0[:, 0] * u0 + G1[:, 0] * u1, exact, rtol=1e-10)


def test_line_inertia_matrix_closed_form(h2):
    """``M_line`` from the netlist against its closed form: each cylinder carries its chamber
    lines and the accumulator lines, and the accumulator lines couple front and rear of a
    side (junctions A1/B2 join the left cylinders' chambers, B1/A2 the right ones')."""
    from h2plant.control.design_model import line_inertia, line_inertia_matrix

    P = dict(zip([v.name for v in h2.params], h2.p0))
    Ac = np.pi * P["cylinder.bore"] ** 2 / 4
    Ar = Ac - np.pi * P["cylinder.rod_diameter"] ** 2 / 4
    rho = P[f"{h2.netlist.fluid.name}.density"]

    def L(line):
        return rho * P[f"{line}.length"] / (np.pi * P[f"{line}.bore"] ** 2 / 4)

    M = line_inertia_matrix(h2)
    diag = (L("chamber_line") + L("accumulator_line")) * (Ac**2 + Ar**2)
    off = L("accumulator_line") * (Ac**2 + Ar**2)
    expect = np.diag(np.full(4, diag))
    for i, j in ((0, 2), (1, 3)):  # fl-rl, fr-rr
        expect[i, j] = expect[j, i] = off
    np.testing.assert_allclose(M, expect, rtol=1e-12)
    np.testing.assert_allclose(np.diag(M), line_inertia(h2), rtol=1e-12)


@pytest.fixture(scope="module")
def plant():
    return reduced_plant("H2Poster", dt=0.002)


def _road(duration, seed=15):
    return IsoRoad(name="r", rig="any", duration=duration, speed=20.0, road_class="C", seed=seed,
                   taper=min(1.0, 0.25 * duration))


def test_reduced_plant_valve_law_is_the_valve_map(plant):
    vm = plant.valve_map
    rows = slice(20, -20)  # |v| up to about 1 m/s
    v = vm.v[rows]
    for j in (0, 9, 26):  # 0.3, 0.74, 1.6 A
        I = np.full(v.size, vm.I[j])
        got = np.array(plant.corner_law.map(v.size)(v[None, :], I[None, :], I[None, :])).ravel()
        np.testing.assert_allclose(got, vm.table[rows, j], rtol=1e-9, atol=1e-9)


def test_reduced_plant_step_against_a_tight_step(plant):
    """The trapezoidal step at 2 ms against the same plant at 0.5 ms: Wk and tyre-load RMS of a
    switching schedule (every 20 ms, soft/hard) within 0.3 %."""
    ex = _road(1.2)
    fine = ReducedPlant("H2Poster", dt=0.0005)
    n = 600
    U = np.where((np.arange(n) // 10) % 2 == 0, 0.3, 1.6)[:, None] * np.ones((1, 8))
    a = kpis_of(plant.run_schedule(ex, U), None, ex, 0.3)
    b = kpis_of(fine.run_schedule(ex, np.repeat(U, 4, axis=0)), None, ex, 0.3)
    for k in ("wk_rms_az", "tyre_load_rms_rel", "travel_rms"):
        assert a[k] == pytest.approx(b[k], rel=3e-3), k


def test_reduced_plant_against_the_fmu(plant, built_fmus):
    """Constant currents on a class C road at 20 m/s: the reduced plant's indicators against
    the H2Poster FMU's (the bound is only as good as this agreement: on the campaign's 20 s
    road Wk 1.327/1.152/1.208 against 1.296/1.149/1.206 at 0.3/1.0/1.6 A)."""
    from h2plant.control.closed_loop import closed_loop

    ex = _road(4.0)
    for I, tol_wk in ((0.3, 0.05), (1.0, 0.03)):
        fmu = kpis_of(closed_loop(built_fmus["H2Poster"], design("constant", current=I), ex),
                      None, ex, 1.0)
        red = kpis_of(plant.run_schedule(ex, I), None, ex, 1.0)
        assert red["wk_rms_az"] == pytest.approx(fmu["wk_rms_az"], rel=tol_wk)
        assert red["tyre_load_rms_rel"] == pytest.approx(fmu["tyre_load_rms_rel"], rel=0.04)
        assert red["travel_rms"] == pytest.approx(fmu["travel_rms"], rel=0.04)


@pytest.fixture(scope="module")
def bound(plant):
    ex = _road(0.5, seed=3)
    # from the best constant. On the calibrated plant (issue 25) that is the softest, 0.3 A, on
    # every current's lower bound, and IPOPT takes longer to leave it: after 30 iterations
    # its iterate (Wk 0.548) was still worse than the start (0.527), which the bound then kept
    # (gain 0); after 60 Wk 0.497 (5.8 %), after 100 0.397 (24.6 % below 0.3 A; 9.4 s of
    # IPOPT CPU on the loaded machine against 4.4 s for 30)
    b = clairvoyant_bound(ex, plant=plant, max_iter=100)
    return ex, b


def test_bound_is_feasible_and_its_objective_is_the_indicator(plant, bound):
    ex, b = bound
    assert b.currents.shape == (250, 8)
    assert b.currents.min() >= 0.3 - 1e-9 and b.currents.max() <= 1.6 + 1e-9
    assert b.kpis["tyre_load_rms_rel"] <= b.tyre_limit * (1 + 1e-3)
    assert b.kpis["stop_contacts"] == 0 if "stop_contacts" in b.kpis else True
    # the NLP's objective (Wk filter states, first-order hold) on the schedule's own run
    # against ride_kpis' Wk RMS (exact weighting by FFT): 0.08 % apart at 2 ms
    from h2plant.control.clairvoyant import _Problem

    t, Z = plant.road(ex)
    prob = _Problem(plant, t, Z, b.skip, b.tyre_limit, None)
    W = prob.initial_guess(b.currents)
    aw = (prob.Cw @ W[prob.off["w"], :]).ravel()
    wk = np.sqrt(np.sum(prob.mask * aw**2) / prob.n_kpi)
    assert wk == pytest.approx(b.kpis["wk_rms_az"], rel=2e-3)
    # and IPOPT's own objective, at its last iterate (within its constraint violation)
    assert np.sqrt(b.stats["starts"][0]["objective"]) == pytest.approx(b.kpis["wk_rms_az"],
                                                                       rel=1e-2)
    # IPOPT improves on every start by a margin, not only on the best constant
    assert b.kpis["wk_rms_az"] < 0.97 * min(d["start_wk_rms_az"] for d in b.stats["starts"])


def test_bound_beats_every_constant_and_controller_on_its_road(plant, bound):
    """At least as good as every controller run on the same plant and road: lower Wk than
    each that holds the road as well (tyre load within the bound's limit), and a larger gain
    over the best constant than every controller."""
    ex, b = bound
    best = min(b.constants, key=lambda I: b.constants[I]["wk_rms_az"])
    for I, k in b.constants.items():
        assert b.kpis["wk_rms_az"] < k["wk_rms_az"], I
    from h2plant.control.report import Row

    rows = [Row(f"{I}", "r", "constant", f"{I:g} A", k, "ok", "", 0, 0)
            for I, k in b.constants.items()]
    g_bound = bound_gain(Row("b", "r", "clairvoyant", "b", b.kpis, "ok", "", 0, 0), rows)[0]
    assert g_bound > 0.05
    for name in ("skyhook", "groundhook", "hybrid", "lqr", "lqr_wk", "mpc", "mpc_wk"):
        run = plant.closed_loop(design(name), ex, noise=NOISE, delay=0.002, seed=1)
        k = kpis_of(run, None, ex, b.skip)
        g = bound_gain(Row(name, "r", "controller", name, k, "ok", "", 0, 0), rows)[0]
        assert g < g_bound, (name, g, g_bound)
        if k["tyre_load_rms_rel"] <= b.tyre_limit:
            assert b.kpis["wk_rms_az"] <= k["wk_rms_az"], name
    assert best == b.best_constant
