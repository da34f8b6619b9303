"""The assembled circuits against conservation laws, analytic estimates and a second formulation.

- a violent 1.2 s run (multi-frequency strokes up to about 1 m/s, Radau with the exact CasADi
  Jacobian, rtol 1e-8) on the former data (``assumed_2026_12``: it spans 0.14-67 bar, the
  calibrated data only 6.6-36 bar): junction constraints to round-off, oil mass per circuit to
  1e-9, the adiabatic law with the gas volume taken from the oil that actually flowed in;
- slow roll / bounce / wrap driving: stiffnesses against the quasi-static equilibrium
  (:meth:`rest_state` with the same oil mass) and the analytic estimate 2 kappa A^2;
- 1 m/s stroke-rate steps: no pressure reaches the vapour pressure;
- Jacobian at rest and in motion against central finite differences; rest and steady states;
- the reference damper's force-velocity curve against its documented target band;
- a netlist with linked junctions (weighted Laplacian) against a numpy solve of eq. (24)-(26).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from h2plant.hydraulics import load_circuit

DATA = Path(__file__).parent / "data" / "hydraulics"
RTOL = 1e-8  # integrator tolerance of the conservation runs (atol = RTOL * nominal)

H2_STATES = (
    [f"p_reb_{c}" for c in ("fl", "fr", "rl", "rr")]
    + [f"p_comp_{c}" for c in ("fl", "fr", "rl", "rr")]
    + ["p_acc_a", "p_acc_b"]
    + [f"Q_reb_{c}" for c in ("fl", "fr", "rl", "rr")]
    + [f"Q_comp_{c}" for c in ("fl", "fr", "rl", "rr")]
    + ["Q_acc_a1", "Q_acc_a2", "Q_acc_b1", "Q_acc_b2"]
)
# Junction -> branches that leave it (every H2 branch is oriented junction -> volume).
H2_JUNCTIONS = {
    "a1": ("Q_reb_fl", "Q_reb_rl", "Q_acc_a1"),
    "a2": ("Q_comp_fr", "Q_comp_rr", "Q_acc_a2"),
    "b1": ("Q_reb_fr", "Q_reb_rr", "Q_acc_b1"),
    "b2": ("Q_comp_fl", "Q_comp_rl", "Q_acc_b2"),
}


def atol(c):
    return RTOL * np.array([v.nominal for v in c.states])


# -- API --------------------------------------------------------------------------------------
def test_h2_variables(h2):
    assert h2.state_names == H2_STATES
    assert h2.input_names == ([f"Z_{c}" for c in ("fl", "fr", "rl", "rr")]
                              + [f"Zdot_{c}" for c in ("fl", "fr", "rl", "rr")]
                              + [f"I_valve_{i}" for i in range(1, 9)])
    assert h2.cylinders == ["fl", "fr", "rl", "rr"]
    assert list(h2.circuits) == ["A", "B"]
    assert set(h2.circuits["A"]) == {"reb_fl", "reb_rl", "comp_fr", "comp_rr", "acc_a", "a1", "a2"}
    np.testing.assert_array_equal(h2.u0, [0.08] * 4 + [0.0] * 4 + [1.0] * 8)
    units = {v.name: v.unit for v in h2.states}
    assert units["p_acc_a"] == "Pa" and units["Q_acc_b2"] == "m3/s"
    assert {v.nominal for v in h2.states} == {1e6, 1e-4}
    assert all(v.description for v in h2.states + h2.inputs + h2.params)
    currents = [v for v in h2.inputs if v.name.startswith("I_")]
    assert all((v.min, v.max) == (0.3, 1.6) for v in currents)
    assert h2.ode.name_in() == ["x", "u", "p"] and h2.ode.name_out() == ["xdot"]
    assert h2.ode.size1_in(0) == 22 and h2.force.size1_out(0) == 4
    assert len(h2.junction_names) == 4 and h2.junction_pressures.size1_out(0) == 4


def test_parameters_out_of_range_are_refused(h2):
    h2.check_params(h2.p0)
    for name, value, words in [
        ("accumulator.V0", -0.5e-3, "accumulator.V0"),
        ("cylinder.rod_diameter", 0.06, "cylinder.rod_diameter < cylinder.bore"),
        ("accumulator.p0", 25e5, "accumulator.p0 < circuit.p_static"),
        ("ces.discharge_coefficient", 1.5, "[0.1, 1]"),
        ("oil.air_fraction", 0.0, "oil.air_fraction"),
    ]:
        with pytest.raises(ValueError, match="parameter") as err:
            h2.check_params(h2.params_with(**{name.replace(".", "__"): value}))
        assert words in str(err.value)


# -- rest -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["kinetic_h2", "reference_dampers"])
def test_rest_state_is_a_true_rest(name, h2, ref):
    c = h2 if name == "kinetic_h2" else ref
    scale = np.array([v.nominal for v in c.states])
    Zs = [0.03, 0.11, 0.07, 0.09]
    cases = [
        (c.rest_state(), c.u0),
        (c.rest_state(Z=Zs), c.make_u(Z=Zs)),
        (c.rest_state(p={k: 15e5 + 1e5 * i for i, k in enumerate(c.circuits)}), c.u0),
        (c.rest_state(Z=Zs, same_mass=True), c.make_u(Z=Zs)),
    ]
    for x, u in cases:
        xdot = np.asarray(c.ode(x, u, c.p0)).ravel()
        assert np.max(np.abs(xdot) / scale) < 1e-12
    # same_mass keeps the oil of the design rest
    x0 = c.rest_state()
    x1 = c.rest_state(Z=Zs, same_mass=True)
    m0 = np.asarray(c.oil_mass(x0, c.u0, c.p0)).ravel()
    m1 = np.asarray(c.oil_mass(x1, c.make_u(Z=Zs), c.p0)).ravel()
    np.testing.assert_allclose(m1, m0, rtol=1e-13)


# -- Jacobian ---------------------------------------------------------------------------------
def fd_jacobian(f, x, u, h):
    J = np.zeros((x.size, x.size))
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h[j]
        J[:, j] = (f(x + e, u) - f(x - e, u)) / (2 * h[j])
    return J


@pytest.mark.parametrize("name", ["kinetic_h2", "reference_dampers"])
def test_jacobian_at_rest_is_finite_and_matches_finite_differences(name, h2, ref):
    c = h2 if name == "kinetic_h2" else ref
    num = c.numeric()
    scale = np.array([v.nominal for v in c.states])
    x, u = c.rest_state(), c.u0
    J = num.jac(x, u)
    assert np.all(np.isfinite(J))
    Js = J * scale / scale[:, None]  # scaled d(xdot_i)/d(x_j)
    row_max = np.max(np.abs(Js), axis=1, keepdims=True)

    def error(h):
        Jfd = fd_jacobian(num.rhs, x, u, h * scale)
        return np.max(np.abs(Js - Jfd * scale / scale[:, None]) / row_max)

    errors = [error(h) for h in (1e-7, 1e-8, 1e-9)]
    print(f"\n{name}: max scaled |J_AD - J_FD| for h = 1e-7, 1e-8, 1e-9 x nominal: "
          + ", ".join(f"{e:.1e}" for e in errors))
    if name == "kinetic_h2":
        # At rest every flow sits in the check valves' linear leakage band: FD is exact.
        assert errors[0] < 1e-8
    else:
        # The base-valve table has a knot at Q = 0 (C1, curvature jumps): central differences
        # are first order there and must converge onto the AD slope.
        assert errors[1] < 0.2 * errors[0] and errors[2] < 0.2 * errors[1] and errors[2] < 1e-6


def test_jacobian_in_motion_matches_finite_differences(h2, ref):
    for c in (h2, ref):
        num = c.numeric()
        scale = np.array([v.nominal for v in c.states])
        rng = np.random.default_rng(3)
        x = c.rest_state() * (1 + 0.05 * rng.standard_normal(c.nx))
        x[c.nv:] = 3e-4 * rng.standard_normal(c.nx - c.nv)  # flows well outside the leak band
        u = c.make_u(Z=[0.05, 0.1, 0.07, 0.12], Zdot=[0.4, -0.7, 0.2, -0.1])
        J = num.jac(x, u)
        Jfd = fd_jacobian(num.rhs, x, u, 1e-6 * scale)
        Js, Jfds = J * scale / scale[:, None], Jfd * scale / scale[:, None]
        tol = 1e-5 * np.max(np.abs(Js), axis=1, keepdims=True)
        assert np.all(np.abs(Js - Jfds) <= tol)


# -- violent run: junctions, oil mass, adiabatic law -----------------------------------------------
VIOLENT_T = 1.2  # [s]
T_RAMP = 0.1  # [s] smooth start from rest


def violent_strokes(c, seed=7):
    """Multi-frequency strokes per cylinder, peak rate about 1 m/s, smooth start from rest."""
    rng = np.random.default_rng(seed)
    amps = 1.15 * np.array([0.025, 0.012, 0.005])  # [m]
    w = 2 * np.pi * np.array([1.5, 4.5, 11.0])  # [rad/s]
    ph = rng.uniform(0, 2 * np.pi, (len(c.cylinders), 3))
    Z0 = c.u0[0]

    def strokes(t):
        s = min(t / T_RAMP, 1.0)
        e, de = s * s * (3 - 2 * s), (6 * s * (1 - s) / T_RAMP if t < T_RAMP else 0.0)
        S = (amps * np.sin(w * t + ph)).sum(1)
        dS = (amps * w * np.cos(w * t + ph)).sum(1)
        return Z0 + e * S, de * S + e * dS

    return strokes


#: The violent run's data: the former set. These strokes take the calibrated circuit (0.3 m x
#: 25 mm chamber lines, 1.5 L accumulators at 15 bar) through only 6.6-36.1 bar, and its
#: accumulators to 15.9-26.2 bar, the low end below the 1.1 p0 = 16.5 bar of their gas range.
#: Stronger inputs do not help: 1.6 A gives 41.2 bar, 1.36 m/s strokes (more 11 Hz) 42.7 bar,
#: 1.48 m/s (6 and 20 Hz) 43.1 bar, the accumulators unchanged within 0.2 bar (their swing is
#: the roll-wise volume of the 1.5 Hz part, the chamber peaks are the accumulator pressure plus
#: the valve drops, near their blow-off); a 10 mm offset of the strokes moves nothing either.
#: The former data (1.5 m x 16 mm lines, 0.85 L at 11 bar) span 0.14-67.1 bar with the
#: accumulators at 12.6-39.6 bar (above 1.1 p0 = 12.1 bar): the wide range these conservation
#: checks want, and they hold on any data (measured 2026-12-22, scipy Radau as below).
VIOLENT_PARAMS = "assumed_2026_12"


def violent_params(c):
    """The parameter vector of :data:`VIOLENT_PARAMS` for circuit ``c``."""
    from h2plant.paramfile import load_params, resolve

    names = {v.name for v in c.params}
    given = load_params(resolve(VIOLENT_PARAMS))
    return c.params_with(**{k.replace(".", "__"): v for k, v in given.items() if k in names})


@pytest.fixture(scope="module")
def violent(h2):
    c = h2
    P = violent_params(c)
    assert P[c.param_index("accumulator.V0")] == 0.85e-3  # the former set, not the defaults
    num = c.numeric(P)
    strokes = violent_strokes(c)
    base = c.make_u(I=1.0)
    n = len(c.cylinders)
    iq = [c.state_names.index(n_) for n_ in ("Q_acc_a1", "Q_acc_a2", "Q_acc_b1", "Q_acc_b2")]

    def u_of(t):
        Z, Zd = strokes(t)
        u = base.copy()
        u[:n], u[n:2 * n] = Z, Zd
        return u

    # Augmented with the integrated accumulator inflows (linear quadratures).
    def rhs(t, y):
        f = num.rhs(y[:-2], u_of(t))
        return np.concatenate([f, [y[iq[0]] + y[iq[1]], y[iq[2]] + y[iq[3]]]])

    def jac(t, y):
        J = np.zeros((c.nx + 2, c.nx + 2))
        J[:c.nx, :c.nx] = num.jac(y[:-2], u_of(t))
        J[c.nx, iq[:2]] = 1.0
        J[c.nx + 1, iq[2:]] = 1.0
        return J

    y0 = np.concatenate([c.rest_state(params=P), [0.0, 0.0]])
    sol = solve_ivp(rhs, (0, VIOLENT_T), y0, method="Radau", jac=jac, rtol=RTOL,
                    atol=np.concatenate([atol(c), [RTOL * 1e-4] * 2]),
                    t_eval=np.linspace(0, VIOLENT_T, 1201))
    assert sol.status == 0, sol.message
    U = np.array([u_of(t) for t in sol.t]).T
    return c, sol, U, P


def test_violent_run_is_violent(violent):
    c, sol, U, P = violent
    n = len(c.cylinders)
    peak_rate = np.abs(U[n:2 * n]).max()
    p = sol.y[:c.nv]
    print(f"\nviolent run: peak stroke rate {peak_rate:.2f} m/s, pressures {p.min() / 1e5:.3f} .. "
          f"{p.max() / 1e5:.1f} bar, {sol.nfev} rhs evaluations")
    assert peak_rate > 0.9
    assert p.max() > 3 * P[c.param_index("circuit.p_static")]  # 67.1 bar measured


def test_junction_constraints_hold_to_round_off(violent):
    c, sol, _, P = violent
    Qmax = np.abs(sol.y[c.nv:c.nx]).max()
    worst = 0.0
    for j, names in H2_JUNCTIONS.items():
        total = sum(sol.y[c.state_names.index(nm)] for nm in names)
        worst = max(worst, np.abs(total).max())
        assert np.abs(total).max() <= 1e-12 * Qmax, j
    print(f"\njunction constraints: max |sum Q| = {worst:.1e} m3/s (flows up to {Qmax:.1e} m3/s)")
    # and eq. (26) keeps them: d/dt sum Q = 0 at every sample
    num = c.numeric(P)
    for k in range(0, sol.t.size, 50):
        xdot = num.rhs(sol.y[:c.nx, k], c.u0 if k == 0 else _u_at(c, sol, k))
        for names in H2_JUNCTIONS.values():
            s = sum(xdot[c.state_names.index(nm)] for nm in names)
            assert abs(s) <= 1e-9 * max(np.abs(xdot[c.nv:]).max(), 1e-12)


def _u_at(c, sol, k):
    strokes = violent_strokes(c)
    Z, Zd = strokes(sol.t[k])
    n = len(c.cylinders)
    u = c.make_u(I=1.0)
    u[:n], u[n:2 * n] = Z, Zd
    return u


def test_oil_mass_per_circuit_is_conserved(violent):
    c, sol, U, P = violent
    m = np.array([np.asarray(c.oil_mass(sol.y[:c.nx, k], U[:, k], P)).ravel()
                  for k in range(sol.t.size)])
    err = np.abs(m / m[0] - 1).max(axis=0)
    print(f"\noil mass relative drift per circuit A, B: {err[0]:.2e}, {err[1]:.2e} "
          f"(m = {m[0, 0]:.4f} kg)")
    assert np.all(err < 1e-9)


def test_accumulators_follow_the_adiabatic_law_of_the_oil_that_flowed_in(violent):
    c, sol, U, P = violent
    V0, p0, V_port, gamma = (P[c.param_index(f"accumulator.{k}")]
                             for k in ("V0", "p0", "V_port", "gamma"))
    rho_ref = P[c.param_index("oil.density")]
    from h2plant.hydraulics.fluid import fluid_state_function

    state = fluid_state_function()
    keys = ("density", "bulk_modulus", "air_fraction", "vapour_pressure", "viscosity")
    fl = [P[c.param_index(f"oil.{k}")] for k in keys] + [P[c.param_index("ambient.p_atm")]]
    for k_acc, name in enumerate(("p_acc_a", "p_acc_b")):
        p = sol.y[c.state_names.index(name)]
        assert p.min() > 1.1 * p0, "the run must keep the accumulators in their gas range"
        rho = np.array([float(state(pk, fl)[0]) for pk in p])
        m_acc0 = rho[0] * (V_port + V0 - V0 * (p0 / p[0]) ** (1 / gamma))
        m_acc = m_acc0 + rho_ref * sol.y[c.nx + k_acc]  # oil mass that flowed in (eq. 10)
        V_gas = V_port + V0 - m_acc / rho  # eq. (9): the rest of the accumulator is gas
        law = p * V_gas**gamma / (p0 * V0**gamma)  # eq. (12)
        print(f"\n{name}: {p.min() / 1e5:.2f} .. {p.max() / 1e5:.2f} bar, "
              f"max |p V_gas^gamma / C - 1| = {np.abs(law - 1).max():.2e}")
        assert np.abs(law - 1).max() < 1e-7


# -- roll / bounce / wrap ------------------------------------------------------------------
MODES = {"roll": (-1, 1, -1, 1), "bounce": (-1, -1, -1, -1), "wrap": (-1, 1, 1, -1)}
MODE_AMPLITUDE = 5e-3  # [m] per cylinder (-1 = compress)
MODE_FREQUENCY = 0.1  # [Hz] slow: the lines' oil mass (~66 kg at the piston) is negligible


@pytest.fixture(scope="module")
def mode_stiffness(h2):
    c = h2
    num = c.numeric()
    Z0 = c.u0[0]
    a, w = MODE_AMPLITUDE, 2 * math.pi * MODE_FREQUENCY
    T = 2 / MODE_FREQUENCY
    out = {}
    for mode, pattern in MODES.items():
        pat = np.array(pattern, dtype=float)
        base = c.make_u(I=1.0)

        def u_of(t, pat=pat, base=base):
            u = base.copy()
            u[:4] = Z0 + pat * a * math.sin(w * t)
            u[4:8] = pat * a * w * math.cos(w * t)
            return u

        sol = solve_ivp(lambda t, y: num.rhs(y, u_of(t)), (0, T), c.rest_state(), method="Radau",
                        jac=lambda t, y: num.jac(y, u_of(t)), rtol=1e-7, atol=10 * atol(c),
                        t_eval=np.linspace(0, T, 801))
        assert sol.status == 0
        F = np.array([np.asarray(c.force(sol.y[:, k], u_of(t), c.p0)).ravel()
                      for k, t in enumerate(sol.t)])
        F_mode = F @ (-pat) / 4  # generalised force resisting the mode
        d = a * np.sin(w * sol.t)
        dd = a * w * np.cos(w * sol.t)
        last = sol.t >= T / 2  # second cycle
        X = np.c_[d, dd, np.sign(dd), np.ones_like(d)][last]
        k, cdamp, fric, F0 = np.linalg.lstsq(X, F_mode[last], rcond=None)[0]
        dp_ab = sol.y[c.state_names.index("p_acc_b")] - sol.y[c.state_names.index("p_acc_a")]
        # quasi-static truth: equilibrium with the same oil at +-a (rest_state, same mass)
        Fqs = []
        for s in (1, -1):
            Z = Z0 + s * pat * a
            xs = c.rest_state(Z=Z, same_mass=True)
            Fqs.append(np.asarray(c.force(xs, c.make_u(Z=Z), c.p0)).ravel() @ (-pat) / 4)
        out[mode] = dict(k=k, c=cdamp, friction=fric, F0=F0, k_qs=(Fqs[0] - Fqs[1]) / (2 * a),
                         dp_ab=np.abs(dp_ab).max(), corr=np.corrcoef(d, dp_ab)[0, 1])
    return out


def test_roll_is_stiff_wrap_and_bounce_are_soft(h2, mode_stiffness):
    c = h2
    A_comp, A_reb, A_rod = c.netlist.components["cylinder"].numeric_areas()
    gamma, V0, p0 = (c.default(f"accumulator.{k}") for k in ("gamma", "V0", "p0"))
    p_s = c.default("circuit.p_static")
    kappa = gamma * p_s / (V0 * (p0 / p_s) ** (1 / gamma))  # gas stiffness [Pa/m3]
    estimate = {"roll": 2 * kappa * (A_comp + A_reb) ** 2, "bounce": 2 * kappa * A_rod**2,
                "wrap": 0.0}
    print("\nmode    k_dynamic [N/m]  k_quasi-static  k_analytic  damping [N s/m]  "
          "|p_B - p_A| [bar]")
    for mode, r in mode_stiffness.items():
        print(f"{mode:7s} {r['k']:15.1f} {r['k_qs']:15.1f} {estimate[mode]:11.1f} {r['c']:16.1f} "
              f"{r['dp_ab'] / 1e5:14.3f}")
    roll, bounce, wrap = (mode_stiffness[m] for m in ("roll", "bounce", "wrap"))
    # roll: the circuits' pressure difference follows the roll displacement (B compressed)
    assert roll["corr"] < -0.999 or roll["corr"] > 0.999
    dp_ab = 2 * kappa * 2 * (A_comp + A_reb) * MODE_AMPLITUDE  # both accumulators move
    assert roll["dp_ab"] == pytest.approx(dp_ab, rel=0.03)
    assert roll["k"] == pytest.approx(roll["k_qs"], rel=0.01)
    assert roll["k"] == pytest.approx(estimate["roll"], rel=0.02)
    assert bounce["k_qs"] == pytest.approx(estimate["bounce"], rel=0.02)
    assert bounce["k"] == pytest.approx(bounce["k_qs"], rel=0.1)
    assert abs(wrap["k_qs"]) < 1e-6 * roll["k_qs"]
    # at least 20x less stiffness in wrap and bounce than in roll
    assert abs(bounce["k"]) * 20 < roll["k"] and abs(wrap["k"]) * 20 < roll["k"]
    assert wrap["dp_ab"] < 1e-3 * roll["dp_ab"]


# -- vapour floor -------------------------------------------------------------------------------
STEP_SCHEDULE = [  # (duration [s], stroke rates per cylinder [m/s]) -- 1 m/s steps
    (0.04, (1, 1, 1, 1)), (0.08, (-1, -1, -1, -1)), (0.04, (1, 1, 1, 1)),
    (0.04, (1, -1, -1, 1)), (0.08, (-1, 1, 1, -1)), (0.04, (1, -1, -1, 1)),
]


def run_steps(c, I):
    num = c.numeric()
    n = len(c.cylinders)
    x, Z, t = c.rest_state(), np.full(n, c.u0[0]), 0.0
    base = c.make_u(I=I) if c.currents else c.u0
    p_min = np.inf
    for dur, rate in STEP_SCHEDULE:
        rate = np.array(rate, dtype=float)

        def u_of(tt, Zs=Z, rate=rate, ts=t):
            u = base.copy()
            u[:n], u[n:2 * n] = Zs + rate * (tt - ts), rate
            return u

        sol = solve_ivp(lambda tt, y: num.rhs(y, u_of(tt)), (t, t + dur), x, method="Radau",
                        jac=lambda tt, y: num.jac(y, u_of(tt)), rtol=RTOL, atol=atol(c),
                        dense_output=True)
        assert sol.status == 0, sol.message
        dense = sol.sol(np.linspace(t, t + dur, 2001))[:c.nv]
        p_min = min(p_min, sol.y[:c.nv].min(), dense.min())
        x, Z, t = sol.y[:, -1], Z + rate * dur, t + dur
    return p_min


@pytest.mark.parametrize("I", [0.3, 1.6])
def test_no_pressure_reaches_vapour_pressure_with_1_m_per_s_steps(h2, I):
    p_vap = h2.default("oil.vapour_pressure")
    p_min = run_steps(h2, I)
    print(f"\n{I} A: lowest pressure {p_min:.1f} Pa absolute, {p_min - p_vap:.1f} Pa above p_vap")
    assert p_min > p_vap
    assert p_min < 0.1 * h2.default("ambient.p_atm"), \
        "the steps must drive the chambers to cavitation"


# -- steady flow and damping --------------------------------------------------------------------
def test_steady_state_is_steady_and_more_current_damps_more(h2):
    c = h2
    scale = np.array([v.nominal for v in c.states])
    F_static = c.static_force()[0]
    forces = []
    for I in (0.3, 0.6, 1.0, 1.6):
        x, F = c.steady_state({"fl": 0.26}, I=I)
        u = c.make_u(Zdot={"fl": 0.26}, I=I)
        xdot = np.asarray(c.ode(x, u, c.p0)).ravel() / scale
        acc = [c.state_names.index(n) for n in ("p_acc_a", "p_acc_b")]
        others = np.delete(xdot, acc)
        assert np.max(np.abs(others)) < 1e-9 * np.max(np.abs(xdot[acc]))
        forces.append(F[0] - F_static)
    print("\nH2 damping force at +0.26 m/s for 0.3/0.6/1.0/1.6 A [N]:", np.round(forces))
    assert np.all(np.diff(np.abs(forces)) > 0) and forces[0] < 0


def test_reference_damper_force_velocity_is_in_its_documented_band(ref):
    c = ref
    F_static = c.static_force()[0]
    v = np.array([0.05, 0.1, 0.26, 0.52, 1.0])
    reb = np.array([-(c.steady_state(vi)[1][0] - F_static) for vi in v])
    comp = np.array([c.steady_state(-vi)[1][0] - F_static for vi in v])
    print("\nreference damper, v [m/s]:", v, "\n  rebound [N]:", np.round(reb),
          "\n  compression [N]:", np.round(comp))
    assert 1000 <= reb[2] <= 1600 and 400 <= comp[2] <= 700
    for F in (reb, comp):  # digressive: the secant slope F/v falls with speed
        assert np.all(np.diff(F) > 0) and np.all(np.diff(F / v) < 0)
    # steady state really is one: only the reservoir pressure moves
    x, _ = c.steady_state(0.26)
    xdot = np.asarray(c.ode(x, c.make_u(Zdot=0.26), c.p0)).ravel()
    chambers = [c.state_names.index(n) for n in ("p_reb_fl", "p_comp_fl")]
    assert np.max(np.abs(xdot[chambers])) < 1e-6 * abs(xdot[c.state_names.index("p_res_fl")])


def test_reference_damper_algebraic_flows_invert_the_folded_valves(ref):
    c = ref
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = c.rest_state() + rng.uniform(-30e5, 30e5, c.nx) * (rng.random(c.nx) < 0.7)
        x = np.maximum(x, 2e4)
        Q = np.asarray(c.branch_flows(x, c.u0, c.p0)).ravel()
        dp = np.asarray(c.branch_drops(Q, c.u0, c.p0)).ravel()
        P = dict(zip(c.node_names, np.asarray(c.node_pressures(x, c.u0, c.p0)).ravel(),
                     strict=True))
        for b, d in zip(c.netlist.branches, dp, strict=True):
            assert d == pytest.approx(P[b.a] - P[b.c], rel=1e-12, abs=1e-6)


# -- generic assembly: linked junctions ------------------------------------------------------------
def test_linked_junctions_follow_the_weighted_laplacian():
    c = load_circuit(DATA / "linked_junctions.toml")
    assert c.junction_names == ["j1", "j2"]
    rng = np.random.default_rng(11)
    x = c.rest_state()
    x[:c.nv] += rng.uniform(-3e5, 3e5, c.nv)
    x[c.nv:] = rng.uniform(-1e-3, 1e-3, c.nx - c.nv)
    # make the flows satisfy eq. (25): into j1 Q_v1 + Q_v2 = Q_j1j2, out of j2 Q_v3 + Q_v4 = Q_j1j2
    idx = {n: i for i, n in enumerate(c.state_names)}
    x[idx["Q_j1j2"]] = x[idx["Q_v1"]] + x[idx["Q_v2"]]
    x[idx["Q_v4"]] = x[idx["Q_j1j2"]] - x[idx["Q_v3"]]
    u = c.u0
    xdot = np.asarray(c.ode(x, u, c.p0)).ravel()
    # eq. (25) differentiated: the constraints stay satisfied
    tol = 1e-12 * np.abs(xdot).max()
    assert abs(xdot[idx["Q_v1"]] + xdot[idx["Q_v2"]] - xdot[idx["Q_j1j2"]]) < tol
    assert abs(xdot[idx["Q_j1j2"]] - xdot[idx["Q_v3"]] - xdot[idx["Q_v4"]]) < tol
    # junction pressures against an independent numpy solve of eq. (24)-(26)
    pJ = np.asarray(c.junction_pressures(x, u, c.p0)).ravel()
    nb = len(c.netlist.branches)
    Qb = np.asarray(c.branch_flows(x, u, c.p0)).ravel()
    dp = np.asarray(c.branch_drops(Qb, u, c.p0)).ravel()
    rho = c.default("oil.density")
    L = []  # inertances in series add (eq. 17, 23)
    for b in c.netlist.branches:
        L.append(sum(e.component.values["length"] * rho
                     / (math.pi * e.component.values["bore"] ** 2 / 4)
                     for e in b.elements if e.component.kind == "line"))
    pV = dict(zip(c.volume_nodes, x[:c.nv], strict=True))
    # unknowns p_j1, p_j2: sum over branches of N Qdot = 0
    M, r = np.zeros((2, 2)), np.zeros(2)
    jn = {"j1": 0, "j2": 1}
    for i, b in enumerate(c.netlist.branches[:nb]):
        for n, N in ((b.a, -1), (b.c, 1)):
            if n in jn:
                # Qdot_b = (p_a - p_c - dp)/L
                for m, Nm in ((b.a, 1), (b.c, -1)):
                    if m in jn:
                        M[jn[n], jn[m]] += N * Nm / L[i]
                    else:
                        r[jn[n]] -= N * Nm * pV[m] / L[i]
                r[jn[n]] += N * dp[i] / L[i]
    np.testing.assert_allclose(pJ, np.linalg.solve(M, r), rtol=1e-12)
    # eq. (23): every flow state obeys Qdot = (p_from - p_to - dp_folded) / L_sum
    P = dict(zip(c.node_names, np.asarray(c.node_pressures(x, u, c.p0)).ravel(), strict=True))
    for i, b in enumerate(c.netlist.branches):
        expected = (P[b.a] - P[b.c] - dp[i]) / L[i]
        assert xdot[idx[f"Q_{b.name}"]] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_series_folding_adds_the_drops(h2):
    c = h2
    Q = np.linspace(-2.5e-3, 2.5e-3, 101)
    k = c.branch_names.index("reb_rl")  # valve group on I_valve_3 + chamber line
    I = np.linspace(0.3, 1.6, 8)  # I_valve_1..8 all different
    u = c.make_u(I=I)
    Qs = np.zeros((len(c.branch_names), Q.size))
    Qs[k] = Q
    folded = np.asarray(c.branch_drops(Qs, u, c.p0))[k]
    parts = c.component_drop("valve_group", Q, I=I[2]) + c.component_drop("chamber_line", Q)
    np.testing.assert_allclose(folded, parts, rtol=1e-14, atol=1e-9)


def test_plot_valves_writes_figures(tmp_path):
    from h2plant.cli import main

    assert main(["plot-valves", "--out", str(tmp_path), "--points", "9"]) == 0
    for name in ("valve_group.png", "force_velocity.png", "valve_group.csv", "force_velocity.csv"):
        assert (tmp_path / name).stat().st_size > 200


@pytest.mark.parametrize("name", ["h2", "ref"])
def test_rhs_is_finite_at_any_trial_pressure(name, h2, ref):
    """A solver's trial stages may put pressures anywhere, even below the vapour pressure or
    negative: the right-hand side and its Jacobian stay finite there (no NaN, no overflow), so a
    stiff solver can reject the step instead of failing."""
    c = h2 if name == "h2" else ref
    n = len(c.volume_nodes)
    u = c.make_u(Zdot=[0.5, -0.5, 0.3, -0.3])
    for p in (500.0, 0.0, -1e5, -1e9, 1e9):
        x = c.rest_state()
        x[:n] = p
        assert np.all(np.isfinite(np.asarray(c.ode(x, u, c.p0)))), p
        assert np.all(np.isfinite(np.asarray(c.ode_jacobian(x, u, c.p0)))), p
