"""C-level checks of c_src/dense_lu.c and c_src/rosenbrock.c through a small compiled harness."""

from __future__ import annotations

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
static long nf = 0;

static int rhs(void *c, const double *x, double *f) {
    (void)c; nf++;
    if (prothero) { f[0] = lam * (x[0] - cos(x[1])) - sin(x[1]); f[1] = 1.0; }
    else f[0] = lam * x[0];
    return 0;
}
static int jac(void *c, const double *x, double *J) {
    (void)c;
    if (prothero) { /* column-major: J = [[lam, lam sin t - cos t], [0, 0]] */
        J[0] = lam; J[1] = 0.0; J[2] = lam * sin(x[1]) - cos(x[1]); J[3] = 0.0;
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
    {
        int method = atoi(argv[2]);
        double h = atof(argv[3]), t1 = atof(argv[4]);
        RosCoeffs co; RosWork w; RosMemory mem; RosStats st; RosOptions opt;
        double atol[2] = {1e-10, 1e-10}, x[2];
        int n = 1, rc;
        double *d; int *iv; char msg[256];
        lam = atof(argv[5]);
        prothero = !strcmp(what, "prothero");
        if (prothero) n = 2;
        if (ros_coeffs(ros_tableau(method), &co) != 0) return 3;
        d = calloc(ros_work_doubles(n), sizeof(double)); iv = calloc(ros_work_ints(n), sizeof(int));
        ros_work_bind(&w, n, d, iv);
        memset(&mem, 0, sizeof(mem)); memset(&st, 0, sizeof(st)); memset(&opt, 0, sizeof(opt));
        opt.rtol = 1e-6; opt.atol = atol; opt.h_max = 1e9; opt.h_fixed = h; opt.jac_reuse = 1;
        x[0] = 1.0; x[1] = 0.0;
        rc = ros_integrate(&co, &w, &mem, &st, &opt, rhs, jac, NULL, 0.0, t1, x, msg, sizeof msg);
        printf("rc=%d x=%.17g steps=%ld f=%ld J=%ld name=%s\n", rc, x[0], st.steps, st.rhs, st.jac,
               co.tab->name);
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
        vals = {}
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


@pytest.mark.parametrize("method", [1, 2, 3])
def test_l_stability_one_huge_step_damps_completely(harness, method):
    r = harness("linear", method, 1.0, 1.0, -1e12)  # h*lambda = -1e12
    assert int(r["rc"]) == 0
    assert abs(float(r["x"])) < 1e-8


@pytest.mark.parametrize("method, evals", [(1, 4), (2, 6), (3, 3)])
def test_function_evaluations_per_step(harness, method, evals):
    r = harness("linear", method, 0.1, 1.0, -1.0)
    assert int(r["steps"]) == 10 and int(r["f"]) == 10 * evals and int(r["J"]) == 10


@pytest.mark.parametrize("method, order", [(1, 3), (2, 4), (3, 3)])
def test_fixed_step_convergence_order_on_a_linear_problem(harness, method, order):
    errs = []
    for n in (10, 20, 40):
        r = harness("linear", method, 1.0 / n, 1.0, -2.0)
        errs.append(abs(float(r["x"]) - np.exp(-2.0)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.3), rates


@pytest.mark.parametrize("method", [1, 2, 3])
def test_adaptive_prothero_robinson_is_accurate_when_stiff(harness, method):
    """y' = lam (y - cos t) - sin t, y(0) = 1, exact y = cos t, lam = -1e6 (stiff)."""
    r = harness("prothero", method, 0.0, 2.0, -1e6)
    assert int(r["rc"]) == 0
    assert abs(float(r["x"]) - np.cos(2.0)) < 1e-5
    assert int(r["steps"]) < 400
