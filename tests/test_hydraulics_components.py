"""Hydraulic components against independent truths (hand formulas written here in numpy).

Lines: Hagen-Poiseuille and Blasius. Orifice, check valve, blow-off: their forward laws.
Tables: knots, C1, monotone, inverse round trip. Fluid: K_eff from a hand derivative.
Accumulator: the adiabatic law and eq. (14). Cylinder: eq. (2)-(8).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from h2plant.hydraulics.fluid import FLUID_NAMES, fluid_state_function
from h2plant.hydraulics.resistances import (
    line_drop,
    orifice_coefficients,
    orifice_drop,
    orifice_flow,
    two_sided_drop,
    two_sided_flow,
)
from h2plant.hydraulics.tables import MonotoneCubic
from h2plant.hydraulics.volumes import volume_node_function

L_PER_MIN = 1e-3 / 60


def fluid_vector(c):
    return np.array([c.default(f"oil.{k}") for k in
                     ("density", "bulk_modulus", "air_fraction", "vapour_pressure", "viscosity")]
                    + [c.default("ambient.p_atm")])


def sx_fn(expr_builder, nin=1):
    xs = [ca.SX.sym(f"a{i}") for i in range(nin)]
    e = expr_builder(*xs)
    return ca.Function("f", xs, [e, ca.jacobian(e, ca.vertcat(*xs))])


# -- lines, eq. (16)-(17) -------------------------------------------------------------------------
def test_line_is_hagen_poiseuille_at_low_reynolds_and_blasius_at_high(h2):
    d, l = h2.default("chamber_line.bore"), h2.default("chamber_line.length")
    rho, nu = h2.default("oil.density"), h2.default("oil.viscosity")
    Re_lo, Re_hi = h2.default("chamber_line.Re_laminar"), h2.default("chamber_line.Re_turbulent")
    A = math.pi * d**2 / 4

    def reynolds(Q):
        return 4 * np.abs(Q) / (math.pi * d * nu)

    Q = np.linspace(-1, 1, 41) * Re_lo * math.pi * d * nu / 4 * 0.999  # Re < Re_laminar
    dp = h2.component_drop("chamber_line", Q)
    hagen_poiseuille = 128 * (rho * nu) * l * Q / (math.pi * d**4)
    np.testing.assert_allclose(dp, hagen_poiseuille, rtol=1e-13, atol=1e-9)

    Q = np.concatenate([-np.geomspace(3e-3, 1.01 * Re_hi * math.pi * d * nu / 4, 20),
                        np.geomspace(1.01 * Re_hi * math.pi * d * nu / 4, 3e-3, 20)])
    assert reynolds(Q).min() > Re_hi
    v = Q / A
    blasius = 0.3164 * reynolds(Q) ** -0.25 * (l / d) * rho * v * np.abs(v) / 2
    np.testing.assert_allclose(h2.component_drop("chamber_line", Q), blasius, rtol=1e-12)

    # The blend is monotone (and smooth) across the transition.
    Q = np.linspace(0.8, 1.2 * Re_hi / Re_lo, 4001) * Re_lo * math.pi * d * nu / 4
    assert np.all(np.diff(h2.component_drop("chamber_line", Q)) > 0)


def test_line_drop_derivative_at_zero_flow_is_the_laminar_resistance():
    f = sx_fn(lambda Q: line_drop(Q, 0.01, 1.5, 860.0, 12e-6, 2000.0, 4000.0))
    _, dpdq = f(0.0)
    assert float(dpdq) == pytest.approx(128 * 860 * 12e-6 * 1.5 / (math.pi * 0.01**4), rel=1e-14)


def test_line_inertance_is_l_rho_over_A(h2):
    # Qdot = (p_from - p_to - dp)/L_h: at zero flow the sensitivity to p_from is 1/L_h.
    x = h2.rest_state()
    J = np.asarray(h2.ode_jacobian(x, h2.u0, h2.p0))
    i_Q, i_p = h2.state_names.index("Q_acc_a1"), h2.state_names.index("p_acc_a")
    d, l = h2.default("accumulator_line.bore"), h2.default("accumulator_line.length")
    rho = h2.default("oil.density")
    # dQdot/dp_acc = -1/L_h (+ the junction pressure's share, eq. 26)
    L_acc = l * rho / (math.pi * d**2 / 4)
    d_ch = h2.default("chamber_line.bore")
    L_ch = h2.default("chamber_line.length") * rho / (math.pi * d_ch**2 / 4)
    w_acc = (1 / L_acc) / (1 / L_acc + 2 / L_ch)
    assert J[i_Q, i_p] == pytest.approx(-(1 - w_acc) / L_acc, rel=1e-12)


# -- orifice, check valve, blow-off ---------------------------------------------------------------
def test_orifice_inverse_round_trip_and_limits():
    A, Cd, Re_c, rho, nu = 27e-6, 0.7, 12.0, 860.0, 12e-6
    c, Q_tr = (float(v) for v in orifice_coefficients(A, Cd, Re_c, rho, nu))
    assert c == pytest.approx(rho / (2 * Cd**2 * A**2))
    d_h = math.sqrt(4 * A / math.pi)
    assert Q_tr * d_h / (A * nu) == pytest.approx(Re_c)  # Reynolds number at Q_tr
    drop = sx_fn(lambda Q: orifice_drop(Q, c, Q_tr))
    flow = sx_fn(lambda dp: orifice_flow(dp, c, Q_tr))
    Q = np.concatenate([-np.geomspace(1e-2, 1e-10, 50), [0.0], np.geomspace(1e-10, 1e-2, 50)])
    dp = np.array(drop(Q[None, :])[0]).ravel()
    back = np.array(flow(dp[None, :])[0]).ravel()
    np.testing.assert_allclose(back, Q, rtol=1e-13, atol=1e-22)
    big = Q[np.abs(Q) > 1e3 * Q_tr]
    np.testing.assert_allclose(np.array(drop(big[None, :])[0]).ravel(), c * big * np.abs(big),
                               rtol=1e-6)
    assert float(drop(0.0)[1]) == pytest.approx(c * Q_tr)  # laminar slope at Q = 0


def test_check_valve_law_matches_its_forward_characteristic(h2):
    G = h2.default("check_in.leakage_conductance")
    p_c = h2.default("check_in.cracking_pressure")
    Q_o, dp_o = h2.default("check_in.open_flow"), h2.default("check_in.open_pressure_drop")
    k = (Q_o - G * dp_o) / (dp_o - p_c) ** 2
    drop = sx_fn(lambda Q: two_sided_drop(Q, G, p_c, k, 0.0, 0.0))
    Qc = G * p_c
    Q = np.concatenate([np.linspace(-1e-3, Qc, 50), Qc + np.geomspace(1e-14, 3e-3, 50)])
    dp, slope = (np.array(v).ravel() for v in drop(Q[None, :]))
    # independent truth: forward form Q = G dp + k <dp - p_c>^2, closed in reverse (leakage)
    np.testing.assert_allclose(G * dp + k * np.maximum(dp - p_c, 0) ** 2, Q, rtol=1e-12,
                               atol=1e-20)
    assert float(drop(Q_o)[0]) == pytest.approx(dp_o, rel=1e-12)  # the data point
    # C1 at the cracking joint: slope 1/G on both sides
    s_lo = float(drop(Qc * (1 - 1e-12))[1])
    s_hi = float(drop(Qc * (1 + 1e-12))[1])
    assert s_lo == pytest.approx(1 / G, rel=1e-12)
    assert s_hi == pytest.approx(1 / G, rel=1e-6)
    assert np.all(np.diff(dp) > 0) and np.all(slope > 0)


def test_two_sided_law_is_the_parallel_combination_and_inverts_exactly():
    G, p_f, k_f, p_r, k_r = 4e-11, 8.6e5, 8e-18, 0.5e5, 1e-15
    drop = sx_fn(lambda Q: two_sided_drop(Q, G, p_f, k_f, p_r, k_r))
    flow = sx_fn(lambda dp: two_sided_flow(dp, G, p_f, k_f, p_r, k_r))
    dp = np.linspace(-60e5, 60e5, 2001)
    Q = G * dp + k_f * np.maximum(dp - p_f, 0) ** 2 - k_r * np.maximum(-dp - p_r, 0) ** 2
    np.testing.assert_allclose(np.array(flow(dp[None, :])[0]).ravel(), Q, rtol=1e-14, atol=1e-22)
    np.testing.assert_allclose(np.array(drop(Q[None, :])[0]).ravel(), dp, rtol=1e-11, atol=1e-3)


# -- tables ---------------------------------------------------------------------------------------
def test_monotone_cubic_interpolates_is_c1_monotone_and_inverts(ref):
    base = ref.netlist.components["base_valve"].table
    x, y = base.x, base.y
    q = ca.SX.sym("q")
    fwd = ca.Function("f", [q], [base.eval(q), ca.jacobian(base.eval(q), q)])
    d = ca.SX.sym("d")
    inv = ca.Function("g", [d], [base.inverse(d), ca.jacobian(base.inverse(d), d)])
    val, _ = fwd(x[None, :])
    np.testing.assert_array_equal(np.array(val).ravel(), y)  # knots reproduced exactly
    eps = 1e-9 * (x[-1] - x[0])
    left = np.array(fwd((x - eps)[None, :])[1]).ravel()
    right = np.array(fwd((x + eps)[None, :])[1]).ravel()
    np.testing.assert_allclose(left, right, rtol=1e-5)  # C1 at every knot
    Q = np.linspace(2 * x[0], 2 * x[-1], 40001)  # includes the linear extensions
    dp = np.array(fwd(Q[None, :])[0]).ravel()
    assert np.all(np.diff(dp) > 0)
    back, dback = (np.array(v).ravel() for v in inv(dp[None, :]))
    assert np.max(np.abs(back - Q)) <= 1e-12 * np.max(np.abs(Q))
    np.testing.assert_allclose(dback * np.array(fwd(Q[None, :])[1]).ravel(), 1.0, rtol=1e-9)
    outside = Q > x[-1]
    np.testing.assert_allclose(np.diff(dp[outside]) / np.diff(Q[outside]), base.m[-1], rtol=1e-8)


def test_fritsch_carlson_does_not_overshoot_a_step():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    y = np.array([0.0, 0.01, 0.02, 1.0, 1.01, 1.02])  # a natural cubic spline overshoots here
    t = MonotoneCubic(x, y)
    xs = np.linspace(0, 5, 5001)
    ys = t(xs)
    assert np.all(np.diff(ys) >= 0)
    assert ys.min() >= 0 and ys.max() <= 1.02


# -- CES valve and valve group --------------------------------------------------------------------
def test_more_current_more_drop_at_equal_flow(h2):
    Q = np.concatenate([-np.geomspace(3e-3, 1e-6, 20), np.geomspace(1e-6, 3e-3, 20)])
    currents = np.linspace(0.3, 1.6, 14)
    dp = np.array([h2.component_drop("valve_group", Q, I=I) for I in currents])
    assert np.all(np.diff(np.abs(dp), axis=0) > 0), "drop must grow with current at every flow"
    ces = h2.netlist.components["ces"]
    np.testing.assert_allclose(ces.area_table(ces.area_table.x), ces.area_table.y)
    assert np.all(np.diff(ces.area_table.y) < 0)


def ces_bleed_reference(h2, I):
    """The CES low-speed resistance R_b(I) [Pa s/m3] (0 without a bleed table)."""
    ces = h2.netlist.components["ces"]
    return 0.0 if ces.bleed_table is None else float(ces.bleed_table(np.array([I]))[0])


def ces_drop_reference(h2, Q, I):
    """CES drop written out independently: low-speed resistance R_b(I) combined with the orifice
    (``q sqrt(c^2 q^2 + (c Q_tr)^2 + R_b^2)``) up to the pilot pressure, then a slope that
    falls linearly (in flow) from that law's slope to ``blowoff_slope`` over ``w Q1``."""
    ces = h2.netlist.components["ces"]
    A = h2.default("ces.area_scale") * float(ces.area_table(np.array([I]))[0])
    rho, nu = h2.default("oil.density"), h2.default("oil.viscosity")
    Cd, Re_c = h2.default("ces.discharge_coefficient"), h2.default("ces.critical_reynolds")
    c = rho / (2 * Cd**2 * A**2)
    Q_tr = Re_c * nu * A / math.sqrt(4 * A / math.pi)
    p_bo = h2.default("ces.blowoff_scale") * float(ces.blowoff_table(np.array([I]))[0])
    s2, w = h2.default("ces.blowoff_slope"), h2.default("ces.blowoff_width")
    R_b = ces_bleed_reference(h2, I)

    def orifice(q):
        return q * math.sqrt((c * q) ** 2 + (c * Q_tr) ** 2 + R_b**2)

    lo, hi = 0.0, 1.0
    for _ in range(200):  # Q1: orifice drop = p_bo, by bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if orifice(mid) < p_bo else (lo, mid)
    Q1 = 0.5 * (lo + hi)
    h = 1e-7 * Q1
    s1 = (orifice(Q1 + h) - orifice(Q1 - h)) / (2 * h)
    dQ = w * Q1

    def one(q):
        a = abs(q)
        if a <= Q1:
            return orifice(q)
        x = a - Q1
        if x <= dQ:  # integral of the linearly falling slope
            d = p_bo + s1 * x + (s2 - s1) * x * x / (2 * dQ)
        else:
            d = p_bo + 0.5 * (s1 + s2) * dQ + s2 * (x - dQ)
        return math.copysign(d, q)

    return np.array([one(q) for q in np.atleast_1d(Q)])


def test_ces_blowoff_is_digressive_monotone_c1_and_inverts(h2):
    from h2plant.hydraulics.resistances import blowoff_drop, blowoff_flow

    rho = h2.default("oil.density")
    c, Q_tr = rho / (2 * 0.7**2 * (20e-6) ** 2), 2e-6
    p_bo, s2, w = 6e5, 2e8, 0.3
    drop = sx_fn(lambda Q: blowoff_drop(Q, c, Q_tr, p_bo, s2, w))
    flow = sx_fn(lambda dp: blowoff_flow(dp, c, Q_tr, p_bo, s2, w))
    q = ca.SX.sym("q")
    slope = ca.Function("s", [q], [ca.jacobian(blowoff_drop(q, c, Q_tr, p_bo, s2, w), q)])
    Q = np.linspace(-4e-3, 4e-3, 4001)
    dp = np.array([float(drop(v)[0]) for v in Q])
    assert np.all(np.diff(dp) > 0)
    np.testing.assert_allclose(dp, -dp[::-1], rtol=1e-12, atol=1e-9)  # odd
    back = np.array([float(flow(v)[0]) for v in dp])
    np.testing.assert_allclose(back, Q, rtol=1e-10, atol=1e-15)
    # C1 at the blow-off flow and at the end of the transition; slope s2 beyond
    Q1 = float(orifice_flow(p_bo, c, Q_tr))
    for qj in (Q1, Q1 * (1 + w)):
        left, right = float(slope(qj * (1 - 1e-9))), float(slope(qj * (1 + 1e-9)))
        assert left == pytest.approx(right, rel=1e-6)
    assert float(slope(3 * Q1)) == pytest.approx(s2, rel=1e-12)
    assert float(slope(0.5 * Q1)) > s2  # digressive: steeper before the pilot opens


def test_valve_group_is_check_pair_plus_ces_and_c1_through_zero(h2):
    G = h2.default("check_in.leakage_conductance") + h2.default("check_out.leakage_conductance")
    Q = np.linspace(-2e-3, 2e-3, 801)
    I = 1.0
    group = h2.component_drop("valve_group", Q, I=I)
    # independent: parallel check pair (forward form inverted by bisection) + CES orifice
    ces = h2.netlist.components["ces"]
    A = h2.default("ces.area_scale") * float(ces.area_table(np.array([I]))[0])
    rho, nu = h2.default("oil.density"), h2.default("oil.viscosity")
    Cd, Re_c = h2.default("ces.discharge_coefficient"), h2.default("ces.critical_reynolds")
    c = rho / (2 * Cd**2 * A**2)
    Q_tr = Re_c * nu * A / math.sqrt(4 * A / math.pi)

    def k_of(name):
        g = h2.default(f"{name}.leakage_conductance")
        dp_open = h2.default(f"{name}.open_pressure_drop")
        return ((h2.default(f"{name}.open_flow") - g * dp_open)
                / (dp_open - h2.default(f"{name}.cracking_pressure")) ** 2)

    p_f, p_r = h2.default("check_in.cracking_pressure"), h2.default("check_out.cracking_pressure")
    k_f, k_r = k_of("check_in"), k_of("check_out")

    def pair_flow(dp):
        return G * dp + k_f * max(dp - p_f, 0) ** 2 - k_r * max(-dp - p_r, 0) ** 2

    def pair_drop(q):
        lo, hi = -1e8, 1e8
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if pair_flow(mid) < q else (lo, mid)
        return 0.5 * (lo + hi)

    expected = np.array([pair_drop(q) for q in Q]) + ces_drop_reference(h2, Q, I)
    np.testing.assert_allclose(group, expected, rtol=1e-9, atol=1e-6)
    # C1 through Q = 0: left and right slopes from AD agree
    comp = h2.netlist.components["valve_group"]
    fdrop = comp.drop_function()
    theta = [h2.p0[h2.param_index(n)] for n in comp.theta_names]
    q = ca.SX.sym("q")
    slope = ca.Function("s", [q], [ca.jacobian(fdrop(q, I, theta, fluid_vector(h2)), q)])
    s0, sm, sp = (float(slope(v)) for v in (0.0, -1e-12, 1e-12))
    s_ces = math.sqrt((c * Q_tr) ** 2 + ces_bleed_reference(h2, I) ** 2)
    assert sm == pytest.approx(sp, rel=1e-9) and s0 == pytest.approx(1 / G + s_ces, rel=1e-6)


# -- fluid ----------------------------------------------------------------------------------------
def test_effective_bulk_modulus_from_ad_matches_hand_derivative(h2):
    fl = fluid_vector(h2)
    rho_0, K, x_air, p_vap, _, p_atm = fl
    state = fluid_state_function()
    v_l0 = 1 / rho_0
    v_g0 = v_l0 * x_air / (1 - x_air)
    for p in (p_vap + 100.0, 2e3, 1e5, 5e5, 2e6, 1e7):
        rho, drho = (float(v) for v in state(p, fl))
        v = v_l0 * math.exp(-(p - p_atm) / K) + v_g0 * (p_atm - p_vap) / (p - p_vap)
        dv = -v_l0 / K * math.exp(-(p - p_atm) / K) - v_g0 * (p_atm - p_vap) / (p - p_vap) ** 2
        assert rho == pytest.approx(1 / v, rel=1e-12)
        assert rho / drho == pytest.approx(-v / dv, rel=1e-10)  # K_eff = -v/(dv/dp)
    # no air: K_eff is exactly K_oil; near p_vap the compliance blows up like 1/(p - p_vap)
    rho, drho = (float(v) for v in state(3e6, [rho_0, K, 1e-12, p_vap, 1e-5, p_atm]))
    assert rho / drho == pytest.approx(K, rel=1e-8)
    rho, drho = (float(v) for v in state(p_vap + 10.0, fl))
    assert rho / drho == pytest.approx(10.0, rel=0.05) and rho < 0.05 * rho_0


# -- accumulator, eq. (9)-(14) --------------------------------------------------------------------
def test_accumulator_adiabatic_law_and_eq14(h2):
    acc = h2.netlist.components["accumulator"]
    theta = np.array([acc.values[s.key] for s in acc.PARAMS])
    V0, p0, V_port, gamma = theta
    gas = acc.gas_function()
    p = np.geomspace(1.1 * p0, 50 * p0, 200)
    Vg = np.array(gas(p[None, :], theta)).ravel()
    np.testing.assert_allclose(p * Vg**gamma / (p0 * V0**gamma), 1.0, rtol=1e-10)
    below = np.geomspace(1e3, 0.9 * p0, 50)
    np.testing.assert_allclose(np.array(gas(below[None, :], theta)).ravel(), V0, rtol=1e-12)
    # eq. (14) with incompressible, air-free oil: dp/dt = gamma p^(1+1/gamma) Q / C^(1/gamma).
    # Oil of bulk modulus K adds two first-order terms, here written by hand: the oil in the
    # accumulator (V_oil) is compressed too, and rho(p) > rho_ref. At K = 1e10 Pa they take
    # 2.0e-3 off eq. (14) at 4 p0 on the calibrated data (p0 = 15 bar, V0 = 1.5 L: 1.4e-3
    # compliance, 5.9e-4 density; it was under 2e-3 at the former 11 bar, 0.85 L), so the node
    # is checked against eq. (14) with them (to 2e-15, measured) and against eq. (14) itself at
    # K = 1e13 Pa, where they are 2.0e-6.
    node = volume_node_function()
    vol = acc.volume_function()
    Q = 1e-4
    C = p0 * V0**gamma
    for K, x_air in ((1e10, 1e-6), (1e13, 1e-9)):
        rho_0, p_vap, p_atm = 860.0, 1e3, 1.01325e5
        stiff_oil = [rho_0, K, x_air, p_vap, 1e-5, p_atm]
        v_l0 = 1 / rho_0
        v_g0 = v_l0 * x_air / (1 - x_air)
        for pk in (1.2 * p0, 2 * p0, 4 * p0):
            V, dVdp = vol(pk, theta)
            pdot = float(node(pk, Q, V, dVdp, 0.0, stiff_oil))
            eq14 = gamma * pk ** (1 + 1 / gamma) * Q / C ** (1 / gamma)
            # specific volume v(p) of oil + entrained air and -v/(dv/dp) = K_eff, as in
            # test_effective_bulk_modulus_from_ad_matches_hand_derivative
            v = v_l0 * math.exp(-(pk - p_atm) / K) + v_g0 * (p_atm - p_vap) / (pk - p_vap)
            dv = (-v_l0 / K * math.exp(-(pk - p_atm) / K)
                  - v_g0 * (p_atm - p_vap) / (pk - p_vap) ** 2)
            V_gas = V0 * (p0 / pk) ** (1 / gamma)
            V_oil = V_port + V0 - V_gas
            assert float(V) == pytest.approx(V_oil, rel=1e-10)
            exact = eq14 * (v * rho_0) / (1 + gamma * pk * V_oil / ((-v / dv) * V_gas))
            assert pdot == pytest.approx(exact, rel=1e-12)
            if K > 1e12:
                assert pdot == pytest.approx(eq14, rel=1e-5)


# -- cylinder, eq. (2)-(8) ------------------------------------------------------------------------
def test_cylinder_volumes_rates_and_force(h2):
    cyl = h2.netlist.components["cylinder"]
    t = cyl.values
    theta = np.array([t[s.key] for s in cyl.PARAMS])
    A_comp, A_reb, A_rod = cyl.numeric_areas()
    assert A_comp == pytest.approx(math.pi * 0.05**2 / 4)
    assert A_rod == pytest.approx(math.pi * 0.025**2 / 4)
    geom = cyl.geometry_function()
    Z, Zdot = 0.05, 0.7
    V_reb, dV_reb, V_comp, dV_comp = (float(v) for v in geom(Z, Zdot, theta))
    eq2 = (t["l_reb0"] + t["stroke"] - Z) * A_reb + t["dead_volume_reb"]
    eq3 = (t["l_comp0"] - (t["stroke"] - Z)) * A_comp + t["dead_volume_comp"]
    assert V_reb == pytest.approx(eq2, rel=1e-14)
    assert V_comp == pytest.approx(eq3, rel=1e-14)
    assert dV_reb == pytest.approx(-Zdot * A_reb, rel=1e-14)  # eq. (4)
    assert dV_comp == pytest.approx(Zdot * A_comp, rel=1e-14)  # eq. (5)
    F = cyl.force_function()
    fl = fluid_vector(h2)
    p_atm = fl[FLUID_NAMES.index("p_atm")]
    eq8 = A_comp * 1e6 - A_reb * 3e6 - A_rod * p_atm
    assert float(F(3e6, 1e6, theta, fl)) == pytest.approx(eq8)
    rod_force = A_rod * (h2.default("circuit.p_static") - p_atm)
    np.testing.assert_allclose(h2.static_force(), rod_force, rtol=1e-13)


def test_softplus_against_log1p_exp_and_its_clamped_tail():
    """softplus(y, k) = log(1 + exp(k y)) / k (numpy's logaddexp as the independent formula)
    over the range where the tail is a normal double, with its derivative 1 / (1 + exp(-k y));
    beyond |k y| = 700 (where exp would underflow through libm's slow path) the smooth max is
    exact to the last bit on the positive side, and a positive normal 9.9e-305 / k on the
    negative side, with finite derivatives everywhere."""
    from h2plant.hydraulics.smooth import SOFTPLUS_TAIL_MAX, smooth_floor, softplus

    y = ca.SX.sym("y")
    for k in (1.0, 250.0):
        f = ca.Function("sp", [y], [softplus(y, k), ca.gradient(softplus(y, k), y)])
        for v in np.r_[np.linspace(-690, 690, 139) / k, 0.0]:
            val, der = (float(a) for a in f(v))
            assert val == pytest.approx(np.logaddexp(0.0, k * v) / k, rel=1e-14, abs=1e-300)
            assert der == pytest.approx(1.0 / (1.0 + np.exp(-k * v)), rel=1e-13, abs=1e-300)
        for v in (1e3, 1e6, 3.7e9):
            val, der = (float(a) for a in f(v / k))
            assert val == v / k and der == 1.0
        for v in (-1e3, -1e6, -3.7e9):
            val, der = (float(a) for a in f(v / k))
            assert val == pytest.approx(np.exp(-SOFTPLUS_TAIL_MAX) / k, rel=1e-14)
            assert val >= np.finfo(float).tiny and der == 0.0  # normal, not subnormal
    # a pressure floor at 1 Pa scale: the pressure itself, to the bit, at 3 MPa
    x = ca.SX.sym("x")
    fl = ca.Function("fl", [x], [smooth_floor(x, 1.0)])
    assert float(fl(3e6)) == 3e6 and float(fl(2.5)) == pytest.approx(np.logaddexp(0, 2.5))
