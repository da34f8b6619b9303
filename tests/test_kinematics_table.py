"""The tabulated five-link kinematics against the exact loop closure, and the car built on them
against the car built on the closure (the reference formulation)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from h2plant.vehicle import CORNERS, car, load_car_data
from h2plant.vehicle.corner import CornerKinematics
from h2plant.vehicle.kinematics_table import (
    RACK_RANGE,
    TRAVEL_RANGE,
    KinematicsTable,
    table_accuracy,
)

#: Largest differences accepted against the exact closure in the working range (travel within
#: +-0.12 m, past every stop; rack within its +-0.08 m): m and rad for the coordinates, m/m
#: and rad/m for the velocity maps. Measured: travel tables 4e-14 / 2e-12 / 1e-11, the steered
#: corners' tables over travel and rack 3e-9, 2e-9 (B_u), 1e-7 (B_s), 2e-8 (Om_t), 1.2e-6 (Om_s).
BOUNDS_1D = {"v": 1e-12, "B_u": 1e-10, "Om_t": 1e-10}
BOUNDS_2D = {"v": 1e-8, "B_u": 1e-8, "B_s": 5e-7, "Om_t": 1e-7, "Om_s": 5e-6}


@pytest.fixture(scope="module")
def tables():
    d = load_car_data()
    kin = CornerKinematics()
    out = {}
    for c in ("fl", "rr"):
        corner = d.corners[c]
        guess = kin.fit_guess(corner, d.max_rack_travel)
        out[c] = KinematicsTable(kin, corner, guess, rack=False)
    corner = d.corners["fl"]
    out["fl_rack"] = KinematicsTable(kin, corner, kin.fit_guess(corner, d.max_rack_travel),
                                     rack=True)
    return out


def test_tables_reproduce_the_exact_closure(tables):
    for key in ("fl", "rr"):
        acc = table_accuracy(tables[key], points=80, seed=1)
        for k, bound in BOUNDS_1D.items():
            assert acc[k] <= bound, f"{key} {k}: {acc[k]:.1e} > {bound:.0e}"
    acc = table_accuracy(tables["fl_rack"], points=120, seed=2)
    for k, bound in BOUNDS_2D.items():
        assert acc[k] <= bound, f"fl over travel and rack, {k}: {acc[k]:.1e} > {bound:.0e}"


def test_second_derivatives_are_the_exact_acceleration_bias(tables):
    """rho_tt, rho_ts, rho_ss of the table against the exact closure's (the velocity maps'
    acceleration bias at unit rates, implicit function theorem)."""
    tab = tables["fl_rack"]
    kin = tab.exact.kin
    m10 = kin.loop.velocity_maps(ca.DM.ones(1), ca.DM.zeros(1))
    m01 = kin.loop.velocity_maps(ca.DM.zeros(1), ca.DM.ones(1))
    c_v = ca.Function("c_v", [kin.v, kin.z, kin.s, kin.geom], [m10.c_v, m01.c_v])
    geom = tab.corner.flat()
    rng = np.random.default_rng(4)
    for _ in range(20):
        t, s = rng.uniform(-0.1, 0.1), rng.uniform(-0.06, 0.06)
        v, _, _, v_ts, _ = tab.exact.solve([t], [s], mixed=True)
        v_tt, v_ss = (np.array(a).ravel() for a in c_v(v[0], geom[2] + t, s, geom))
        k = tab.evaluate(t, s)
        # relative to the size of the curvatures (about 7-30 1/m here)
        assert np.abs(k["rho_tt"][:2] - v_tt[:2]).max() < 1e-6 * np.abs(v_tt[:2]).max()
        assert np.abs(k["rho_ts"][:2] - v_ts[0, :2]).max() < 1e-5 * np.abs(v_ts[0, :2]).max()
        assert np.abs(k["rho_ss"][:2] - v_ss[:2]).max() < 1e-5 * np.abs(v_ss[:2]).max()


def test_pieces_join_with_continuous_value_and_slope(tables):
    """At every piece boundary the two neighbouring pieces give the same value and first
    derivatives to rounding (1e-12; before the pieces matched slopes, 1e-11 to 1e-9: the
    equilibrium solve at rest did not converge on a boundary)."""
    for key, tab in tables.items():
        ta = tab.t_axis
        s = 0.013 if tab.rack else 0.0
        for k in range(1, ta.pieces):
            b = ta.lo + k * ta.width
            lo, hi = tab.evaluate(np.nextafter(b, -1.0), s), tab.evaluate(b, s)
            for name in ("rho", "rho_t", "rho_s", "ang", "Om_t", "Om_s"):
                assert np.abs(lo[name] - hi[name]).max() <= 1e-12 * (1 + np.abs(hi[name]).max()), \
                    f"{key}: {name} jumps at travel {b:+.2f} m"
        if tab.rack:
            sa = tab.s_axis
            for k in range(1, sa.pieces):
                b = sa.lo + k * sa.width
                lo, hi = tab.evaluate(0.021, np.nextafter(b, -1.0)), tab.evaluate(0.021, b)
                for name in ("rho", "rho_t", "rho_s", "ang", "Om_t", "Om_s"):
                    assert np.abs(lo[name] - hi[name]).max() <= 1e-12 * (
                        1 + np.abs(hi[name]).max()), f"{name} jumps at rack {b:+.3f} m"


def test_velocities_are_the_time_derivatives_of_the_positions(tables):
    """The tabulated kinematics are a motion in their own right: rho_t, rho_s are the
    derivatives of rho, and Om_t, Om_s the angular velocity of R (vee(dR/dx R^T)), by central
    differences of the table itself."""
    tab = tables["fl_rack"]
    h = 1e-6
    for t, s in ((0.031, -0.022), (-0.07, 0.05)):
        k = tab.evaluate(t, s)
        R = k["R"]
        for name, dt, ds in (("t", h, 0.0), ("s", 0.0, h)):
            p, m = tab.evaluate(t + dt, s + ds), tab.evaluate(t - dt, s - ds)
            drho = (p["rho"] - m["rho"]) / (2 * h)
            assert np.abs(drho - k[f"rho_{name}"]).max() < 1e-8
            dR = (p["R"] - m["R"]) / (2 * h)
            W = dR @ R.T
            om = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
            assert np.abs(om - k[f"Om_{name}"]).max() < 1e-7


def test_beyond_the_box_the_table_continues_linearly_and_never_fails(tables):
    tab = tables["fl_rack"]
    lo, hi = TRAVEL_RANGE
    edge = tab.evaluate(hi, 0.0)
    out = tab.evaluate(hi + 0.05, 0.0)
    assert np.allclose(out["rho"], edge["rho"] + 0.05 * edge["rho_t"], atol=1e-15)
    assert np.allclose(out["rho_t"], edge["rho_t"], atol=1e-15)
    assert np.abs(out["rho_tt"]).max() == 0.0
    # far outside, infinite or NaN: finite piece indices (no out-of-table read), no exception
    for t, s in ((-1e300, 1e300), (np.inf, -np.inf), (np.nan, 0.0), (0.0, np.nan),
                 (lo - 1.0, RACK_RANGE[1] + 1.0)):
        tab.evaluate(t, s)


@pytest.fixture(scope="module", params=["poster", "road"])
def two_cars(request):
    rig = request.param
    return car(rig, arb=True, kinematics="closure"), car(rig, arb=True, kinematics="table")


def test_car_on_tables_equals_car_on_the_closure(two_cars):
    """The same ODE, outputs, mass matrix and energy from both formulations at random states
    (on the road: the rack steered, the tyres over the bump's slopes and the height table)."""
    ref, tab = two_cars
    rtol = 1e-11 if ref.rig == "poster" else 5e-8
    n = ref.n_coords
    p = ref.p0.copy()
    u = ref.u0.copy()
    if ref.rig == "road":
        names = ref.p_names
        p[names.index("road.bump_height")] = 0.1
        p[names.index("road.bump_start")] = 0.5
        heights = [k for k in names if k.startswith("road.table_h[")]
        p[[names.index(k) for k in heights]] = 0.01 * np.sin(np.arange(len(heights)))
    xe = ref.equilibrium(p=p) if ref.rig == "poster" else ref.equilibrium()
    rng = np.random.default_rng(7)
    ref_y = ref.reference(xe)
    for _ in range(12):
        x = xe.copy()
        x[:n] += rng.normal(0, 0.03, n)
        x[n : 2 * n] = rng.normal(0, 0.5, n)
        if ref.rig == "road":
            x[0] = rng.uniform(0.0, 3.0)  # over the bump and the table
            x[n] += 10.0
            x[2 * n + 4] = rng.uniform(-0.07, 0.07)  # rack travel
            x[2 * n + 5] = rng.normal(0, 0.1)
        for f in ("ode", "mass_matrix"):
            a = np.array(getattr(ref, f)(x, u, p))
            b = np.array(getattr(tab, f)(x, u, p))
            assert np.abs(a - b).max() <= rtol * np.abs(a).max(), f
        a = np.array(ref.y(x, u, p, ref_y)).ravel()
        b = np.array(tab.y(x, u, p, ref_y)).ravel()
        scale = np.array([max(abs(v), o.nominal) for v, o in zip(a, ref.outputs)])
        assert np.abs((a - b) / scale).max() <= 10 * rtol
        Ea = float(sum(ref.energy(x, u, p)))
        Eb = float(sum(tab.energy(x, u, p)))
        assert abs(Ea - Eb) <= rtol * abs(Ea)


def test_strokes_of_the_invariants_equal_the_dynamics_strokes(two_cars):
    ref, tab = two_cars
    x = tab.equilibrium()
    n = tab.n_coords
    x[n - 4 : n] += [0.03, -0.02, 0.05, -0.06]
    y = np.array(tab.corner_outputs(x, tab.u0, tab.p0))[:, 0]
    assert np.allclose(np.array(tab.strokes(x, tab.p0)).ravel(), y, rtol=0, atol=1e-15)
    assert np.allclose(np.array(ref.strokes(x, ref.p0)).ravel(), y, rtol=0, atol=1e-10)
    assert len(y) == len(CORNERS)
