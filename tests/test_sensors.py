"""The plant's production sensors and valve actuator: corner and wheel accelerations against a
finite-difference second derivative of independently computed positions, the CES current lag
against its closed-form step response, and the design forces F_act against statics."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from h2plant.plant import variant
from h2plant.vehicle import CORNERS


def _rot(pitch, roll):
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Ry @ Rx


@pytest.fixture(scope="module")
def poster():
    return variant("H2Poster")


def _vectors(spec, **values):
    u = np.array([v.start for v in spec.inputs])
    p = np.array([v.start for v in spec.params])
    names_u = [v.name for v in spec.inputs]
    names_p = [v.name for v in spec.params]
    for k, val in values.items():
        if k in names_u:
            u[names_u.index(k)] = val
        else:
            p[names_p.index(k)] = val
    return u, p


def _rk4(f, x, h, n):
    out = [x]
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return out


def test_corner_and_wheel_accelerations_are_second_derivatives_of_positions(poster):
    """Mount positions r_c + R(pitch, roll) a and wheel centres (loop closure solved
    numerically) along an RK4 trajectory; their central second difference equals the
    az_corner_* / az_wheel_* outputs at the middle point."""
    spec, car = poster.spec, poster.car
    u, p = _vectors(spec)
    x0, ref, _ = spec.init(u, p)
    x = np.array(x0).ravel()
    names = [v.name for v in spec.states]
    # a violent state: body heaving, pitching and rolling, wheels moving
    for k, val in {
        "der_chassis_z": 0.3,
        "der_chassis_pitch": 0.4,
        "der_chassis_roll": -0.6,
        "chassis_pitch": 0.01,
        "chassis_roll": -0.02,
        "der_travel_fl": 0.5,
        "der_travel_rr": -0.7,
        "travel_fr": 0.02,
    }.items():
        x[names.index(k)] += val
    ode = lambda z: np.array(spec.ode(z, u, p)).ravel()  # noqa: E731
    h = 2e-5  # small: the hydraulic modes near 190 Hz need it for a 0.2 % central difference
    traj = _rk4(ode, x, h, 2)
    y = dict(zip([v.name for v in spec.outputs], np.array(spec.out(traj[1], u, p, ref)).ravel()))
    data, kin = car.data, car.kinematics
    i_z, i_p, i_r = (names.index(k) for k in ("chassis_z", "chassis_pitch", "chassis_roll"))
    for c in CORNERS:
        geom = data.corners[c]
        mount, wheel = [], []
        for xs in traj:
            R = _rot(xs[i_p], xs[i_r])
            r = np.array([0, 0, xs[i_z]])
            mount.append((r + R @ geom.coil_chassis)[2])
            t = xs[names.index(f"travel_{c}")]
            v = np.array(kin.solve(t, 0.0, geom.flat(), car.loop_guess[c])).ravel()
            rho = np.array([v[0], v[1], geom.wheel_centre[2] + t])
            wheel.append((r + R @ rho)[2])
        a_mount = (mount[2] - 2 * mount[1] + mount[0]) / h**2
        a_wheel = (wheel[2] - 2 * wheel[1] + wheel[0]) / h**2
        assert abs(y[f"az_corner_{c}"]) > 0.1
        assert y[f"az_corner_{c}"] == pytest.approx(a_mount, rel=2e-3, abs=2e-3)
        assert y[f"az_wheel_{c}"] == pytest.approx(a_wheel, rel=2e-3, abs=2e-3)
    i_rd = names.index("der_chassis_roll")
    assert y["roll_rate"] == traj[1][i_rd]
    assert y["pitch_rate"] == traj[1][names.index("der_chassis_pitch")]


def test_sensors_read_zero_at_rest(poster):
    spec = poster.spec
    u, p = _vectors(spec)
    x0, ref, _ = spec.init(u, p)
    y = dict(zip([v.name for v in spec.outputs], np.array(spec.out(x0, u, p, ref)).ravel()))
    for c in CORNERS:
        assert abs(y[f"az_corner_{c}"]) < 1e-9 and abs(y[f"az_wheel_{c}"]) < 1e-9


def _integrate(spec, x0, u, p, T):
    x = ca.MX.sym("x", spec.nx)
    F = ca.integrator(
        "F",
        "cvodes",
        {"x": x, "ode": spec.ode(x, u, p)},
        0.0,
        T,
        {"abstol": 1e-10, "reltol": 1e-10},
    )
    return np.array(F(x0=x0)["xf"]).ravel()


@pytest.mark.parametrize("tau", [0.01, 0.025])
def test_valve_lag_follows_first_order_step_response(poster, tau):
    spec = poster.spec
    low = {f"I_valve_{k}": 0.3 for k in range(1, 9)}
    u0, p = _vectors(spec, **{"ces.time_constant": tau, **low})
    x0, ref, _ = spec.init(u0, p)
    u1 = u0.copy()
    names_u = [v.name for v in spec.inputs]
    u1[names_u.index("I_valve_3")] = 1.6
    for T in (tau, 3 * tau):
        xT = _integrate(spec, np.array(x0).ravel(), u1, p, T)
        y = dict(zip([v.name for v in spec.outputs], np.array(spec.out(xT, u1, p, ref)).ravel()))
        assert y["I_ces_3"] == pytest.approx(1.6 - 1.3 * np.exp(-T / tau), abs=1e-7)
        assert y["I_ces_1"] == pytest.approx(0.3, abs=1e-12)


def test_zero_time_constant_makes_the_valve_instantaneous(poster):
    spec = poster.spec
    u, p = _vectors(spec, **{"ces.time_constant": 0.0, "I_valve_2": 0.3})
    x0, ref, _ = spec.init(u, p)
    names_u = [v.name for v in spec.inputs]
    u[names_u.index("I_valve_2")] = 1.45
    y = dict(zip([v.name for v in spec.outputs], np.array(spec.out(x0, u, p, ref)).ravel()))
    assert y["I_ces_2"] == 1.45
    # and the hydraulics see it: with a flow through valve 2 the derivative changes with I
    names_x = [v.name for v in spec.states]
    x = np.array(x0).ravel()
    x[names_x.index("Q_reb_fr")] = 2e-4
    f1 = np.array(spec.ode(x, u, p)).ravel()
    u[names_u.index("I_valve_2")] = 0.3
    f0 = np.array(spec.ode(x, u, p)).ravel()
    k = names_x.index("Q_reb_fr")
    assert abs(f1[k] - f0[k]) > 0.5 * abs(f0[k])
    # with a lag the hydraulics see the effective current, not the command
    p[[v.name for v in spec.params].index("ces.time_constant")] = 0.01
    u[names_u.index("I_valve_2")] = 1.45
    f_lag = np.array(spec.ode(x, u, p)).ravel()
    assert f_lag[k] == f0[k]


@pytest.mark.parametrize("name", ["H2Poster", "RefPoster"])
def test_design_forces_act_in_parallel_with_the_cylinders(name):
    """Static: 400 N of F_act at every corner lifts the body, leaves the tyre loads summing to
    the weight, and the F_susp_* outputs (the cylinder alone) keep reading the cylinder."""
    spec = variant(name).spec
    out = [v.name for v in spec.outputs]
    res = {}
    for F in (0.0, 400.0):
        u, p = _vectors(spec, **{f"F_act_{c}": F for c in CORNERS})
        x0, ref0, r = spec.init(u, p)
        assert float(r) < spec.init_tol
        res[F] = dict(zip(out, np.array(spec.out(x0, u, p, ref0)).ravel())), np.array(x0).ravel()
    names_x = [v.name for v in spec.states]
    z0, z1 = (res[F][1][names_x.index("chassis_z")] for F in (0.0, 400.0))
    assert z1 - z0 > 1e-3  # lifted by millimetres
    for F in (0.0, 400.0):
        Fz = sum(res[F][0][f"Fz_tyre_{c}"] for c in CORNERS)
        assert Fz == pytest.approx(Fz_weight(spec), rel=1e-9)
    for c in CORNERS:
        assert res[400.0][0][f"F_susp_{c}"] == pytest.approx(res[0.0][0][f"F_susp_{c}"], rel=1e-2)


def Fz_weight(spec):
    P = {v.name: v.start for v in spec.params}
    m = P["chassis.mass"] + 2 * P["front.unsprung_mass"] + 2 * P["rear.unsprung_mass"]
    return m * P["gravity"]
