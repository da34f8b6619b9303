/*
 * cosim.c - Co-Simulation: one communication step with the internal Rosenbrock solver.
 *
 * Inputs are held constant over the step (the ODE is autonomous on [t0, t0 + h]) unless the
 * master set input derivatives (fmi2SetRealInputDerivatives, first order): then each input is
 * the ramp u + udot (tau - t0), the solver sees a non-autonomous ODE with df/dt = f_u udot, and
 * at the end of the step the inputs are advanced to u + udot h (pulled onto their ranges). On
 * failure the states, inputs and the solver memory are rolled back to t0 and fmi2Discard
 * returned.
 *
 * Stall guard: the wall time of one doStep is bounded by the solver parameter
 * max_step_wall_time. The callbacks read the clock; once past the deadline they fail (and keep
 * failing), so ros_integrate returns within a few LU solves and the step is discarded with a
 * message naming the limit.
 */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#endif
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#ifdef _WIN32
#include <windows.h>
#endif

#include "dense_lu.h"
#include "h2fmu_instance.h"

#define H2_FD_MAX_COLOR_SHARE 0.75 /* see h2_solver_prepare */

/* Functions kept out of line so that a profile (benchmarks/dostep_overhead.py) names them. */
#if defined(__GNUC__)
#define H2_NOINLINE __attribute__((noinline))
#else
#define H2_NOINLINE
#endif

typedef struct StepCtx {
    H2Instance *S;
    double deadline; /* wall clock [s] after which the callbacks fail */
    int stalled;     /* set once the deadline has passed */
} StepCtx;

static double wall_seconds(void)
{
#ifdef _WIN32
    LARGE_INTEGER f, c;
    if (!QueryPerformanceFrequency(&f) || !QueryPerformanceCounter(&c)) return 0.0;
    return (double)c.QuadPart / (double)f.QuadPart;
#else
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) return 0.0;
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
}

static int past_deadline(StepCtx *c)
{
    if (!c->stalled && wall_seconds() > c->deadline) c->stalled = 1;
    return c->stalled;
}

static int rhs_cb(void *ctx, const double *x, double *xdot)
{
    StepCtx *c = (StepCtx *)ctx;
    if (past_deadline(c)) return 1;
    return h2_eval_ode(c->S, x, xdot);
}

/* a new Jacobian: the input columns kept with the old one are dropped */
static void drop_input_columns(H2Instance *S)
{
    int k;
    for (k = 0; k < S->model->nu; ++k) S->v.Ju_ok[k] = 0.0;
}

static int jac_cb(void *ctx, const double *x, double *J)
{
    StepCtx *c = (StepCtx *)ctx;
    H2Instance *S = c->S;
    if (past_deadline(c)) return 1;
    drop_input_columns(S);
    return S->jac_fd ? h2_eval_jac_fd(S, x, S->v.u, J) : h2_eval_jac(S, x, J);
}

/* ramped inputs: f, J and df/dt at the inputs of the time set by ramp_time_cb */
static void ramp_time_cb(void *ctx, double t)
{
    H2Instance *S = ((StepCtx *)ctx)->S;
    const double dt = t - S->t_ramp0;
    int k;
    for (k = 0; k < S->model->nu; ++k) S->u_ramp[k] = S->v.u[k] + S->v.udot[k] * dt;
}

static int ramp_rhs_cb(void *ctx, const double *x, double *xdot)
{
    StepCtx *c = (StepCtx *)ctx;
    H2Instance *S = c->S;
    if (past_deadline(c)) return 1;
    return h2_eval_ode_u(S, x, S->u_ramp, xdot);
}

static int ramp_jac_cb(void *ctx, const double *x, double *J)
{
    StepCtx *c = (StepCtx *)ctx;
    H2Instance *S = c->S;
    if (past_deadline(c)) return 1;
    drop_input_columns(S);
    return S->jac_fd ? h2_eval_jac_fd(S, x, S->u_ramp, J) : h2_eval_jac_u(S, x, S->u_ramp, J);
}

/*
 * df/dt = (df/du) udot, with the columns df/du_k of the ramped inputs kept with the Jacobian
 * (when a Jacobian serves several steps; with a fresh one every step, one difference in time):
 * a column missing for the kept Jacobian costs one f (forward difference, the input moved by
 * H2_FT_DT_REL of its change over the communication step: far above rounding, far below the
 * step's curvature), then every doStep reuses it. A W-method needs only an approximation; the
 * other tableaus take a fresh Jacobian, hence fresh columns, every step. The f evaluations
 * are counted here (the engine does not count the calls of its df/dt callback).
 */
#define H2_FT_DT_REL 1e-6
static int ramp_ft_cb(void *ctx, const double *x, const double *f, double *ft)
{
    H2Instance *S = ((StepCtx *)ctx)->S;
    const H2Model *m = S->model;
    const int n = m->nx;
    int k, i, rc;
    if (!S->coeffs.tab->w_method || S->jac_reuse <= 1) {
        /* a Jacobian every step: one difference in time (one f) beats one per ramped input */
        const double dt = H2_FT_DT_REL * S->h_ramp;
        if (!(dt > 0.0)) { /* a communication step too short to difference over: df/dt ~ 0 */
            memset(ft, 0, sizeof(double) * (size_t)n);
            return 0;
        }
        for (k = 0; k < m->nu; ++k) S->u_ramp[k] += S->v.udot[k] * dt;
        S->v.stats.rhs++;
        rc = h2_eval_ode_u(S, x, S->u_ramp, ft);
        /* u_ramp is reset by the engine (set_time) after this call */
        if (rc) return rc;
        for (i = 0; i < n; ++i) ft[i] = (ft[i] - f[i]) / dt;
        return 0;
    }
    memset(ft, 0, sizeof(double) * (size_t)n);
    for (k = 0; k < m->nu; ++k) {
        double *col = S->v.Ju + (size_t)k * n;
        if (S->v.udot[k] == 0.0) continue;
        if (S->v.Ju_ok[k] == 0.0) {
            const double u0 = S->u_ramp[k];
            double du;
            S->u_ramp[k] = u0 + S->v.udot[k] * (H2_FT_DT_REL * S->h_ramp);
            du = S->u_ramp[k] - u0; /* the increment as represented */
            if (!(fabs(du) > 0.0) || !isfinite(du)) {
                /* too short a step to move the input (found by tests/fuzz: a 1e-300 s step
                   gave 0/0 here, kept in the FMU state): a relative increment instead */
                const double inc = 1.4901161193847656e-08 * (fabs(u0) > 1.0 ? fabs(u0) : 1.0);
                S->u_ramp[k] = u0 + (S->v.udot[k] >= 0.0 ? inc : -inc);
                du = S->u_ramp[k] - u0;
            }
            S->v.stats.rhs++;
            rc = h2_eval_ode_u(S, x, S->u_ramp, col);
            S->u_ramp[k] = u0;
            if (rc) return rc;
            for (i = 0; i < n; ++i) col[i] = (col[i] - f[i]) / du;
            for (i = 0; i < n; ++i)
                if (!isfinite(col[i])) { /* not kept (the column is FMU state): the step fails */
                    memset(col, 0, sizeof(double) * (size_t)n);
                    return 1;
                }
            S->v.Ju_ok[k] = 1.0;
        }
        for (i = 0; i < n; ++i) ft[i] += col[i] * S->v.udot[k];
    }
    return 0;
}

/*
 * Projection onto the invariants (the oil mass of each sub-circuit), at the end of the doStep
 * (project_invariants = 1, the default) or after every accepted internal step (2, through the
 * engine's RosOptions.project; it costs an evaluation of the strokes, about a quarter of an f,
 * per step). Either keeps the mass at the communication points exactly; with 1 it drifts by
 * the solver's error within a doStep only. The least change of x in
 * the solver's error norm, min sum_i ((dx_i)/sc_i)^2 with sc_i = atol_i + rtol |x_i|, subject to
 * g(x + dx) = g0, by Newton on the Lagrange conditions with the gradient G at each iterate:
 * dx = -D G^T (G D G^T)^-1 (g(x) - g0), D = diag(sc^2). G is 0 outside the circuit's pressure
 * states, so only pressures move, mostly where a Pa holds the most oil (a node with a vapour
 * cavity takes nearly all of a correction, a liquid node almost none). Converged when every
 * |g_k - g0_k| <= H2_PROJ_RTOL d_k, d_k = |g0_k| + sum_i |G_ki| sc_i; Newton converges in 1-2
 * iterations from a step that passed the error test (the residual is within the tolerance);
 * damped (step halved until the residual falls) where a cavity makes the mass strongly
 * nonlinear in the pressure. Where no step lowers the residual any more (the rounding step of
 * a cavitated node's pressure holds up to about 1e-12 of the mass) a residual below
 * H2_PROJ_ACCEPT is accepted.
 */
#define H2_PROJ_RTOL 1e-15       /* target: a few rounding errors of the mass */
#define H2_PROJ_ACCEPT 1e-11     /* accepted when no step lowers the residual any more */
#define H2_PROJ_MAX_ITER 20
#define H2_PROJ_MAX_HALVINGS 10

/* Record why a projection failed (for the discard message); returns 1. */
static int proj_fail(H2Instance *S, const char *what, int it, int k, double value)
{
    snprintf(S->proj_why, sizeof(S->proj_why), "%s (iteration %d, index %d, value %.6g)", what,
             it, k, value);
    return 1;
}

/* max_k |g_k - g0_k| / d_k at the invariants in S->inv_g (d: S->inv_d, the scale of each
   invariant); residuals into r (ninv), the worst k into *worst_k; NaN if any is not finite */
static double proj_residual(const H2Instance *S, double *r, int *worst_k)
{
    double worst = 0.0;
    int k, bad = 0;
    *worst_k = 0;
    for (k = 0; k < S->model->ninv; ++k) {
        const double rel = fabs(S->inv_g[k] - S->inv_g0[k]) / S->inv_d[k];
        r[k] = S->inv_g[k] - S->inv_g0[k];
        if (!isfinite(rel)) bad = 1;
        else if (rel > worst) { worst = rel; *worst_k = k; }
    }
    return bad ? NAN : worst;
}

/* The columns of the gradient G (ninv x nx, column-major) with a nonzero entry into cols; their
   number. G is 0 outside the corrected states: the loops over its columns skip the rest (an
   added 0 changes nothing). */
static int gradient_columns(const H2Instance *S, int *cols)
{
    const int n = S->model->nx, q = S->model->ninv;
    int i, k, nc = 0;
    for (i = 0; i < n; ++i)
        for (k = 0; k < q; ++k)
            if (S->inv_G[k + (size_t)i * q] != 0.0) {
                cols[nc++] = i;
                break;
            }
    return nc;
}

H2_NOINLINE static int project_cb(void *ctx, double t, double *x)
{
    StepCtx *c = (StepCtx *)ctx;
    H2Instance *S = c->S;
    const H2Model *m = S->model;
    const int n = m->nx, q = m->ninv;
    const double rtol = S->sp_eff[H2_SP_RTOL];
    const double *G = S->inv_G;
    double *M = S->inv_M, *lam = S->inv_lam, *dx = S->inv_dx, *xt = S->inv_xt, sum = 0.0, res;
    int *cols = S->inv_cols;
    int it, i, j, k, kw, nc, ncorr = 0;
    (void)t; /* the invariants do not depend on time or inputs (checked by the exporter) */
    if (past_deadline(c)) return proj_fail(S, "stall guard", 0, -1, 0.0);
    memcpy(S->inv_x, x, sizeof(double) * (size_t)n);
    if (h2_eval_inv_w(S, x, S->inv_w) != 0) /* fixed: only G's states move */
        return proj_fail(S, "invariant geometry not evaluable", 0, -1, 0.0);
    if (h2_eval_inv(S, x, S->inv_w, S->inv_g, S->inv_G) != 0)
        return proj_fail(S, "invariants not evaluable", 0, -1, 0.0);
    nc = gradient_columns(S, cols);
    /* scale of each invariant: |g0| plus what one tolerance of every corrected state holds
       (never 0, even for a sub-circuit whose mass is near 0: column separation) */
    for (k = 0; k < q; ++k) {
        double v = fabs(S->inv_g0[k]);
        for (j = 0; j < nc; ++j) {
            i = cols[j];
            v += fabs(G[k + (size_t)i * q]) * (S->atol[i] + rtol * fabs(x[i]));
        }
        S->inv_d[k] = v;
    }
    res = proj_residual(S, lam, &kw);
    if (!isfinite(res)) return proj_fail(S, "invariants not finite", 0, kw, res);
    for (it = 0; res > H2_PROJ_RTOL; ++it) {
        double alpha = 1.0, res_t = res;
        int halvings = 0, descent = 0, jj;
        if (it == H2_PROJ_MAX_ITER) {
            if (res <= H2_PROJ_ACCEPT) break; /* at the rounding floor of a cavitated node */
            return proj_fail(S, "no convergence", it, kw, res);
        }
        if (past_deadline(c)) return proj_fail(S, "stall guard", it, -1, res);
        if (it > 0) { /* G at this iterate (the trial points evaluate g alone) */
            if (h2_eval_inv(S, x, S->inv_w, S->inv_g, S->inv_G) != 0)
                return proj_fail(S, "invariants not evaluable", it, -1, res);
            nc = gradient_columns(S, cols);
        }
        for (j = 0; j < q; ++j)
            for (k = 0; k < q; ++k) {
                double v = 0.0;
                for (jj = 0; jj < nc; ++jj) {
                    const double sc = S->atol[cols[jj]] + rtol * fabs(x[cols[jj]]);
                    v += G[j + (size_t)cols[jj] * q] * G[k + (size_t)cols[jj] * q] * sc * sc;
                }
                M[j + (size_t)k * q] = v;
            }
        if (lu_factor(q, M, S->inv_piv) != 0)
            return proj_fail(S, "gradients singular", it, -1, res);
        lu_solve(q, M, S->inv_piv, lam);
        memset(dx, 0, sizeof(double) * (size_t)n);
        for (jj = 0; jj < nc; ++jj) {
            const double sc = S->atol[cols[jj]] + rtol * fabs(x[cols[jj]]);
            double gl = 0.0;
            i = cols[jj];
            for (k = 0; k < q; ++k) gl += G[k + (size_t)i * q] * lam[k];
            dx[i] = -sc * sc * gl;
        }
        /* damped: the full Newton step, halved until the residual falls (a cavity's volume is
           cubic in the pressure, and a full step can overshoot); a step never takes a state
           down across its bound (one already below it is the engine's business). The trial
           points need the invariants alone (h2g_inv_g, about a third of the cost with the
           gradient). */
        for (;;) {
            int ok = 1;
            for (i = 0; i < n; ++i) {
                xt[i] = x[i] + alpha * dx[i];
                if (!isfinite(xt[i]) || (dx[i] < 0.0 && xt[i] < S->x_lo[i])) ok = 0;
            }
            if (ok && h2_eval_inv_g(S, xt, S->inv_w, S->inv_g) == 0) {
                res_t = proj_residual(S, lam, &kw);
                if (res_t < res) { descent = 1; break; }
            }
            if (++halvings > H2_PROJ_MAX_HALVINGS) break;
            alpha *= 0.5;
        }
        if (!descent) {
            /* no step lowers the residual: the rounding floor (a Pa of a cavitated node holds
               up to 1e-12 of the mass), accepted if small, else a failure */
            if (res <= H2_PROJ_ACCEPT) {
                if (h2_eval_inv_g(S, x, S->inv_w, S->inv_g) != 0) /* g back at x */
                    return proj_fail(S, "invariants not evaluable", it, -1, res);
                break;
            }
            return proj_fail(S, "no descent", it, kw, res);
        }
        memcpy(x, xt, sizeof(double) * (size_t)n);
        res = res_t;
    }
    for (i = 0; i < n; ++i) { /* the correction in units of the tolerance, RMS over the
                                 corrected states (a diagnostic, logged per doStep) */
        const double d = x[i] - S->inv_x[i];
        if (d != 0.0) {
            const double sc = S->atol[i] + rtol * fabs(S->inv_x[i]);
            sum += (d / sc) * (d / sc);
            ++ncorr;
        }
    }
    if (ncorr > 0 && sqrt(sum / ncorr) > S->proj_max) S->proj_max = sqrt(sum / ncorr);
    return 0;
}

/*
 * The reference of the projection at the start of a doStep: the invariants g0 at S->v.x.
 * After a doStep that ended with a projection (project_invariants = 1), the invariants at its
 * end state were the last thing the projection evaluated; while the state is still that one
 * (compared bitwise) they are reused: the same function of the same arguments (the invariants
 * depend on the states, parameters and reference values only, and the strokes they take from
 * the uncorrected states are the same), so the same numbers, one evaluation of the strokes and
 * of the invariants fewer per doStep. 1 if g0 is finite (the projection can run), else 0.
 */
H2_NOINLINE static int proj_start(H2Instance *S)
{
    const H2Model *m = S->model;
    int k, ok = 1;
    if (S->inv_gc_valid && memcmp(S->inv_xc, S->v.x, sizeof(double) * (size_t)m->nx) == 0) {
        memcpy(S->inv_g0, S->inv_gc, sizeof(double) * (size_t)m->ninv);
    } else if (h2_eval_inv_w(S, S->v.x, S->inv_w) != 0 ||
               h2_eval_inv(S, S->v.x, S->inv_w, S->inv_g0, S->inv_G) != 0) {
        return 0;
    }
    S->inv_gc_valid = 0;
    for (k = 0; k < m->ninv; ++k) ok = ok && isfinite(S->inv_g0[k]);
    return ok;
}

/* 1 if any input has a nonzero derivative */
static int ramps_on(const H2Instance *S)
{
    int k;
    for (k = 0; k < S->model->nu; ++k)
        if (S->v.udot[k] != 0.0) return 1;
    return 0;
}

/* The inputs at t0 + h of their ramps, pulled onto their declared ranges. */
static void advance_inputs(H2Instance *S, double h)
{
    const H2Model *m = S->model;
    int k;
    for (k = 0; k < m->nvars; ++k) {
        const H2VarInfo *vi = &m->vars[k];
        double v;
        if (vi->kind != H2_KIND_INPUT || S->v.udot[vi->index] == 0.0) continue;
        v = S->v.u[vi->index] + S->v.udot[vi->index] * h;
        S->v.u[vi->index] = v < vi->min ? vi->min : (v > vi->max ? vi->max : v);
    }
}

int h2_apply_preset(H2Instance *S)
{
    const H2Model *m = S->model;
    const int k = (int)S->v.sp[H2_SP_PRESET];
    const int chosen = S->v.sp_set[H2_SP_PRESET] >= (double)H2_SET_MASTER;
    int j;
    if (k < 0 || k >= m->npresets) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "solver_preset = %d: expected 0 to %d", k,
               m->npresets - 1);
        return -1;
    }
    for (j = 0; j < H2_SP_COUNT; ++j) {
        const double by = S->v.sp_set[j], pv = m->presets[(size_t)k * H2_SP_COUNT + j];
        S->sp_eff[j] = S->v.sp[j];
        if (j == H2_SP_PRESET || by >= (double)H2_SET_MASTER || isnan(pv)) continue;
        if (by == (double)H2_SET_START || chosen) S->sp_eff[j] = pv;
    }
    return 0;
}

int h2_solver_check(H2Instance *S)
{
    const int method = (int)S->sp_eff[H2_SP_METHOD];
    if (S->type == fmi2CoSimulation && ros_method_explicit(method) == ROS_EXPLICIT_RK4 &&
        !(S->sp_eff[H2_SP_FIXED_STEP] > 0.0)) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "solver = %d (RK4) takes fixed steps only and fixed_step = %g: expected "
               "fixed_step > 0 (the communication step, for real time), or solver = 4 (DOPRI5) or "
               "5 (AUTO) for error-controlled steps", method, S->sp_eff[H2_SP_FIXED_STEP]);
        return -1;
    }
    return 0;
}

int h2_solver_prepare(H2Instance *S)
{
    const H2Model *m = S->model;
    const int chosen = (int)S->sp_eff[H2_SP_METHOD];
    const int method = chosen == ROS_METHOD_DEFAULT
                           ? ros_default_method(S->sp_eff[H2_SP_FIXED_STEP] > 0.0)
                           : chosen;
    const RosTableau *tab = ros_tableau(method);
    int i;
    if (!tab || ros_coeffs(tab, &S->coeffs) != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "method = %d: no such Rosenbrock tableau", method);
        return -1;
    }
    S->coeffs.explicit_mode = ros_method_explicit(method);
    for (i = 0; i < m->nx; ++i) {
        /* only states whose spec asks for a solver bound (Var.solver_floor) are bounded: a
           state's min alone is not enforced (the valve lags sit at their 0.3 A minimum, and
           ROS34PW2 undershoots a decaying lag on long steps, a harmless error) */
        const int k = m->x_floor_param[i];
        const double lo = k >= 0 ? S->v.p[k] + m->x_floor_offset[i] : -INFINITY;
        S->atol[i] = S->sp_eff[H2_SP_ATOL] * m->x_nominal[i];
        S->x_lo[i] = k >= 0 && m->x_min[i] > lo ? m->x_min[i] : lo;
    }
    S->jac_reuse = S->sp_eff[H2_SP_JAC_REUSE] >= 1.0
                       ? (int)S->sp_eff[H2_SP_JAC_REUSE]
                       : ros_default_jac_reuse(S->sp_eff[H2_SP_FIXED_STEP] > 0.0);
    /* W-methods take any Jacobian approximation: coloured forward differences cost ncolor + 1
       evaluations of f. On the H2 variants (sparse: 22 colours of 44 columns, 33 of 56) that
       is 1.6-2.3x cheaper than the AD Jacobian through the loop-closure Newton solves (about
       37 and 77 f, fmu_build/README.md); on the reference cars (22 of 26, 33 of 38) the AD one
       is as cheap or cheaper. Deterministic rule, so that results do not depend on timing:
       differences when at most H2_FD_MAX_COLOR_SHARE of the columns need their own colour.
       The other tableaus need the exact Jacobian. */
    S->jac_fd = tab->w_method && (double)(S->cw.ncolor + 1) <= H2_FD_MAX_COLOR_SHARE * m->nx;
    return 0;
}

static const char *ros_status_name(RosStatus s)
{
    switch (s) {
    case ROS_OK: return "ok";
    case ROS_FAIL_RHS: return "non-finite right-hand side";
    case ROS_FAIL_REJECTS: return "too many rejected steps";
    case ROS_FAIL_HMIN: return "step size too small";
    case ROS_FAIL_MAXSTEPS: return "too many steps";
    case ROS_FAIL_SINGULAR: return "singular iteration matrix";
    case ROS_FAIL_BOUND: return "state below its physical bound";
    case ROS_FAIL_PROJECT: return "projection onto the invariants failed";
    case ROS_SWITCH: return "method switch"; /* internal to ros_integrate, never returned */
    }
    return "unknown failure";
}

/* The variable table row of continuous state i, or NULL. */
static const H2VarInfo *state_row(const H2Model *m, int i)
{
    int k;
    for (k = 0; k < m->nvars; ++k)
        if (m->vars[k].kind == H2_KIND_STATE && m->vars[k].index == i) return &m->vars[k];
    return NULL;
}

/*
 * After a discarded doStep: why a retry cannot help, or NULL if a smaller step may.
 * FMI 2.0 lets the master retry a discarded step with a smaller one (4.2.2, fmi2DoStep) and
 * tells it to stop (fmi2Terminate) when fmi2GetBooleanStatus(fmi2Terminated) is fmi2True
 * (4.2.3). fmpy retries the very same step for as long as that is fmi2False, so a discard
 * that no retry can help must say so. The internal solver controls its own steps: where it
 * failed, they had already shrunk to the minimum, or the failure does not depend on the
 * communication step (the stall guards, fixed steps, a bound the solution itself reaches, a
 * singular matrix, a projection that fails). Only an adaptive step whose f was not finite or
 * whose error could not be met in 10 tries may do better over a shorter step (the blow-up of
 * a solution: a step that ends before it). The flag is advice: a master may still retry, and
 * a completed step clears it.
 */
static const char *no_retry_reason(RosStatus rs, int stalled, const RosOptions *opt)
{
    if (stalled) return "the stall guard found the solver stuck";
    if (opt->h_fixed > 0.0) /* whatever failed: a divergence, a projection that fails on it */
        return "fixed_step, not the communication step, sets the solver's steps";
    switch (rs) {
    case ROS_FAIL_MAXSTEPS: return "the solver took its largest number of steps in one call";
    case ROS_FAIL_HMIN:
        return "the solver's own step fell to its minimum inside this step: a smaller "
               "communication step cannot take the run past that point";
    case ROS_FAIL_BOUND: return "the solution itself reaches the bound";
    case ROS_FAIL_SINGULAR: return "the iteration matrix is singular even for tiny steps";
    case ROS_FAIL_PROJECT: return "the solution cannot be projected onto the invariants";
    default: return NULL;
    }
}

/* Log the discard of the doStep from t0 by h (cause rs, details why) with what the master can
   do, and set the instance's discard memory and fmi2Terminated (see no_retry_reason). */
static void log_discard(H2Instance *S, RosStatus rs, int stalled, const RosOptions *opt,
                        const char *why, double t0, double h)
{
    const H2Model *m = S->model;
    const char *cannot = no_retry_reason(rs, stalled, opt);
    const double eps = 1e-12 * (1.0 + fabs(t0)); /* as fmi2DoStep compares points */
    char cause[H2_MSG_LEN], advice[H2_MSG_LEN];
    const char *hint;

    S->discard_count = (S->discard_count > 0 && fabs(t0 - S->discard_t) <= eps)
                           ? S->discard_count + 1
                           : 1;
    S->discard_t = t0;
    S->terminated = cannot != NULL || S->discard_count >= 2;

    if (stalled) {
        snprintf(cause, sizeof(cause), ": stall guard, wall time above max_step_wall_time = "
                 "%.6g s", S->sp_eff[H2_SP_MAX_WALL_TIME]);
        hint = "; raise max_step_wall_time if this step is legitimately long";
    } else if (rs == ROS_FAIL_BOUND && S->rw.bound_state >= 0) {
        const int i = S->rw.bound_state;
        const H2VarInfo *row = state_row(m, i);
        snprintf(cause, sizeof(cause), " (%s): %s; state %d is %s, whose minimum is %.6g %s",
                 ros_status_name(rs), why, i, row ? row->name : "?", S->x_lo[i],
                 row ? row->unit : "");
        hint = "; a tighter rtol may keep the solution off the bound, if it is the solver's "
               "error that reaches it";
    } else {
        snprintf(cause, sizeof(cause), " (%s): %s", ros_status_name(rs), why);
        hint = opt->h_fixed > 0.0 && S->coeffs.explicit_mode == ROS_EXPLICIT_ONLY
                   ? "; fixed steps of the explicit DOPRI5 (solver = 4) are stable only while "
                     "fixed_step times the largest |eigenvalue| of the model stays below about "
                     "3.3 (real eigenvalues) or about 1 (lightly damped oscillations): take a "
                     "smaller fixed_step, solver = 6 (RK4, about 2.8 for both), or solver = 1"
               : opt->h_fixed > 0.0 && S->coeffs.explicit_mode == ROS_EXPLICIT_RK4
                   ? "; fixed steps of the explicit RK4 (solver = 6) are stable only while "
                     "fixed_step times the largest |eigenvalue| of the model stays below about "
                     "2.8: take a smaller fixed_step, or solver = 1"
               : opt->h_fixed > 0.0 ? "; take a smaller fixed_step or fixed_step = 0"
                                    : "; other tolerances may help";
    }
    if (cannot)
        snprintf(advice, sizeof(advice), "Not retryable (%s): fmi2Terminated is now true, "
                 "stop the simulation here (fmi2Terminate)%s.", cannot, hint);
    else if (S->terminated)
        snprintf(advice, sizeof(advice), "Discarded from this point %d times since the last "
                 "completed step: fmi2Terminated is now true, stop the simulation here "
                 "(fmi2Terminate)%s.", S->discard_count, hint);
    else
        snprintf(advice, sizeof(advice), "Retry with a smaller communication step%s; a second "
                 "discard from this point sets fmi2Terminated.", hint);
    h2_log(S, fmi2Discard, H2_LOG_DISCARD,
           "fmi2DoStep from t = %.16g s by %.6g s discarded%s. States rolled back to t = "
           "%.16g s. %s", t0, h, cause, S->v.t, advice);
}

fmi2Status h2_do_step(H2Instance *S, double t0, double h)
{
    const H2Model *m = S->model;
    const RosMemory mem_save = S->v.rmem;
    const RosStats st0 = S->v.stats;
    const int ramp = ramps_on(S);
    RosOptions opt;
    RosStatus rs;
    char why[H2_MSG_LEN];
    StepCtx ctx;
    int project; /* H2_SP_PROJECT in effect for this step: 0 off, 1 at t0 + h, 2 every step */

    ctx.S = S;
    ctx.stalled = 0;
    ctx.deadline = wall_seconds() + S->sp_eff[H2_SP_MAX_WALL_TIME];

    opt.rtol = S->sp_eff[H2_SP_RTOL];
    opt.atol = S->atol;
    opt.h_max = S->sp_eff[H2_SP_MAX_STEP];
    opt.h_fixed = S->sp_eff[H2_SP_FIXED_STEP];
    opt.jac_reuse = S->jac_reuse;
    opt.x_min = S->x_lo;
    opt.set_time = ramp ? ramp_time_cb : NULL;
    opt.ft = ramp ? ramp_ft_cb : NULL;
    opt.project = NULL;
    opt.span = h;
    S->proj_max = 0.0;
    project = 0;
    if (m->ninv > 0 && S->sp_eff[H2_SP_PROJECT] != 0.0 && proj_start(S)) {
        /* held to their values at t0: at t0 + h (1) or after every internal step (2) */
        project = (int)S->sp_eff[H2_SP_PROJECT];
        if (project == 2) opt.project = project_cb;
    }
    if (m->ninv > 0 && S->sp_eff[H2_SP_PROJECT] != 0.0 && !project)
        h2_log(S, fmi2Warning, H2_LOG_WARNING,
               "fmi2DoStep from t = %.16g s: the invariants (oil mass) are not finite at the "
               "start of the step; not projected in this step", t0);
    memcpy(S->x_save, S->v.x, sizeof(double) * (size_t)m->nx);
    S->t_ramp0 = t0;
    S->h_ramp = h;

    rs = ros_integrate(&S->coeffs, &S->rw, &S->v.rmem, &S->v.stats, &opt,
                       ramp ? ramp_rhs_cb : rhs_cb, ramp ? ramp_jac_cb : jac_cb, &ctx, t0, t0 + h,
                       S->v.x, why, sizeof(why));
    S->y_valid = 0;
    S->xdot_valid = 0;
    if (rs == ROS_OK && project == 1 && project_cb(&ctx, t0 + h, S->v.x) != 0) {
        rs = ROS_FAIL_PROJECT;
        snprintf(why, sizeof(why), "at t = %.16g s: %s", t0 + h, S->proj_why);
    } else if (rs == ROS_FAIL_PROJECT) { /* after internal steps (project_invariants = 2) */
        const size_t len = strlen(why);
        snprintf(why + len, sizeof(why) - len, "; last failure: %s", S->proj_why);
    }
    if (rs != ROS_OK) {
        memcpy(S->v.x, S->x_save, sizeof(double) * (size_t)m->nx);
        S->v.rmem = mem_save;
        S->v.rmem.jac_valid = 0; /* the kept Jacobian may have been overwritten */
        S->rw.lu_h = 0.0;
        S->v.mode = H2_MODE_STEP_FAILED;
        S->v.last_step_status = fmi2Discard;
        log_discard(S, rs, ctx.stalled, &opt, why, t0, h);
        return fmi2Discard;
    }
    if (project == 1) { /* the invariants at the end state: the next doStep's reference */
        memcpy(S->inv_gc, S->inv_g, sizeof(double) * (size_t)m->ninv);
        memcpy(S->inv_xc, S->v.x, sizeof(double) * (size_t)m->nx);
        S->inv_gc_valid = 1;
    }
    if (ramp) advance_inputs(S, h);
    S->v.t = t0 + h;
    S->v.mode = H2_MODE_STEP_COMPLETE;
    S->terminated = 0;
    S->discard_count = 0;
    S->v.last_step_status = fmi2OK;
    if (!S->log_on[H2_LOG_SOLVER]) return fmi2OK; /* the message below costs a few us */
    why[0] = '\0';
    if (project)
        snprintf(why, sizeof(why), "; invariants held %s, largest correction %.3g tolerances "
                 "(RMS)", project == 2 ? "at every step" : "at t", S->proj_max);
    h2_log(S, fmi2OK, H2_LOG_SOLVER,
           "%s step to t = %.16g s: %ld steps, %ld rejected, %ld f, %ld J, %ld LU (next h %.3g s)"
           "%s",
           ros_method_name(&S->coeffs), S->v.t, S->v.stats.steps - st0.steps,
           S->v.stats.rejected - st0.rejected, S->v.stats.rhs - st0.rhs,
           S->v.stats.jac - st0.jac, S->v.stats.lu - st0.lu, S->v.rmem.h_next, why);
    return fmi2OK;
}
