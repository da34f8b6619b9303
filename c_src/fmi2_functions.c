/*
 * fmi2_functions.c - every FMI 2.0 entry point (Model Exchange and Co-Simulation), generic.
 *
 * Never edited per variant: the variant is the constant h2fmu_model (generated glue). Each
 * entry point checks the instance's state and its arguments first and refuses a bad call with
 * fmi2Error and a logged message naming the variable, the value and what was expected; a
 * refused call changes nothing, so the instance stays usable. Functions whose capability flag
 * is false are exported too and say so.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "h2fmu_instance.h"

/* Two communication points are the same if they differ by less than this times (1 + |t|). */
#define H2_TIME_EPS_REL 1e-12
/* What a non-finite derivative means in Model Exchange: the importer's integrator diverged. */
#define H2_ME_BLOWUP_HINT                                                                      \
    "Likely cause: the importer's integration step is too large for this stiff model (an "     \
    "explicit method such as forward Euler diverges). Use the Co-Simulation interface (its "   \
    "own implicit solver), an implicit/stiff solver (BDF, CVODE), or a much smaller step; "    \
    "if none helps, check the parameters and inputs."
/* A value this close to a range limit (relative to |limit|) is taken as the limit: masters
   that interpolate inputs produce 1.6000000000000003 for a 1.6 A limit. Relative only, so that
   a tiny limit (rtol >= 1e-12, atol >= 1e-14) still refuses 0. */
#define H2_RANGE_RTOL 1e-12
/* Most fixed_step substeps one fmi2DoStep may take: the adaptive solver's own limit
   (ROS_MAX_STEPS). Beyond, the call is refused before it starts: a 10 ms step at the smallest
   accepted fixed_step would otherwise run for hours, and the substep count overflow a long. */
#define H2_MAX_FIXED_SUBSTEPS 1e6

/* An FMU state snapshot: the serialised layout of fmu_state.c, in memory. */
typedef struct H2FmuState {
    size_t size;            /* bytes in data */
    unsigned char data[];   /* h2_state_size(model) bytes */
} H2FmuState;

/* ---- logging ------------------------------------------------------------------------------ */

/* Copy src to dst doubling every '%', since loggers treat the message as a format string. */
static void escape_percent(const char *src, char *dst, size_t len)
{
    size_t j = 0;
    for (; *src && j + 2 < len; ++src) {
        if (*src == '%') dst[j++] = '%';
        dst[j++] = *src;
    }
    dst[j] = '\0';
}

void h2_log(H2Instance *S, fmi2Status status, H2LogCategory cat, const char *fmt, ...)
{
    char buf[H2_MSG_LEN], esc[2 * H2_MSG_LEN];
    va_list ap;
    if (!S || !S->logger || !S->log_on[cat]) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    escape_percent(buf, esc, sizeof(esc));
    S->logger(S->env, S->name, status, S->model->log_categories[cat], esc);
}

static const char *mode_name(int mode)
{
    switch (mode) {
    case H2_MODE_INSTANTIATED: return "instantiated";
    case H2_MODE_INIT: return "initialization mode";
    case H2_MODE_EVENT: return "event mode";
    case H2_MODE_CONTINUOUS: return "continuous-time mode";
    case H2_MODE_STEP_COMPLETE: return "step complete";
    case H2_MODE_STEP_FAILED: return "step failed";
    case H2_MODE_TERMINATED: return "terminated";
    default: return "unknown state";
    }
}

/* 1 if the instance is in one of the states of mask, else log and 0. */
static int allowed(H2Instance *S, const char *fname, int mask)
{
    char list[256] = "";
    int bit;
    if (S->v.mode & mask) return 1;
    for (bit = 1; bit <= H2_MODE_TERMINATED; bit <<= 1) {
        if (!(mask & bit)) continue;
        if (list[0]) strncat(list, ", ", sizeof(list) - strlen(list) - 1);
        strncat(list, mode_name(bit), sizeof(list) - strlen(list) - 1);
    }
    h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: not allowed in %s (allowed in: %s)", fname,
           mode_name(S->v.mode), list);
    return 0;
}

static int check_type(H2Instance *S, const char *fname, fmi2Type type)
{
    if (S->type == type) return 1;
    h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: this instance was instantiated for %s", fname,
           S->type == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
    return 0;
}

/* Entry guards: bind S, log the call, check the interface type, then the state. */
#define ENTER_TYPED(fname, mask, type_ok)                                                      \
    H2Instance *S = (H2Instance *)c;                                                           \
    if (!S) return fmi2Error;                                                                  \
    h2_log(S, fmi2OK, H2_LOG_CALL, "%s", fname);                                               \
    if (!(type_ok) || !allowed(S, fname, mask)) return fmi2Error
#define ENTER(fname, mask) ENTER_TYPED(fname, mask, 1)
#define ENTER_ME(fname, mask) ENTER_TYPED(fname, mask, check_type(S, fname, fmi2ModelExchange))
#define ENTER_CS(fname, mask) ENTER_TYPED(fname, mask, check_type(S, fname, fmi2CoSimulation))

#define REFUSE(...)                                                                            \
    do {                                                                                       \
        h2_log(S, fmi2Error, H2_LOG_ERROR, __VA_ARGS__);                                       \
        return fmi2Error;                                                                      \
    } while (0)

#define NEED_ARRAY(fname, ptr, n)                                                              \
    if ((n) > 0 && !(ptr)) REFUSE("%s: argument %s is NULL", fname, #ptr)

/* ---- instance values ---------------------------------------------------------------------- */

static void set_defaults(H2Instance *S, int reset_stats)
{
    const H2Model *m = S->model;
    int k;
    S->v.mode = H2_MODE_INSTANTIATED;
    S->v.last_step_status = fmi2OK;
    S->v.t = 0.0;
    S->t_floor = 0.0;
    S->terminated = 0;
    S->discard_count = 0;
    S->discard_t = 0.0;
    S->v.t_stop = 0.0;
    S->v.t_stop_defined = 0;
    S->v.init_res = 0.0;
    memset(S->v.x, 0, sizeof(double) * (size_t)m->nx);
    memset(S->v.ref, 0, sizeof(double) * (size_t)m->nref);
    for (k = 0; k < m->nvars; ++k) {
        const H2VarInfo *vi = &m->vars[k];
        if (vi->kind == H2_KIND_PARAM) S->v.p[vi->index] = vi->start;
        if (vi->kind == H2_KIND_INPUT) S->v.u[vi->index] = vi->start;
        if (vi->kind == H2_KIND_INPUT) S->v.udot[vi->index] = S->v.Ju_ok[vi->index] = 0.0;
        if (vi->kind == H2_KIND_SOLVER) S->v.sp[vi->index] = vi->start;
    }
    for (k = 0; k < H2_SP_COUNT; ++k) S->v.sp_set[k] = (double)H2_SET_START;
    memset(S->v.ev_side, 0, sizeof(double) * (size_t)m->nz);
    memset(&S->v.rmem, 0, sizeof(S->v.rmem));
    if (reset_stats) {
        memset(&S->v.stats, 0, sizeof(S->v.stats));
        memset(S->rw.limit_count, 0, sizeof(int) * (size_t)m->nx);
    }
    S->rw.lu_h = 0.0;
    S->rw.f0_valid = 0;
    S->inv_gc_valid = 0;
    S->pd_valid = 0;
    S->y_valid = S->xdot_valid = S->init_valid = 0;
}

/* Static equilibrium for the current u, p (paper eq. 32 at rest); 0 or -1 with a message. */
/* Name of the variable of a kind with index i (the variable table row), "?" if none. */
static const char *kind_name(const H2Model *m, H2VarKind kind, int i)
{
    int k;
    for (k = 0; k < m->nvars; ++k)
        if (m->vars[k].kind == kind && m->vars[k].index == i) return m->vars[k].name;
    return "?";
}

/* A failed initialisation leaves no partial (possibly non-finite) states behind: they would
   be saved into FMU states that no instance could load back. */
static int init_failed(H2Instance *S)
{
    memset(S->v.x, 0, sizeof(double) * (size_t)S->model->nx);
    memset(S->v.ref, 0, sizeof(double) * (size_t)S->model->nref);
    return -1;
}

static int ensure_init(H2Instance *S, const char *fname)
{
    const H2Model *m = S->model;
    double res = NAN;
    int k, rc;
    if (S->init_valid) return 0;
    if (m->nchecks > 0) { /* relations between parameters that their ranges cannot express */
        double *g = S->cw.checks_g;
        rc = h2_eval_checks(S, g);
        if (rc != 0) {
            h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: parameter check function %s failed (code %d)",
                   fname, m->checks.name, rc);
            return -1;
        }
        for (k = 0; k < m->nchecks; ++k) {
            if (!(g[k] > 0.0)) { /* g[k] is the relation itself: 1 holds, 0 (or NaN) not */
                h2_log(S, fmi2Error, H2_LOG_ERROR,
                       "%s: the parameters violate the relation '%s': change them before "
                       "initialisation",
                       fname, m->check_texts[k]);
                return -1;
            }
        }
    }
    rc = h2_eval_init(S, S->v.x, S->v.ref, &res);
    S->y_valid = S->xdot_valid = 0;
    if (rc != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: initialisation function %s failed (code %d)",
               fname, m->init.name, rc);
        return init_failed(S);
    }
    for (k = 0; k < m->nvars; ++k) {
        const H2VarInfo *vi = &m->vars[k];
        if (vi->kind == H2_KIND_STATE && !isfinite(S->v.x[vi->index])) {
            h2_log(S, fmi2Error, H2_LOG_ERROR,
                   "%s: initialisation gave %s = %g: expected a finite number", fname, vi->name,
                   S->v.x[vi->index]);
            return init_failed(S);
        }
    }
    for (k = 0; k < m->nref; ++k) {
        if (!isfinite(S->v.ref[k])) {
            h2_log(S, fmi2Error, H2_LOG_ERROR,
                   "%s: initialisation gave reference value %d = %g: expected a finite number",
                   fname, k, S->v.ref[k]);
            return init_failed(S);
        }
    }
    S->v.init_res = res;
    if (!(res <= m->init_tol)) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "%s: static equilibrium not found for the parameters and inputs set: scaled "
               "residual %.3g exceeds init_tol = %.3g (on the road rig, a steer command or a "
               "left-right road height difference admits no steady straight-line start)",
               fname, res, m->init_tol);
        return init_failed(S);
    }
    S->init_valid = 1;
    return 0;
}

static int ensure_xdot(H2Instance *S, const char *fname)
{
    int k;
    if (S->xdot_valid) return 0;
    if (h2_eval_ode(S, S->v.x, S->xdot) != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: right-hand side %s failed", fname,
               S->model->ode.name);
        return -1;
    }
    for (k = 0; k < S->model->nx; ++k) {
        if (!isfinite(S->xdot[k])) {
            h2_log(S, fmi2Error, H2_LOG_ERROR,
                   "%s: der(%s) is %g at t = %.16g s: expected a finite number. %s",
                   fname, kind_name(S->model, H2_KIND_STATE, k), S->xdot[k], S->v.t,
                   S->type == fmi2ModelExchange ? H2_ME_BLOWUP_HINT
                                                : "Check the parameters and inputs.");
            return -1;
        }
    }
    S->xdot_valid = 1;
    return 0;
}

static int ensure_y(H2Instance *S, const char *fname)
{
    int k;
    if (S->y_valid) return 0;
    if (h2_eval_out(S, S->y) != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: output function %s failed", fname,
               S->model->out.name);
        return -1;
    }
    for (k = 0; k < S->model->ny; ++k) {
        if (!isfinite(S->y[k])) {
            h2_log(S, fmi2Error, H2_LOG_ERROR,
                   "%s: output %s is %g at t = %.16g s: expected a finite number", fname,
                   kind_name(S->model, H2_KIND_OUTPUT, k), S->y[k], S->v.t);
            return -1;
        }
    }
    S->y_valid = 1;
    return 0;
}

static const char *type_name(H2VarType t) { return t == H2_TYPE_INTEGER ? "Integer" : "Real"; }

/* Variable of value reference vr, or NULL (logged) if unknown or of another type. */
static const H2VarInfo *lookup(H2Instance *S, const char *fname, fmi2ValueReference vr,
                               H2VarType type)
{
    const H2Model *m = S->model;
    if (vr >= (fmi2ValueReference)m->nvars) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "%s: unknown value reference %u (this FMU has value references 0 to %d)", fname,
               (unsigned)vr, m->nvars - 1);
        return NULL;
    }
    if (m->vars[vr].type != type) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "%s: value reference %u is %s, an %s variable; use fmi2Get%s/fmi2Set%s", fname,
               (unsigned)vr, m->vars[vr].name, type_name(m->vars[vr].type),
               type_name(m->vars[vr].type), type_name(m->vars[vr].type));
        return NULL;
    }
    return &m->vars[vr];
}

/* Value of one variable into *out; 0 or -1 (logged). */
static int get_value(H2Instance *S, const char *fname, const H2VarInfo *vi, double *out)
{
    int needs_states = (vi->kind == H2_KIND_STATE || vi->kind == H2_KIND_OUTPUT ||
                        vi->kind == H2_KIND_DERIVATIVE);
    if (needs_states && S->v.mode == H2_MODE_INIT && ensure_init(S, fname) != 0) return -1;
    switch (vi->kind) {
    case H2_KIND_TIME: *out = S->v.t; return 0;
    case H2_KIND_PARAM: *out = S->v.p[vi->index]; return 0;
    case H2_KIND_SOLVER: /* after initialisation: the value in effect (the preset applied) */
        *out = (S->v.mode & (H2_MODE_INSTANTIATED | H2_MODE_INIT)) ? S->v.sp[vi->index]
                                                                   : S->sp_eff[vi->index];
        return 0;
    case H2_KIND_INPUT: *out = S->v.u[vi->index]; return 0;
    case H2_KIND_STATE: *out = S->v.x[vi->index]; return 0;
    case H2_KIND_OUTPUT:
        if (ensure_y(S, fname) != 0) return -1;
        *out = S->y[vi->index];
        return 0;
    case H2_KIND_DERIVATIVE:
        if (ensure_xdot(S, fname) != 0) return -1;
        *out = S->xdot[vi->index];
        return 0;
    }
    return -1;
}

/* May vi be set to value now? 0 or -1 (logged). */
static int check_settable(H2Instance *S, const char *fname, const H2VarInfo *vi, double value)
{
    const int before_init = S->v.mode & (H2_MODE_INSTANTIATED | H2_MODE_INIT);
    switch (vi->kind) {
    case H2_KIND_PARAM:
    case H2_KIND_SOLVER:
        if (!before_init) {
            h2_log(S, fmi2Error, H2_LOG_ERROR,
                   "%s: %s is a fixed parameter: it can only be set before "
                   "fmi2ExitInitializationMode (the instance is in %s)",
                   fname, vi->name, mode_name(S->v.mode));
            return -1;
        }
        break;
    case H2_KIND_INPUT:
        if (!(S->v.mode & (H2_MODE_INSTANTIATED | H2_MODE_INIT | H2_MODE_EVENT |
                           H2_MODE_CONTINUOUS | H2_MODE_STEP_COMPLETE))) {
            h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: input %s cannot be set in %s", fname,
                   vi->name, mode_name(S->v.mode));
            return -1;
        }
        break;
    case H2_KIND_STATE:
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "%s: state %s is computed by the initialisation (static equilibrium) and cannot "
               "be set%s",
               fname, vi->name,
               S->type == fmi2ModelExchange ? "; an integrator uses fmi2SetContinuousStates" : "");
        return -1;
    default:
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: %s is %s and cannot be set", fname, vi->name,
               vi->kind == H2_KIND_OUTPUT ? "an output"
               : vi->kind == H2_KIND_TIME ? "the independent variable"
                                          : "a state derivative");
        return -1;
    }
    if (!isfinite(value)) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: %s = %g: expected a finite number [%s]", fname,
               vi->name, value, vi->unit);
        return -1;
    }
    if (value < vi->min - H2_RANGE_RTOL * fabs(vi->min) ||
        value > vi->max + H2_RANGE_RTOL * fabs(vi->max)) {
        /* a dimensionless unit ("1") is not printed: "solver = 7 is outside ..." */
        const char *u = strcmp(vi->unit, "1") == 0 ? "" : vi->unit;
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "%s: %s = %.17g%s%s is outside its range: expected a value in [%g, %g]%s%s", fname,
               vi->name, value, *u ? " " : "", u, vi->min, vi->max, *u ? " " : "", u);
        return -1;
    }
    return 0;
}

/* value, pulled onto the range of vi if check_settable accepted it within H2_RANGE_RTOL */
static double clamp_to_range(const H2VarInfo *vi, double value)
{
    return value < vi->min ? vi->min : (value > vi->max ? vi->max : value);
}

/* Set vi to value; set_by (H2SetBy) records who set a solver parameter, for the preset. */
static void set_value(H2Instance *S, const H2VarInfo *vi, double value, H2SetBy set_by)
{
    double *slot;
    value = clamp_to_range(vi, value);
    if (vi->kind == H2_KIND_SOLVER && S->v.sp_set[vi->index] < (double)set_by)
        S->v.sp_set[vi->index] = (double)set_by; /* even when the value is the start value */
    slot = vi->kind == H2_KIND_PARAM    ? &S->v.p[vi->index]
           : vi->kind == H2_KIND_SOLVER ? &S->v.sp[vi->index]
                                        : &S->v.u[vi->index];
    if (*slot == value) return;
    *slot = value;
    if (vi->kind == H2_KIND_PARAM) S->pd_valid = 0;
    S->y_valid = S->xdot_valid = 0;
    if (S->v.mode & (H2_MODE_INSTANTIATED | H2_MODE_INIT)) S->init_valid = 0;
}

/* ---- inquiry, creation, destruction ------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

static void log_raw(const fmi2CallbackFunctions *fn, fmi2String name, const char *msg)
{
    char esc[2 * H2_MSG_LEN]; /* msg may quote the caller's strings: escape their '%' */
    if (!fn || !fn->logger) return;
    escape_percent(msg, esc, sizeof(esc));
    fn->logger(fn->componentEnvironment, name ? name : "?", fmi2Error, "logStatusError", esc);
}

void fmi2FreeInstance(fmi2Component c);

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    const H2Model *m = &h2fmu_model;
    char buf[H2_MSG_LEN];
    H2Instance *S;
    int k, ok;
    (void)fmuResourceLocation; /* no resources: all data is compiled in */
    (void)visible;             /* no user interface */
    if (!instanceName || !instanceName[0]) {
        log_raw(functions, instanceName, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, m->guid) != 0) {
        snprintf(buf, sizeof(buf),
                 "fmi2Instantiate: fmuGUID = %.100s but this binary of %s has GUID %s",
                 fmuGUID ? fmuGUID : "NULL", m->identifier, m->guid);
        log_raw(functions, instanceName, buf);
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        log_raw(functions, instanceName,
                "fmi2Instantiate: fmuType must be fmi2ModelExchange or fmi2CoSimulation");
        return NULL;
    }
    S = (H2Instance *)calloc(1, sizeof(H2Instance));
    if (!S) return NULL;
    S->model = m;
    S->type = fmuType;
    S->logger = functions ? functions->logger : NULL;
    S->env = functions ? functions->componentEnvironment : NULL;
    S->name = (char *)malloc(strlen(instanceName) + 1);
    if (S->name) strcpy(S->name, instanceName);
    for (k = 0; k < H2_LOG_COUNT; ++k)
        S->log_on[k] = (k == H2_LOG_ERROR || k == H2_LOG_DISCARD) ? 1 : (loggingOn ? 1 : 0);
    /* sizes + 1 so that empty vectors still get a valid pointer */
    S->v.x = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->v.u = (double *)calloc((size_t)m->nu + 1, sizeof(double));
    S->v.udot = (double *)calloc((size_t)m->nu + 1, sizeof(double));
    S->v.Ju = (double *)calloc((size_t)m->nx * m->nu + 1, sizeof(double));
    S->v.Ju_ok = (double *)calloc((size_t)m->nu + 1, sizeof(double));
    S->u_ramp = (double *)calloc((size_t)m->nu + 1, sizeof(double));
    S->v.p = (double *)calloc((size_t)m->np + 1, sizeof(double));
    S->v.ref = (double *)calloc((size_t)m->nref + 1, sizeof(double));
    S->y = (double *)calloc((size_t)m->ny + 1, sizeof(double));
    S->xdot = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->pd = (double *)calloc((size_t)m->npd + 1, sizeof(double));
    S->atol = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->x_lo = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->x_save = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->rw_d = (double *)calloc(ros_work_doubles(m->nx) + 1, sizeof(double));
    S->rw_i = (int *)calloc(ros_work_ints(m->nx) + 1, sizeof(int));
    S->inv_g0 = (double *)calloc((size_t)m->ninv + 1, sizeof(double));
    S->inv_g = (double *)calloc((size_t)m->ninv + 1, sizeof(double));
    S->inv_G = (double *)calloc((size_t)m->ninv * m->nx + 1, sizeof(double));
    S->inv_M = (double *)calloc((size_t)m->ninv * m->ninv + 1, sizeof(double));
    S->inv_lam = (double *)calloc((size_t)m->ninv + 1, sizeof(double));
    S->inv_d = (double *)calloc((size_t)m->ninv + 1, sizeof(double));
    S->inv_piv = (int *)calloc((size_t)m->ninv + 1, sizeof(int));
    S->inv_x = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->inv_w = (double *)calloc((size_t)m->ninv_w + 1, sizeof(double));
    S->inv_dx = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->inv_xt = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->inv_gc = (double *)calloc((size_t)m->ninv + 1, sizeof(double));
    S->inv_cols = (int *)calloc((size_t)m->nx + 1, sizeof(int));
    S->inv_xc = (double *)calloc((size_t)m->nx + 1, sizeof(double));
    S->v.ev_side = (double *)calloc((size_t)m->nz + 1, sizeof(double));
    S->ev_z = (double *)calloc((size_t)m->nz + 1, sizeof(double));
    ok = S->name && S->pd && S->v.x && S->v.u && S->v.udot && S->v.Ju && S->v.Ju_ok && S->u_ramp && S->v.p && S->v.ref && S->y && S->xdot && S->atol && S->x_lo &&
         S->x_save && S->rw_d && S->rw_i && S->inv_g0 && S->inv_g && S->inv_G && S->inv_M &&
         S->inv_lam && S->inv_d && S->inv_piv && S->inv_x && S->inv_w && S->inv_dx && S->inv_xt &&
         S->inv_gc && S->inv_xc && S->inv_cols &&
         S->v.ev_side && S->ev_z;
    if (ok) {
        ros_work_bind(&S->rw, m->nx, S->rw_d, S->rw_i);
        ok = (h2_casadi_setup(S) == 0);
    }
    for (k = 0; ok && k < m->nvars; ++k) { /* guard against an inconsistent generated table */
        const H2VarInfo *vi = &m->vars[k];
        int n = vi->kind == H2_KIND_PARAM    ? m->np
                : vi->kind == H2_KIND_SOLVER ? H2_SP_COUNT
                : vi->kind == H2_KIND_INPUT  ? m->nu
                : vi->kind == H2_KIND_OUTPUT ? m->ny
                : vi->kind == H2_KIND_TIME   ? 1
                                             : m->nx;
        if (vi->index < 0 || vi->index >= n) {
            h2_log(S, fmi2Error, H2_LOG_ERROR, "fmi2Instantiate: variable table row %d (%s) "
                   "has index %d outside 0..%d", k, vi->name, vi->index, n - 1);
            ok = 0;
        }
    }
    if (!ok) {
        log_raw(functions, instanceName, "fmi2Instantiate: out of memory or invalid model data");
        fmi2FreeInstance(S);
        return NULL;
    }
    set_defaults(S, 1);
    h2_log(S, fmi2OK, H2_LOG_CALL, "fmi2Instantiate: %s as %s", m->identifier,
           fmuType == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
    return S;
}

void fmi2FreeInstance(fmi2Component c)
{
    H2Instance *S = (H2Instance *)c;
    if (!S) return;
    h2_log(S, fmi2OK, H2_LOG_CALL, "fmi2FreeInstance");
    h2_casadi_teardown(S);
    free(S->v.x);
    free(S->v.u);
    free(S->v.udot);
    free(S->v.Ju);
    free(S->v.Ju_ok);
    free(S->u_ramp);
    free(S->v.p);
    free(S->v.ref);
    free(S->y);
    free(S->xdot);
    free(S->pd);
    free(S->atol);
    free(S->x_lo);
    free(S->x_save);
    free(S->rw_d);
    free(S->rw_i);
    free(S->inv_g0);
    free(S->inv_g);
    free(S->inv_G);
    free(S->inv_M);
    free(S->inv_lam);
    free(S->inv_d);
    free(S->inv_piv);
    free(S->inv_x);
    free(S->inv_w);
    free(S->inv_dx);
    free(S->inv_xt);
    free(S->inv_gc);
    free(S->inv_cols);
    free(S->inv_xc);
    free(S->v.ev_side);
    free(S->ev_z);
    free(S->name);
    free(S);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    size_t i;
    int k;
    ENTER("fmi2SetDebugLogging", H2_MODE_ANY);
    NEED_ARRAY("fmi2SetDebugLogging", categories, nCategories);
    for (i = 0; i < nCategories; ++i) { /* check all names before changing anything */
        for (k = 0; k < H2_LOG_COUNT; ++k)
            if (categories[i] && strcmp(categories[i], S->model->log_categories[k]) == 0) break;
        if (k == H2_LOG_COUNT)
            REFUSE("fmi2SetDebugLogging: unknown log category %.80s (known: %s, %s, %s, %s, %s)",
                   categories[i] ? categories[i] : "NULL", S->model->log_categories[0],
                   S->model->log_categories[1], S->model->log_categories[2],
                   S->model->log_categories[3], S->model->log_categories[4]);
    }
    if (nCategories == 0) {
        for (k = 0; k < H2_LOG_COUNT; ++k)
            if (k != H2_LOG_ERROR && k != H2_LOG_DISCARD) S->log_on[k] = loggingOn ? 1 : 0;
        return fmi2OK;
    }
    for (i = 0; i < nCategories; ++i)
        for (k = 0; k < H2_LOG_COUNT; ++k)
            if (strcmp(categories[i], S->model->log_categories[k]) == 0)
                S->log_on[k] = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* ---- event indicators (Model Exchange) ---------------------------------------------------- */

/* The event indicators at the current point into z (nz); 0 or -1 (logged with fname). */
static int eval_indicators(H2Instance *S, const char *fname, double *z)
{
    const H2Model *m = S->model;
    int i;
    if (m->nz == 0) return 0;
    if (h2_eval_events(S, z) != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: event indicator function %s failed", fname,
               m->events.name);
        return -1;
    }
    for (i = 0; i < m->nz; ++i)
        if (!isfinite(z[i])) {
            h2_log(S, fmi2Error, H2_LOG_ERROR,
                   "%s: indicator %d is %g at t = %.16g s: expected a finite number", fname, i,
                   z[i], S->v.t);
            return -1;
        }
    return 0;
}

/* Record the side (-1, 0, +1) of every event indicator at the current point in v.ev_side; with
   crossed != NULL, *crossed = 1 if any indicator is on another side than at the last record
   (an event indicator crossed, or left or reached zero), else 0. 0 or -1 (logged). */
static int event_sides(H2Instance *S, const char *fname, int *crossed)
{
    int i;
    if (crossed) *crossed = 0;
    if (eval_indicators(S, fname, S->ev_z) != 0) return -1;
    for (i = 0; i < S->model->nz; ++i) {
        const double z = S->ev_z[i];
        const double side = (double)((z > 0.0) - (z < 0.0));
        if (crossed && side != S->v.ev_side[i]) *crossed = 1;
        S->v.ev_side[i] = side;
    }
    return 0;
}

/* ---- initialisation, termination, reset ---------------------------------------------------- */

static const H2VarInfo *solver_var(const H2Model *m, int index)
{
    int k;
    for (k = 0; k < m->nvars; ++k)
        if (m->vars[k].kind == H2_KIND_SOLVER && m->vars[k].index == index) return &m->vars[k];
    return NULL;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    ENTER("fmi2SetupExperiment", H2_MODE_INSTANTIATED);
    if (!isfinite(startTime))
        REFUSE("fmi2SetupExperiment: startTime = %g: expected a finite time [s]", startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        REFUSE("fmi2SetupExperiment: stopTime = %.16g: expected a finite time >= startTime = "
               "%.16g s", stopTime, startTime);
    if (toleranceDefined) {
        const H2VarInfo *vi = solver_var(S->model, H2_SP_RTOL);
        if (!vi || check_settable(S, "fmi2SetupExperiment (tolerance)", vi, tolerance) != 0)
            return fmi2Error;
        set_value(S, vi, tolerance, H2_SET_EXPERIMENT);
    }
    S->v.t = startTime;
    S->t_floor = startTime;
    S->v.t_stop_defined = stopTimeDefined ? 1 : 0;
    S->v.t_stop = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    ENTER("fmi2EnterInitializationMode", H2_MODE_INSTANTIATED);
    S->v.mode = H2_MODE_INIT;
    S->init_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    ENTER("fmi2ExitInitializationMode", H2_MODE_INIT);
    if (h2_apply_preset(S) != 0 || h2_solver_check(S) != 0) return fmi2Error;
    if (ensure_init(S, "fmi2ExitInitializationMode") != 0) return fmi2Error;
    if (h2_solver_prepare(S) != 0) return fmi2Error;
    if (S->type == fmi2ModelExchange && event_sides(S, "fmi2ExitInitializationMode", NULL) != 0)
        return fmi2Error;
    memset(&S->v.rmem, 0, sizeof(S->v.rmem));
    S->rw.lu_h = 0.0;
    S->inv_gc_valid = 0;
    S->v.mode = (S->type == fmi2CoSimulation) ? H2_MODE_STEP_COMPLETE : H2_MODE_EVENT;
    S->v.last_step_status = fmi2OK;
    h2_log(S, fmi2OK, H2_LOG_SOLVER,
           "initialised at t = %.16g s: equilibrium residual %.3g (init_tol %.3g); solver_preset "
           "%d; solver %s, jacobian reuse %d, rtol %.3g, atol %.3g x nominal, max_step %.3g s, "
           "fixed_step %.3g s; Jacobian %s (%d colours of %d columns)",
           S->v.t, S->v.init_res, S->model->init_tol, (int)S->v.sp[H2_SP_PRESET],
           ros_method_name(&S->coeffs),
           S->coeffs.tab->w_method ? S->jac_reuse : 1, S->sp_eff[H2_SP_RTOL],
           S->sp_eff[H2_SP_ATOL], S->sp_eff[H2_SP_MAX_STEP], S->sp_eff[H2_SP_FIXED_STEP],
           S->jac_fd ? "by coloured forward differences" : "exact (CasADi AD)", S->cw.ncolor,
           S->model->nx);
    return fmi2OK;
}

#define H2_LIMIT_REPORT 3 /* states named in the step-size diagnostic at fmi2Terminate */

/* Name of state i (the variable table row of kind STATE with that index). */
static const char *state_name(const H2Model *m, int i) { return kind_name(m, H2_KIND_STATE, i); }

static void log_statistics(H2Instance *S, const char *when)
{
    const H2Model *m = S->model;
    char limits[H2_MSG_LEN] = "";
    long total = 0;
    int r, i, used[H2_LIMIT_REPORT];
    for (i = 0; i < m->nx; ++i) total += S->rw.limit_count[i];
    for (r = 0; r < H2_LIMIT_REPORT && total > 0; ++r) { /* the few states that most often */
        int best = -1, q;                                  /* had the largest scaled error */
        for (i = 0; i < m->nx; ++i) {
            int taken = 0;
            for (q = 0; q < r; ++q) taken |= (used[q] == i);
            if (!taken && S->rw.limit_count[i] > 0 &&
                (best < 0 || S->rw.limit_count[i] > S->rw.limit_count[best]))
                best = i;
        }
        if (best < 0) break;
        used[r] = best;
        snprintf(limits + strlen(limits), sizeof(limits) - strlen(limits), "%s%s %.2f",
                 r ? ", " : "; largest error share: ", state_name(m, best),
                 (double)S->rw.limit_count[best] / (double)total);
    }
    h2_log(S, fmi2OK, H2_LOG_SOLVER,
           "%s at t = %.16g s: %ld steps, %ld rejected, %ld f, %ld J, %ld LU; of the steps "
           "%ld explicit (DOPRI5 or RK4), %ld method switches%s", when, S->v.t,
           S->v.stats.steps, S->v.stats.rejected, S->v.stats.rhs, S->v.stats.jac,
           S->v.stats.lu, S->v.stats.explicit_steps, S->v.stats.switches, limits);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ENTER("fmi2Terminate", H2_MODE_EVENT | H2_MODE_CONTINUOUS | H2_MODE_STEP_COMPLETE |
                               H2_MODE_STEP_FAILED);
    log_statistics(S, "solver statistics");
    S->v.mode = H2_MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    ENTER("fmi2Reset", H2_MODE_ANY);
    set_defaults(S, 1);
    return fmi2OK;
}

/* ---- getters and setters ------------------------------------------------------------------ */

#define GETTER_MODES (H2_MODE_ANY & ~H2_MODE_INSTANTIATED)
#define SETTER_MODES                                                                           \
    (H2_MODE_INSTANTIATED | H2_MODE_INIT | H2_MODE_EVENT | H2_MODE_CONTINUOUS |                \
     H2_MODE_STEP_COMPLETE)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    size_t i;
    ENTER("fmi2GetReal", GETTER_MODES);
    NEED_ARRAY("fmi2GetReal", vr, nvr);
    NEED_ARRAY("fmi2GetReal", value, nvr);
    for (i = 0; i < nvr; ++i) {
        const H2VarInfo *vi = lookup(S, "fmi2GetReal", vr[i], H2_TYPE_REAL);
        if (!vi || get_value(S, "fmi2GetReal", vi, &value[i]) != 0) return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    size_t i;
    ENTER("fmi2GetInteger", GETTER_MODES);
    NEED_ARRAY("fmi2GetInteger", vr, nvr);
    NEED_ARRAY("fmi2GetInteger", value, nvr);
    for (i = 0; i < nvr; ++i) {
        const H2VarInfo *vi = lookup(S, "fmi2GetInteger", vr[i], H2_TYPE_INTEGER);
        double d;
        if (!vi || get_value(S, "fmi2GetInteger", vi, &d) != 0) return fmi2Error;
        value[i] = (fmi2Integer)d;
    }
    return fmi2OK;
}

/* No Boolean or String variables: any value reference is unknown or of another type. */
static fmi2Status no_such_type(H2Instance *S, const char *fname, const fmi2ValueReference vr[],
                               size_t nvr, const char *tname)
{
    if (nvr == 0) return fmi2OK;
    if (!vr) REFUSE("%s: argument vr is NULL", fname);
    if (vr[0] < (fmi2ValueReference)S->model->nvars)
        REFUSE("%s: value reference %u is %s, a %s variable; this FMU has no %s variables", fname,
               (unsigned)vr[0], S->model->vars[vr[0]].name,
               type_name(S->model->vars[vr[0]].type), tname);
    REFUSE("%s: unknown value reference %u; this FMU has no %s variables", fname,
           (unsigned)vr[0], tname);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    ENTER("fmi2GetBoolean", GETTER_MODES);
    (void)value;
    return no_such_type(S, "fmi2GetBoolean", vr, nvr, "Boolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    ENTER("fmi2GetString", GETTER_MODES);
    (void)value;
    return no_such_type(S, "fmi2GetString", vr, nvr, "String");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    size_t i;
    ENTER("fmi2SetReal", SETTER_MODES);
    NEED_ARRAY("fmi2SetReal", vr, nvr);
    NEED_ARRAY("fmi2SetReal", value, nvr);
    for (i = 0; i < nvr; ++i) { /* all or nothing: check every value first */
        const H2VarInfo *vi = lookup(S, "fmi2SetReal", vr[i], H2_TYPE_REAL);
        if (!vi || check_settable(S, "fmi2SetReal", vi, value[i]) != 0) return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) set_value(S, &S->model->vars[vr[i]], value[i], H2_SET_MASTER);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    size_t i;
    ENTER("fmi2SetInteger", SETTER_MODES);
    NEED_ARRAY("fmi2SetInteger", vr, nvr);
    NEED_ARRAY("fmi2SetInteger", value, nvr);
    for (i = 0; i < nvr; ++i) {
        const H2VarInfo *vi = lookup(S, "fmi2SetInteger", vr[i], H2_TYPE_INTEGER);
        if (!vi || check_settable(S, "fmi2SetInteger", vi, (double)value[i]) != 0)
            return fmi2Error;
    }
    for (i = 0; i < nvr; ++i)
        set_value(S, &S->model->vars[vr[i]], (double)value[i], H2_SET_MASTER);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    ENTER("fmi2SetBoolean", SETTER_MODES);
    (void)value;
    return no_such_type(S, "fmi2SetBoolean", vr, nvr, "Boolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    ENTER("fmi2SetString", SETTER_MODES);
    (void)value;
    return no_such_type(S, "fmi2SetString", vr, nvr, "String");
}

/* ---- FMU state ---------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    const size_t size = h2_state_size(&h2fmu_model);
    H2FmuState *st;
    ENTER("fmi2GetFMUstate", H2_MODE_ANY);
    if (!FMUstate) REFUSE("fmi2GetFMUstate: argument FMUstate is NULL");
    st = (H2FmuState *)*FMUstate;
    if (!st || st->size != size) { /* a state of this instance may be overwritten in place */
        H2FmuState *fresh = (H2FmuState *)malloc(sizeof(H2FmuState) + size);
        if (!fresh) REFUSE("fmi2GetFMUstate: out of memory (%lu bytes)", (unsigned long)size);
        if (st) free(st);
        st = fresh;
        st->size = size;
    }
    h2_state_write(S, st->data);
    *FMUstate = st;
    return fmi2OK;
}

/* Check a state's bytes against this instance: layout, GUID, checksum, ranges, interface. */
static int accept_state(H2Instance *S, const char *fname, const unsigned char *data, size_t size)
{
    const int cs_modes = H2_MODE_STEP_COMPLETE | H2_MODE_STEP_FAILED;
    const int me_modes = H2_MODE_EVENT | H2_MODE_CONTINUOUS;
    int mode;
    if (h2_state_check(S, data, size, S->msg, sizeof(S->msg)) != 0) {
        h2_log(S, fmi2Error, H2_LOG_ERROR, "%s: %s", fname, S->msg);
        return -1;
    }
    mode = h2_state_mode(data);
    if ((S->type == fmi2CoSimulation && (mode & me_modes)) ||
        (S->type == fmi2ModelExchange && (mode & cs_modes))) {
        h2_log(S, fmi2Error, H2_LOG_ERROR,
               "%s: the state was saved in %s by a %s instance; this one is %s", fname,
               mode_name(mode), S->type == fmi2CoSimulation ? "Model Exchange" : "Co-Simulation",
               S->type == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
        return -1;
    }
    return 0;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    const H2FmuState *st = (const H2FmuState *)FMUstate;
    ENTER("fmi2SetFMUstate", H2_MODE_ANY);
    if (!st) REFUSE("fmi2SetFMUstate: argument FMUstate is NULL");
    if (accept_state(S, "fmi2SetFMUstate", st->data, st->size) != 0) return fmi2Error;
    h2_state_read(S, st->data);
    S->inv_gc_valid = 0; /* the parameters or reference values may be others */
    S->pd_valid = 0;
    S->t_floor = S->v.t;
    if (!(S->v.mode & (H2_MODE_INSTANTIATED | H2_MODE_INIT)) &&
        (h2_apply_preset(S) != 0 || h2_solver_prepare(S) != 0))
        return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2FreeFMUstate", H2_MODE_ANY);
    if (!FMUstate) return fmi2OK;
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    ENTER("fmi2SerializedFMUstateSize", H2_MODE_ANY);
    if (!FMUstate || !size) REFUSE("fmi2SerializedFMUstateSize: NULL argument");
    *size = ((const H2FmuState *)FMUstate)->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    const H2FmuState *st = (const H2FmuState *)FMUstate;
    ENTER("fmi2SerializeFMUstate", H2_MODE_ANY);
    if (!st || !serializedState) REFUSE("fmi2SerializeFMUstate: NULL argument");
    if (size < st->size)
        REFUSE("fmi2SerializeFMUstate: buffer of %lu bytes is too small: expected %lu",
               (unsigned long)size, (unsigned long)st->size);
    memcpy(serializedState, st->data, st->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    const unsigned char *data = (const unsigned char *)serializedState;
    H2FmuState *st;
    ENTER("fmi2DeSerializeFMUstate", H2_MODE_ANY);
    if (!serializedState || !FMUstate) REFUSE("fmi2DeSerializeFMUstate: NULL argument");
    if (accept_state(S, "fmi2DeSerializeFMUstate", data, size) != 0) return fmi2Error;
    st = (H2FmuState *)*FMUstate; /* a previous state may be passed for re-use */
    if (!st || st->size != size) {
        H2FmuState *fresh = (H2FmuState *)malloc(sizeof(H2FmuState) + size);
        if (!fresh) REFUSE("fmi2DeSerializeFMUstate: out of memory");
        if (st) free(st);
        st = fresh;
        st->size = size;
    }
    memcpy(st->data, data, size);
    *FMUstate = st;
    return fmi2OK;
}

/* ---- directional derivatives -------------------------------------------------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    const char *f = "fmi2GetDirectionalDerivative";
    const H2Model *m;
    size_t i;
    int k;
    ENTER(f, H2_MODE_EVENT | H2_MODE_CONTINUOUS | H2_MODE_STEP_COMPLETE | H2_MODE_STEP_FAILED |
                 H2_MODE_TERMINATED);
    m = S->model;
    NEED_ARRAY(f, vUnknown_ref, nUnknown);
    NEED_ARRAY(f, vKnown_ref, nKnown);
    NEED_ARRAY(f, dvKnown, nKnown);
    NEED_ARRAY(f, dvUnknown, nUnknown);
    for (k = 0; k < m->nx; ++k) S->cw.seed_x[k] = 0.0;
    for (k = 0; k < m->nu; ++k) S->cw.seed_u[k] = 0.0;
    for (i = 0; i < nKnown; ++i) {
        const H2VarInfo *vi = lookup(S, f, vKnown_ref[i], H2_TYPE_REAL);
        if (!vi) return fmi2Error;
        if (!isfinite(dvKnown[i])) REFUSE("%s: seed of %s is %g: expected a finite number", f,
                                          vi->name, dvKnown[i]);
        if (vi->kind == H2_KIND_STATE)
            S->cw.seed_x[vi->index] += dvKnown[i];
        else if (vi->kind == H2_KIND_INPUT)
            S->cw.seed_u[vi->index] += dvKnown[i];
        else
            REFUSE("%s: known %s is not a state or an input", f, vi->name);
    }
    for (i = 0; i < nUnknown; ++i) {
        const H2VarInfo *vi = lookup(S, f, vUnknown_ref[i], H2_TYPE_REAL);
        if (!vi) return fmi2Error;
        if (vi->kind != H2_KIND_DERIVATIVE && vi->kind != H2_KIND_OUTPUT)
            REFUSE("%s: unknown %s is not a state derivative or an output", f, vi->name);
    }
    if (h2_eval_dirder(S, S->cw.seed_x, S->cw.seed_u, S->cw.sens_x, S->cw.sens_y) != 0)
        REFUSE("%s: derivative function %s failed", f, m->dirder.name);
    for (i = 0; i < nUnknown; ++i) {
        const H2VarInfo *vi = &m->vars[vUnknown_ref[i]];
        dvUnknown[i] = vi->kind == H2_KIND_DERIVATIVE ? S->cw.sens_x[vi->index]
                                                      : S->cw.sens_y[vi->index];
        if (!isfinite(dvUnknown[i]))
            REFUSE("%s: derivative of %s is %g: expected a finite number", f, vi->name,
                   dvUnknown[i]);
    }
    return fmi2OK;
}

/* ---- Model Exchange ----------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    ENTER_ME("fmi2EnterEventMode", H2_MODE_EVENT | H2_MODE_CONTINUOUS);
    S->v.mode = H2_MODE_EVENT;
    S->t_floor = S->v.t;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    int crossed = 0;
    ENTER_ME("fmi2NewDiscreteStates", H2_MODE_EVENT);
    if (!eventInfo) REFUSE("fmi2NewDiscreteStates: argument eventInfo is NULL");
    /*
     * The state events (event indicators at the road profile's breakpoints, where the bump's
     * curvature jumps between 0 and +-H/(2 w Ls) and the road table's slope jumps at its ends)
     * are there to stop the importer's integrator and restart it: the model has no discrete
     * states and no event iteration is needed.
     *
     * Restart is what matters, and FMI 2.0 has one signal for it. A master with root finding
     * (CVODE) locates a crossing inside a step it has already accepted: on the flat road before
     * a bump the solution is at rest, so that step may span the whole profile and never see
     * it. fmpy restarts at every event anyway; Reference-FMUs' fmusim (and any master written
     * from the standard's pseudo-code) re-initialises its integrator only when
     * valuesOfContinuousStatesChanged or nominalsOfContinuousStatesChanged is reported. The
     * standard (FMI 2.0, section 3.2.2) defines valuesOfContinuousStatesChanged as "at least one
     * element of the continuous state vector has changed its value" and requires fmi2False
     * otherwise, because a master that re-reads the states could then loop at one instant.
     * Here the states do not jump, but the law of the right-hand side changes and the step the
     * master holds across it is wrong: this FMU reports the flag exactly once per crossing, in
     * the first call after an indicator changed side since the last event (or the
     * initialisation), and fmi2False in every further call at the same point, so no loop can
     * arise. The values fmi2GetContinuousStates then returns are the master's own, unchanged:
     * the restart is all the flag causes. The nominals never change (fmi2False: a master that
     * restarts on them restarts on the values too).
     */
    if (event_sides(S, "fmi2NewDiscreteStates", &crossed) != 0) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = crossed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    ENTER_ME("fmi2EnterContinuousTimeMode", H2_MODE_EVENT);
    S->v.mode = H2_MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    ENTER_ME("fmi2CompletedIntegratorStep", H2_MODE_CONTINUOUS);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation)
        REFUSE("fmi2CompletedIntegratorStep: NULL argument");
    *enterEventMode = fmi2False; /* no step events: state events come from the indicators */
    *terminateSimulation = fmi2False;
    S->t_floor = S->v.t;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    ENTER_ME("fmi2SetTime", H2_MODE_EVENT | H2_MODE_CONTINUOUS);
    if (!isfinite(time)) REFUSE("fmi2SetTime: time = %g: expected a finite time [s]", time);
    if (time < S->t_floor - H2_TIME_EPS_REL * (1.0 + fabs(S->t_floor)))
        REFUSE("fmi2SetTime: time = %.16g s is before %.16g s, the last accepted time (start, "
               "event or completed integrator step): expected a time >= %.16g s; to go back, "
               "restore an FMU state (fmi2SetFMUstate) or fmi2Reset",
               time, S->t_floor, S->t_floor);
    S->v.t = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    size_t i;
    ENTER_ME("fmi2SetContinuousStates", H2_MODE_CONTINUOUS);
    if (nx != (size_t)S->model->nx)
        REFUSE("fmi2SetContinuousStates: nx = %lu, expected %d", (unsigned long)nx,
               S->model->nx);
    NEED_ARRAY("fmi2SetContinuousStates", x, nx);
    for (i = 0; i < nx; ++i)
        if (!isfinite(x[i]))
            REFUSE("fmi2SetContinuousStates: x[%lu] = %g (%s) at t = %.16g s: expected a "
                   "finite number. %s", (unsigned long)i, x[i],
                   kind_name(S->model, H2_KIND_STATE, (int)i), S->v.t, H2_ME_BLOWUP_HINT);
    memcpy(S->v.x, x, sizeof(double) * nx);
    S->y_valid = S->xdot_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    ENTER_ME("fmi2GetDerivatives",
             H2_MODE_INIT | H2_MODE_EVENT | H2_MODE_CONTINUOUS | H2_MODE_TERMINATED);
    if (nx != (size_t)S->model->nx)
        REFUSE("fmi2GetDerivatives: nx = %lu, expected %d", (unsigned long)nx, S->model->nx);
    NEED_ARRAY("fmi2GetDerivatives", derivatives, nx);
    if (S->v.mode == H2_MODE_INIT && ensure_init(S, "fmi2GetDerivatives") != 0) return fmi2Error;
    if (ensure_xdot(S, "fmi2GetDerivatives") != 0) return fmi2Error;
    memcpy(derivatives, S->xdot, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    ENTER_ME("fmi2GetEventIndicators",
             H2_MODE_INIT | H2_MODE_EVENT | H2_MODE_CONTINUOUS | H2_MODE_TERMINATED);
    if (ni != (size_t)S->model->nz)
        REFUSE("fmi2GetEventIndicators: ni = %lu, expected %d (numberOfEventIndicators)",
               (unsigned long)ni, S->model->nz);
    NEED_ARRAY("fmi2GetEventIndicators", eventIndicators, ni);
    if (ni == 0) return fmi2OK;
    if (S->v.mode == H2_MODE_INIT && ensure_init(S, "fmi2GetEventIndicators") != 0)
        return fmi2Error;
    if (eval_indicators(S, "fmi2GetEventIndicators", eventIndicators) != 0) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    ENTER_ME("fmi2GetContinuousStates",
             H2_MODE_INIT | H2_MODE_EVENT | H2_MODE_CONTINUOUS | H2_MODE_TERMINATED);
    if (nx != (size_t)S->model->nx)
        REFUSE("fmi2GetContinuousStates: nx = %lu, expected %d", (unsigned long)nx,
               S->model->nx);
    NEED_ARRAY("fmi2GetContinuousStates", x, nx);
    if (S->v.mode == H2_MODE_INIT && ensure_init(S, "fmi2GetContinuousStates") != 0)
        return fmi2Error;
    memcpy(x, S->v.x, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    ENTER_ME("fmi2GetNominalsOfContinuousStates", H2_MODE_ANY);
    if (nx != (size_t)S->model->nx)
        REFUSE("fmi2GetNominalsOfContinuousStates: nx = %lu, expected %d", (unsigned long)nx,
               S->model->nx);
    NEED_ARRAY("fmi2GetNominalsOfContinuousStates", x_nominal, nx);
    memcpy(x_nominal, S->model->x_nominal, sizeof(double) * nx);
    return fmi2OK;
}

/* ---- Co-Simulation ------------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    const H2Model *m;
    size_t i;
    ENTER_CS("fmi2SetRealInputDerivatives",
             H2_MODE_INSTANTIATED | H2_MODE_INIT | H2_MODE_STEP_COMPLETE);
    m = S->model;
    NEED_ARRAY("fmi2SetRealInputDerivatives", vr, nvr);
    NEED_ARRAY("fmi2SetRealInputDerivatives", order, nvr);
    NEED_ARRAY("fmi2SetRealInputDerivatives", value, nvr);
    for (i = 0; i < nvr; ++i) { /* check all first: a refused call changes nothing */
        const H2VarInfo *vi;
        if (vr[i] >= (fmi2ValueReference)m->nvars)
            REFUSE("fmi2SetRealInputDerivatives: value reference %u does not exist (0..%d)",
                   (unsigned)vr[i], m->nvars - 1);
        vi = &m->vars[vr[i]];
        if (vi->kind != H2_KIND_INPUT || vi->type != H2_TYPE_REAL)
            REFUSE("fmi2SetRealInputDerivatives: %s (value reference %u) is not a Real input",
                   vi->name, (unsigned)vr[i]);
        if (order[i] != 1)
            REFUSE("fmi2SetRealInputDerivatives: order %d for %s: this FMU interpolates inputs "
                   "linearly, only order 1 (the first derivative) is accepted",
                   (int)order[i], vi->name);
        if (!isfinite(value[i]))
            REFUSE("fmi2SetRealInputDerivatives: d%s/dt = %g: expected a finite number [%s/s]",
                   vi->name, value[i], vi->unit);
    }
    for (i = 0; i < nvr; ++i) S->v.udot[m->vars[vr[i]].index] = value[i];
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    ENTER_CS("fmi2GetRealOutputDerivatives", H2_MODE_ANY);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    REFUSE("fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    H2Instance *S = (H2Instance *)c;
    double eps;
    if (!S) return fmi2Error;
    h2_log(S, fmi2OK, H2_LOG_CALL, "fmi2DoStep(%.16g, %.16g)", currentCommunicationPoint,
           communicationStepSize);
    if (!check_type(S, "fmi2DoStep", fmi2CoSimulation) ||
        !allowed(S, "fmi2DoStep", H2_MODE_STEP_COMPLETE | H2_MODE_STEP_FAILED))
        return fmi2Error;
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    if (!(isfinite(communicationStepSize) && communicationStepSize > 0.0))
        REFUSE("fmi2DoStep: communicationStepSize = %.16g s: expected a positive, finite step",
               communicationStepSize);
    eps = H2_TIME_EPS_REL * (1.0 + fabs(S->v.t));
    if (!(fabs(currentCommunicationPoint - S->v.t) <= eps))
        REFUSE("Expected currentCommunicationPoint = %.16g but was %.16g.", S->v.t,
               currentCommunicationPoint);
    if (S->v.t_stop_defined &&
        currentCommunicationPoint + communicationStepSize > S->v.t_stop + eps)
        REFUSE("fmi2DoStep: step to t = %.16g s goes past stopTime = %.16g s of "
               "fmi2SetupExperiment", currentCommunicationPoint + communicationStepSize,
               S->v.t_stop);
    if (!isfinite(currentCommunicationPoint + communicationStepSize))
        REFUSE("fmi2DoStep: step from t = %.16g s by %.16g s ends past the largest time",
               currentCommunicationPoint, communicationStepSize);
    if (S->sp_eff[H2_SP_FIXED_STEP] > 0.0 &&
        !(communicationStepSize / S->sp_eff[H2_SP_FIXED_STEP] <= H2_MAX_FIXED_SUBSTEPS))
        REFUSE("fmi2DoStep: communicationStepSize = %.16g s needs %.3g substeps of fixed_step "
               "= %.3g s: expected at most %.0f (raise fixed_step or shorten the step)",
               communicationStepSize, communicationStepSize / S->sp_eff[H2_SP_FIXED_STEP],
               S->sp_eff[H2_SP_FIXED_STEP], H2_MAX_FIXED_SUBSTEPS);
    return h2_do_step(S, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    ENTER_CS("fmi2CancelStep", H2_MODE_ANY);
    REFUSE("fmi2CancelStep: fmi2DoStep runs synchronously; there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    ENTER_CS("fmi2GetStatus", GETTER_MODES);
    if (!value) REFUSE("fmi2GetStatus: argument value is NULL");
    if (s == fmi2DoStepStatus) {
        *value = (fmi2Status)S->v.last_step_status;
        return fmi2OK;
    }
    h2_log(S, fmi2Discard, H2_LOG_DISCARD, "fmi2GetStatus: status kind %d not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    ENTER_CS("fmi2GetRealStatus", GETTER_MODES);
    if (!value) REFUSE("fmi2GetRealStatus: argument value is NULL");
    if (s == fmi2LastSuccessfulTime) {
        *value = S->v.t; /* a discarded step rolls back to the last communication point */
        return fmi2OK;
    }
    h2_log(S, fmi2Discard, H2_LOG_DISCARD, "fmi2GetRealStatus: status kind %d not available",
           (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    ENTER_CS("fmi2GetIntegerStatus", GETTER_MODES);
    (void)value;
    h2_log(S, fmi2Discard, H2_LOG_DISCARD, "fmi2GetIntegerStatus: status kind %d not available",
           (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    ENTER_CS("fmi2GetBooleanStatus", GETTER_MODES);
    if (!value) REFUSE("fmi2GetBooleanStatus: argument value is NULL");
    if (s == fmi2Terminated) {
        /* fmi2True after a discard that a smaller communication step cannot help, or the
           second discard from one point (cosim.c, h2_do_step); the model itself never asks
           to stop */
        *value = S->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    h2_log(S, fmi2Discard, H2_LOG_DISCARD, "fmi2GetBooleanStatus: status kind %d not available",
           (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    ENTER_CS("fmi2GetStringStatus", GETTER_MODES);
    if (!value) REFUSE("fmi2GetStringStatus: argument value is NULL");
    if (s == fmi2PendingStatus) {
        *value = "no asynchronous step pending";
        return fmi2OK;
    }
    h2_log(S, fmi2Discard, H2_LOG_DISCARD, "fmi2GetStringStatus: status kind %d not available",
           (int)s);
    return fmi2Discard;
}
