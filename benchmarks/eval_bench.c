/*
 * eval_bench.c - microseconds per evaluation of the generated functions of one FMU variant.
 *
 * Compiled against an FMU's sources/ folder with the variant's CasADi header(s) force-included:
 *   gcc -std=c99 -O2 -I SOURCES -include SOURCES/<id>_casadi.h eval_bench.c \
 *       SOURCES/<id>_casadi.c SOURCES/dense_lu.c -lm -o eval_bench
 * FMUs whose right-hand side takes its parameter part apart (h2g_ode(x, u, p, pd) with
 * pd = h2g_par(p), in <id>_casadi_hot.c): also -include SOURCES/<id>_casadi_hot.h, link
 * <id>_casadi_hot.c and define H2_HAS_PAR; pd is computed once, as the FMU does once per
 * parameter change, and us_par reports its cost.
 * Input file: "nx nu np nref" then the values of x, u, p, ref (whitespace separated).
 * Prints us_ode, us_jac, us_dirder, us_out, us_lu (dense LU of I/(h gamma) - J), jac_nnz
 * (and us_par with H2_HAS_PAR).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "dense_lu.h"

#define MIN_SECONDS 0.2 /* time each function at least this long */

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

typedef int (*EvalFn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
typedef int (*WorkFn)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);

static const casadi_real **g_arg;
static casadi_real **g_res;
static casadi_int *g_iw;
static casadi_real *g_w;

static void alloc_work(WorkFn *works, int n)
{
    casadi_int a = 0, r = 0, i = 0, w = 0, ma = 0, mr = 0, mi = 0, mw = 0;
    int k;
    for (k = 0; k < n; ++k) {
        works[k](&a, &r, &i, &w);
        if (a > ma) ma = a;
        if (r > mr) mr = r;
        if (i > mi) mi = i;
        if (w > mw) mw = w;
    }
    g_arg = calloc((size_t)ma + 1, sizeof(*g_arg));
    g_res = calloc((size_t)mr + 1, sizeof(*g_res));
    g_iw = calloc((size_t)mi + 1, sizeof(*g_iw));
    g_w = calloc((size_t)mw + 1, sizeof(*g_w));
}

/* Mean time of fn(args) -> res [us]. */
static double time_fn(EvalFn fn, const double **args, int nargs, double **res, int nres)
{
    long n = 0, batch = 1;
    double t0 = now(), t;
    for (;;) {
        long k;
        for (k = 0; k < batch; ++k) {
            int i;
            for (i = 0; i < nargs; ++i) g_arg[i] = args[i];
            for (i = 0; i < nres; ++i) g_res[i] = res[i];
            fn(g_arg, g_res, g_iw, g_w, 0);
        }
        n += batch;
        t = now() - t0;
        if (t > MIN_SECONDS) break;
        batch *= 2;
    }
    return 1e6 * t / n;
}

int main(int argc, char **argv)
{
    int nx, nu, np, nref, i;
    double *x, *u, *p, *ref, *xd, *y, *jnz, *dx, *du, *dxd, *dy, *W, *J;
    int *piv;
    FILE *f;
#ifdef H2_HAS_PAR
    WorkFn works[5] = {h2g_ode_work, h2g_jac_work, h2g_dirder_work, h2g_out_work, h2g_par_work};
    const int nworks = 5, nargs_ode = 4;
    double *pd;
#else
    WorkFn works[4] = {h2g_ode_work, h2g_jac_work, h2g_dirder_work, h2g_out_work};
    const int nworks = 4, nargs_ode = 3;
#endif
    const casadi_int *sp;
    long nnz;
    if (argc < 2 || !(f = fopen(argv[1], "r"))) {
        fprintf(stderr, "usage: %s VALUES_FILE\n", argv[0]);
        return 2;
    }
    if (fscanf(f, "%d %d %d %d", &nx, &nu, &np, &nref) != 4) return 2;
    x = calloc(nx + 1, 8); u = calloc(nu + 1, 8); p = calloc(np + 1, 8); ref = calloc(nref + 1, 8);
    for (i = 0; i < nx; ++i) if (fscanf(f, "%lf", &x[i]) != 1) return 2;
    for (i = 0; i < nu; ++i) if (fscanf(f, "%lf", &u[i]) != 1) return 2;
    for (i = 0; i < np; ++i) if (fscanf(f, "%lf", &p[i]) != 1) return 2;
    for (i = 0; i < nref; ++i) if (fscanf(f, "%lf", &ref[i]) != 1) return 2;
    fclose(f);
    alloc_work(works, nworks);
    sp = h2g_jac_sparsity_out(0);
    nnz = (sp[1] == 0 || sp[2] == 1) ? (long)(sp[0] * sp[1]) : (long)sp[2 + sp[1]];
    xd = calloc(nx + 1, 8); y = calloc(1024, 8); jnz = calloc(nnz + 1, 8);
    dx = calloc(nx + 1, 8); du = calloc(nu + 1, 8); dxd = calloc(nx + 1, 8); dy = calloc(1024, 8);
    W = calloc((size_t)nx * nx + 1, 8); J = calloc((size_t)nx * nx + 1, 8);
    piv = calloc(nx + 1, sizeof(int));
    dx[0] = 1.0;
#ifdef H2_HAS_PAR
    pd = calloc((size_t)h2g_par_sparsity_out(0)[0] + 1, 8);
#endif
    {
#ifdef H2_HAS_PAR
        const double *a_ode[4] = {x, u, p, pd}, *a_par[1] = {p};
        double *r_par[1] = {pd};
        double us_par = time_fn(h2g_par, a_par, 1, r_par, 1);
#else
        const double *a_ode[3] = {x, u, p};
#endif
        const double *a_out[4] = {x, u, p, ref};
        const double *a_dd[6] = {x, u, p, ref, dx, du};
        double *r_ode[1] = {xd}, *r_jac[1] = {jnz}, *r_out[1] = {y}, *r_dd[2] = {dxd, dy};
        double us_ode = time_fn(h2g_ode, a_ode, nargs_ode, r_ode, 1);
        double us_jac = time_fn(h2g_jac, a_ode, 3, r_jac, 1);
        double us_dd = time_fn(h2g_dirder, a_dd, 6, r_dd, 2);
        double us_out = time_fn(h2g_out, a_out, 4, r_out, 1);
        long n = 0, c, k;
        double t0, t;
        /* dense W = I/(h gamma) - J from the Jacobian nonzeros */
        if (sp[1] == 0 || sp[2] == 1) {
            memcpy(J, jnz, sizeof(double) * (size_t)nnz);
        } else {
            for (c = 0; c < sp[1]; ++c)
                for (k = sp[2 + c]; k < sp[3 + c]; ++k) J[c * nx + sp[3 + sp[1] + k]] = jnz[k];
        }
        t0 = now();
        do {
            for (k = 0; k < (long)nx * nx; ++k) W[k] = -J[k];
            for (k = 0; k < nx; ++k) W[k * nx + k] += 1e3;
            lu_factor(nx, W, piv);
            ++n;
            t = now() - t0;
        } while (t < MIN_SECONDS);
        printf("us_ode=%.4g us_jac=%.4g us_dirder=%.4g us_out=%.4g us_lu=%.4g jac_nnz=%ld nx=%d\n",
               us_ode, us_jac, us_dd, us_out, 1e6 * t / n, nnz, nx);
#ifdef H2_HAS_PAR
        printf("us_par=%.4g\n", us_par);
#endif
    }
    return 0;
}
