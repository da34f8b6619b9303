/*
 * model_eval.c - the model callbacks: evaluate the CasADi-generated functions of the variant
 * with the instance's own work memory, through the documented entry points only
 * (f, f_work, f_sparsity_in/out, f_n_in/out, f_checkout/release, f_incref/decref).
 */
#include <stdlib.h>
#include <string.h>

#include "h2fmu_instance.h"

/*
 * CasADi's compressed sparsity: [nrow, ncol, colind[ncol+1], row[nnz]], or the short form
 * [nrow, ncol, 1] for a dense pattern (unambiguous, since colind[0] is always 0).
 */
static long sp_numel(const casadi_int *sp) { return (long)(sp[0] * sp[1]); }
static int sp_dense(const casadi_int *sp) { return sp[1] == 0 || sp[2] == 1; }
static long sp_nnz(const casadi_int *sp) { return sp_dense(sp) ? sp_numel(sp) : (long)sp[2 + sp[1]]; }

/* Check that argument/result i of f has numel elements; log and return -1 if not. */
static int check_shape(H2Instance *S, const H2CasadiFunction *f, int out, int i, long numel)
{
    const casadi_int *sp = out ? f->sparsity_out(i) : f->sparsity_in(i);
    if (!sp || sp_numel(sp) != numel) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "generated function %s: %s %d has %ld elements, expected %ld", f->name,
               out ? "result" : "argument", i, sp ? sp_numel(sp) : -1L, numel);
        return -1;
    }
    return 0;
}

static int check_function(H2Instance *S, const H2CasadiFunction *f, int n_in, const long *in,
                          int n_out, const long *out)
{
    int i;
    if (f->n_in() != n_in || f->n_out() != n_out) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "generated function %s has %d arguments and %d results, expected %d and %d",
               f->name, (int)f->n_in(), (int)f->n_out(), n_in, n_out);
        return -1;
    }
    for (i = 0; i < n_in; ++i)
        if (check_shape(S, f, 0, i, in[i])) return -1;
    for (i = 0; i < n_out; ++i)
        if (check_shape(S, f, 1, i, out[i])) return -1;
    return 0;
}

/* Vectors (all but the Jacobian) must be stored densely so that they can be passed as is. */
static int check_dense_vectors(H2Instance *S, const H2CasadiFunction *f, int skip_out0)
{
    int i;
    for (i = 0; i < (int)f->n_in(); ++i) {
        const casadi_int *sp = f->sparsity_in(i);
        if (sp_nnz(sp) != sp_numel(sp)) {
            h2_log(S, fmi2Error, H2_LOG_ERROR, "generated function %s: argument %d is sparse",
                   f->name, i);
            return -1;
        }
    }
    for (i = skip_out0 ? 1 : 0; i < (int)f->n_out(); ++i) {
        const casadi_int *sp = f->sparsity_out(i);
        if (sp_nnz(sp) != sp_numel(sp)) {
            h2_log(S, fmi2Error, H2_LOG_ERROR, "generated function %s: result %d is sparse",
                   f->name, i);
            return -1;
        }
    }
    return 0;
}

/* Rows of column c of the Jacobian pattern: [*begin, *end) into *rows (NULL: all rows). */
static void jac_column(const casadi_int *sp, long c, long *begin, long *end,
                       const casadi_int **rows)
{
    if (sp_dense(sp)) {
        *begin = 0;
        *end = (long)sp[0];
        *rows = NULL;
    } else {
        *begin = (long)sp[2 + c];
        *end = (long)sp[3 + c];
        *rows = sp + 3 + sp[1];
    }
}

/*
 * Greedy colouring of the Jacobian's columns: columns of one colour share no row, so one
 * evaluation of f with all of them perturbed gives all their entries (Curtis, Powell & Reid,
 * J. Inst. Math. Appl. 13 (1974) 117-119). Fills cw.color and cw.ncolor; 0 or -1 (memory).
 */
static int color_columns(H2Instance *S)
{
    const casadi_int *sp = S->cw.jac_sp;
    const long n = S->model->nx;
    unsigned char *pat = (unsigned char *)calloc((size_t)(n * n) + 1, 1); /* pat[c*n + r] */
    long c, k, q, r;
    if (!pat) return -1;
    for (c = 0; c < n; ++c) {
        long b, e;
        const casadi_int *rows;
        jac_column(sp, c, &b, &e, &rows);
        for (k = b; k < e; ++k) pat[c * n + (rows ? (long)rows[k] : k)] = 1;
    }
    S->cw.ncolor = 0;
    for (c = 0; c < n; ++c) {
        int color = 0, clash = 1;
        while (clash) {
            clash = 0;
            for (q = 0; q < c && !clash; ++q) {
                if (S->cw.color[q] != color) continue;
                for (r = 0; r < n; ++r)
                    if (pat[c * n + r] && pat[q * n + r]) { clash = 1; break; }
            }
            if (clash) ++color;
        }
        S->cw.color[c] = color;
        if (color + 1 > S->cw.ncolor) S->cw.ncolor = color + 1;
    }
    free(pat);
    return 0;
}

int h2_casadi_setup(H2Instance *S)
{
    const H2Model *m = S->model;
    const H2CasadiFunction *fs[11];
    casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0;
    long nx = m->nx, nu = m->nu, np = m->np, ny = m->ny, nref = m->nref;
    int k;
    {
        const long in_ode[4] = {nx, nu, np, m->npd}, out_ode[1] = {nx};
        const long in_par[1] = {np}, out_par[1] = {m->npd};
        const long in_jac[3] = {nx, nu, np}, out_jac[1] = {nx * nx};
        const long in_out[4] = {nx, nu, np, nref}, out_out[1] = {ny};
        const long in_init[2] = {nu, np}, out_init[3] = {nx, nref, 1};
        const long in_dd[6] = {nx, nu, np, nref, nx, nu}, out_dd[2] = {nx, ny};
        const long in_ck[1] = {np}, out_ck[1] = {m->nchecks};
        const long in_ev[3] = {nx, nu, np}, out_ev[1] = {m->nz};
        const long in_iw[3] = {nx, np, nref}, out_iw[1] = {m->ninv_w};
        const long in_inv[4] = {nx, m->ninv_w, np, nref};
        const long out_inv[2] = {m->ninv, (long)m->ninv * nx};
        const long out_inv_g[1] = {m->ninv};
        if (check_function(S, &m->ode, 4, in_ode, 1, out_ode) ||
            check_function(S, &m->par, 1, in_par, 1, out_par) ||
            check_function(S, &m->jac, 3, in_jac, 1, out_jac) ||
            check_function(S, &m->out, 4, in_out, 1, out_out) ||
            check_function(S, &m->init, 2, in_init, 3, out_init) ||
            check_function(S, &m->dirder, 6, in_dd, 2, out_dd) ||
            check_function(S, &m->checks, 1, in_ck, 1, out_ck) ||
            check_function(S, &m->events, 3, in_ev, 1, out_ev) ||
            check_function(S, &m->inv_w, 3, in_iw, 1, out_iw) ||
            check_function(S, &m->inv, 4, in_inv, 2, out_inv) ||
            check_function(S, &m->inv_g, 4, in_inv, 1, out_inv_g) ||
            check_dense_vectors(S, &m->ode, 0) || check_dense_vectors(S, &m->par, 0) ||
            check_dense_vectors(S, &m->jac, 1) ||
            check_dense_vectors(S, &m->out, 0) || check_dense_vectors(S, &m->init, 0) ||
            check_dense_vectors(S, &m->dirder, 0) || check_dense_vectors(S, &m->checks, 0) ||
            check_dense_vectors(S, &m->events, 0) || check_dense_vectors(S, &m->inv_w, 0) ||
            check_dense_vectors(S, &m->inv, 0) || check_dense_vectors(S, &m->inv_g, 0))
            return -1;
    }
    fs[0] = &m->ode;
    fs[1] = &m->jac;
    fs[2] = &m->out;
    fs[3] = &m->init;
    fs[4] = &m->dirder;
    fs[5] = &m->checks;
    fs[6] = &m->events;
    fs[7] = &m->inv_w;
    fs[8] = &m->inv;
    fs[9] = &m->par;
    fs[10] = &m->inv_g;
    for (k = 0; k < 11; ++k) {
        casadi_int a = 0, r = 0, i = 0, w = 0;
        fs[k]->incref();
        if (fs[k]->work(&a, &r, &i, &w) != 0) return -1;
        if (a > sz_arg) sz_arg = a;
        if (r > sz_res) sz_res = r;
        if (i > sz_iw) sz_iw = i;
        if (w > sz_w) sz_w = w;
    }
    S->cw.mem_ode = m->ode.checkout();
    S->cw.mem_par = m->par.checkout();
    S->cw.mem_jac = m->jac.checkout();
    S->cw.mem_out = m->out.checkout();
    S->cw.mem_init = m->init.checkout();
    S->cw.mem_dirder = m->dirder.checkout();
    S->cw.mem_checks = m->checks.checkout();
    S->cw.mem_events = m->events.checkout();
    S->cw.mem_inv_w = m->inv_w.checkout();
    S->cw.mem_inv = m->inv.checkout();
    S->cw.mem_inv_g = m->inv_g.checkout();
    S->cw.jac_sp = m->jac.sparsity_out(0);
    S->cw.arg = (const casadi_real **)calloc((size_t)sz_arg + 1, sizeof(casadi_real *));
    S->cw.res = (casadi_real **)calloc((size_t)sz_res + 1, sizeof(casadi_real *));
    S->cw.iw = (casadi_int *)calloc((size_t)sz_iw + 1, sizeof(casadi_int));
    S->cw.w = (casadi_real *)calloc((size_t)sz_w + 1, sizeof(casadi_real));
    S->cw.jac_nz = (double *)calloc((size_t)sp_nnz(S->cw.jac_sp) + 1, sizeof(double));
    S->cw.seed_x = (double *)calloc((size_t)nx + 1, sizeof(double));
    S->cw.seed_u = (double *)calloc((size_t)nu + 1, sizeof(double));
    S->cw.sens_x = (double *)calloc((size_t)nx + 1, sizeof(double));
    S->cw.sens_y = (double *)calloc((size_t)ny + 1, sizeof(double));
    S->cw.checks_g = (double *)calloc((size_t)m->nchecks + 1, sizeof(double));
    S->cw.color = (int *)calloc((size_t)nx + 1, sizeof(int));
    S->cw.fd_x = (double *)calloc((size_t)nx + 1, sizeof(double));
    S->cw.fd_f0 = (double *)calloc((size_t)nx + 1, sizeof(double));
    S->cw.fd_f1 = (double *)calloc((size_t)nx + 1, sizeof(double));
    if (!S->cw.color || !S->cw.fd_x || !S->cw.fd_f0 || !S->cw.fd_f1 || color_columns(S) != 0)
        return -1;
    if (!S->cw.arg || !S->cw.res || !S->cw.iw || !S->cw.w || !S->cw.jac_nz || !S->cw.seed_x ||
        !S->cw.seed_u || !S->cw.sens_x || !S->cw.sens_y || !S->cw.checks_g)
        return -1;
    return 0;
}

void h2_casadi_teardown(H2Instance *S)
{
    const H2Model *m = S->model;
    if (S->cw.arg) { /* setup got past incref/checkout */
        m->ode.release(S->cw.mem_ode);
        m->par.release(S->cw.mem_par);
        m->jac.release(S->cw.mem_jac);
        m->out.release(S->cw.mem_out);
        m->init.release(S->cw.mem_init);
        m->dirder.release(S->cw.mem_dirder);
        m->checks.release(S->cw.mem_checks);
        m->events.release(S->cw.mem_events);
        m->inv_w.release(S->cw.mem_inv_w);
        m->inv.release(S->cw.mem_inv);
        m->inv_g.release(S->cw.mem_inv_g);
        m->ode.decref();
        m->par.decref();
        m->jac.decref();
        m->out.decref();
        m->init.decref();
        m->dirder.decref();
        m->checks.decref();
        m->events.decref();
        m->inv_w.decref();
        m->inv.decref();
        m->inv_g.decref();
    }
    free((void *)S->cw.arg);
    free(S->cw.res);
    free(S->cw.iw);
    free(S->cw.w);
    free(S->cw.jac_nz);
    free(S->cw.seed_x);
    free(S->cw.seed_u);
    free(S->cw.sens_x);
    free(S->cw.sens_y);
    free(S->cw.checks_g);
    free(S->cw.color);
    free(S->cw.fd_x);
    free(S->cw.fd_f0);
    free(S->cw.fd_f1);
    memset(&S->cw, 0, sizeof(S->cw));
}

int h2_eval_ode(H2Instance *S, const double *x, double *xdot)
{
    return h2_eval_ode_u(S, x, S->v.u, xdot);
}

/* pd = par(p), once per parameter change (pd_valid is cleared by every setter of a parameter,
   fmi2Reset and fmi2SetFMUstate); 0 or the generated function's code */
static int ensure_pd(H2Instance *S)
{
    int rc;
    if (S->pd_valid) return 0;
    S->cw.arg[0] = S->v.p;
    S->cw.res[0] = S->pd;
    rc = S->model->par.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_par);
    S->pd_valid = rc == 0;
    return rc;
}

int h2_eval_ode_u(H2Instance *S, const double *x, const double *u, double *xdot)
{
    const int rc = ensure_pd(S);
    if (rc) return rc;
    S->cw.arg[0] = x;
    S->cw.arg[1] = u;
    S->cw.arg[2] = S->v.p;
    S->cw.arg[3] = S->pd;
    S->cw.res[0] = xdot;
    return S->model->ode.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_ode);
}

int h2_eval_jac(H2Instance *S, const double *x, double *J)
{
    return h2_eval_jac_u(S, x, S->v.u, J);
}

int h2_eval_jac_u(H2Instance *S, const double *x, const double *u, double *J)
{
    const casadi_int *sp = S->cw.jac_sp;
    const long n = S->model->nx, ncol = (long)sp[1];
    long c, k;
    int rc;
    S->cw.arg[0] = x;
    S->cw.arg[1] = u;
    S->cw.arg[2] = S->v.p;
    S->cw.res[0] = S->cw.jac_nz;
    rc = S->model->jac.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_jac);
    if (rc) return rc;
    if (sp_dense(sp)) { /* already column-major n x n */
        memcpy(J, S->cw.jac_nz, sizeof(double) * (size_t)(n * n));
        return 0;
    }
    memset(J, 0, sizeof(double) * (size_t)(n * n));
    for (c = 0; c < ncol; ++c) {
        const casadi_int *colind = sp + 2, *row = sp + 3 + ncol;
        for (k = (long)colind[c]; k < (long)colind[c + 1]; ++k)
            J[c * n + (long)row[k]] = S->cw.jac_nz[k];
    }
    return 0;
}

int h2_eval_out(H2Instance *S, double *y)
{
    S->cw.arg[0] = S->v.x;
    S->cw.arg[1] = S->v.u;
    S->cw.arg[2] = S->v.p;
    S->cw.arg[3] = S->v.ref;
    S->cw.res[0] = y;
    return S->model->out.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_out);
}

int h2_eval_init(H2Instance *S, double *x0, double *ref, double *res)
{
    S->cw.arg[0] = S->v.u;
    S->cw.arg[1] = S->v.p;
    S->cw.res[0] = x0;
    S->cw.res[1] = ref;
    S->cw.res[2] = res;
    return S->model->init.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_init);
}

int h2_eval_dirder(H2Instance *S, const double *dx, const double *du, double *dxdot, double *dy)
{
    S->cw.arg[0] = S->v.x;
    S->cw.arg[1] = S->v.u;
    S->cw.arg[2] = S->v.p;
    S->cw.arg[3] = S->v.ref;
    S->cw.arg[4] = dx;
    S->cw.arg[5] = du;
    S->cw.res[0] = dxdot;
    S->cw.res[1] = dy;
    return S->model->dirder.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_dirder);
}

int h2_eval_checks(H2Instance *S, double *g)
{
    S->cw.arg[0] = S->v.p;
    S->cw.res[0] = g;
    return S->model->checks.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_checks);
}

#define H2_FD_REL 1e-7 /* forward-difference increment, relative to max(|x_j|, nominal_j): the
                          column-scaled error against the AD Jacobian is below 2e-6 on the four
                          plant variants (1e-8: 9e-6, rounding; 1e-6: 1.3e-6, truncation) */

int h2_eval_jac_fd(H2Instance *S, const double *x, const double *u, double *J)
{
    const casadi_int *sp = S->cw.jac_sp;
    const H2Model *m = S->model;
    const long n = m->nx;
    long c, k;
    int color, rc;
    rc = h2_eval_ode_u(S, x, u, S->cw.fd_f0);
    if (rc) return rc;
    memset(J, 0, sizeof(double) * (size_t)(n * n));
    for (color = 0; color < S->cw.ncolor; ++color) {
        memcpy(S->cw.fd_x, x, sizeof(double) * (size_t)n);
        for (c = 0; c < n; ++c) {
            if (S->cw.color[c] != color) continue;
            {
                const double ax = x[c] < 0 ? -x[c] : x[c];
                S->cw.fd_x[c] = x[c] + H2_FD_REL * (ax > m->x_nominal[c] ? ax : m->x_nominal[c]);
            }
        }
        rc = h2_eval_ode_u(S, S->cw.fd_x, u, S->cw.fd_f1);
        if (rc) return rc;
        for (c = 0; c < n; ++c) {
            long b, e;
            const casadi_int *rows;
            double inv;
            if (S->cw.color[c] != color) continue;
            inv = 1.0 / (S->cw.fd_x[c] - x[c]); /* the increment as represented */
            jac_column(sp, c, &b, &e, &rows);
            for (k = b; k < e; ++k) {
                const long r = rows ? (long)rows[k] : k;
                J[c * n + r] = (S->cw.fd_f1[r] - S->cw.fd_f0[r]) * inv;
            }
        }
    }
    return 0;
}

int h2_eval_events(H2Instance *S, double *z)
{
    S->cw.arg[0] = S->v.x;
    S->cw.arg[1] = S->v.u;
    S->cw.arg[2] = S->v.p;
    S->cw.res[0] = z;
    return S->model->events.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_events);
}

int h2_eval_inv_w(H2Instance *S, const double *x, double *w)
{
    S->cw.arg[0] = x;
    S->cw.arg[1] = S->v.p;
    S->cw.arg[2] = S->v.ref;
    S->cw.res[0] = w;
    return S->model->inv_w.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_inv_w);
}

int h2_eval_inv(H2Instance *S, const double *x, const double *w, double *g, double *G)
{
    S->cw.arg[0] = x;
    S->cw.arg[1] = w;
    S->cw.arg[2] = S->v.p;
    S->cw.arg[3] = S->v.ref;
    S->cw.res[0] = g;
    S->cw.res[1] = G;
    return S->model->inv.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_inv);
}

int h2_eval_inv_g(H2Instance *S, const double *x, const double *w, double *g)
{
    S->cw.arg[0] = x;
    S->cw.arg[1] = w;
    S->cw.arg[2] = S->v.p;
    S->cw.arg[3] = S->v.ref;
    S->cw.res[0] = g;
    return S->model->inv_g.eval(S->cw.arg, S->cw.res, S->cw.iw, S->cw.w, S->cw.mem_inv_g);
}
