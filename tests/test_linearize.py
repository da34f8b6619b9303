"""Operating points, invariant removal, modal outputs, bilinear terms and FMU linearisation
(h2plant.control.linear), against finite differences, the unreduced model, the FMU's own
directional derivatives and a nonlinear simulation of the steady turn."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from h2plant.control.linear import (
    bilinear_terms,
    linearize,
    linearize_fmu,
    modal_transform,
    operating_point,
)
from h2plant.plant import VARIANTS

POSTS = ["z_road_fl", "z_road_fr", "z_road_rl", "z_road_rr"]
ODD = {"inputs_at": {"z_road_fl": 0.01, "z_road_rr": -0.004}}  # a non-default operating point


def _odd(variant):
    kw = dict(ODD)
    if variant.startswith("H2"):
        kw["currents"] = {"I_valve_3": 1.4, "I_valve_6": 0.5}
    return kw


@pytest.fixture(scope="module")
def poster_fmus(tmp_path_factory):
    """H2Poster and RefPoster FMUs built from this checkout into a temporary folder."""
    from h2plant.fmu import build_fmus

    folder = tmp_path_factory.mktemp("lin_fmu")
    names = ["H2Poster", "RefPoster"]
    build_fmus([VARIANTS[n]() for n in names], folder)
    return {n: folder / f"{n}.fmu" for n in names}


def test_bad_values_are_refused():
    with pytest.raises(ValueError, match=r"I_valve_9.*expected one of I_valve_1"):
        linearize("H2Poster", currents={"I_valve_9": 1.0})
    with pytest.raises(ValueError, match=r"input I_valve_2 = nan: expected a finite value in "
                                         r"\[0.3, 1.6\] A"):
        linearize("H2Poster", currents={"I_valve_2": float("nan")})
    with pytest.raises(ValueError, match=r"input I_valve_1 = 5.0: expected .*\[0.3, 1.6\]"):
        linearize("H2Poster", currents=5.0)
    with pytest.raises(ValueError, match="RefPoster has no valve-current inputs"):
        linearize("RefPoster", currents=1.0)
    with pytest.raises(ValueError, match=r"parameter 'chassis.mas'.*expected one of"):
        linearize("RefPoster", params={"chassis.mas": 1500.0})
    nu = VARIANTS["RefPoster"]().nu
    with pytest.raises(ValueError, match=rf"input vector of RefPoster: 3 values, expected {nu}"):
        linearize("RefPoster", u=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"operating_point = 'turn'.*'rest'"):
        linearize("RefPoster", operating_point="turn", ay=2.0)
    with pytest.raises(ValueError, match=r"ay = 2.0: only used with operating_point='turn'"):
        linearize("RefRoad", ay=2.0)
    with pytest.raises(ValueError, match=r"inputs_at\['steer'\].*trimmed"):
        linearize("RefRoad", operating_point="turn", ay=2.0, inputs_at={"steer": 0.1})


@pytest.mark.parametrize("variant", ["H2Poster", "RefPoster"])
def test_jacobian_against_central_differences(variant):
    """A and B at a non-default point equal central differences of the nonlinear ODE."""
    spec = VARIANTS[variant]()
    op = operating_point(variant, **_odd(variant))
    sys = linearize(variant, remove_invariants=False, **_odd(variant))
    xs, us = ca.MX.sym("x", spec.nx), ca.MX.sym("u", spec.nu)
    f = ca.Function("f", [xs, us], [spec.ode(xs, us, op.p)])
    xn = np.array([v.nominal for v in spec.states])
    for j in range(spec.nx):
        # small steps: at zero flow the valve laws are C1 with a jump in curvature, so the
        # central difference there converges only linearly (error ~ 1e-2 h / nominal)
        h = 1e-8 * xn[j]
        e = np.zeros(spec.nx)
        e[j] = h
        fd = (np.array(f(op.x + e, op.u)) - np.array(f(op.x - e, op.u))).ravel() / (2 * h)
        scale = np.abs(sys.A[:, j]).max() + 1e-300
        assert np.abs(fd - sys.A[:, j]).max() < 1e-5 * scale, spec.states[j].name
    for j in range(4):  # the post heights
        e = np.zeros(spec.nu)
        e[j] = 1e-7
        fd = (np.array(f(op.x, op.u + e)) - np.array(f(op.x, op.u - e))).ravel() / 2e-7
        assert np.abs(fd - sys.B[:, j]).max() < 1e-5 * np.abs(sys.B[:, j]).max()


@pytest.mark.parametrize("variant,removed", [("H2Poster", 6), ("RefPoster", 4)])
def test_invariants_removed_exactly(variant, removed):
    full = linearize(variant, remove_invariants=False)
    red, inv = linearize(variant, return_invariants=True)
    assert full.nstates - red.nstates == removed == inv.W.shape[1]
    assert red.state_labels[0] == "z1"
    T, P = red.state_basis, red.state_projection
    assert np.abs(P @ T - np.eye(red.nstates)).max() < 1e-12
    # W^T A = 0 on the hyperplane and W^T B = 0, in nominal-scaled coordinates
    spec = VARIANTS[variant]()
    xn = np.array([v.nominal for v in spec.states])
    un = np.array([v.nominal for v in spec.inputs])
    As, Bs = full.A * xn / xn[:, None], full.B * un / xn[:, None]
    Ws, Ts = inv.W * xn[:, None], T / xn[:, None]
    assert np.abs(Ts.T @ Ts - np.eye(red.nstates)).max() < 1e-12  # orthonormal when scaled
    assert np.abs(Ws.T @ As @ Ts).max() < 1e-8 * np.abs(As).max() * np.abs(Ws).max()
    assert np.abs(Ws.T @ Bs).max() < 1e-8 * np.abs(Bs).max() * np.abs(Ws).max()
    # eigenvalues: the full set minus `removed` (near) zeros
    ef, er = np.linalg.eigvals(full.A), np.linalg.eigvals(red.A)
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(er[:, None] - ef[None, :])
    i, j = linear_sum_assignment(cost)
    scale = np.abs(ef).max()
    assert cost[i, j].max() < 1e-9 * scale
    left = np.delete(ef, j)
    assert left.size == removed and np.abs(left).max() < 1e-4
    assert np.abs(er).min() > 1e-3  # nothing near zero is left
    # transfer functions unchanged. The full model's reference is evaluated in the
    # nominal-scaled states (the same transfer function): in SI units its sI - A has a
    # condition number of 1e24 at 0.05 Hz (pascals beside metres and m3/s), and evaluating it
    # there (python-control's full(s)) loses 1.6e-8 of max|G| on the calibrated data (0.026 of
    # 1.66e6, p_acc_a per z_road_fr; 1.7e-9 on the former data); scaled, cond 5.5e5, it agrees
    # with the reduced model to 6e-12 of max|G|, as does a residual-refined long-double solve
    A_s = np.asarray(full.A) * xn / xn[:, None]
    B_s, C_s = np.asarray(full.B) / xn[:, None], np.asarray(full.C) * xn
    for f in (0.05, 1.0, 12.0):
        s = 2j * np.pi * f
        G1 = C_s @ np.linalg.solve(s * np.eye(full.nstates) - A_s, B_s) + np.asarray(full.D)
        G2 = red(s)
        assert np.abs(G1 - G2).max() < 1e-8 * np.abs(G1).max()
    # the state maps: x = T z of a reduced state obeys the full model
    z = np.random.default_rng(0).standard_normal(red.nstates)
    assert np.allclose(full.A @ (T @ z), T @ (red.A @ z), rtol=0, atol=1e-9 * np.abs(
        full.A @ (T @ z)).max())


def test_invariant_names_say_what_they_weight():
    _, inv = linearize("H2Poster", return_invariants=True)
    assert inv.stage.count(1) == 4 and inv.stage.count(2) == 2  # junctions, then oil masses
    junction = [w for w, s in zip(inv.weights, inv.stage) if s == 1]
    assert all(len(w) == 3 and all(n.startswith("Q_") for n in w) for w in junction)
    mass = [w for w, s in zip(inv.weights, inv.stage) if s == 2]
    assert sorted(n for w in mass for n in w if n.startswith("p_acc")) == ["p_acc_a", "p_acc_b"]


def test_lqr_needs_the_reduction():
    """The uncontrollable zero modes make the full Riccati problem ill-posed."""
    import control

    names = [v.name for v in VARIANTS["H2Poster"]().inputs]
    act = [n for n in names if n.startswith("F_act_")] or POSTS
    full = linearize("H2Poster", inputs=act, remove_invariants=False)
    red = linearize("H2Poster", inputs=act)
    try:  # raises, or "succeeds" leaving the invariant modes at 0 with huge gains
        K, _, E = control.lqr(full, np.eye(full.nstates), np.eye(len(act)))
        ill_posed = np.max(E.real) > -1e-6
    except Exception:  # noqa: BLE001 - scipy/python-control raise different types
        ill_posed = True
    assert ill_posed
    K, _, E = control.lqr(red, np.eye(red.nstates), np.eye(len(act)))
    assert np.max(E.real) < 0 and np.all(np.isfinite(K))


def test_modal_transform_and_outputs():
    M, Minv, names, corners = modal_transform()
    assert names == ["heave", "pitch_m", "roll_m", "warp"] and corners == ["fl", "fr", "rl", "rr"]
    assert np.abs(M @ Minv - np.eye(4)).max() == 0 and np.abs(Minv @ M - np.eye(4)).max() == 0
    assert np.abs(M @ M.T - np.eye(4) / 4).max() == 0
    assert np.allclose(M[3], [0.25, -0.25, -0.25, 0.25])  # warp = (fl - fr - rl + rr)/4
    sys = linearize("RefPoster", modal=True)
    strokes = [sys.output_labels.index(f"stroke_{c}") for c in corners]
    modal = [sys.output_labels.index(n) for n in names]
    assert np.allclose(sys.C[modal], M @ sys.C[strokes], rtol=0, atol=1e-15)
    heave = linearize("RefPoster", inputs=POSTS, outputs=["heave", "warp"], modal=True)
    G = heave(2j * np.pi * 1e-3)  # quasi-static: all posts up 1 mm -> no stroke change
    assert abs(G[0].sum()) < 1e-3 and abs(G[1].sum()) < 1e-3
    with pytest.raises(ValueError, match="modal = 'F_sus'"):
        linearize("RefPoster", modal="F_sus")


def test_bilinear_terms_against_central_differences():
    """N_k = dA/dI_k: the valve currents the circuit sees (lag states where modelled, else the
    I_valve_* inputs) against a central difference of the AD Jacobian A."""
    spec = VARIANTS["H2Poster"]()
    sx = [v.name for v in spec.states]
    # between the knots of the valve tables (at a knot the laws are C1 only and the central
    # difference converges linearly)
    cur = {f"I_valve_{i}": 1.13 for i in range(1, 9)}
    op = operating_point("H2Poster", currents=cur)
    N = bilinear_terms("H2Poster", currents=cur)
    assert len(N) == 8
    h = 1e-4
    for k in list(N)[::5]:
        def A(dI, k=k):
            c, x = dict(cur), op.x.copy()
            if k in sx:
                x[sx.index(k)] += dI
            else:
                c[k] += dI
            return linearize("H2Poster", currents=c, x=x, remove_invariants=False).A

        fd = (A(h) - A(-h)) / (2 * h)
        assert np.abs(N[k]).max() > 0
        assert np.abs(N[k] - fd).max() < 1e-5 * np.abs(N[k]).max()
    # the commanded currents do not reach the car at rest: their B columns touch at most the
    # lag states, whose own columns of A are zero
    sys = linearize("H2Poster", remove_invariants=False)
    lag = [i for i, v in enumerate(spec.states) if v.unit == "A"]
    other = [i for i in range(spec.nx) if i not in lag]
    cols = [i for i, n in enumerate(sys.input_labels) if n.startswith("I_valve")]
    assert np.abs(sys.B[np.ix_(other, cols)]).max() == 0
    assert not lag or np.abs(sys.A[np.ix_(other, lag)]).max() == 0
    G = linearize("H2Poster", inputs=[sys.input_labels[cols[0]]], outputs=["z_body", "roll"])
    assert np.abs(G(2j * np.pi * 1.0)).max() < 1e-12  # [m/A], [rad/A]: rounding only
    red = bilinear_terms("H2Poster", list(N)[:1], currents=cur, reduce=True)[list(N)[0]]
    n_red = linearize("H2Poster").nstates
    assert red.shape == (n_red, n_red)


@pytest.mark.parametrize("variant", ["H2Poster", "RefPoster"])
def test_fmu_linearisation_equals_casadi(poster_fmus, variant):
    for kw in ({}, _odd(variant)):
        F = linearize_fmu(poster_fmus[variant], remove_invariants=False, **kw)
        L = linearize(variant, remove_invariants=False, **kw)
        assert F.state_labels == L.state_labels and F.input_labels == L.input_labels
        assert F.output_labels == L.output_labels
        for m in "ABCD":
            a, b = getattr(F, m), getattr(L, m)
            assert np.abs(a - b).max() <= 1e-6 * max(np.abs(b).max(), 1e-300), m
        Fr = linearize_fmu(poster_fmus[variant], **kw)
        Lr = linearize(variant, **kw)
        assert Fr.nstates == Lr.nstates
        w = 2j * np.pi * 2.0
        assert np.abs(Fr(w) - Lr(w)).max() < 1e-8 * np.abs(Lr(w)).max()
    with pytest.raises(ValueError, match=r"input z_road_fl = 3.0: expected"):
        linearize_fmu(poster_fmus[variant], inputs_at={"z_road_fl": 3.0})


def test_steady_turn_trim_holds_in_the_nonlinear_model():
    """H2Road at ay = 3 m/s2: the trim is a relative equilibrium of the full ODE."""
    spec = VARIANTS["H2Road"]()
    op = operating_point("H2Road", operating_point="turn", ay=3.0)
    assert op.residual < 1e-9
    y = np.array(spec.out(op.x, op.u, op.p, op.ref)).ravel()
    names = [v.name for v in spec.outputs]
    v0 = op.p[[v.name for v in spec.params].index("v0")]
    assert y[names.index("ay_body")] == pytest.approx(3.0, abs=1e-9)
    assert y[names.index("vx")] == pytest.approx(v0, abs=1e-9)
    assert op.yaw_rate == pytest.approx(3.0 / v0, rel=1e-6)  # ay = r vx in the steady turn
    # integrate 1 s and rotate back: the heading-frame state must not move
    xs = ca.MX.sym("x", spec.nx)
    F = ca.integrator("hold", "cvodes", {"x": xs, "ode": spec.ode(xs, op.u, op.p)}, 0.0, 1.0,
                      {"abstol": 1e-10, "reltol": 1e-10})
    x1 = np.array(F(x0=op.x)["xf"]).ravel()
    sx = [v.name for v in spec.states]
    psi = x1[sx.index("chassis_yaw")]
    assert psi == pytest.approx(op.yaw_rate, rel=1e-6)
    i, j = sx.index("der_chassis_x"), sx.index("der_chassis_y")
    c, s = np.cos(psi), np.sin(psi)
    x1[i], x1[j] = c * x1[i] + s * x1[j], -s * x1[i] + c * x1[j]
    keep = [k for k, n in enumerate(sx) if n not in ("chassis_x", "chassis_y", "chassis_yaw")]
    nom = np.array([v.nominal for v in spec.states])
    assert np.abs((x1 - op.x)[keep] / nom[keep]).max() < 1e-6
    # the co-rotating linear model: heading stays a zero eigenvalue, the position pair rotates
    # at the yaw rate (+-j r); and it predicts a small nonlinear deviation from the turn
    sys = linearize("H2Road", operating_point="turn", ay=3.0, remove_invariants=False)
    assert sys.operating_point.kind == "turn"
    ev = np.linalg.eigvals(sys.A)
    r = op.yaw_rate
    assert np.abs(ev).min() < 1e-6
    assert np.abs(ev - 1j * r).min() < 1e-6 and np.abs(ev + 1j * r).min() < 1e-6
    d = np.zeros(spec.nx)
    d[[sx.index("der_chassis_y"), sx.index("der_chassis_yaw")]] = [1e-4, 1e-4]
    t = 0.3
    F = ca.integrator("dev", "cvodes", {"x": xs, "ode": spec.ode(xs, op.u, op.p)}, 0.0, t,
                      {"abstol": 1e-12, "reltol": 1e-12})
    xa, xb = (np.array(F(x0=x0)["xf"]).ravel() for x0 in (op.x + d, op.x))
    dev = xa - xb  # deviation from the trim trajectory at t, rotated back by its heading r t
    c, s = np.cos(r * t), np.sin(r * t)
    dev[i], dev[j] = c * dev[i] + s * dev[j], -s * dev[i] + c * dev[j]
    import scipy.linalg

    lin = scipy.linalg.expm(sys.A * t) @ d
    # all but the positions (which feed nothing back); the error is the nonlinear remainder,
    # 1.2e-5 of the deviation (4e-3 without the -r S term of the co-rotating frame)
    k = keep + [sx.index("chassis_yaw")]
    err = np.abs((dev - lin)[k] / nom[k]).max()
    assert err < 1e-4 * np.abs(lin[k] / nom[k]).max()


def test_turn_at_zero_ay_is_the_straight_line():
    straight = linearize("RefRoad", remove_invariants=False)
    turn = linearize("RefRoad", operating_point="turn", ay=0.0, remove_invariants=False)
    assert turn.operating_point.yaw_rate == pytest.approx(0.0, abs=1e-12)
    for m in "ABCD":
        a, b = getattr(turn, m), getattr(straight, m)
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max(), m


def test_turn_keeps_the_oil_mass_and_refuses_the_impossible():
    from h2plant.plant import variant

    pl = variant("H2Road")
    spec = pl.spec
    op = operating_point("H2Road", operating_point="turn", ay=3.0)
    straight = operating_point("H2Road")
    sx, sy = [v.name for v in spec.states], [v.name for v in spec.outputs]
    c = pl.circuit

    def mass(o):  # the circuit's own oil mass at the strokes of that state
        y = np.array(spec.out(o.x, o.u, o.p, o.ref)).ravel()
        uh = [y[sy.index("stroke_vel_" + v.name[5:])] if v.name.startswith("Zdot_") else
              y[sy.index("stroke_" + v.name[2:])] if v.name.startswith("Z_") else 1.0
              for v in c.inputs]
        xh = [o.x[sx.index(v.name)] for v in c.states]
        return np.array(c.oil_mass(xh, uh, c.p0)).ravel()

    assert np.abs(mass(op) / mass(straight) - 1).max() < 1e-12
    roll = np.array(spec.out(op.x, op.u, op.p, op.ref)).ravel()[sy.index("roll")]
    assert 0 < roll < 0.05  # rolls out of the turn (ISO: right side down), a little
    with pytest.raises(RuntimeError, match="steady turn at ay = 30.0 m/s2"):
        operating_point("H2Road", operating_point="turn", ay=30.0)
