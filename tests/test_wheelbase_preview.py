"""The MPC's causal wheelbase preview and its force about a nominal damper (issue 28).

* The Kalman estimator with ``wheelbase_delay`` knows that the rear wheels run in the front
  wheels' tracks: checked against a simulated truth built another way (the design model whose
  rear road heights are copied from a buffer of the front's), it predicts the rear road's change
  over the middle half of the delay ahead to a small part of that change, with the rear exactly
  in the front's tracks and with the MPC's default rear noise, where the plain estimator (which
  predicts none) misses all of it; a truth with the delay one or two steps off is told apart.
* ``c_nominal`` re-parametrises the MPC's decision (``u = F + c_nominal v``, its prediction is
  checked in tests/test_mpc.py): in closed loop it removes the collapse of a 0.3 s horizon.
* In closed loop on the bound's stretch of the campaign's road, the preview buys mpc_wk comfort
  and road holding.
"""

from __future__ import annotations

import numpy as np
import pytest

from h2plant.control.controllers import KalmanEstimator, _design_model_cached, design

DT = 0.002
ND = 69  # 2.76 m at 20 m/s in 2 ms steps


def _truth(est, nd, n=12000, seed=3):
    """The discretised design model (the plain estimator's own matrices) driven by the road's
    velocity noise at the front and a random force, the rear road heights set every step to
    the front's ``nd`` steps before (a buffer, not the estimator's delay line); samples as the
    estimator defines them, with the sensor noise it assumes."""
    rng = np.random.default_rng(seed)
    n_x, nc = est.n, est.n_car
    x = np.zeros(n_x)
    front = [np.zeros(2)] * (nd + 1)
    sd, q = np.sqrt(np.diag(est.RN)), np.sqrt(np.diag(est.QN))
    X, Y, U = [], [], []
    u_prev = np.zeros(4)
    for _ in range(n):
        x[nc + 2:nc + 4] = front[-nd - 1]
        u = 300.0 * rng.standard_normal(4)
        Y.append(est.Cm @ x + est.Dm @ u_prev + sd * rng.standard_normal(8))
        X.append(x.copy())
        U.append(u)
        w = q * rng.standard_normal(4)
        w[2:] = 0.0
        x = est.Ad @ x + est.Bd @ u + est.Gd @ w
        front.append(x[nc:nc + 2].copy())
        u_prev = u
    return np.array(X), np.array(Y), np.array(U)


def _ahead(est, Y, U, s):
    """Run the estimator on the samples; the road heights ``s`` ahead it gives each step."""
    est.reset()
    out = []
    for k in range(len(Y)):
        x = est.update(Y[k])
        out.append(est.road_ahead(s))
        est.predict(x, U[k])
    return np.array(out)


def _rear_change_error(est, X, Y, U, nd, burn=2000):
    """RMS error of the predicted change of the rear-left road height between a quarter and
    three quarters of the assumed delay ahead, and the RMS of that change (truth: the
    front-left height that much less than the truth's delay ``nd`` ago)."""
    nc, K = est.n_car, len(Y)
    s = np.array([0.25, 0.75]) * ND * DT
    A = _ahead(est, Y, U, s)
    k = np.arange(burn, K)
    front = [np.interp(k - (nd - sj / DT), np.arange(K), X[:, nc]) for sj in s]
    true = front[1] - front[0]
    pred = A[burn:, 1, 2] - A[burn:, 0, 2]
    return float(np.sqrt(np.mean((pred - true) ** 2))), float(np.sqrt(np.mean(true ** 2)))


@pytest.fixture(scope="module")
def estimators():
    model = _design_model_cached("H2Poster")
    kw = dict(road_class="C", speed=20.0, accel_noise=0.05, vel_noise=0.005)
    return (KalmanEstimator(model, DT, **kw),
            {share: KalmanEstimator(model, DT, wheelbase_delay=ND * DT,
                                    rear_road_noise=share, **kw) for share in (0.0, 1.0)})


@pytest.fixture(scope="module")
def truths(estimators):
    plain, _ = estimators
    return {nd: _truth(plain, nd) for nd in (ND, ND + 1, ND + 2)}


@pytest.mark.parametrize("share", [0.0, 1.0], ids=["exact_tracks", "mpc_default"])
def test_the_rear_road_ahead_is_the_front_road_behind(estimators, truths, share):
    """The rear road's change over the middle half of the delay ahead, which the delay line
    holds: measured 0.62 mm of error on a change of 8.5 mm RMS (7.3 %) with the rear exactly
    in the front's tracks, 0.65 mm (7.6 %) with the MPC's default rear noise (which leaves the
    present rear height to the rear sensors); the plain estimator (no change) misses it all."""
    plain, chain = estimators
    X, Y, U = truths[ND]
    e_chain, rms = _rear_change_error(chain[share], X, Y, U, ND)
    e_plain, _ = _rear_change_error(plain, X, Y, U, ND)
    assert rms > 5e-3  # the road does change over 1.4 m of travel
    assert e_chain < 0.12 * rms, (e_chain, rms)
    assert e_plain > 0.9 * rms, (e_plain, rms)


@pytest.mark.parametrize("off", [1, 2])
def test_a_delay_one_step_off_is_told_apart(estimators, truths, off):
    """The same check on a truth whose rear runs one or two steps later than the estimator
    assumes: the error grows past what the right delay gives (the check can fail)."""
    _, chain = estimators
    e_right, _ = _rear_change_error(chain[0.0], *truths[ND], ND)
    e_off, _ = _rear_change_error(chain[0.0], *truths[ND + off], ND + off)
    assert e_off > 1.5 * e_right, (e_off, e_right)


def test_no_delay_line_without_the_wheelbase(estimators):
    """``wheelbase_delay`` 0 is the plain estimator, and its road ahead is each corner's
    present estimate (the design model's road states) faded with the design model's leak, as
    the MPC predicted before the wheelbase preview."""
    plain, _ = estimators
    model = _design_model_cached("H2Poster")
    same = KalmanEstimator(model, DT, road_class="C", speed=20.0, accel_noise=0.05,
                           vel_noise=0.005, wheelbase_delay=0.0)
    assert same.wheelbase_steps == 0 and same._A.shape == plain.Ad.shape
    X, Y, U = _truth(plain, ND, n=300)
    s = np.array([0.0, 0.05, 0.1])
    a, b = _ahead(plain, Y, U, s), _ahead(same, Y, U, s)
    np.testing.assert_array_equal(a, b)
    plain.reset()  # the present estimate's road states, the former prediction's start
    z0 = []
    for k in range(len(Y)):
        x = plain.update(Y[k])
        z0.append(x[plain.n_car:plain.n_car + 4])
        plain.predict(x, U[k])
    z0 = np.array(z0)
    np.testing.assert_array_equal(a[:, 0, :], z0)
    np.testing.assert_allclose(a[:, 2, :], z0 * np.exp(-plain.road_leak * 0.1), rtol=1e-12)


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match=r"c_nominal = -1\.0: expected a finite number"):
        design("mpc_wk", "H2Poster", DT, c_nominal=-1.0)
    with pytest.raises(ValueError, match=r"wheelbase_preview = 'yes': expected True or False"):
        design("mpc_wk", "H2Poster", DT, wheelbase_preview="yes")
    with pytest.raises(ValueError, match=r"rear_road_noise = 'x': expected a finite number"):
        design("mpc", "H2Poster", DT, rear_road_noise="x")
    with pytest.warns(UserWarning, match=r"no wheelbase preview at 1 m/s"):
        slow = design("mpc_wk", "H2Poster", DT, speed=1.0)  # 2.76 s of delay line
    assert slow.est.wheelbase_steps == 0
    with pytest.raises(ValueError, match="unknown option 'c_nominal'"):
        design("lqr_wk", "H2Poster", DT, c_nominal=3500.0)
    model = _design_model_cached("H2Poster")
    with pytest.raises(ValueError, match="wheelbase_delay"):
        KalmanEstimator(model, DT, accel_noise=0.05, vel_noise=0.005, wheelbase_delay=-0.1)
    with pytest.raises(ValueError, match=r"wheelbase_delay = 1\.0: expected at most 250"):
        KalmanEstimator(model, DT, accel_noise=0.05, vel_noise=0.005, wheelbase_delay=1.0)
    with pytest.raises(ValueError, match=r"wheelbase = -2\.0: expected a finite number"):
        design("mpc_wk", "H2Poster", DT, wheelbase=-2.0)
    with pytest.raises(ValueError, match=r"wheelbase = -2\.0: expected a finite number"):
        design("mpc", "H2Poster", DT, wheelbase=-2.0)  # refused with the preview off too


@pytest.fixture(scope="module")
def stretch():
    from h2plant.control.manoeuvres import load_campaign
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _campaign_noise, _shorten, kpi_skip, kpis_of

    campaign = load_campaign()
    ex0 = campaign["excitations"]["iso_C_20"]
    ex = _shorten(ex0, campaign["clairvoyant"]["duration"] / ex0.duration, DT)
    plant = reduced_plant("H2Poster", dt=DT)
    seed = 100 + list(campaign["excitations"]).index("iso_C_20")

    def run(causal=True, **opts):
        c = design("mpc_wk", "H2Poster", DT, road_class="C", speed=20.0,
                   sensor_delay=campaign["delay"] if causal else 0.0, **opts)
        r = plant.closed_loop(c, ex, noise=_campaign_noise(campaign) if causal else None,
                              delay=campaign["delay"] if causal else 0.0, seed=seed)
        return kpis_of(r, None, ex, kpi_skip(ex))

    return run


def test_a_long_horizon_no_longer_collapses(stretch):
    """Full information (preview, no noise, no delay), a 0.3 s horizon: measured Wk 0.540
    m/s2 about the nominal damper against 0.779 with the force itself as the decision (whose
    envelope at stale predicted rates let the plan push with the motion: 53 % of its later
    forces did), where the best constant current makes 0.788."""
    new = stretch(False, preview=True, horizon=0.3, wheelbase_preview=False)
    old = stretch(False, preview=True, horizon=0.3, wheelbase_preview=False, c_nominal=0.0)
    assert new["wk_rms_az"] < 0.8 * old["wk_rms_az"], (new["wk_rms_az"], old["wk_rms_az"])
    assert new["tyre_load_rms_rel"] <= old["tyre_load_rms_rel"]


def test_the_wheelbase_preview_buys_comfort_and_road_holding(stretch):
    """The campaign's conditions (noise, 2 ms delay, seed): measured Wk 0.5743 against 0.6109
    m/s2 (6.0 %) and tyre load 0.234 against 0.245; held to 3 % and no worse road holding."""
    on, off = stretch(), stretch(wheelbase_preview=False)
    assert on["wk_rms_az"] < 0.97 * off["wk_rms_az"], (on["wk_rms_az"], off["wk_rms_az"])
    assert on["tyre_load_rms_rel"] <= off["tyre_load_rms_rel"]


def test_the_campaign_tells_the_designs_each_excitations_speed():
    """The bump at 10 m/s and the steering manoeuvres carry their own speed to the model-based
    designs (their wheelbase preview: the rear wheels reach the bump 2.76 m / 10 m/s later),
    in h2plant control and in h2plant sweep."""
    from h2plant.control.closed_loop import make_controller
    from h2plant.control.manoeuvres import load_campaign
    from h2plant.control.report import build_cases
    from h2plant.sweep.spec import _closed_loop

    campaign = load_campaign()
    fmus = {v: f"/nonexistent/{v}.fmu" for v in ("H2Poster", "H2Road", "RefPoster", "RefRoad")}
    cases = [c for c in build_cases(fmus, campaign, excitations=["bump", "step_steer"])
             if c.controller == "mpc_wk"]
    assert {c.excitation.name: c.options["speed"] for c in cases} == {
        "bump": pytest.approx(10.0), "step_steer": pytest.approx(22.2)}
    bump = make_controller(next(c for c in cases if c.excitation.name == "bump"))
    assert bump.est.wheelbase_steps == round(2.76 / 10.0 / DT)
    exp = _closed_loop("bump", "H2", 1.0, "mpc_wk", "spec.toml", "experiment")
    assert exp.controller_options["speed"] == pytest.approx(10.0)
