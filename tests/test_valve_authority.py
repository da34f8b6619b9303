"""The CES current has authority at body-motion speeds, through the valve's own law.

- simulated: a 1 Hz sine of stroke (one corner; roll mode), Radau with the exact Jacobian; the
  damping force at 1.6 A is at least twice that at 0.3 A at 0.02, 0.05 and 0.1 m/s peak
  velocity (independent of ``benchmarks/valve_authority.py``: here the force is the mode's
  generalised force fitted over the second period, F = k d + F_damp(v));
- the valve-group and CES characteristics are strictly monotone in flow and in current, C1,
  their low-speed slope is the tabulated R_b(I), and the CES law has an exact inverse.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from h2plant.hydraulics.fluid import FLUID_NAMES

FREQ = 1.0  # [Hz]
PATTERNS = {"single": (1, 0, 0, 0), "roll": (1, -1, 1, -1)}  # +1 = extend
SPEEDS = (0.02, 0.05, 0.1)  # [m/s] peak stroke velocity
LOW, HIGH = 0.3, 1.6  # [A]


def fl_damping(c, num, v, I, pattern):
    """FL damping force amplitude [N]: over the 2nd period, fit F_fl - F_static against the
    stroke d and the velocity's sign-preserving odd part (least squares of F = k d + F_v(t)),
    and return the mean |F - k d| in the 10 % of samples nearest each velocity peak."""
    w = 2 * math.pi * FREQ
    a = v / w
    pat = np.asarray(pattern, dtype=float)
    base = c.make_u(I=I)
    Z0 = base[:4].copy()

    def u_of(t):
        u = base.copy()
        u[:4] = Z0 + pat * a * math.sin(w * t)
        u[4:8] = pat * a * w * math.cos(w * t)
        return u

    T = 2 / FREQ
    t_eval = np.linspace(1 / FREQ, T, 401)
    sol = solve_ivp(lambda t, y: num.rhs(y, u_of(t)), (0, T), c.rest_state(), method="Radau",
                    jac=lambda t, y: num.jac(y, u_of(t)), rtol=1e-7,
                    atol=1e-7 * np.array([s.nominal for s in c.states]), t_eval=t_eval,
                    max_step=0.01)
    assert sol.status == 0, sol.message
    F_static = c.static_force()[0]
    F = np.array([float(np.asarray(c.force(sol.y[:, k], u_of(t), c.p0)).ravel()[0])
                  for k, t in enumerate(sol.t)]) - F_static
    d = a * np.sin(w * sol.t)
    dd = a * w * np.cos(w * sol.t)
    # the spring part is in phase with d, the damping with dd: remove k d (fit on d, dd, 1)
    k = np.linalg.lstsq(np.c_[d, dd, np.ones_like(d)], F, rcond=None)[0][0]
    Fd = F - k * d
    near = np.abs(dd) >= 0.99 * v
    return float(np.mean(np.abs(Fd[near])))


@pytest.fixture(scope="module")
def authority(h2):
    num = h2.numeric()
    return {(m, v): (fl_damping(h2, num, v, LOW, p), fl_damping(h2, num, v, HIGH, p))
            for m, p in PATTERNS.items() for v in SPEEDS}


@pytest.mark.parametrize("mode", list(PATTERNS))
def test_current_doubles_the_force_at_body_motion_speeds(authority, mode):
    for v in SPEEDS:
        lo, hi = authority[mode, v]
        print(f"\n{mode} {v} m/s: {lo:.0f} N at {LOW} A, {hi:.0f} N at {HIGH} A, ratio "
              f"{hi / lo:.2f}")
        assert lo > 0 and hi >= 2.0 * lo


def test_roll_and_single_corner_agree(authority):
    for v in SPEEDS:
        for i in range(2):
            assert authority["roll", v][i] == pytest.approx(authority["single", v][i], rel=0.1)


# -- the characteristic itself ------------------------------------------------------------------
FLOWS = np.concatenate([-np.logspace(-9, -2.3, 300)[::-1], [0.0], np.logspace(-9, -2.3, 300)])
CURRENTS = np.linspace(0.3, 1.6, 27)


@pytest.mark.parametrize("component", ["valve_group", "ces"])
def test_characteristic_is_monotone_in_flow_and_in_current(h2, component):
    D = np.array([ces_drop(h2, FLOWS, I) if component == "ces"
                  else h2.component_drop("valve_group", FLOWS, I=I) for I in CURRENTS])
    assert np.all(np.diff(D, axis=1) > 0), "not strictly increasing in flow"
    more = np.diff(D, axis=0) * np.sign(FLOWS)[None, :]
    assert np.all(more[:, FLOWS != 0] > 0), "|dp| does not grow with current at every flow"
    assert np.all(D[:, FLOWS == 0] == 0)


def _ces_functions(h2):
    ces = h2.netlist.components["ces"]
    Q, dp, I = ca.SX.sym("Q"), ca.SX.sym("dp"), ca.SX.sym("I")
    theta = ca.DM([h2.default(n) for n in ces.theta_names])
    fluid = ca.DM([h2.default(f"oil.{k}") for k in
                   ("density", "bulk_modulus", "air_fraction", "vapour_pressure", "viscosity")]
                  + [h2.default("ambient.p_atm")])
    assert fluid.numel() == len(FLUID_NAMES)
    (atom,) = ces.atoms(I, theta, fluid)
    drop = ca.Function("d", [Q, I], [atom.drop(Q)])
    flow = ca.Function("f", [dp, I], [atom.flow(dp)])
    slope = ca.Function("s", [Q, I], [ca.jacobian(atom.drop(Q), Q)])
    return ces, drop, flow, slope


def ces_drop(h2, Q, I):
    _, drop, _, _ = _ces_functions(h2)
    return np.array([float(drop(q, I)) for q in Q])


def test_ces_low_speed_slope_is_the_tabulated_resistance(h2):
    ces, _, _, slope = _ces_functions(h2)
    assert ces.bleed_table is not None
    for I, R in zip(ces.bleed_table.x, ces.bleed_table.y, strict=True):
        s0 = float(slope(0.0, I))
        # R_b plus the orifice's tiny laminar slope c Q_tr (Re_crit = 12)
        assert s0 == pytest.approx(R, rel=1e-3)
        assert s0 >= R
    s_lo, s_hi = float(slope(0.0, LOW)), float(slope(0.0, HIGH))
    assert s_hi > 10 * s_lo  # the current sets the low-speed damping over a decade


def test_ces_inverse_round_trip_and_c1(h2):
    _, drop, flow, slope = _ces_functions(h2)
    Q = np.concatenate([-np.logspace(-8, -2, 60)[::-1], [0.0], np.logspace(-8, -2, 60)])
    for I in (0.3, 0.7, 1.0, 1.37, 1.6):
        for q in Q:
            d = float(drop(q, I))
            assert float(flow(d, I)) == pytest.approx(q, rel=1e-10, abs=1e-16)
        # C1: the slope is continuous (no jump between neighbouring fine samples)
        q = np.linspace(-3e-3, 3e-3, 6001)
        s = np.array([float(slope(x, I)) for x in q])
        assert np.all(s > 0)
        assert np.max(np.abs(np.diff(s))) < 0.02 * np.max(s)


def test_bleed_table_inverse_round_trip(h2):
    tab = h2.netlist.components["ces"].bleed_table
    I = ca.SX.sym("I")
    fwd = ca.Function("f", [I], [tab.eval(I)])
    y = ca.SX.sym("y")
    inv = ca.Function("g", [y], [tab.inverse(y)])
    for Iq in np.linspace(0.1, 1.8, 35):
        assert float(inv(fwd(Iq))) == pytest.approx(Iq, rel=1e-12, abs=1e-12)
