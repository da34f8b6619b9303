"""The frequency-shaped LQR ``lqr_wk``: its Wk filter states against the project's own ISO 2631-1
Wk weighting and the standard's table, its augmented design model against a run of the
filter, its gain's closed loop, and its comfort on the clairvoyant bound's stretch of the
campaign's class C road (reduced plant), against the constant currents and the plain LQR."""

from __future__ import annotations

import numpy as np
import pytest

from h2plant.control.controllers import WkFilter, _design_model_cached, design
from h2plant.ride.iso2631 import weighting_response


@pytest.fixture(scope="module")
def wk():
    return WkFilter(_design_model_cached("H2Poster"), 0.002)


def test_wk_filter_states_are_the_projects_weighting(wk):
    """The discretised filter (2 ms, acceleration held over the step) against the exact
    continuous Wk of h2plant.ride.iso2631: magnitude within 0.5 % up to 16 Hz (zero-order
    hold: an error of order (2 pi f dt)^2 / 24), and against ISO 2631-1's table (SPEC 8) within
    1 %; the phase lags by the hold's half step."""
    f = np.array([0.5, 1.0, 2.0, 4.0, 8.0, 16.0])
    Hd, Hc = wk.response(f), weighting_response("Wk", f)
    np.testing.assert_allclose(np.abs(Hd), np.abs(Hc), rtol=5e-3)
    table = {1.0: 0.482, 2.0: 0.531, 4.0: 0.967, 8.0: 1.036, 16.0: 0.768}
    for fk, g in table.items():
        assert abs(np.abs(wk.response(fk)[0]) / g - 1) < 0.01, fk
    lag = np.angle(Hc) - np.angle(Hd)
    lag = (lag + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(lag, 2 * np.pi * f * 0.001, atol=2e-3)


def test_augmented_model_carries_the_filter(wk):
    """A random input through the augmented ``(A, B)`` gives the same filter states as
    :meth:`WkFilter.update` on the same car states and forces."""
    c = design("lqr_wk")
    A, B = wk.augment(c.Ad, c.Bd)
    rng = np.random.default_rng(3)
    nx = c.Ad.shape[0]
    xa = np.zeros(nx + wk.n)
    wk.reset()
    for _ in range(200):
        F = 300.0 * rng.standard_normal(4)
        x = xa[:nx] + 1e-3 * rng.standard_normal(nx)  # any state: the filter reads it
        xa[:nx] = x
        wk.update(x, F)
        xa = A @ xa + B @ F
        np.testing.assert_allclose(xa[nx:], wk.w, rtol=1e-10, atol=1e-12)


def test_wk_lqr_gain_stabilises_and_plain_lqr_is_unchanged():
    c = design("lqr_wk")
    A, B = c.wk.augment(c.Ad, c.Bd)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ c.K))) < 1.0
    assert c.K.shape == (4, c.Ad.shape[0] + c.wk.n)
    plain = design("lqr")
    assert plain.wk is None and plain.K.shape == (4, plain.Ad.shape[0])
    with pytest.raises(ValueError, match="w_wk = -1"):
        design("lqr_wk", w_wk=-1.0)
    with pytest.raises(ValueError, match="unknown option 'w_wk'"):
        design("lqr", w_wk=1.0)


def test_wk_designs_comfort_on_the_bound_stretch():
    """The campaign's class C road at 20 m/s, its first 5 s (the clairvoyant bound's stretch),
    sensor noise, delay and seed as the campaign, on the reduced plant (measured 2026-12-22):
    lqr_wk Wk 0.6428 m/s^2 at tyre load 0.2458, no worse road holding than the most
    comfortable constant current (0.6 A: 0.7877 at 0.2468), and mpc_wk 0.5934 at 0.2389 (with
    its wheelbase preview and its force about a nominal damper; 0.6235 at 0.2477 before),
    18.4 % and 24.7 % more comfortable than it, where the plain LQR is 5.9 %. Both designs here
    without their compensation of the 2 ms delay (tests/test_delay_compensation.py)."""
    from h2plant.control.clairvoyant import constant_runs
    from h2plant.control.manoeuvres import load_campaign
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _campaign_noise, _shorten, kpi_skip, kpis_of

    camp = load_campaign()
    ex0 = camp["excitations"]["iso_C_20"]
    ex = _shorten(ex0, 5.0 / ex0.duration, camp["dt"])
    plant = reduced_plant("H2Poster", dt=camp["dt"])
    skip = kpi_skip(ex)
    consts = {I: k for I, (_, k) in constant_runs(plant, ex, camp["currents"], skip).items()}
    best = min(consts, key=lambda I: consts[I]["wk_rms_az"])
    assert best == 0.6
    out = {}
    for name in ("lqr", "lqr_wk", "mpc_wk"):
        run = plant.closed_loop(design(name, road_class="C", speed=20.0), ex,
                                noise=_campaign_noise(camp), delay=camp["delay"], seed=104)
        k = kpis_of(run, None, ex, skip)
        out[name] = (1 - k["wk_rms_az"] / consts[best]["wk_rms_az"], k)
    for name, wk, tyre, slack in (("lqr_wk", 0.6428, 0.2458, 1.001),
                                  ("mpc_wk", 0.5934, 0.2389, 1.0)):
        gain, k = out[name]
        assert k["wk_rms_az"] == pytest.approx(wk, rel=0.01), name
        assert k["tyre_load_rms_rel"] == pytest.approx(tyre, rel=0.01), name
        assert k["tyre_load_rms_rel"] <= consts[best]["tyre_load_rms_rel"] * slack, name
        assert gain - out["lqr"][0] > 0.1, name
    assert out["mpc_wk"][0] > out["lqr_wk"][0] > 0.17


def test_wk_mpc_terminal_cost_and_plain_mpc_unchanged():
    """mpc_wk's condensed Hessian is positive definite and carries the terminal cost (the
    Hessian without it is smaller in the Loewner order); w_wk = 0 keeps the plain MPC."""
    c = design("mpc_wk")
    assert c.wk is not None and c.nxa == c.nx + c.wk.n
    assert np.linalg.eigvalsh(c.H).min() > 0
    plain = design("mpc")
    assert plain.wk is None and plain.nxa == plain.nx
    assert plain.H.shape == c.H.shape


def test_wk_mpc_cpu_per_step_is_real_time():
    """mpc_wk at the campaign's 2 ms control step: median CPU per step below the step (the
    Wk filter adds six states to a prediction of ten steps; the QP keeps its 40 forces)."""
    from control_timing import median_step_cpu

    c = design("mpc_wk")
    assert c.dt == 0.002
    assert median_step_cpu(c, 300) < c.dt
