"""The multibody car against independent truth: loop closure, a Lagrangian formulation, energy
conservation, statics, and the dynamics of a sensible mid-size sedan."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from h2plant.jit import compiled
from h2plant.multibody.loop import static_pivot_order
from h2plant.multibody.rotations import bryant, vee
from h2plant.vehicle import CORNERS, car, load_car_data
from h2plant.vehicle.corner import (
    FIT_TRAVEL,
    GUESS_TERMS,
    NEWTON_JACOBIANS,
    NEWTON_STEPS,
    chassis_pose,
    unpack_geom,
)


@pytest.fixture(scope="module")
def poster():
    return car("poster", arb=True)


@pytest.fixture(scope="module")
def road():
    return car("road", arb=True)


# --------------------------------------------------------------------------------------------
# loop closure
# --------------------------------------------------------------------------------------------
def test_loop_closure_residual_over_travel_and_steering(poster):
    kin = poster.kinematics
    max_rack = poster.data.max_rack_travel
    worst = 0.0
    for c in CORNERS:
        geom = poster.geometry[c]
        racks = np.linspace(-max_rack, max_rack, 9) if c[0] == "f" else [0.0]
        for s in racks:
            for t in np.linspace(-0.12, 0.12, 13):
                v = np.array(kin.solve(t, s, geom, poster.loop_guess[c])).ravel()
                res = np.array(kin.loop.residual(v, np.r_[geom[2] + t, s, geom])).ravel()
                worst = max(worst, np.abs(res).max())
    assert worst < 1e-10, f"loop-closure residual {worst:.2e} m"


def test_unrolled_loop_closure_matches_the_rootfinder(road):
    """The model's loop closure (NEWTON_STEPS unrolled Newton updates from the fitted guess,
    NEWTON_JACOBIANS of them with a fresh Jacobian) against CasADi's fast_newton rootfinder
    iterated to its 1e-14 m tolerance: the same dependent coordinates over +-0.2 m of travel
    (beyond the +-0.14 m fit, past any stop) and the whole rack travel, on a steered and an
    unsteered corner. One update fewer still converges over the fitted range, which is the
    margin the constants claim."""
    kin = road.kinematics
    max_rack = road.data.max_rack_travel
    t, s = ca.SX.sym("t"), ca.SX.sym("s")
    C = ca.SX.sym("C", 5, GUESS_TERMS)
    worst, worst_res, worst_fewer = 0.0, 0.0, 0.0
    for c in ("fl", "rr"):
        geom, guess, rows = road.geometry[c], road.loop_guess[c], road.loop_pivots[c]
        v3 = kin.loop.newton_unrolled(
            C @ kin._mono(t, s),
            kin.geom[2] + t,
            s,
            kin.geom,
            rows,
            NEWTON_STEPS - 1,
            NEWTON_JACOBIANS,
        )
        fewer = ca.Function("fewer", [t, s, kin.geom, C], [v3])
        racks = np.linspace(-max_rack, max_rack, 7) if c[0] == "f" else [0.0]
        for rack in racks:
            for travel in np.linspace(-0.2, 0.2, 17):
                v_ref = np.array(kin.solve(travel, rack, geom, guess)).ravel()
                args = np.r_[geom[2] + travel, rack, geom]
                assert np.abs(np.array(kin.loop.residual(v_ref, args))).max() < 1e-13
                v = np.array(kin.solve_unrolled(travel, rack, geom, guess, rows)).ravel()
                worst = max(worst, np.abs(v - v_ref).max())
                worst_res = max(worst_res, np.abs(np.array(kin.loop.residual(v, args))).max())
                if abs(travel) <= FIT_TRAVEL:
                    v3 = np.array(fewer(travel, rack, geom, guess)).ravel()
                    worst_fewer = max(worst_fewer, np.abs(v3 - v_ref).max())
    # m and rad; the rootfinder stops at a 1e-14 m residual, so it differs by about that
    assert worst < 1e-11, f"unrolled vs rootfinder: {worst:.2e}"
    assert worst_res < 1e-12, f"unrolled residual {worst_res:.2e} m"
    assert worst_fewer < 1e-12, f"{NEWTON_STEPS - 1} updates: {worst_fewer:.2e}"


def test_static_pivot_order_is_partial_pivoting():
    """static_pivot_order against scipy's LU with partial pivoting on random matrices, and a
    clear error for a singular one."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.normal(size=(5, 5))
        P, _, _ = scipy.linalg.lu(A)  # A = P L U: row k of L U is row argmax(P[:, k]) of A
        assert static_pivot_order(A) == tuple(int(i) for i in np.argmax(P, axis=0))
    with pytest.raises(ValueError, match="singular"):
        static_pivot_order(np.zeros((3, 3)))


def test_steering_turns_the_front_wheels_only(road):
    s = 0.03
    angles = {}
    for c in CORNERS:
        v = np.array(road.kinematics.solve(0.0, s, road.geometry[c], road.loop_guess[c])).ravel()
        angles[c] = v[4]
    assert abs(angles["rl"]) < 1e-12 and abs(angles["rr"]) < 1e-12
    # same sign, magnitudes a few degrees apart (Ackermann-like), and the gain is consistent
    assert np.sign(angles["fl"]) == np.sign(angles["fr"]) != 0
    mean = 0.5 * (angles["fl"] + angles["fr"])
    assert mean / s == pytest.approx(road.steer_gain, rel=0.05)


# --------------------------------------------------------------------------------------------
# mass matrix and an independent (Lagrangian) formulation
# --------------------------------------------------------------------------------------------
def _random_states(m, k, seed):
    rng = np.random.default_rng(seed)
    n = m.n_coords
    xe = m.equilibrium()
    scale_q = np.array([0.02 if v.unit == "rad" else 0.03 for v in m.states[:n]])
    scale_q[-4:] = 0.05
    out = []
    for _ in range(k):
        x = xe.copy()
        x[:n] += rng.normal(0, 1, n) * scale_q
        x[n : 2 * n] = rng.normal(0, 1, n) * np.where(scale_q > 0.025, 0.5, 0.3)
        out.append(x)
    return out


@pytest.mark.parametrize("rig", ["poster", "road"])
def test_mass_matrix_symmetric_positive_definite(rig, poster, road):
    m = poster if rig == "poster" else road
    for x in _random_states(m, 8, 3):
        M = np.array(m.mass_matrix(x, m.u0, m.p0))
        assert np.abs(M - M.T).max() <= 1e-12 * np.abs(M).max()
        assert np.linalg.eigvalsh(M).min() > 1.0  # kg or kg m2: the wheel carriers are ~40 kg


def _lagrangian_accelerations(m):
    """Accelerations from Lagrange's equations, T and V built from positions only.

    Independent of the Kane projection: body velocities come from CasADi's automatic
    differentiation of the positions through the loop-closure rootfinder (implicit-function
    theorem), not from the velocity maps B_u, c_v; generalized forces are gradients of the
    potential energy, not virtual powers.
    """
    n, nc = m.n_coords, m.n_chassis
    q = ca.MX.sym("q", n)
    qd = ca.MX.sym("qd", n)
    p = ca.MX.sym("p", len(m.p0))

    def P(k):
        return p[m.param_index(k)]

    def vel(r):
        return ca.jtimes(r, q, qd)

    def omega(R):
        Rd = ca.reshape(ca.jtimes(ca.vec(R), q, qd), 3, 3)
        return vee(R.T @ Rd)

    def pos(x):
        return ca.fmax(x, 0)

    r_c, R_c = chassis_pose(m.rig, q[:nc])
    I_c = ca.diag(ca.vertcat(P("chassis.Ixx"), P("chassis.Iyy"), P("chassis.Izz")))
    T = 0.5 * P("chassis.mass") * ca.sumsqr(vel(r_c)) + 0.5 * ca.dot(omega(R_c), I_c @ omega(R_c))
    V = P("chassis.mass") * P("gravity") * r_c[2]
    for i, c in enumerate(CORNERS):
        ax = "front" if c[0] == "f" else "rear"
        geom = ca.DM(m.geometry[c])
        G = unpack_geom(geom)
        t = q[nc + i]
        v = m.kinematics.solve(t, 0, geom, ca.DM(m.loop_guess[c]))
        rho = ca.vertcat(v[0], v[1], G["wc"][2] + t)
        R_rel = bryant(v[2], v[3], v[4])
        r_w, R_w = r_c + R_c @ rho, R_c @ R_rel
        m_w = P(f"{ax}.unsprung_mass")
        I_w = ca.diag(ca.vertcat(*[P(f"{ax}.unsprung_I{k}") for k in ("xx", "yy", "zz")]))
        T += 0.5 * m_w * ca.sumsqr(vel(r_w)) + 0.5 * ca.dot(omega(R_w), I_w @ omega(R_w))
        V += m_w * P("gravity") * r_w[2]
        cg = m.data.corners[c]
        dL = ca.norm_2(rho + R_rel @ G["coil_w"] - G["coil_c"]) - cg.coil_length_design
        V += (
            -P(f"{ax}.spring_preload") * dL
            + 0.5 * P(f"{ax}.spring_rate") * dL**2
            + P(f"{ax}.bump_stiffness") * pos(-dL - P(f"{ax}.bump_clearance")) ** 3 / 3
            + P(f"{ax}.rebound_stiffness") * pos(dL - P(f"{ax}.rebound_clearance")) ** 3 / 3
            + P(f"{ax}.end_stop_stiffness") * pos(-dL - P(f"{ax}.stroke_design")) ** 3 / 3
        )
        a = R_w[:, 1]
        nz = ca.DM([0, 0, 1])
        radial = nz - ca.dot(nz, a) * a
        P_c = r_w - P("tyre.unloaded_radius") * radial / ca.norm_2(radial)
        V += 0.5 * P("tyre.vertical_stiffness") * pos(-P_c[2]) ** 2
    V += 0.5 * P("front.arb_rate") * (q[nc] - q[nc + 1]) ** 2
    V += 0.5 * P("rear.arb_rate") * (q[nc + 2] - q[nc + 3]) ** 2
    M_L = ca.hessian(T, qd)[0]
    rhs = ca.gradient(T - V, q) - ca.jacobian(ca.gradient(T, qd), q) @ qd
    return ca.Function("lagrange", [q, qd, p], [ca.solve(M_L, rhs), M_L])


def _conservative_params(m):
    """Parameters without dissipation or tyre slip forces (a conservative system), with the
    cylinders' end stops on: full compression 20 mm below design (:data:`END_STOP_TEST`), inside
    the bump stop's clearance, so that the free motion and the random states touch them."""
    p = m.p0.copy()
    zero = ["tyre.vertical_damping"]
    if m.rig == "road":
        zero += ["tyre.PKY1", "tyre.rolling_resistance", "aero.drag_area", "v0"]
    for k in zero:
        p[m.p_names.index(k)] = 0.0
    for axle in ("front", "rear"):
        for k, value in END_STOP_TEST.items():
            p[m.p_names.index(f"{axle}.{k}")] = value
    return p


#: The end stop of the tests above: a car alone has no cylinder (stroke_design 0, end stop off).
END_STOP_TEST = {"stroke_design": 0.02, "end_stop_stiffness": 1e9}


#: Agreement of the model's equations (Kane's projection on the tabulated kinematics) with
#: Lagrange's on the exact closure: rounding on the poster, whose tables reproduce the closure
#: to 1e-13 m; on the road the steered corners' tables over travel and rack agree to about
#: 1e-9 m and rad (tests/test_kinematics_table.py), measured here as 6e-11 of the largest
#: acceleration and 7e-12 of the largest mass-matrix entry.
LAGRANGE_TOL = {"poster": (1e-10, 1e-12), "road": (1e-9, 1e-10)}  # (accelerations, M)


@pytest.mark.parametrize("rig", ["poster", "road"])
def test_projected_equations_equal_lagrange(rig, poster, road):
    m = poster if rig == "poster" else road
    tol_udd, tol_M = LAGRANGE_TOL[rig]
    n = m.n_coords
    f_lag = _lagrangian_accelerations(m)
    p = _conservative_params(m)
    for x in _random_states(m, 6, 11):
        if rig == "road":  # lagged slip angles 0 so the (zeroed) MF gives no force anyway
            x[2 * n :] = 0.0
        udd_kane = np.array(m.accelerations(x, m.u0, p)).ravel()
        udd_lag, M_lag = f_lag(x[:n], x[n : 2 * n], p)
        M_kane = np.array(m.mass_matrix(x, m.u0, p))
        scale = np.abs(udd_kane).max()
        assert np.abs(udd_kane - np.array(udd_lag).ravel()).max() <= tol_udd * scale
        assert np.abs(M_kane - np.array(M_lag)).max() <= tol_M * np.abs(M_kane).max()


# --------------------------------------------------------------------------------------------
# energy conservation
# --------------------------------------------------------------------------------------------
def test_energy_conserved_without_damping(poster):
    m = poster
    n = m.n_coords
    p = _conservative_params(m)
    xe = m.equilibrium(p=p)
    x0 = xe.copy()
    x0[n : 2 * n] = [0.4, 0.3, 0.3, 1.0, -0.8, 0.6, -1.2]  # a violent free motion, stops touched
    xs = ca.MX.sym("x", len(x0))
    f = compiled(ca.Function("test_poster_free", [xs], [m.ode(xs, m.u0, p)], {"max_num_dir": 1}))
    grid = np.linspace(0, 10, 201)
    F = ca.integrator(
        "F",
        "cvodes",
        {"x": xs, "ode": f(xs)},
        0,
        grid[1:],
        {
            "abstol": 1e-12,
            "reltol": 1e-12,
            "linear_multistep_method": "adams",
            "max_num_steps": 10**7,
        },
    )
    X = np.array(F(x0=x0)["xf"])
    assert np.abs(X[n : n + 4]).max() > 0.5  # it really moved (m/s, rad/s)
    Z = np.array([np.array(m.strokes(X[:, k], p)).ravel() for k in range(X.shape[1])])
    assert Z.min() < -1e-3, Z.min()  # ... and a cylinder went past its end: the end stop acts
    E = np.array([float(sum(m.energy(X[:, k], m.u0, p))) for k in range(X.shape[1])])
    E0 = float(sum(m.energy(x0, m.u0, p)))
    E_eq = float(sum(m.energy(xe, m.u0, p)))
    drift = np.abs(E - E0).max() / (E0 - E_eq)
    assert drift < 1e-6, f"energy drift {drift:.2e} of the motion energy {E0 - E_eq:.1f} J"


# --------------------------------------------------------------------------------------------
# statics
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rig", ["poster", "road"])
def test_static_equilibrium(rig, poster, road):
    m = poster if rig == "poster" else road
    d = m.data
    xe = m.equilibrium()
    n = m.n_coords
    u = m.u0.copy()
    if rig == "road":
        u[m.u_names.index("F_drive")] = m.holding_drive_force()
    xdot = np.array(m.ode(xe, u, m.p0)).ravel()
    xdot[0] -= m.p0[m.p_names.index("v0")] if rig == "road" else 0.0  # steady forward motion
    assert np.abs(xdot[n:]).max() < 1e-9
    y = np.array(m.y(xe, u, m.p0, m.reference(xe))).ravel()
    Fz = np.array([y[m.y_names.index(f"Fz_tyre_{c}")] for c in CORNERS])
    weight = d.total_mass * d.gravity
    assert Fz.sum() == pytest.approx(weight, rel=1e-9)
    if rig == "poster":  # at rest: the design load split
        assert (Fz[0] + Fz[1]) / weight == pytest.approx(d.front_load_fraction, rel=1e-9)
        assert np.abs(xe[:n] - m.design_q).max() < 1e-9  # preloads put equilibrium at design
    # left-right symmetry
    assert Fz[0] == pytest.approx(Fz[1], rel=1e-9) and Fz[2] == pytest.approx(Fz[3], rel=1e-9)


def test_road_holding_force_is_rolling_plus_aero_drag(road):
    d = road.data
    v0 = road.p0[road.p_names.index("v0")]
    expected = (
        d.tyre.rolling_resistance * d.total_mass * d.gravity
        + 0.5 * d.air_density * d.drag_area * v0**2
    )
    assert road.holding_drive_force() == pytest.approx(expected, rel=2e-3)


# --------------------------------------------------------------------------------------------
# a sensible car
# --------------------------------------------------------------------------------------------
def _modes(m, arb_rates=None):
    p = m.p0.copy()
    xe = m.equilibrium(p=p)
    xs = ca.MX.sym("x", len(xe))
    A = np.array(ca.Function("A", [xs], [ca.jacobian(m.ode(xs, m.u0, p), xs)])(xe))
    n = m.n_coords
    w, V = np.linalg.eig(A[: 2 * n, : 2 * n])
    modes = []
    for k in range(len(w)):
        if w[k].imag > 1e-6:
            shape = np.abs(V[:n, k])
            modes.append((w[k].imag / (2 * np.pi), shape / shape.max()))
    return sorted(modes, key=lambda t: t[0])


def test_bounce_and_wheel_hop_frequencies(poster):
    modes = _modes(poster)
    assert len(modes) == 7
    body, hop = modes[:3], modes[3:]
    # wheel hop: the wheels move relative to the body much more than the body moves
    lever = np.array([1.0, 1.4, 0.77])  # [m/m, m/rad, m/rad]: angles to corner displacements
    assert all(f < 3.0 for f, _ in body), body
    for f, s in hop:
        assert s[3:].max() > 3 * (s[:3] * lever).max(), (f, s)
    # bounce: the body mode with the most vertical motion per rotation
    bounce = max(body, key=lambda fs: fs[1][0] / (fs[1][1:3] * lever[1:]).max())
    assert 1.0 <= bounce[0], modes
    # against the pitch-plane two-mass estimate (body bounce and pitch on the axles' ride rates:
    # coil rate times the coil's motion ratio squared, in series with the tyre). The calibrated
    # springs (74.3/44.8 kN/m, issue 25) put bounce at 1.609 Hz, above the 1.6 Hz this test
    # capped before (a car-typical band, 1.429 Hz on the former 50/46 kN/m); the estimate gives
    # 1.640 Hz (1.9 % above; 1.474 Hz, 3.1 %, on the former springs): the linkage's geometric
    # stiffness and the pitch/bounce coupling through the unsprung masses are not in it
    d = poster.data
    p = poster.p0.copy()
    xe = poster.equilibrium(p=p)
    xs = ca.MX.sym("x", len(xe))
    J = np.array(ca.Function("J", [xs], [ca.jacobian(
        poster.y(xs, poster.u0, p, poster.reference(xe)), xs)])(xe))
    mr = {c: abs(J[poster.y_names.index(f"stroke_{c}"), poster.x_names.index(f"travel_{c}")])
          for c in ("fl", "rl")}
    kt = d.tyre.vertical_stiffness
    Kf, Kr = (2 * k * mr[c] ** 2 * kt / (k * mr[c] ** 2 + kt)
              for k, c in ((d.front.spring_rate, "fl"), (d.rear.spring_rate, "rl")))
    a = d.cog_to_front_axle
    b = d.wheelbase - a
    K2 = np.array([[Kf + Kr, Kr * b - Kf * a], [Kr * b - Kf * a, Kf * a**2 + Kr * b**2]])
    w2 = np.linalg.eigvals(np.linalg.solve(np.diag([d.sprung_mass, d.chassis_inertia[1]]), K2))
    f_two_mass = np.sqrt(np.sort(w2.real)) / (2 * np.pi)
    assert bounce[0] == pytest.approx(f_two_mass[0], rel=0.04), (modes, f_two_mass)
    assert all(10.0 <= f <= 16.0 for f, _ in hop), modes


def _steady_turn(m, steer_deg=5.0, t_end=7.0):
    """Road run at 10 m/s with a 1 s ramp to a constant steer; a linear damper (3 kN s/m) at
    each coilover stands in for the suspension force so that the body settles, and a
    proportional speed controller on F_drive holds 10 m/s."""
    p = m.p0
    xe = m.equilibrium()
    F_hold = m.holding_drive_force()
    x = ca.MX.sym("x", len(xe))
    t = ca.MX.sym("t")
    u = ca.MX(m.u0)
    corner = m.corner_outputs(x, u, p)
    psi, vx_w, vy_w = (
        x[m.x_names.index("chassis_yaw")],
        x[m.x_names.index("der_chassis_x")],
        x[m.x_names.index("der_chassis_y")],
    )
    vx = ca.cos(psi) * vx_w + ca.sin(psi) * vy_w
    u = ca.vertcat(
        -3000.0 * corner[:, 1],
        u[4:8],
        np.radians(steer_deg) * ca.fmin(t, 1.0),
        F_hold + 2000.0 * (10.0 - vx),
    )
    name = f"test_turn_{'arb' if m.arb else 'noarb'}"
    f = compiled(
        ca.Function(
            name, [t, x], [m.ode(x, u, p), m.y(x, u, p, m.reference(xe))], {"max_num_dir": 1}
        )
    )
    grid = np.linspace(0, t_end, 141)
    F = ca.integrator(
        "F",
        "cvodes",
        {"t": t, "x": x, "ode": f(t, x)[0]},
        0,
        grid[1:],
        {"abstol": 1e-9, "reltol": 1e-8, "max_num_steps": 10**6},
    )
    X = np.c_[xe, np.array(F(x0=xe)["xf"])]
    Y = np.array([np.array(f(grid[k], X[:, k])[1]).ravel() for k in range(len(grid))])
    return grid, Y


@pytest.fixture(scope="module")
def turns():
    out = {}
    for arb in (True, False):
        m = car("road", arb=arb)
        out[arb] = (m, *_steady_turn(m))
    return out


def test_steady_turn_lateral_acceleration_is_v2_over_R(turns):
    m, tgrid, Y = turns[True]
    names = m.y_names
    late = tgrid > tgrid[-1] - 2.0
    x, yy = Y[late, names.index("x_body")], Y[late, names.index("y_body")]
    # circle through the path (algebraic least-squares fit)
    A = np.c_[2 * x, 2 * yy, np.ones_like(x)]
    cx, cy, c0 = np.linalg.lstsq(A, x**2 + yy**2, rcond=None)[0]
    R = np.sqrt(c0 + cx**2 + cy**2)
    v = Y[late, names.index("vx")].mean()
    ay = Y[late, names.index("ay_body")].mean()
    assert ay == pytest.approx(v**2 / R, rel=0.01)
    assert 2.0 < ay < 4.0  # 10 m/s, 5 deg steer: about 0.3 g


def test_roll_gradient_of_a_mid_size_sedan(turns):
    grads = {}
    for arb, (m, _, Y) in turns.items():
        names = m.y_names
        roll = Y[-1, names.index("roll")]
        ay = Y[-1, names.index("ay_body")]
        grads[arb] = np.degrees(roll) / (ay / 9.81)
    assert 3.0 <= grads[True] <= 6.0, grads
    assert grads[False] > grads[True] * 1.2, grads
    # positive lateral acceleration to the left rolls the body right side down (ISO: positive)
    assert turns[True][2][-1, turns[True][0].y_names.index("roll")] > 0


# --------------------------------------------------------------------------------------------
# model data errors
# --------------------------------------------------------------------------------------------
@pytest.fixture
def vehicle_copy(tmp_path):
    """A copy of model/vehicle/ and a function that edits one file of it."""
    import shutil

    from h2plant.modeldata import model_dir

    folder = tmp_path / "vehicle"
    shutil.copytree(model_dir() / "vehicle", folder)

    def edit(name, old, new):
        path = folder / name
        text = path.read_text()
        assert text.count(old) == 1, old
        path.write_text(text.replace(old, new))

    return folder, edit


def _refused(folder):
    from h2plant.modeldata import ModelDataError

    with pytest.raises(ModelDataError) as err:
        load_car_data(folder)
    return err.value


def test_bad_build_time_data_is_refused(vehicle_copy):
    folder, edit = vehicle_copy
    edit(
        "audi_a6.toml",
        'total_mass = { value = 1600.0, unit = "kg"',
        'total_mass = { value = 1600.0, unit = "m"',
    )
    msg = str(_refused(folder))
    assert "audi_a6.toml" in msg and "vehicle.total_mass" in msg and "'m'" in msg and "mass" in msg


def test_bad_build_time_key_is_refused(vehicle_copy):
    folder, edit = vehicle_copy
    edit("audi_a6.toml", "cog_height =", "cog_heigth =")
    err = _refused(folder)
    assert err.file.endswith("audi_a6.toml") and "cog_height" in str(err)


def test_catalogue_refuses_a_value_outside_its_range(vehicle_copy):
    folder, edit = vehicle_copy
    edit("audi_a6.toml", "value = 45.0\n", "value = -45.0\n")
    err = _refused(folder)
    assert err.file.endswith("audi_a6.toml")
    assert err.field == "front.unsprung_mass.value" and err.value == -45.0
    assert "range [0.001, 1000] kg" in err.expected


def test_catalogue_refuses_a_missing_unit(vehicle_copy):
    folder, edit = vehicle_copy
    edit("tyre_205_60R15.toml", 'value = 200000.0\nunit = "N/m"\n', "value = 200000.0\n")
    err = _refused(folder)
    assert err.file.endswith("tyre_205_60R15.toml")
    assert err.field == "structure.vertical_stiffness.unit" and "present" in err.expected


def test_catalogue_refuses_a_unit_of_the_wrong_dimension(vehicle_copy):
    folder, edit = vehicle_copy
    edit("road.toml", 'value = 3.0\nunit = "m"', 'value = 3.0\nunit = "kg"')
    err = _refused(folder)
    assert err.file.endswith("road.toml")
    assert err.field == "bump.length.unit" and err.value == "kg"
    assert "a unit of length" in err.expected


def test_catalogue_refuses_an_unknown_key(vehicle_copy):
    folder, edit = vehicle_copy
    edit(
        "audi_a6.toml",
        'parameter = "front.spring_rate"\n',
        'parameter = "front.spring_rate"\nnominla = 1.0\n',
    )
    err = _refused(folder)
    assert err.file.endswith("audi_a6.toml")
    assert err.field == "front.spring_rate.nominla" and err.value == 1.0
    assert "no such key" in err.expected and "nominal" in err.expected


def test_catalogue_refuses_a_missing_or_unknown_parameter(vehicle_copy):
    folder, edit = vehicle_copy
    edit("audi_a6.toml", 'parameter = "rear.arb_rate"', 'parameter = "rear.arb_rat"')
    err = _refused(folder)
    assert err.field == "rear.arb_rate" and "a parameter entry" in err.expected
    edit("audi_a6.toml", 'parameter = "rear.arb_rat"', 'parameter = "rear.arb_rate"')
    with open(folder / "audi_a6.toml", "a") as fh:
        fh.write(
            '\n[aero.lift_area]\nparameter = "aero.lift_area"\ndescription = "lift"\n'
            'value = 0.1\nunit = "m2"\nassumed = "because"\n'
            'range = { min = 0.0, max = 1.0, assumed = "because" }\nnominal = 0.1\n'
        )
    err = _refused(folder)
    assert err.file.endswith("audi_a6.toml")
    assert err.field == "aero.lift_area.parameter" and err.value == "aero.lift_area"
    assert "a parameter of the car model" in err.expected


def test_catalogue_refuses_a_range_without_reason(vehicle_copy):
    folder, edit = vehicle_copy
    edit(
        "audi_a6.toml",
        'max = 30.0, assumed = "because 0 (weightless) to about 3 g covers '
        'every test of a car; more is a typing error" }',
        "max = 30.0 }",
    )
    err = _refused(folder)
    assert err.field == "environment.gravity.range"
    assert "'source' or 'assumed" in err.expected and "for the range" in err.expected


def test_catalogue_refuses_a_value_without_source(vehicle_copy):
    folder, edit = vehicle_copy
    edit("audi_a6.toml", 'source = "standard gravity, rounded"\n', "")
    err = _refused(folder)
    assert err.field == "environment.gravity.value" and err.value == 9.81
    assert "source" in err.expected


def test_loader_refuses_a_violated_relation(vehicle_copy):
    from h2plant.vehicle.forces import ROAD_BUMP_RELATION, TYRE_CURVATURE_RELATION

    folder, edit = vehicle_copy
    edit("tyre_205_60R15.toml", "value = -1.003\n", "value = 0.464\n")
    err = _refused(folder)
    assert err.file.endswith("tyre_205_60R15.toml") and err.field == "magic_formula.PEY1.value"
    assert err.value == 0.464 and err.expected.startswith(TYRE_CURVATURE_RELATION.text)
    edit("tyre_205_60R15.toml", "value = 0.464\n", "value = 0.462\n")  # 0.462 + 0.537 < 1
    edit(
        "road.toml",
        'value = 1.0\nunit = "m"\nrange = { min = 0.005',
        'value = 1.5000000000000002\nunit = "m"\nrange = { min = 0.005',
    )
    err = _refused(folder)
    assert err.file.endswith("road.toml") and err.field == "bump.slope_length.value"
    assert err.expected.startswith(ROAD_BUMP_RELATION.text)
    edit("road.toml", "value = 1.5000000000000002\n", "value = 1.5\n")  # exactly half: holds
    assert load_car_data(folder).road.bump_slope_length == 1.5


def test_catalogue_holds_every_parameter_with_unit_range_reason_and_source(poster, road):
    cat = poster.data.catalogue
    for m in (poster, road):
        for v in m.params:
            e = cat[v.name.split("[")[0]]
            assert (v.unit, v.min, v.max, v.nominal) == (e.unit, e.min, e.max, e.nominal)
            assert e.range_source.startswith("because") and (e.computed or e.source)
    assert len(road.params) == len(cat.entries) + road.data.road.table_points - 1


def test_bad_rig_argument():
    with pytest.raises(ValueError, match="rig = 'track'.*poster, road"):
        car("track")
