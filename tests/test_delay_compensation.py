"""The model-based designs' compensation of a known sensor delay (``sensor_delay``).

The Kalman estimator updates at the instant a delayed sample was taken and carries the estimate
to the present through the design model with the forces applied since. Checked against the
design model itself (a simulated truth): the compensated estimate of the present state is as
good as an estimator without delay and far better than one that takes the delayed samples as
present; zero delay changes nothing; and in closed loop on the reduced plant it buys ``mpc_wk``
comfort on the bound's stretch of the campaign's class C road."""

from __future__ import annotations

import numpy as np
import pytest

from h2plant.control.controllers import KalmanEstimator, _design_model_cached, design

DT = 0.002


def _truth(est, n=3000, seed=7):
    """The discretised design model driven by the road-velocity white noise of the estimator's
    own process model and a random force; samples ``y_k = Cm x_k + Dm u_(k-1)`` as the
    estimator defines them, with the sensor noise it assumes."""
    rng = np.random.default_rng(seed)
    nx = est.Ad.shape[0]
    x = np.zeros(nx)
    u_prev = np.zeros(4)
    sd = np.sqrt(np.diag(est.RN))
    q = np.sqrt(np.diag(est.QN))
    X, Y, U = [], [], []
    for _ in range(n):
        u = 300.0 * rng.standard_normal(4)
        y = est.Cm @ x + est.Dm @ u_prev + sd * rng.standard_normal(8)
        X.append(x.copy())
        Y.append(y)
        U.append(u)
        x = est.Ad @ x + est.Bd @ u + est.Gd @ (q * rng.standard_normal(4))
        u_prev = u
    return np.array(X), np.array(Y), np.array(U)


def _run(est, Y, U, lag):
    """Feed samples ``lag`` steps old; return the estimates the estimator gives each step."""
    est.reset()
    out = []
    for k in range(len(Y)):
        y = Y[max(k - lag, 0)]
        x = est.update(y)
        out.append(x)
        est.predict(x, U[k])
    return np.array(out)


def _augmented(est, n):
    """An independent formulation: the steady-state Kalman filter (python-control ``dlqe``) of
    the design model with ``n`` past states appended, ``z_k = [x_k, x_(k-1), .., x_(k-n)]``,
    measuring ``x_(k-n)``; returns a function running it on (Y, U) with samples ``n`` steps
    old, giving the estimates of ``x_k``."""
    import control

    nx = est.Ad.shape[0]
    nz = nx * (n + 1)
    Az = np.zeros((nz, nz))
    Az[:nx, :nx] = est.Ad
    for j in range(n):
        Az[(j + 1) * nx:(j + 2) * nx, j * nx:(j + 1) * nx] = np.eye(nx)
    Bz = np.vstack([est.Bd, np.zeros((nz - nx, 4))])
    Gz = np.vstack([est.Gd, np.zeros((nz - nx, 4))])
    Cz = np.hstack([np.zeros((8, nz - nx)), est.Cm])
    _, P, _ = control.dlqe(Az, Gz, Cz, est.QN, est.RN)
    L = P @ Cz.T @ np.linalg.inv(Cz @ P @ Cz.T + est.RN)

    def run(Y, U):
        z = np.zeros(nz)
        out = []
        for k in range(len(Y)):
            y = Y[max(k - n, 0)]
            u_meas = U[k - n - 1] if k - n - 1 >= 0 else np.zeros(4)  # acting at the sample
            zp = z + L @ (y - Cz @ z - est.Dm @ u_meas)
            out.append(zp[:nx])
            z = Az @ zp + Bz @ U[k]
        return np.array(out)

    return run


@pytest.mark.parametrize("steps", [1, 3])
def test_delayed_samples_carried_to_the_present(steps):
    """The compensated estimator against the delay-state Kalman filter (the same optimum by
    another formulation): the same present-state estimates once the start-up has passed; and
    its stroke-rate error well below that of taking the delayed samples as present."""
    model = _design_model_cached("H2Poster")
    kw = dict(road_class="C", speed=20.0, accel_noise=0.02, vel_noise=0.002)
    plain = KalmanEstimator(model, DT, **kw)
    comp = KalmanEstimator(model, DT, sensor_delay=steps * DT, **kw)
    X, Y, U = _truth(plain)
    C = plain.Cm[4:8]  # the stroke rates the controllers act on
    E_comp = _run(comp, Y, U, steps)
    E_aug = _augmented(plain, steps)(Y, U)
    scale = float(np.sqrt(np.mean((X[1000:] @ C.T) ** 2)))
    np.testing.assert_allclose(E_comp[1000:] @ C.T, E_aug[1000:] @ C.T, rtol=0,
                               atol=1e-6 * scale)

    def err(E):
        return float(np.sqrt(np.mean(((E[1000:] - X[1000:]) @ C.T) ** 2)))

    e_naive = err(_run(plain, Y, U, steps))  # delayed samples taken as present
    assert err(E_comp) < 0.8 * e_naive, (err(E_comp), e_naive)


def test_zero_delay_is_the_plain_estimator():
    model = _design_model_cached("H2Poster")
    kw = dict(road_class="C", speed=20.0, accel_noise=0.02, vel_noise=0.002)
    a, b = KalmanEstimator(model, DT, **kw), KalmanEstimator(model, DT, sensor_delay=0.0, **kw)
    X, Y, U = _truth(a, n=400)
    np.testing.assert_array_equal(_run(a, Y, U, 0), _run(b, Y, U, 0))


def test_a_delay_of_no_whole_step_is_refused():
    with pytest.raises(ValueError, match=r"sensor_delay = 0\.003: expected a whole number"):
        design("mpc_wk", "H2Poster", DT, sensor_delay=0.003)
    with pytest.raises(ValueError, match="sensor_delay"):
        design("lqr", "H2Poster", DT, sensor_delay=-0.002)
    for bad in ("2 ms", None, [0.002], True):
        with pytest.raises(ValueError, match=r"sensor_delay = .*: expected a finite number"):
            design("mpc_wk", "H2Poster", DT, sensor_delay=bad)
    with pytest.raises(ValueError, match=r"w_tyre = 'x': expected a finite number"):
        design("lqr", "H2Poster", DT, w_tyre="x")
    with pytest.raises(ValueError, match="unknown option 'sensor_delay'"):
        design("skyhook", "H2Poster", DT, sensor_delay=0.002)


def test_mpc_wk_gains_comfort_from_the_compensation():
    """On the bound's 5 s of iso_C_20 (reduced plant, the campaign's noise, seed and 2 ms
    delay): Wk 0.5934 -> 0.5743 m/s2 when measured (benchmarks/RESULTS_mpc_gap.md), tyre load
    no worse; held to a 1 % gain at least."""
    from h2plant.control.manoeuvres import load_campaign
    from h2plant.control.reduced_plant import reduced_plant
    from h2plant.control.report import _campaign_noise, _shorten, kpi_skip, kpis_of

    campaign = load_campaign()
    ex0 = campaign["excitations"]["iso_C_20"]
    ex = _shorten(ex0, campaign["clairvoyant"]["duration"] / ex0.duration, DT)
    plant = reduced_plant("H2Poster", dt=DT)
    seed = 100 + list(campaign["excitations"]).index("iso_C_20")
    out = {}
    for d in (0.0, campaign["delay"]):
        c = design("mpc_wk", "H2Poster", DT, road_class="C", speed=20.0, sensor_delay=d)
        run = plant.closed_loop(c, ex, noise=_campaign_noise(campaign),
                                delay=campaign["delay"], seed=seed)
        out[d] = kpis_of(run, None, ex, kpi_skip(ex))
    before, after = out[0.0], out[campaign["delay"]]
    assert after["wk_rms_az"] < 0.99 * before["wk_rms_az"], (before["wk_rms_az"],
                                                             after["wk_rms_az"])
    assert after["tyre_load_rms_rel"] <= 1.005 * before["tyre_load_rms_rel"]


def test_the_campaign_and_the_sweep_tell_the_designs_the_nominal_delay():
    """h2plant control's cases (the robustness run at 5 ms included: designed for the nominal
    delay) and h2plant sweep's closed-loop experiments give the model-based designs the
    campaign's delay as ``sensor_delay``; the other designs get none."""
    from h2plant.control.closed_loop import make_controller
    from h2plant.control.manoeuvres import load_campaign
    from h2plant.control.report import build_cases
    from h2plant.sweep.spec import _closed_loop

    campaign = load_campaign()
    fmus = {v: f"/nonexistent/{v}.fmu" for v in ("H2Poster", "H2Road", "RefPoster", "RefRoad")}
    cases = build_cases(fmus, campaign, excitations=["iso_C_20"], robustness=True)
    seen = set()
    for c in cases:
        if c.controller in ("lqr", "lqr_wk", "mpc", "mpc_wk"):
            assert c.options["sensor_delay"] == pytest.approx(campaign["delay"]), c.name
            seen.add(c.condition)
        else:
            assert "sensor_delay" not in c.options, c.name
    assert "delay 5 ms" in seen and "nominal" in seen
    ctrl = make_controller(next(c for c in cases if c.controller == "mpc_wk"))
    assert ctrl.est.delay_steps == 1
    exp = _closed_loop("iso_C_20", "H2", 1.0, "lqr_wk", "spec.toml", "experiment")
    assert exp.controller_options["sensor_delay"] == pytest.approx(campaign["delay"])
    assert exp.delay == pytest.approx(campaign["delay"])
    sky = _closed_loop("iso_C_20", "H2", 1.0, "skyhook", "spec.toml", "experiment")
    assert "sensor_delay" not in sky.controller_options
