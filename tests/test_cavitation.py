"""Cavitation that integrates: the regularised discrete vapour cavity of the volume nodes.

The case of issue 12: 50 mm of pure roll at 1 m/s at the cylinders of ``kinetic_h2``, then hold.
Before the cavity law, Radau and BDF (exact Jacobian) stopped at t = 56 ms and LSODA returned
-5e9 Pa. Checked here:

- the cavity law itself: exactly 0 above ``p_vap + CAVITY_BAND``, C2 there (one-sided finite
  differences of the first and second derivative agree), strictly decreasing below, C1 and
  linear below ``p_vap + CAVITY_S_MIN``, finite at any trial pressure;
- the roll integrates with Radau and BDF, both drive accumulator A into its cavity, keep every
  pressure above ``p_vap`` (so >= 0), and agree with each other;
- oil mass through the cavity, against the flows: each sub-circuit's mass is constant, and the
  oil mass of accumulator A (gas, oil and cavity) changes by exactly ``rho_ref`` times the
  integrated flow of its two lines (a quadrature integrated alongside the ODE).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from h2plant.hydraulics import load_circuit
from h2plant.hydraulics.fluid import FLUID_NAMES
from h2plant.hydraulics.volumes import (
    CAVITY_BAND,
    CAVITY_S_MIN,
    CAVITY_VOLUME_SCALE,
    cavity_volume,
    volume_mass_function,
)

RTOL = 1e-5
ROLL = np.array([-1.0, 1.0, -1.0, 1.0])  # fl fr rl rr, -1 = compress: pure roll
AMPLITUDE = 0.05  # [m] per cylinder
RATE = 1.0  # [m/s]
T_END = 0.07  # [s]: the roll ends at 50 ms, the old model failed at 56 ms


@pytest.fixture(scope="module")
def h2():
    return load_circuit("kinetic_h2")


def pv(c, name):
    return float(c.p0[c.param_index(name)])


def fluid_vector(c):
    keys = {"rho_0": "oil.density", "K_oil": "oil.bulk_modulus", "x_air": "oil.air_fraction",
            "p_vap": "oil.vapour_pressure", "nu": "oil.viscosity", "p_atm": "ambient.p_atm"}
    return [pv(c, keys[k]) for k in FLUID_NAMES]


# -- the cavity law -------------------------------------------------------------------------
def _vcav(c, p):
    import casadi as ca

    ps = ca.SX.sym("p")
    f = ca.Function("v", [ps], [cavity_volume(ps, ca.DM(fluid_vector(c)))])
    return np.array([float(f(v)) for v in np.atleast_1d(p)])


def test_cavity_law_is_zero_above_the_band_and_c2_at_its_edge(h2):
    p_vap = pv(h2, "oil.vapour_pressure")
    edge = p_vap + CAVITY_BAND
    assert np.all(_vcav(h2, [edge, edge + 1.0, 2e5, 3e7]) == 0.0)
    # analytic inside the band
    s = np.array([50.0, 250.0, 500.0, 900.0])
    exact = CAVITY_VOLUME_SCALE * (CAVITY_BAND / s - 1.0) ** 3
    assert np.allclose(_vcav(h2, p_vap + s), exact, rtol=1e-12)
    # C2 at the edge: value, slope and curvature from just inside tend to 0
    d = 1e-2
    v = _vcav(h2, [edge - 2 * d, edge - d, edge])
    slope, curv = (v[1] - v[0]) / d, (v[0] - 2 * v[1] + v[2]) / d**2
    assert abs(slope) < 1e-12 and abs(curv) < 1e-12  # analytic: 3e-13 and 6e-13 at 1 cm of Pa


def test_cavity_law_is_decreasing_c1_and_finite_everywhere(h2):
    p_vap = pv(h2, "oil.vapour_pressure")
    p = np.concatenate([[-1e9, -1e5, 0.0], p_vap + np.linspace(-5, CAVITY_BAND, 400)])
    v = _vcav(h2, p)
    assert np.all(np.isfinite(v))
    assert np.all(np.diff(v) < 0)
    # C1 at p_vap + s_min: the slopes on either side agree
    d = 1e-4
    a = _vcav(h2, p_vap + CAVITY_S_MIN + np.array([-2 * d, -d, d, 2 * d]))
    left, right = (a[1] - a[0]) / d, (a[3] - a[2]) / d
    assert right == pytest.approx(left, rel=1e-4)
    # the cavity that would take the pressure down to p_vap + s_min is unreachable (97 m3)
    assert _vcav(h2, [p_vap + CAVITY_S_MIN])[0] > 50.0


# -- the roll that used to stop the solvers --------------------------------------------------
def roll_run(c, method):
    num = c.numeric()
    n = len(c.cylinders)
    Z0 = c.u0[:n].copy()
    base = c.make_u(I=1.0)
    t_roll = AMPLITUDE / RATE
    iq = [c.state_names.index(k) for k in ("Q_acc_a1", "Q_acc_a2")]

    def u_of(t):
        u = base.copy()
        u[:n] = Z0 + ROLL * RATE * min(t, t_roll)
        u[n:2 * n] = ROLL * RATE * (t < t_roll)
        return u

    def rhs(t, y):
        return np.append(num.rhs(y[:-1], u_of(t)), y[iq[0]] + y[iq[1]])

    def jac(t, y):
        J = np.zeros((c.nx + 1, c.nx + 1))
        J[:c.nx, :c.nx] = num.jac(y[:-1], u_of(t))
        J[c.nx, iq] = 1.0
        return J

    nominal = np.array([v.nominal for v in c.states])
    y0 = np.append(c.rest_state(), 0.0)
    sol = solve_ivp(rhs, (0.0, T_END), y0, method=method, jac=jac, rtol=RTOL,
                    atol=np.append(RTOL * nominal, 1e-14),
                    t_eval=np.linspace(0.0, T_END, 241))
    U = np.array([u_of(t) for t in sol.t]).T
    return sol, U


@pytest.fixture(scope="module", params=["Radau", "BDF"])
def roll(request, h2):
    sol, U = roll_run(h2, request.param)
    return request.param, sol, U


@pytest.fixture(scope="module")
def roll_ends():
    return {}


def test_roll_into_cavitation_integrates_above_vapour_pressure(h2, roll, roll_ends):
    method, sol, _ = roll
    c = h2
    assert sol.status == 0, f"{method}: {sol.message}"
    p = sol.y[:c._nv]
    p_vap = pv(c, "oil.vapour_pressure")
    i_acc = c.state_names.index("p_acc_a")
    print(f"\n{method}: {sol.nfev} f, {sol.njev} J, {sol.nlu} LU; lowest pressure "
          f"{p.min():.0f} Pa (p_vap {p_vap:.0f} Pa), p_acc_a min {p[i_acc].min():.0f} Pa")
    assert np.all(np.isfinite(sol.y))
    assert p.min() > p_vap  # hence >= 0
    # the run is in the cavity: accumulator A inside the band
    assert p[i_acc].min() < p_vap + CAVITY_BAND
    roll_ends[method] = sol.y[:c.nx, -1]
    if len(roll_ends) == 2:  # Radau and BDF agree (pressures to 1 % of the highest)
        a, b = roll_ends["Radau"], roll_ends["BDF"]
        scale = np.abs(a[:c._nv]).max()
        assert np.abs(a[:c._nv] - b[:c._nv]).max() < 1e-2 * scale


def test_oil_mass_is_conserved_through_the_cavity(h2, roll):
    method, sol, U = roll
    c = h2
    m = np.array([np.asarray(c.oil_mass(sol.y[:c.nx, k], U[:, k], c.p0)).ravel()
                  for k in range(sol.t.size)])
    drift = np.abs(m / m[0] - 1.0).max(axis=0)
    # accumulator A: its oil mass from its pressure against the oil its lines brought in
    acc = c.netlist.components["accumulator"]
    fvol = acc.volume_function()
    theta = [acc.values[s.key] for s in acc.PARAMS]
    fmass = volume_mass_function()
    fl = fluid_vector(c)
    rho_ref = pv(c, "oil.density")
    i_acc = c.state_names.index("p_acc_a")
    m_acc = np.array([float(fmass(pk, float(fvol(pk, theta)[0]), fl)) for pk in sol.y[i_acc]])
    from_flows = m_acc[0] + rho_ref * sol.y[-1]
    err = np.abs(m_acc - from_flows).max()
    swing = np.abs(m_acc - m_acc[0]).max()
    p_vap = pv(c, "oil.vapour_pressure")
    cav = _vcav(c, sol.y[i_acc])
    print(f"\n{method}: circuit oil mass drift A {drift[0]:.1e}, B {drift[1]:.1e}; accumulator A "
          f"oil swing {swing * 1e3:.1f} g, |m(p) - m0 - rho_ref int Q| <= {err * 1e6:.2f} mg; "
          f"largest cavity {cav.max() * 1e6:.1f} cm3")
    assert cav.max() > 1e-6  # a cavity of more than 1 cm3 opened and the mass still balances
    assert np.all(sol.y[i_acc] > p_vap)
    assert np.all(drift < 20 * RTOL)
    # a mass law without the cavity would miss rho_ref V_cav (7 g here): the balance holds to 5 %
    # of that (the integrator's tolerance: Radau 15-28 mg, BDF 97-179 mg, the spread being
    # scipy's step sequence under round-off-level changes of the Jacobian, with the same f)
    assert err < 0.05 * rho_ref * cav.max()
