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


def _piece_poly(tab, piece, field):
    """The monomial coefficients c[i, j] of one field of one piece (xi, eta in [0, 1])."""
    from h2plant.vehicle.kinematics_table import FIELDS

    return tab.coef[piece, FIELDS.index(field)]


def test_pieces_join_with_continuous_value_and_slope(tables):
    """Where two pieces meet, their polynomials take the same value and first derivatives to
    rounding (1e-12; before the pieces matched slopes, 1e-11 to 1e-9: the equilibrium solve at
    rest did not converge on a boundary). Compared on the pieces' own coefficients, at the
    shared end: xi = 1 of the lower piece against xi = 0 of the upper one, along the whole
    edge (eta on a grid)."""
    from h2plant.vehicle.kinematics_table import FIELDS

    eta = np.linspace(0.0, 1.0, 7)
    for key, tab in tables.items():
        ta, sa = tab.t_axis, tab.s_axis
        ns = sa.pieces if sa else 1
        for field in FIELDS:
            for i in range(ta.pieces - 1):
                for j in range(ns):
                    lo, hi = (_piece_poly(tab, i * ns + j, field),
                              _piece_poly(tab, (i + 1) * ns + j, field))
                    nt1, ns1 = lo.shape
                    pe = eta[:, None] ** np.arange(ns1)  # (eta, j)
                    d_xi = np.arange(nt1)[:, None]
                    # value and d/dxi (scaled by the same width) at the shared edge
                    v_lo, v_hi = pe @ lo.sum(0), pe @ hi[0]
                    s_lo, s_hi = pe @ (d_xi * lo).sum(0), pe @ hi[1]
                    scale = 1.0 + np.abs(v_hi).max()
                    assert np.abs(v_lo - v_hi).max() <= 1e-12 * scale, (key, field, i, j)
                    assert np.abs(s_lo - s_hi).max() <= 1e-12 * scale, (key, field, i, j)
            if sa:  # the edges across the rack
                for i in range(ta.pieces):
                    for j in range(ns - 1):
                        lo, hi = (_piece_poly(tab, i * ns + j, field),
                                  _piece_poly(tab, i * ns + j + 1, field))
                        nt1, ns1 = lo.shape
                        px = eta[:, None] ** np.arange(nt1)
                        d_eta = np.arange(ns1)[None, :]
                        v_lo, v_hi = px @ lo.sum(1), px @ hi[:, 0]
                        s_lo, s_hi = px @ (d_eta * lo).sum(1), px @ hi[:, 1]
                        scale = 1.0 + np.abs(v_hi).max()
                        assert np.abs(v_lo - v_hi).max() <= 1e-12 * scale, (key, field, i, j)
                        assert np.abs(s_lo - s_hi).max() <= 1e-12 * scale, (key, field, i, j)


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


def test_beyond_the_box_the_table_continues_linearly(tables):
    """Out of the box in one coordinate the table is its first-order Taylor continuation from
    the edge: values, first derivatives (the cross term included) exact for it, the second
    derivative across the edge 0."""
    tab = tables["fl_rack"]
    hi = TRAVEL_RANGE[1]
    s_in = 0.021
    edge = tab.evaluate(hi, s_in)
    out = tab.evaluate(hi + 0.05, s_in)
    assert np.abs(out["rho"] - (edge["rho"] + 0.05 * edge["rho_t"])).max() < 1e-14
    assert np.abs(out["rho_t"] - edge["rho_t"]).max() < 1e-14
    assert np.abs(out["rho_s"] - (edge["rho_s"] + 0.05 * edge["rho_ts"])).max() < 1e-14
    assert np.abs(out["rho_tt"]).max() == 0.0
    # the derivatives outside are the derivatives of the values outside
    h = 1e-6
    for t, s in ((hi + 0.03, s_in), (0.013, RACK_RANGE[1] + 0.02)):
        k = tab.evaluate(t, s)
        for name, dt, ds in (("t", h, 0.0), ("s", 0.0, h)):
            up, dn = tab.evaluate(t + dt, s + ds), tab.evaluate(t - dt, s - ds)
            d = (up["rho"] - dn["rho"]) / (2 * h)
            assert np.abs(d - k[f"rho_{name}"]).max() < 1e-8, (t, s, name)


def test_generated_table_never_reads_outside_its_table(tables, tmp_path):
    """The piece's coefficients are a raw pointer offset in the generated C: for NaN, infinite
    and huge inputs the offset must stay inside the table however the compiler treats NaN
    (C99, gnu89 with CasADi's pre-C99 fmin/fmax, -ffast-math). Compiled with AddressSanitizer
    where gcc has it; every run must exit 0."""
    import shutil
    import subprocess

    cc = shutil.which("gcc")
    if cc is None:
        pytest.fail("gcc is needed (ci/install.sh installs it)")
    f = tables["fl_rack"].function()
    cg = ca.CodeGenerator("tab.c", {"with_header": True})
    cg.add(f)
    cg.generate(str(tmp_path) + "/")
    name = f.name()
    (tmp_path / "drv.c").write_text(f"""
#include <math.h>
#include <stdio.h>
#include <float.h>
#include "tab.h"
int main(void) {{
  const double vals[] = {{NAN, INFINITY, -INFINITY, 1e300, -1e300, DBL_MAX, -DBL_MAX, 0.3, -0.3}};
  double t, s, out[{f.nnz_out(0)}], w[{f.sz_w()}];
  const double *arg[{f.sz_arg()}]; double *res[{f.sz_res()}];
  long long iw[{max(1, f.sz_iw())}]; int i, j; double acc = 0;
  for (i = 0; i < 9; ++i) for (j = 0; j < 9; ++j) {{
    t = vals[i]; s = vals[j]; arg[0] = &t; arg[1] = &s; res[0] = out;
    if ({name}(arg, res, iw, w, 0)) return 2;
    acc += out[0] == out[0] ? 0 : 1;
  }}
  printf("%g\\n", acc);
  return 0;
}}""")
    asan = subprocess.run([cc, "-fsanitize=address", "-x", "c", "-", "-o", str(tmp_path / "a")],
                          input="int main(void){return 0;}", capture_output=True,
                          text=True).returncode == 0
    for flags in (["-std=c99", "-O1"], ["-std=gnu89", "-O1"], ["-std=c99", "-O1", "-ffast-math"]):
        exe = tmp_path / "drv"
        cmd = [cc, *flags, *(["-fsanitize=address", "-g"] if asan else []), "-I", str(tmp_path),
               str(tmp_path / "tab.c"), str(tmp_path / "drv.c"), "-lm", "-o", str(exe)]
        subprocess.run(cmd, check=True, capture_output=True)
        r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, (flags, r.returncode, r.stderr[-2000:])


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
