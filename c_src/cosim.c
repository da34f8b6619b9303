/*
 * cosim.c - Co-Simulation: one communication step with the internal Rosenbrock solver.
 *
 * Inputs are held constant over the step, so the ODE is autonomous on [t0, t0 + h]. On
 * failure the states and the solver memory are rolled back to t0 and fmi2Discard returned.
 *
 * Stall guard: the wall time of one doStep is bounded by the solver parameter
 * max_step_wall_time. The callbacks read the clock; once past the deadline they fail (and keep
 * failing), so ros_integrate returns within a few LU solves and the step is discarded with a
 * message naming the limit.
 */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#endif
#include <string.h>
#include <time.h>
#ifdef _WIN32
#include <windows.h>
#endif

#include "h2fmu_instance.h"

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

static int jac_cb(void *ctx, const double *x, double *J)
{
    StepCtx *c = (StepCtx *)ctx;
    if (past_deadline(c)) return 1;
    return h2_eval_jac(c->S, x, J);
}

int h2_solver_prepare(H2Instance *S)
{
    const H2Model *m = S->model;
    const int chosen = (int)S->v.sp[H2_SP_METHOD];
    const int method = chosen == ROS_METHOD_DEFAULT
                           ? ros_default_method(S->v.sp[H2_SP_FIXED_STEP] > 0.0)
                           : chosen;
    const RosTableau *tab = ros_tableau(method);
    int i;
    if (!tab || ros_coeffs(tab, &S->coeffs) != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "method = %d: no such Rosenbrock tableau", method);
        return -1;
    }
    for (i = 0; i < m->nx; ++i) S->atol[i] = S->v.sp[H2_SP_ATOL] * m->x_nominal[i];
    S->jac_reuse = S->v.sp[H2_SP_JAC_REUSE] >= 1.0
                       ? (int)S->v.sp[H2_SP_JAC_REUSE]
                       : ros_default_jac_reuse(S->v.sp[H2_SP_FIXED_STEP] > 0.0);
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
    }
    return "unknown failure";
}

fmi2Status h2_do_step(H2Instance *S, double t0, double h)
{
    const H2Model *m = S->model;
    const RosMemory mem_save = S->v.rmem;
    const RosStats st0 = S->v.stats;
    RosOptions opt;
    RosStatus rs;
    char why[H2_MSG_LEN];
    StepCtx ctx;

    ctx.S = S;
    ctx.stalled = 0;
    ctx.deadline = wall_seconds() + S->v.sp[H2_SP_MAX_WALL_TIME];

    opt.rtol = S->v.sp[H2_SP_RTOL];
    opt.atol = S->atol;
    opt.h_max = S->v.sp[H2_SP_MAX_STEP];
    opt.h_fixed = S->v.sp[H2_SP_FIXED_STEP];
    opt.jac_reuse = S->jac_reuse;
    memcpy(S->x_save, S->v.x, sizeof(double) * (size_t)m->nx);

    rs = ros_integrate(&S->coeffs, &S->rw, &S->v.rmem, &S->v.stats, &opt, rhs_cb, jac_cb, &ctx, t0,
                       t0 + h, S->v.x, why, sizeof(why));
    S->y_valid = 0;
    S->xdot_valid = 0;
    if (rs != ROS_OK) {
        memcpy(S->v.x, S->x_save, sizeof(double) * (size_t)m->nx);
        S->v.rmem = mem_save;
        S->v.rmem.jac_valid = 0; /* the kept Jacobian may have been overwritten */
        S->rw.lu_h = 0.0;
        S->v.mode = H2_MODE_STEP_FAILED;
        S->v.last_step_status = fmi2Discard;
        if (ctx.stalled) {
            h2_log(S, fmi2Discard, H2_LOG_DISCARD,
                   "fmi2DoStep from t = %.16g s by %.6g s discarded: stall guard, wall time above "
                   "max_step_wall_time = %.6g s. States rolled back to t = %.16g s; retry with "
                   "a smaller communication step, or raise max_step_wall_time.",
                   t0, h, S->v.sp[H2_SP_MAX_WALL_TIME], S->v.t);
            return fmi2Discard;
        }
        h2_log(S, fmi2Discard, H2_LOG_DISCARD,
               "fmi2DoStep from t = %.16g s by %.6g s discarded (%s): %s. States rolled back to "
               "t = %.16g s; retry with a smaller communication step or other tolerances.",
               t0, h, ros_status_name(rs), why, S->v.t);
        return fmi2Discard;
    }
    S->v.t = t0 + h;
    S->v.mode = H2_MODE_STEP_COMPLETE;
    S->v.last_step_status = fmi2OK;
    h2_log(S, fmi2OK, H2_LOG_SOLVER,
           "%s step to t = %.16g s: %ld steps, %ld rejected, %ld f, %ld J, %ld LU (next h %.3g s)",
           S->coeffs.tab->name, S->v.t, S->v.stats.steps - st0.steps,
           S->v.stats.rejected - st0.rejected, S->v.stats.rhs - st0.rhs,
           S->v.stats.jac - st0.jac, S->v.stats.lu - st0.lu, S->v.rmem.h_next);
    return fmi2OK;
}
