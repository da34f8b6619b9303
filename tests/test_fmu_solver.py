"""C-level checks of c_src/dense_lu.c and c_src/rosenbrock.c through a small compiled harness."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np
import pytest

C_SRC = Path(__file__).resolve().parents[1] / "c_src"

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "dense_lu.h"
#include "rosenbrock.h"

static double lam = -1.0;          /* y' = lam y, or the Prothero-Robinson problem below */
static int prothero = 0;           /* y' = lam (y - cos t) - sin t with t as a state */
static int drop = 0;               /* prothero, lam(t) falling smoothly from lam to -1 at t = 1 */
static double lam_at(double t)
{
    return drop ? -1.0 + (lam + 1.0) / (1.0 + exp(40.0 * (t - 1.0))) : lam;
}
static int nonauto = 0;            /* 1, 2: the same with t from RosSetTime (2: df/dt = 0) */
static int equalise = 0;           /* x0' = lam (x1 - x0) + sin t, x1' = lam (x0 - x1) - sin t:
                                      J's rows sum to zero (t from RosSetTime, df/dt = 0) */
static double t_now = 0.0;         /* time set by set_time */
static long nf = 0;

static void set_time(void *c, double t) { (void)c; t_now = t; }
static int ft_exact(void *c, const double *x, const double *f, double *ft) {
    (void)c; (void)x; (void)f; ft[0] = lam * sin(t_now) - cos(t_now); return 0;
}

static int rotation = 0;           /* x' = -y, y' = x: the radius is an invariant */
static int proj_mode = 0;          /* 1: project onto the unit circle, 2: a failing projection */
static long nproj = 0;
static int project(void *c, double t, double *x) {
    double r = hypot(x[0], x[1]);
    (void)c; (void)t; nproj++;
    if (proj_mode == 2) return 1;
    x[0] /= r; x[1] /= r;
    return 0;
}

static int rhs(void *c, const double *x, double *f) {
    (void)c; nf++;
    if (rotation) { f[0] = -x[1]; f[1] = x[0]; return 0; }
    if (equalise) {
        f[0] = lam * (x[1] - x[0]) + sin(t_now); f[1] = lam * (x[0] - x[1]) - sin(t_now);
        return 0;
    }
    if (prothero) {
        const double l = lam_at(x[1]);
        f[0] = l * (x[0] - cos(x[1])) - sin(x[1]); f[1] = 1.0;
    }
    else if (nonauto) f[0] = lam * (x[0] - cos(t_now)) - sin(t_now);
    else f[0] = lam * x[0];
    return 0;
}
static int jac(void *c, const double *x, double *J) {
    (void)c;
    if (rotation) { J[0] = 0.0; J[1] = 1.0; J[2] = -1.0; J[3] = 0.0; return 0; }
    if (equalise) { J[0] = -lam; J[1] = lam; J[2] = lam; J[3] = -lam; return 0; }
    if (prothero) { /* column-major: J = [[lam, lam sin t - cos t], [0, 0]] */
        const double l = lam_at(x[1]); /* J[2] without dlam/dt: a W-method's approximation */
        J[0] = l; J[1] = 0.0; J[2] = l * sin(x[1]) - cos(x[1]); J[3] = 0.0;
    } else {
        J[0] = lam;
    }
    return 0;
}

int main(int argc, char **argv) {
    const char *what = argc > 1 ? argv[1] : "lu";
    if (!strcmp(what, "lu")) {          /* random systems, with pivoting, against x */
        double worst = 0.0; int trial; srand(7);
        for (trial = 0; trial < 3000; ++trial) {
            int n = 1 + rand() % 30, i, j;
            double *A = malloc(8 * n * n), *LU = malloc(8 * n * n);
            double *x = malloc(8 * n), *b = malloc(8 * n);
            int *piv = malloc(sizeof(int) * n);
            for (i = 0; i < n * n; ++i) A[i] = LU[i] = rand() / (double)RAND_MAX - 0.5;
            for (i = 0; i < n; ++i) x[i] = rand() / (double)RAND_MAX - 0.5;
            for (i = 0; i < n; ++i) {
                b[i] = 0;
                for (j = 0; j < n; ++j) b[i] += A[j * n + i] * x[j];
            }
            if (lu_factor(n, LU, piv) == 0) {
                double e = 0.0, s = 0.0;
                lu_solve(n, LU, piv, b);
                for (i = 0; i < n; ++i) { e = fmax(e, fabs(b[i] - x[i])); s = fmax(s, fabs(x[i])); }
                if (e / s > worst && e / s < 1e300) worst = e / s;
            }
            free(A); free(LU); free(x); free(b); free(piv);
        }
        { double S[4] = {1, 2, 2, 4}; int p[2]; printf("singular=%d\n", lu_factor(2, S, p)); }
        { /* A = [[1, 2, 0], [2, 1, 3], [4, 1, 1]] (column-major below), x = (1, 2, 3):
             interchanges in the first two columns with distinct multipliers */
            double A[9] = {1, 2, 4,  2, 1, 1,  0, 3, 1}, b[3] = {5, 13, 9}; int p[3];
            lu_factor(3, A, p); lu_solve(3, A, p, b);
            printf("pivot_err=%.3g\n", fabs(b[0] - 1) + fabs(b[1] - 2) + fabs(b[2] - 3));
        }
        printf("lu_worst=%.3g\n", worst);
        return 0;
    }
    if (!strcmp(what, "rotation")) {  /* rotation <method> <h_fixed> <t1> <project 0/1/2> */
        RosCoeffs co; RosWork w; RosMemory mem; RosStats st; RosOptions opt;
        double atol[2] = {1e-8, 1e-8}, x[2] = {1.0, 0.0};
        double *d; int *iv, rc; char msg[256];
        rotation = 1; proj_mode = atoi(argv[5]);
        if (ros_coeffs(ros_tableau(atoi(argv[2])), &co) != 0) return 3;
        co.explicit_mode = ros_method_explicit(atoi(argv[2]));
        d = calloc(ros_work_doubles(2), sizeof(double)); iv = calloc(ros_work_ints(2), sizeof(int));
        ros_work_bind(&w, 2, d, iv);
        memset(&mem, 0, sizeof(mem)); memset(&st, 0, sizeof(st)); memset(&opt, 0, sizeof(opt));
        opt.rtol = 1e-4; opt.atol = atol; opt.h_max = 1e9; opt.h_fixed = atof(argv[3]);
        opt.jac_reuse = 1;
        if (proj_mode) opt.project = project;
        rc = ros_integrate(&co, &w, &mem, &st, &opt, rhs, jac, NULL, 0.0, atof(argv[4]), x, msg,
                           sizeof msg);
        printf("rc=%d x=%.17g y=%.17g r=%.17g steps=%ld projections=%ld rejected=%ld\n", rc,
               x[0], x[1], hypot(x[0], x[1]), st.steps, nproj, st.rejected);
        if (rc) printf("message: %s\n", msg);
        free(d); free(iv);
        return 0;
    }
    {
        int method = atoi(argv[2]);
        double h = atof(argv[3]), t1 = atof(argv[4]);
        RosCoeffs co; RosWork w; RosMemory mem; RosStats st; RosOptions opt;
        double atol[2] = {1e-10, 1e-10}, x[2], xmin[2] = {-INFINITY, -INFINITY};
        int n = 1, rc;
        double *d; int *iv; char msg[256];
        lam = atof(argv[5]);
        drop = !strcmp(what, "prothero_drop");
        prothero = drop || !strcmp(what, "prothero");
        equalise = !strcmp(what, "equalise");
        nonauto = !strcmp(what, "nonauto") ? 1 : !strcmp(what, "nonauto0") || equalise ? 2 : 0;
        if (prothero || equalise) n = 2;
        if (ros_coeffs(ros_tableau(method), &co) != 0) return 3;
        co.explicit_mode = ros_method_explicit(method);
        d = calloc(ros_work_doubles(n), sizeof(double)); iv = calloc(ros_work_ints(n), sizeof(int));
        ros_work_bind(&w, n, d, iv);
        memset(&mem, 0, sizeof(mem)); memset(&st, 0, sizeof(st)); memset(&opt, 0, sizeof(opt));
        opt.rtol = 1e-6; opt.atol = atol; opt.h_max = 1e9; opt.h_fixed = h; opt.jac_reuse = 1;
        x[0] = equalise ? 0.0 : 1.0; x[1] = 0.0;
        if (nonauto) { opt.set_time = set_time; opt.ft = nonauto == 1 ? ft_exact : NULL; }
        if (argc > 6) opt.rtol = atof(argv[6]);
        if (argc > 7 && strcmp(argv[7], "-")) { xmin[0] = atof(argv[7]); opt.x_min = xmin; }
        if (argc > 9) opt.jac_reuse = atoi(argv[9]);
        if (argc > 10 && atof(argv[10]) > 0.0) opt.h_max = atof(argv[10]);
        { /* argv[8]: the span in this many equal calls, as communication steps */
            const long calls = argc > 8 ? strtol(argv[8], NULL, 10) : 1;
            long k;
            rc = 0;
            for (k = 0; k < calls && rc == 0; ++k)
                rc = ros_integrate(&co, &w, &mem, &st, &opt, rhs, jac, NULL, t1 * k / calls,
                                   t1 * (k + 1) / calls, x, msg, sizeof msg);
        }
        printf("rc=%d x=%.17g steps=%ld f=%ld J=%ld rejected=%ld bound_state=%d explicit=%ld "
               "switches=%ld name=%s\n", rc, x[0], st.steps, st.rhs, st.jac, st.rejected,
               w.bound_state, st.explicit_steps, st.switches, ros_method_name(&co));
        if (rc) printf("message: %s\n", msg);
        free(d); free(iv);
        return 0;
    }
}
"""


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    d = tmp_path_factory.mktemp("solver")
    src = d / "harness.c"
    src.write_text(HARNESS)
    exe = d / "harness"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    "-I", str(C_SRC), str(src), str(C_SRC / "dense_lu.c"),
                    str(C_SRC / "rosenbrock.c"), "-lm", "-o", str(exe)],
                   check=True, capture_output=True)

    def run(*args) -> dict:
        out = subprocess.run([str(exe), *map(str, args)], check=True, capture_output=True,
                             text=True).stdout
        vals = {"stdout": out}
        for tok in out.split():
            if "=" in tok:
                k, v = tok.split("=", 1)
                vals[k] = v
        return vals

    return run


def test_dense_lu_solves_random_and_pivoting_systems(harness):
    r = harness("lu")
    assert float(r["lu_worst"]) < 1e-8
    assert int(r["singular"]) == 2  # zero pivot found in the second column
    assert float(r["pivot_err"]) < 1e-14


@pytest.mark.parametrize("method", [1, 2, 3, 5])  # 5: AUTO takes fixed steps with ROS34PW2
def test_l_stability_one_huge_step_damps_completely(harness, method):
    r = harness("linear", method, 1.0, 1.0, -1e12)  # h*lambda = -1e12
    assert int(r["rc"]) == 0
    assert abs(float(r["x"])) < 1e-8


@pytest.mark.parametrize("method, evals", [(1, 4), (2, 6), (3, 3)])
def test_function_evaluations_per_step(harness, method, evals):
    r = harness("linear", method, 0.1, 1.0, -1.0)
    assert int(r["steps"]) == 10 and int(r["f"]) == 10 * evals and int(r["J"]) == 10


@pytest.mark.parametrize("method, order", [(1, 3), (2, 4), (3, 3), (4, 5)])
def test_fixed_step_convergence_order_on_a_linear_problem(harness, method, order):
    errs = []
    for n in (10, 20, 40):
        r = harness("linear", method, 1.0 / n, 1.0, -2.0)
        errs.append(abs(float(r["x"]) - np.exp(-2.0)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.3), rates


@pytest.mark.parametrize("method", [1, 2, 3, 5])
def test_adaptive_prothero_robinson_is_accurate_when_stiff(harness, method):
    """y' = lam (y - cos t) - sin t, y(0) = 1, exact y = cos t, lam = -1e6 (stiff)."""
    r = harness("prothero", method, 0.0, 2.0, -1e6)
    assert int(r["rc"]) == 0
    assert abs(float(r["x"]) - np.cos(2.0)) < 1e-5
    assert int(r["steps"]) < 400


@pytest.mark.parametrize("method", [1, 2, 3, 4, 6])
def test_non_autonomous_path_equals_time_as_a_state(harness, method):
    """RosSetTime + exact df/dt is the autonomised system (t as a state, exact Jacobian) to
    rounding, on fixed steps where both take the same steps (relative to the solution: at
    h = 0.1 the explicit methods are outside their stability regions, h lambda = -5, and the
    solution grows to 1e8)."""
    for h in (0.1, 0.013):
        a = harness("prothero", method, h, 1.0, -50.0)
        b = harness("nonauto", method, h, 1.0, -50.0)
        assert int(b["rc"]) == 0 and b["steps"] == a["steps"]
        assert abs(float(a["x"]) - float(b["x"])) < 1e-13 * max(1.0, abs(float(a["x"])))


def test_dopri5_takes_six_evaluations_per_step_first_same_as_last(harness):
    """Fixed steps of DOPRI5: 7 stages, the last at the new solution, which is the next step's
    first: 1 + 6 per step, no Jacobian, every step explicit; the call's last step skips its last
    stage (no error control, and the next call starts from new inputs), so 1 + 10 x 6 - 1."""
    r = harness("linear", 4, 0.1, 1.0, -1.0)
    assert int(r["steps"]) == 10 and int(r["f"]) == 10 * 6 and int(r["J"]) == 0
    assert int(r["explicit"]) == 10 and r["name"] == "DOPRI5"
    assert abs(float(r["x"]) - np.exp(-1.0)) < 1e-8


def test_dopri5_fixed_steps_one_per_call_take_six_evaluations_and_the_same_solution(harness):
    """One fixed DOPRI5 step per call (the real-time mode: fixed_step = the communication
    step): f at the start of each call and stages 2-6, 6 per call instead of 7, and the same
    solution as one call of the same steps (the last stage enters only the error estimate)."""
    one = harness("linear", 4, 0.1, 1.0, -1.0)
    per = harness("linear", 4, 0.1, 1.0, -1.0, 1e-4, "-", 10)
    assert int(per["rc"]) == 0 and int(per["steps"]) == 10
    assert int(per["f"]) == 10 * 6 and int(per["J"]) == 0
    assert abs(float(per["x"]) - float(one["x"])) <= 1e-15
    assert abs(float(per["x"]) - np.exp(-1.0)) < 1e-8


def test_rk4_has_order_four_and_takes_four_evaluations_per_fixed_step(harness):
    """RK4 (method 6) on x' = -x over 1 s: 4 f per step, no Jacobian, every step explicit; the
    error against exp(-1) falls 16x when h halves (order 4) and matches RK4's exact amplification
    factor R(-h) = 1 - h + h^2/2 - h^3/6 + h^4/24 to rounding."""
    errs = []
    for h, n in ((0.1, 10), (0.05, 20)):
        r = harness("linear", 6, h, 1.0, -1.0)
        assert int(r["rc"]) == 0 and int(r["steps"]) == n and int(r["f"]) == 4 * n
        assert int(r["J"]) == 0 and int(r["explicit"]) == n and r["name"] == "RK4"
        amp = 1 - h + h**2 / 2 - h**3 / 6 + h**4 / 24
        assert abs(float(r["x"]) - amp**n) < 1e-13 * amp**n
        errs.append(abs(float(r["x"]) - np.exp(-1.0)))
    assert 15.0 < errs[0] / errs[1] < 17.0


@pytest.mark.parametrize("method", [1, 4])
def test_a_call_stops_after_the_most_steps_it_may_take(harness, method):
    """The stall guard of both adaptive loops: DOPRI5 on a problem stiff beyond its stability
    (lam = -1e8 over 1 s needs 3e7 explicit steps), and ROS34PW2 held to 1e-9 s steps by
    max_step, stop at ROS_MAX_STEPS = 1e6 accepted steps with the reason."""
    r = harness("prothero", method, 0.0, 1.0, -1e8 if method == 4 else -1.0, 1e-4, "-", 1, 0,
                1e-9 if method == 1 else 0.0)
    assert int(r["rc"]) == 4, r["stdout"]  # ROS_FAIL_MAXSTEPS
    assert "more than 1000000 steps in one call" in r["stdout"], r["stdout"]
    assert 1000000 <= int(r["steps"]) <= 1000001


def test_rk4_refuses_adaptive_steps(harness):
    """RK4 has no error estimate: without a fixed step ros_integrate fails instead of stepping."""
    r = harness("linear", 6, 0.0, 1.0, -1.0)
    assert int(r["rc"]) == 3 and int(r["steps"]) == 0  # ROS_FAIL_HMIN
    assert "RK4 takes fixed steps only" in r["stdout"], r["stdout"]


def test_auto_stays_explicit_where_the_problem_is_not_stiff(harness):
    """AUTO on the non-stiff Prothero-Robinson problem (lam = -2) is DOPRI5, step for step."""
    a = harness("prothero", 5, 0.0, 2.0, -2.0)
    b = harness("prothero", 4, 0.0, 2.0, -2.0)
    assert int(a["rc"]) == 0 and int(a["switches"]) == 0 and int(a["J"]) == 0
    assert a["x"] == b["x"] and a["steps"] == b["steps"] == a["explicit"]
    assert abs(float(a["x"]) - np.cos(2.0)) < 1e-5


def test_auto_switches_to_the_rosenbrock_method_when_stiff_and_back_when_not(harness):
    """lam from -1e5 to -1 about t = 1 (a logistic step of width 0.05 s): DOPRI5 alone needs
    h < 3.3e-5 s while stiff (> 30000 steps); AUTO detects the stiffness within a few dozen
    steps, runs ROS34PW2, and returns to DOPRI5 once the Jacobian's spectral radius allows it;
    the solution stays on cos t."""
    auto = harness("prothero_drop", 5, 0.0, 3.0, -1e5)
    erk = harness("prothero_drop", 4, 0.0, 3.0, -1e5)
    assert int(auto["rc"]) == 0 and int(erk["rc"]) == 0
    assert abs(float(auto["x"]) - np.cos(3.0)) < 1e-5
    assert int(auto["switches"]) >= 2 and int(auto["J"]) >= 1
    assert 0 < int(auto["explicit"]) < int(auto["steps"])
    assert int(erk["steps"]) > 30000 and int(auto["steps"]) < int(erk["steps"]) / 20


def test_auto_returns_to_dopri5_when_every_call_is_one_rosenbrock_step(harness):
    """The same problem (lam from -1e4 to -1) in 1000 calls of 0.01 s, where one Rosenbrock step
    spans a whole call once the problem is no longer stiff: AUTO still returns to DOPRI5 (the
    switch test runs on a call's last step too), with a Jacobian every step (reuse 1) only while
    it runs ROS34PW2 (found by review: it stayed there for the last 9 s, 1002 Jacobians)."""
    r = harness("prothero_drop", 5, 0.0, 10.0, -1e4, 1e-4, "-", 1000, 1)
    assert int(r["rc"]) == 0 and abs(float(r["x"]) - np.cos(10.0)) < 1e-3
    assert int(r["switches"]) >= 2 and int(r["explicit"]) > 500
    assert int(r["J"]) < 200, r["stdout"]


def test_auto_sees_the_stiffness_of_a_jacobian_whose_rows_sum_to_zero(harness):
    """x0' = k (x1 - x0) + sin t, x1' = k (x0 - x1) - sin t, k = 1e4 (two pressures equalising
    through a restriction): J (1, ..., 1) = 0, yet the spectral radius is 2k. AUTO switches to
    ROS34PW2 once and stays there (found by review: a power iteration from (1, ..., 1) gave 0,
    and AUTO went back to DOPRI5 on a stiff problem); the difference follows the exact
    2 (2k sin t - cos t) / (4k^2 + 1)."""
    k, t1 = 1e4, 60.0
    r = harness("equalise", 5, 0.0, t1, k, 1e-6, "-", 1, 30)
    assert int(r["rc"]) == 0 and int(r["switches"]) == 1, r["stdout"]
    d = 2.0 * (2.0 * k * np.sin(t1) - np.cos(t1)) / (4.0 * k * k + 1.0)
    assert abs(float(r["x"]) - d / 2.0) < 1e-8


def test_w_method_keeps_order_three_with_df_dt_taken_as_zero(harness):
    """ROS34PW2 is a W-method: dropping the df/dt column (a Jacobian approximation) keeps
    order 3 on the non-stiff Prothero-Robinson problem (lam = -2)."""
    errs = []
    for n in (10, 20, 40):
        r = harness("nonauto0", 1, 1.0 / n, 1.0, -2.0)
        errs.append(abs(float(r["x"]) - np.cos(1.0)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - 3) < 0.3), rates


@pytest.mark.parametrize("method", [1, 2, 3, 4, 5])
def test_adaptive_non_autonomous_error_falls_with_rtol(harness, method):
    """Stiff Prothero-Robinson (lam = -1e4) through the non-autonomous path, adaptive: the
    error at t = 2 falls with rtol and stays within a small multiple of it."""
    errs = []
    for rtol in (1e-3, 1e-5, 1e-7):
        r = harness("nonauto", method, 0.0, 2.0, -1e4, rtol)
        assert int(r["rc"]) == 0
        errs.append(abs(float(r["x"]) - np.cos(2.0)))
        assert errs[-1] < 20 * rtol, (rtol, errs)
    assert errs[0] > errs[1] > errs[2] or errs[2] < 1e-9, errs


# ---- FMI 2.0 input interpolation (fmi2SetRealInputDerivatives), on the quarter-car FMU --------

@pytest.fixture(scope="module")
def qc_fmu():
    import fmu_models as M

    return M.built_fmus()["quarter_car"].fmu


def _qc_reference(t_end, z_of_t, I_valve, rtol=1e-8):
    """Independent truth: solve_ivp Radau on the CasADi ODE with the road z_of_t(t)."""
    import casadi as ca
    import fmu_models as M
    from scipy.integrate import solve_ivp

    from h2plant.reference import parameter_vector

    spec = M.quarter_car_spec()
    p = parameter_vector(spec, None)
    u0 = np.array([z_of_t(0.0), I_valve])
    x0 = np.asarray(spec.init(u0, p)[0]).ravel()
    jac = ca.Function("j", [spec.ode.mx_in(0), spec.ode.mx_in(1), spec.ode.mx_in(2)],
                      [ca.jacobian(spec.ode(*spec.ode.mx_in()), spec.ode.mx_in(0))])
    u_of = lambda t: np.array([z_of_t(t), I_valve])  # noqa: E731
    sol = solve_ivp(lambda t, x: np.asarray(spec.ode(x, u_of(t), p)).ravel(), (0.0, t_end), x0,
                    method="Radau", rtol=rtol, atol=1e-12, dense_output=True,
                    jac=lambda t, x: np.asarray(jac(x, u_of(t), p)))
    return sol


def test_ramped_inputs_match_an_independent_reference_and_held_ones_do_not(qc_fmu):
    """A road ramp handed over with fmi2SetRealInputDerivatives is followed exactly (to the
    solver tolerance); the same samples held as steps are not (what the ramps buy)."""
    from h2plant.fmu.sim import simulate_cs

    dt, t_end, slope = 0.01, 0.1, 0.2  # a 0.2 m/s road ramp [m/s]
    t = np.round(np.arange(0.0, t_end + dt / 2, dt), 12)
    z = slope * t
    u = np.column_stack([z, np.full_like(t, 1.0)])
    ref = _qc_reference(t_end, lambda tt: slope * tt, 1.0)
    x_ref = ref.sol(t).T
    # outputs 0 and 2 of the quarter car: body position and stroke, minus their references
    runs = {}
    for interp in (True, False):
        r = simulate_cs(qc_fmu, t, u, {"rtol": 1e-8, "atol": 1e-8}, outputs=["z_body", "stroke"],
                        interpolate=interp)
        runs[interp] = r
    y_ref = np.column_stack([x_ref[:, 0] - x_ref[0, 0],
                             (x_ref[:, 0] - x_ref[:, 2]) - (x_ref[0, 0] - x_ref[0, 2])])
    scale = np.abs(y_ref).max(0)
    err_ramp = (np.abs(runs[True].y - y_ref) / scale).max()
    err_hold = (np.abs(runs[False].y - y_ref) / scale).max()
    print(f"scaled error: ramps {err_ramp:.2e}, held {err_hold:.2e}")
    assert err_ramp < 1e-5, err_ramp
    assert err_hold > 100 * err_ramp, (err_hold, err_ramp)


def test_input_derivatives_advance_the_inputs_are_saved_and_bad_orders_are_refused(qc_fmu):
    import fmu_models as M

    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(qc_fmu)
    try:
        inst.initialize(values={"z_road": 0.0, "I_valve": 1.0})
        f = inst.fmu
        vr = inst.vr(["z_road"])
        msg = M.refused(inst, f.setRealInputDerivatives, vr, [2], [0.0])
        assert "order 2 for z_road" in msg and "only order 1" in msg
        msg = M.refused(inst, f.setRealInputDerivatives, inst.vr(["m_s"]), [1], [0.0])
        assert "m_s" in msg and "not a Real input" in msg
        msg = M.refused(inst, f.setRealInputDerivatives, vr, [1], [float("nan")])
        assert "dz_road/dt" in msg and "finite" in msg
        f.setRealInputDerivatives(vr, [1], [0.5])
        f.doStep(0.0, 0.01)
        assert inst.get(["z_road"])[0] == pytest.approx(0.005, abs=1e-15)  # advanced on its ramp
        state = f.getFMUstate()
        f.doStep(0.01, 0.01)
        y1 = inst.get(["z_body", "z_road"])
        f.setRealInputDerivatives(vr, [1], [0.0])  # changed after the snapshot ...
        f.setFMUstate(state)  # ... and restored with it
        f.doStep(0.01, 0.01)
        np.testing.assert_array_equal(inst.get(["z_body", "z_road"]), y1)
        f.freeFMUstate(state)
    finally:
        inst.free()
    me = FmuInstance(qc_fmu, interface="ModelExchange")
    try:
        lib = me.fmu.dll.fmi2SetRealInputDerivatives
        lib.restype = ctypes.c_int
        lib.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                        ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)]
        vr_c = (ctypes.c_uint * 1)(*me.vr(["z_road"]))
        assert lib(me.fmu.component, vr_c, 1, (ctypes.c_int * 1)(1),
                   (ctypes.c_double * 1)(0.1)) == 3  # fmi2Error: a Co-Simulation function
    finally:
        me.free()


def test_differenced_jacobian_on_a_sparse_model_integrates_as_the_exact_one(tmp_path):
    """Two coupled quarter cars (10 states, sparse Jacobian): the default ROS34PW2 takes its
    Jacobian by coloured forward differences (named in the log) and agrees with RODAS4 on the
    exact AD Jacobian at tight tolerances."""
    import fmu_models as M

    from h2plant.fmu.build import build_fmus
    from h2plant.fmu.sim import FmuInstance, simulate_cs

    (res,) = build_fmus([M.coupled_cars_spec(2)], tmp_path)
    inst = FmuInstance(res.fmu, logging=True)
    inst.initialize()
    init_msg = inst.log.messages(category="logSolver")[0]
    names_in = inst.inputs
    inst.free()
    assert "coloured forward differences" in init_msg, init_msg
    t = np.round(np.arange(0.0, 0.25 + 0.005, 0.01), 12)
    u = np.tile([inst.vars[n].start or 0.0 for n in names_in], (t.size, 1)).astype(float)
    u[:, 0] = np.where(t > 0.1, 0.02, 0.0)  # a 20 mm road step under the first corner [m]
    ref = simulate_cs(res.fmu, t, u, {"solver": 2, "rtol": 1e-10, "atol": 1e-10})
    scale = np.maximum(np.abs(ref.y).max(0), 1e-3)
    r = simulate_cs(res.fmu, t, u, {"rtol": 1e-8, "atol": 1e-8})
    assert (np.abs(r.y - ref.y) / scale).max() < 1e-6


@pytest.mark.parametrize("method", [1, 2, 3, 4, 5])
def test_a_bound_the_solution_keeps_changes_nothing(harness, method):
    """y' = -y from 1 to t = 2 (exact e^-t > 0.13): a lower bound of 0 on y never binds, so
    the run is bitwise the run without it (same steps, same result)."""
    a = harness("linear", method, 0.0, 2.0, -1.0, 1e-6)
    b = harness("linear", method, 0.0, 2.0, -1.0, 1e-6, 0.0)
    assert int(b["rc"]) == 0 and int(b["rejected"]) == int(a["rejected"])
    assert b["x"] == a["x"] and b["steps"] == a["steps"] and int(b["bound_state"]) == -1
    assert abs(float(b["x"]) - np.exp(-2.0)) < 1e-5


@pytest.mark.parametrize("method", [1, 2, 3, 4, 5])
def test_a_bound_the_solution_crosses_fails_with_a_message(harness, method):
    """y' = -y from 1 with the bound y >= 0.5, which the exact solution crosses at t = ln 2:
    integrating to 0.6 succeeds; to 1.0 the solver refuses every step that ends below the bound
    (the steps shrink onto it) and fails with ROS_FAIL_BOUND (6), naming the state and the
    bound, instead of returning y < 0.5."""
    ok = harness("linear", method, 0.0, 0.6, -1.0, 1e-6, 0.5)
    assert int(ok["rc"]) == 0 and abs(float(ok["x"]) - np.exp(-0.6)) < 1e-6
    r = harness("linear", method, 0.0, 1.0, -1.0, 1e-6, 0.5)
    assert int(r["rc"]) == 6 and int(r["bound_state"]) == 0
    assert "state 0 below its bound 0.5" in r["stdout"]
    # the time it stopped at: where the exact solution reaches the bound (x itself is
    # unspecified after a failure, rosenbrock.h)
    t_stop = float(r["stdout"].split("at t = ")[1].split(" s")[0])
    assert abs(t_stop - np.log(2.0)) < 1e-4


@pytest.mark.parametrize("method", [1, 4])
@pytest.mark.parametrize("fixed", [0.0, 0.05])
def test_projection_holds_the_invariant_of_every_accepted_step(harness, fixed, method):
    """x' = -y, y' = x over 20 periods at rtol 1e-4: without projection the radius drifts by
    the method's error (ROS34PW2 is dissipative), with it every accepted step ends on the
    circle, and the phase still follows cos t (the projection keeps the order)."""
    t1 = 40 * np.pi
    free = harness("rotation", method, fixed, t1, 0)
    held = harness("rotation", method, fixed, t1, 1)
    assert int(free["rc"]) == 0 and int(held["rc"]) == 0
    # drift that the projection has to remove (DOPRI5, order 5, drifts far less on 0.05 s steps)
    assert abs(float(free["r"]) - 1.0) > (1e-6 if method == 1 else 1e-9)
    assert abs(float(held["r"]) - 1.0) < 1e-14
    assert int(held["projections"]) == int(held["steps"])  # every accepted step, nothing else
    x, y = float(held["x"]), float(held["y"])
    # back at angle 0 (mod 2 pi); adaptive at rtol 1e-4, DOPRI5's phase error over 20 periods
    # is 1.2e-3 (ROS34PW2: below 1e-3)
    assert abs(np.arctan2(y, x)) < ((1e-3 if method == 1 else 3e-3) if fixed == 0.0 else 1e-4)


@pytest.mark.parametrize("method", [1, 4])
@pytest.mark.parametrize("fixed", [0.0, 0.05])
def test_a_failing_projection_fails_the_integration_with_its_own_code(harness, fixed, method):
    r = harness("rotation", method, fixed, 1.0, 2)
    assert int(r["rc"]) == 7  # ROS_FAIL_PROJECT
    assert int(r["steps"]) == 0
    assert "projection onto the invariants failed" in r["stdout"]
