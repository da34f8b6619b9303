/*
 * rosenbrock.c - one engine for linearly implicit Rosenbrock and W-methods, with tableaus.
 *
 * Error control and step-size selection follow Hairer & Wanner, Solving ODEs II, 2nd ed.,
 * Springer 1996, section IV.8, and their code rodas.f (predictive controller of Gustafsson).
 * The steps end exactly on the requested end point (no overshoot, no interpolation): the last
 * step is shortened, and the one before it balanced, so that no sliver step is left.
 */
#include "rosenbrock.h"

#include "dense_lu.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- step-size control ------------------------------------------------------------------- */
#define ROS_SAFETY 0.9              /* safety factor on the optimal step (rodas.f: SAFE) */
#define ROS_FAC_MIN 0.2             /* smallest step ratio after one step (rodas.f: 1/FAC1) */
#define ROS_FAC_MAX 6.0             /* largest step ratio after one step (rodas.f: 1/FAC2) */
#define ROS_FIRST_REJECT_SHRINK 0.1 /* ratio when the very first step is rejected (rodas.f) */
#define ROS_FAIL_SHRINK 0.25        /* ratio after a non-finite stage or a singular matrix */
#define ROS_BOUND_SHRINK 0.5        /* ratio after a step that ended below a state's bound */
#define ROS_REPEAT_REJECT_SHRINK 0.2 /* largest ratio after a second rejection in a row: in the
                                        stiff regime the estimate can be nearly flat in h (order
                                        reduction) and the h^(q+1) model shrinks far too slowly
                                        (KPP's RejectMoreH, Sandu et al. 1997) */
#define ROS_ERRACC_MIN 1e-2         /* floor of the stored error, predictive controller (rodas.f) */
#define ROS_KEEP_H_MAX 1.2          /* W-methods with a kept Jacobian: a proposed growth of the step
                                       below this ratio keeps the step, so that the LU of
                                       I/(h gamma) - J serves the next step too (radau5.f: QUOT1 =
                                       1, QUOT2 = 1.2) */
#define ROS_MAX_REJECT 10           /* consecutive rejections before the call fails */
#define ROS_STALE_JAC_REJECTS 2     /* W-methods: a reused Jacobian is refreshed at this many
                                       rejections in a row (one is usually the error estimate,
                                       not the Jacobian; measured in benchmarks/solver_choice) */
#define ROS_MAX_STEPS 1000000L      /* accepted steps in one call before it fails (stall guard) */
#define ROS_H_MIN_REL 1e-13         /* smallest step, relative to max(|t1|, 1 s) */
#define ROS_LAST_STEP_RTOL 1e-12    /* a step within this fraction of the rest ends on t1 */
#define ROS_FIXED_COUNT_RTOL 1e-9   /* fixed step: (t1-t0)/h within this of an integer counts as one */
#define ROS_SPAN_RTOL 1e-9          /* t1 - t0 within this of RosOptions.span is that span */
/* Initial step (Hairer, Norsett & Wanner, Solving ODEs I, 2nd ed., section II.4). */
#define ROS_H0_SMALL 1e-6           /* initial step when the norms give no scale [s] */
#define ROS_H0_NORM_TINY 1e-5       /* scaled norms below this give no scale */
#define ROS_H0_GROWTH 100.0         /* the initial step is at most this times the first guess */

/* ---- DOPRI5 and the automatic switch ------------------------------------------------------- */
/* Step-size control of DOPRI5: the PI controller of Hairer & Wanner, Solving ODEs II, 2nd ed.,
   Springer 1996, section IV.2, as in Hairer's code dopri5.f (BETA = 0.04, EXPO1 = 0.2 - 0.75
   BETA, FAC1 = 0.2, FAC2 = 10). */
#define ERK_ORDER 4                 /* order of the error estimate's lower solution */
#define ERK_BETA 0.04               /* PI controller: weight of the previous error */
#define ERK_EXPO1 (0.2 - 0.75 * ERK_BETA)
#define ERK_FAC_MAX 10.0            /* largest step ratio after one step */
#define ERK_FACOLD_MIN 1e-4         /* floor of the stored error (dopri5.f) */
/* Stability of DOPRI5. Its stability boundary on the negative real axis is about -3.3, where
   |R(z)| is near 1: errors of the fast modes (the 190-270 Hz line/chamber modes, and real modes
   near -1350 1/s) no longer decay and add up over the steps (measured: H2Road entry curving at
   10 ms communication steps, az_body 5 % of its swing at the stability limit, 0.55 % with steps
   capped at 1 ms). So every step is capped at h |lambda| <= ERK_HLAMB_MAX (|R(-2)| = 0.17),
   with |lambda| estimated as in dopri5.f's stiffness test (Hairer & Wanner II, section IV.2)
   from the last two stages, whose arguments coincide to O(h^3). The system counts as stiff when
   the step the error alone would allow (h 0.9 err^(-1/5), before the controller's limits) is at
   least ERK_STIFF_GAIN times that cap in ERK_STIFF_HITS accepted steps without ERK_CALM_HITS
   steps in between where it is not (dopri5.f's counts 15 and 6). */
#define ERK_HLAMB_MAX 2.0
#define ERK_HLAMB_MIN_DX 1e-3       /* the estimate needs the last two stage arguments to differ
                                       by this many tolerances (RMS); below, the fast modes are
                                       too small to matter and the differences are round-off */
#define ERK_CAP_SHRINK 0.2          /* the cap shrinks the step by at most this ratio per step */
#define ERK_STIFF_GAIN 3.0
#define ERK_STIFF_HITS 15
#define ERK_CALM_HITS 6
/* Back from the Rosenbrock tableau to DOPRI5 (ROS_EXPLICIT_AUTO): at a step whose Jacobian is
   fresh, after at least ROS_AUTO_MIN_DWELL Rosenbrock steps, if the Rosenbrock controller's
   next step h times the Jacobian's spectral radius (power iteration on the Jacobian scaled by the
   absolute tolerances) is at most ROS_AUTO_RETURN, 1.5 times DOPRI5's capped step (hysteresis
   against ERK_STIFF_GAIN). */
#define ROS_AUTO_RETURN (1.5 * ERK_HLAMB_MAX)
#define ROS_AUTO_MIN_DWELL 30
#define ROS_POWER_ITERS 24          /* power iterations for the spectral radius */
#define ROS_POWER_WARMUP 12         /* of which the first are not averaged */

/* Dormand & Prince, A family of embedded Runge-Kutta formulae, J. Comput. Appl. Math. 6 (1980)
   19-26; coefficients as in HNW I, table II.5.2. Stage 7 is evaluated at the new solution (first
   same as last), e = b - bhat. */
static const double dp_c[7] = {0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0};
static const double dp_a[7][6] = {
    {0, 0, 0, 0, 0, 0},
    {1.0 / 5.0, 0, 0, 0, 0, 0},
    {3.0 / 40.0, 9.0 / 40.0, 0, 0, 0, 0},
    {44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0, 0, 0},
    {19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0, 0},
    {9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0},
    {35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0}};
static const double dp_e[7] = {71.0 / 57600.0,  0.0,           -71.0 / 16695.0, 71.0 / 1920.0,
                               -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0};

/* ---- tableaus ----------------------------------------------------------------------------- */

#define G34 0.43586652150845900 /* gamma of ROS34PW2 */

/* ROS34PW2: stiffly accurate, L-stable W-method of order 3 with embedded order 2; keeps its
   order for any Jacobian approximation, so a Jacobian may serve several steps. */
static const RosTableau ros34pw2 = {
    "ROS34PW2",
    "J. Rang, L. Angermann, New Rosenbrock W-methods of order 3 for partial differential "
    "algebraic equations of index 1, BIT Numer. Math. 45 (2005) 761-787, table 3.2; "
    "coefficients as in PETSc TSROSWRA34PW2",
    4, 3, 2, 1, ROS_FORM_ALPHA_GAMMA, G34,
    {{0, 0, 0, 0, 0, 0},
     {8.7173304301691801e-01, 0, 0, 0, 0, 0},
     {8.4457060015369423e-01, -1.1299064236484185e-01, 0, 0, 0, 0},
     {0, 0, 1.0, 0, 0, 0}},
    {{G34, 0, 0, 0, 0, 0},
     {-8.7173304301691801e-01, G34, 0, 0, 0, 0},
     {-9.0338057013044082e-01, 5.4180672388095326e-02, G34, 0, 0, 0},
     {2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, G34, 0, 0}},
    {2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00, G34, 0, 0},
    {3.7810903145819369e-01, -9.6042292212423178e-02, 5.0e-01, 2.1793326075422950e-01, 0, 0}};

/* RODAS4: stiffly accurate, L-stable Rosenbrock method of order 4 with embedded order 3
   (exact Jacobian needed: with an approximate one the order drops to 1). */
static const RosTableau rodas4 = {
    "RODAS4",
    "E. Hairer, G. Wanner, Solving Ordinary Differential Equations II, 2nd ed., Springer 1996, "
    "section VI.4 (RODAS), coefficients of rodas.f (METH = 1)",
    6, 4, 3, 0, ROS_FORM_TRANSFORMED, 0.25,
    {{0, 0, 0, 0, 0, 0},
     {1.544000000000000e+00, 0, 0, 0, 0, 0},
     {9.466785280815826e-01, 2.557011698983284e-01, 0, 0, 0, 0},
     {3.314825187068521e+00, 2.896124015972201e+00, 9.986419139977817e-01, 0, 0, 0},
     {1.221224509226641e+00, 6.019134481288629e+00, 1.253708332932087e+01,
      -6.878860361058950e-01, 0, 0},
     {1.221224509226641e+00, 6.019134481288629e+00, 1.253708332932087e+01,
      -6.878860361058950e-01, 1.0, 0}},
    {{0, 0, 0, 0, 0, 0},
     {-5.668800000000000e+00, 0, 0, 0, 0, 0},
     {-2.430093356833875e+00, -2.063599157091915e-01, 0, 0, 0, 0},
     {-1.073529058151375e-01, -9.594562251023355e+00, -2.047028614809616e+01, 0, 0, 0},
     {7.496443313967647e+00, -1.024680431464352e+01, -3.399990352819905e+01,
      1.170890893206160e+01, 0, 0},
     {8.083246795921522e+00, -7.981132988064893e+00, -3.152159432874371e+01,
      1.631930543123136e+01, -6.058818238834054e+00, 0}},
    {1.221224509226641e+00, 6.019134481288629e+00, 1.253708332932087e+01,
     -6.878860361058950e-01, 1.0, 1.0},
    {1.221224509226641e+00, 6.019134481288629e+00, 1.253708332932087e+01,
     -6.878860361058950e-01, 1.0, 0}};

/* RODAS3: stiffly accurate, L-stable Rosenbrock method of order 3 with embedded order 2; the
   second stage argument equals the first, so a step costs 3 evaluations of f. */
static const RosTableau rodas3 = {
    "RODAS3",
    "A. Sandu, J.G. Verwer, J.G. Blom, E.J. Spee, G.R. Carmichael, F.A. Potra, Benchmarking stiff "
    "ODE solvers for atmospheric chemistry problems II: Rosenbrock solvers, Atmos. Environ. 31 "
    "(1997) 3459-3472, method RODAS3",
    4, 3, 2, 0, ROS_FORM_TRANSFORMED, 0.5,
    {{0, 0, 0, 0, 0, 0},
     {0, 0, 0, 0, 0, 0},
     {2.0, 0, 0, 0, 0, 0},
     {2.0, 0, 1.0, 0, 0, 0}},
    {{0, 0, 0, 0, 0, 0},
     {4.0, 0, 0, 0, 0, 0},
     {1.0, -1.0, 0, 0, 0, 0},
     {1.0, -1.0, -8.0 / 3.0, 0, 0, 0}},
    {2.0, 0, 1.0, 1.0, 0, 0},
    {2.0, 0, 1.0, 0, 0, 0}};

/*
 * Defaults, chosen by the work-precision measurements of benchmarks/solver_choice.py.
 * On the stiff test models, whose exact Jacobian costs 2-3 right-hand sides, RODAS4 needs
 * 10-30 % less time than ROS34PW2 for a given error. On the plant variants the Jacobian (AD
 * through the loop-closure Newton solves) costs 35-100 right-hand sides, and ROS34PW2 keeping
 * one Jacobian for up to 30 steps is 1.8-2.1x faster than RODAS4 at a smaller error (H2Poster
 * and H2Road, bump + sine scenario; 2.4-6.7x at equal tolerance): the W-method's freedom
 * pays. (On van der Pol, cheap and fast-changing Jacobian, reuse costs 30 %: set
 * jacobian_reuse = 1 or solver = 2 for such models.) Adaptive steps refresh a reused Jacobian
 * at the second rejection in a row; fixed steps have no such check, so they take a fresh
 * Jacobian every step unless the user asks otherwise (reuse 10 measured 37 % faster there).
 */
#define ROS_METHOD_DEFAULT_ADAPTIVE ROS_METHOD_ROS34PW2
#define ROS_METHOD_DEFAULT_FIXED ROS_METHOD_ROS34PW2
#define ROS_JAC_REUSE_DEFAULT_ADAPTIVE 30 /* steps one Jacobian may serve, adaptive W-method */
#define ROS_JAC_REUSE_DEFAULT_FIXED 1     /* fixed steps: no error control to catch staleness */

int ros_default_method(int fixed_step)
{
    return fixed_step ? ROS_METHOD_DEFAULT_FIXED : ROS_METHOD_DEFAULT_ADAPTIVE;
}

int ros_default_jac_reuse(int fixed_step)
{
    return fixed_step ? ROS_JAC_REUSE_DEFAULT_FIXED : ROS_JAC_REUSE_DEFAULT_ADAPTIVE;
}

const RosTableau *ros_tableau(int method)
{
    switch (method) {
    case ROS_METHOD_DEFAULT: return ros_tableau(ROS_METHOD_DEFAULT_ADAPTIVE);
    case ROS_METHOD_ROS34PW2: return &ros34pw2;
    case ROS_METHOD_RODAS4: return &rodas4;
    case ROS_METHOD_RODAS3: return &rodas3;
    case ROS_METHOD_DOPRI5: /* fall through: AUTO's stiff method; DOPRI5 and RK4 use none */
    case ROS_METHOD_AUTO:
    case ROS_METHOD_RK4: return &ros34pw2;
    default: return NULL;
    }
}

int ros_method_explicit(int method)
{
    if (method == ROS_METHOD_DEFAULT) method = ROS_METHOD_DEFAULT_ADAPTIVE;
    if (method == ROS_METHOD_DOPRI5) return ROS_EXPLICIT_ONLY;
    if (method == ROS_METHOD_AUTO) return ROS_EXPLICIT_AUTO;
    if (method == ROS_METHOD_RK4) return ROS_EXPLICIT_RK4;
    return ROS_EXPLICIT_NONE;
}

const char *ros_method_name(const RosCoeffs *co)
{
    if (co->explicit_mode == ROS_EXPLICIT_ONLY) return "DOPRI5";
    if (co->explicit_mode == ROS_EXPLICIT_AUTO) return "AUTO (DOPRI5 / ROS34PW2)";
    if (co->explicit_mode == ROS_EXPLICIT_RK4) return "RK4 (fixed steps)";
    return co->tab ? co->tab->name : "?";
}

int ros_coeffs(const RosTableau *tab, RosCoeffs *co)
{
    int s = tab->stages, i, j, k;
    memset(co, 0, sizeof(*co));
    co->tab = tab;
    co->s = s;
    co->q = tab->order < tab->order_embedded ? tab->order : tab->order_embedded;
    co->gamma = tab->gamma;
    if (s < 1 || s > ROS_MAX_STAGES || !(tab->gamma > 0.0)) return -1;
    if (tab->form == ROS_FORM_TRANSFORMED) {
        for (i = 0; i < s; ++i) {
            for (j = 0; j < i; ++j) {
                co->a[i][j] = tab->A[i][j];
                co->c[i][j] = tab->G[i][j];
            }
            co->m[i] = tab->b[i];
            co->e[i] = tab->b[i] - tab->bhat[i];
        }
    } else {
        /* eq. (7.26): a = alpha Gamma^-1, c = diag(1/gamma) - Gamma^-1, m = b Gamma^-1 */
        double Gi[ROS_MAX_STAGES][ROS_MAX_STAGES] = {{0}};
        for (j = 0; j < s; ++j) { /* inverse of the lower-triangular Gamma, column by column */
            if (tab->G[j][j] == 0.0) return -1;
            Gi[j][j] = 1.0 / tab->G[j][j];
            for (i = j + 1; i < s; ++i) {
                double acc = 0.0;
                for (k = j; k < i; ++k) acc += tab->G[i][k] * Gi[k][j];
                Gi[i][j] = -acc / tab->G[i][i];
            }
        }
        for (i = 0; i < s; ++i) {
            double mi = 0.0, mhi = 0.0;
            for (j = 0; j < i; ++j) {
                double aij = 0.0;
                for (k = j; k < i; ++k) aij += tab->A[i][k] * Gi[k][j];
                co->a[i][j] = aij;
                co->c[i][j] = -Gi[i][j];
            }
            for (k = i; k < s; ++k) {
                mi += tab->b[k] * Gi[k][i];
                mhi += tab->bhat[k] * Gi[k][i];
            }
            co->m[i] = mi;
            co->e[i] = mi - mhi;
        }
    }
    /* A stage whose argument equals the previous stage's reuses its f evaluation. */
    co->new_f[0] = 1;
    for (i = 1; i < s; ++i) {
        int same = (co->a[i][i - 1] == 0.0);
        for (j = 0; same && j < i - 1; ++j) same = (co->a[i][j] == co->a[i - 1][j]);
        co->new_f[i] = !same;
    }
    return 0;
}

size_t ros_work_doubles(int n)
{
    return (size_t)n * n * 2 + (size_t)n * ROS_MAX_STAGES + (size_t)n * 6;
}

size_t ros_work_ints(int n) { return 4 * (size_t)n + 2 + (size_t)n * n; }

void ros_work_bind(RosWork *w, int n, double *d, int *iv)
{
    w->n = n;
    w->J = d;
    d += (size_t)n * n;
    w->W = d;
    d += (size_t)n * n;
    w->U = d;
    d += (size_t)n * ROS_MAX_STAGES;
    w->xs = d;
    d += n;
    w->fs = d;
    d += n;
    w->rhs = d;
    d += n;
    w->xnew = d;
    d += n;
    w->f0 = d;
    d += n;
    w->ft = d;
    w->piv = iv;
    w->limit_count = iv + n;
    w->lu_ptr = iv + 2 * (size_t)n;
    w->lu_idx = iv + 4 * (size_t)n + 2;
    w->lu_h = 0.0;
    w->f0_valid = 0;
    w->ft_valid = 0;
}

static int all_finite(int n, const double *v)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* First component of x below its bound lo (NULL: none), or -1. NaN is not "below". */
static int below_bound(int n, const double *x, const double *lo)
{
    int i;
    if (!lo) return -1;
    for (i = 0; i < n; ++i)
        if (x[i] < lo[i]) return i;
    return -1;
}

/* Scaled RMS norm of v with weights atol_i + rtol * max(|x_i|, |y_i|); *worst (if given)
   receives the component with the largest scaled entry. */

static double scaled_norm(int n, const double *v, const double *x, const double *y,
                          const RosOptions *opt, int *worst)
{
    double sum = 0.0, big = -1.0;
    int i;
    for (i = 0; i < n; ++i) {
        double ax = fabs(x[i]), ay = y ? fabs(y[i]) : 0.0;
        double sc = opt->atol[i] + opt->rtol * (ax > ay ? ax : ay);
        double r = v[i] / sc;
        sum += r * r;
        if (worst && r * r > big) {
            big = r * r;
            *worst = i;
        }
    }
    return n > 0 ? sqrt(sum / n) : 0.0;
}

/* Outcomes of one step attempt. */
enum {
    STEP_DONE = 0,       /* error estimate computed */
    STEP_STAGE_FAIL = 1, /* a stage evaluation failed or was not finite: retry smaller */
    STEP_SINGULAR = 2,   /* I/(h gamma) - J singular: retry smaller */
    STEP_BASE_FAIL = 3   /* f or J at x_n failed: no smaller step helps */
};

/* One step attempt of size h from x; xnew and the scaled error err on STEP_DONE. */
static int ros_step(const RosCoeffs *co, RosWork *w, RosMemory *mem, RosStats *st,
                    const RosOptions *opt, RosRhs rhs, RosJac jac, void *ctx, double t,
                    const double *x, double h, double *err)
{
    const int n = w->n, s = co->s, nonauto = opt->set_time != NULL;
    int i, j, k;
    const double *fi = w->f0;
    double Ut[ROS_MAX_STAGES]; /* time components of the stage increments (non-autonomous) */
    if (nonauto) opt->set_time(ctx, t);
    if (!mem->jac_valid) {
        st->jac++;
        if (jac(ctx, x, w->J) != 0 || !all_finite(n * n, w->J)) return STEP_BASE_FAIL;
        mem->jac_valid = 1;
        mem->jac_age = 0;
        w->lu_h = 0.0;
        w->ft_valid = 0;
    }
    if (!w->f0_valid) {
        st->rhs++;
        if (rhs(ctx, x, w->f0) != 0 || !all_finite(n, w->f0)) return STEP_BASE_FAIL;
        w->f0_valid = 1;
    }
    if (nonauto && !w->ft_valid) { /* the df/dt column of the Jacobian */
        if (!opt->ft) {
            memset(w->ft, 0, sizeof(double) * (size_t)n);
        } else {
            if (opt->ft(ctx, x, w->f0, w->ft) != 0 || !all_finite(n, w->ft))
                return STEP_BASE_FAIL;
            opt->set_time(ctx, t);
        }
        w->ft_valid = 1;
    }
    if (w->lu_h != h) {
        const double diag = 1.0 / (h * co->gamma);
        for (k = 0; k < n * n; ++k) w->W[k] = -w->J[k];
        for (k = 0; k < n; ++k) w->W[(long)k * n + k] += diag;
        st->lu++;
        if (lu_factor(n, w->W, w->piv) != 0) {
            w->lu_h = 0.0;
            return STEP_SINGULAR;
        }
        lu_pattern(n, w->W, w->lu_ptr, w->lu_idx); /* once per LU, for every solve with it */
        w->lu_h = h;
    }
    for (i = 0; i < s; ++i) {
        double *Ui = w->U + (size_t)i * n;
        double ch[ROS_MAX_STAGES]; /* c_ij / h */
        for (j = 0; j < i; ++j) ch[j] = co->c[i][j] / h;
        if (nonauto) { /* t' = 1 with a zero Jacobian row: (1/(h gamma)) Ut_i = 1 + sum c_ij/h Ut_j */
            double v = 1.0;
            for (j = 0; j < i; ++j) v += ch[j] * Ut[j];
            Ut[i] = h * co->gamma * v;
        }
        if (i > 0 && co->new_f[i]) {
            for (k = 0; k < n; ++k) {
                double v = x[k];
                for (j = 0; j < i; ++j) v += co->a[i][j] * w->U[(size_t)j * n + k];
                w->xs[k] = v;
            }
            if (nonauto) {
                double ts = t;
                for (j = 0; j < i; ++j) ts += co->a[i][j] * Ut[j];
                opt->set_time(ctx, ts);
            }
            st->rhs++;
            if (rhs(ctx, w->xs, w->fs) != 0 || !all_finite(n, w->fs)) return STEP_STAGE_FAIL;
            fi = w->fs;
        }
        for (k = 0; k < n; ++k) {
            double v = fi[k];
            for (j = 0; j < i; ++j) v += ch[j] * w->U[(size_t)j * n + k];
            Ui[k] = v;
        }
        if (nonauto)
            for (k = 0; k < n; ++k) Ui[k] += w->ft[k] * Ut[i];
        lu_solve_pattern(n, w->W, w->piv, w->lu_ptr, w->lu_idx, Ui);
    }
    for (k = 0; k < n; ++k) {
        double v = x[k], e = 0.0;
        for (i = 0; i < s; ++i) {
            v += co->m[i] * w->U[(size_t)i * n + k];
            e += co->e[i] * w->U[(size_t)i * n + k];
        }
        w->xnew[k] = v;
        w->rhs[k] = e;
    }
    if (!all_finite(n, w->xnew)) return STEP_STAGE_FAIL;
    {
        int worst = 0;
        *err = scaled_norm(n, w->rhs, x, w->xnew, opt, &worst);
        if (n > 0) w->limit_count[worst]++;
    }
    return isfinite(*err) ? STEP_DONE : STEP_STAGE_FAIL;
}

/* Bookkeeping of the Jacobian after an accepted step. */
static void jac_after_accept(const RosCoeffs *co, RosMemory *mem, const RosOptions *opt)
{
    mem->jac_age++;
    if (!co->tab->w_method || mem->jac_age >= (opt->jac_reuse > 1 ? opt->jac_reuse : 1))
        mem->jac_valid = 0;
}

/* Initial step from the scaled sizes of x, f(x) and the change of f. */
static RosStatus initial_step(int q, RosWork *w, RosStats *st,
                              const RosOptions *opt, RosRhs rhs, void *ctx, double t,
                              const double *x, double *h_out)
{
    const int n = w->n;
    double d0, d1, d2, h0, h1;
    int k;
    if (opt->set_time) opt->set_time(ctx, t);
    if (!w->f0_valid) {
        st->rhs++;
        if (rhs(ctx, x, w->f0) != 0 || !all_finite(n, w->f0)) return ROS_FAIL_RHS;
        w->f0_valid = 1;
    }
    d0 = scaled_norm(n, x, x, NULL, opt, NULL);
    d1 = scaled_norm(n, w->f0, x, NULL, opt, NULL);
    h0 = (d0 < ROS_H0_NORM_TINY || d1 < ROS_H0_NORM_TINY) ? ROS_H0_SMALL : 0.01 * d0 / d1;
    /* not capped at the span of the call: a first call of 1e-300 s must not set the scale of
       the steps after it (the step itself is cut to the span by ros_integrate); but finite,
       whatever the tolerances and max_step (an infinite step would end up in the FMU state) */
    if (!(h0 <= opt->h_max)) h0 = opt->h_max;
    if (!isfinite(h0) || !(h0 > 0.0)) h0 = ROS_H0_SMALL;
    for (k = 0; k < n; ++k) w->xs[k] = x[k] + h0 * w->f0[k];
    if (opt->set_time) opt->set_time(ctx, t + h0);
    st->rhs++;
    if (rhs(ctx, w->xs, w->fs) != 0 || !all_finite(n, w->fs)) {
        *h_out = h0 * ROS_FAIL_SHRINK;
        return ROS_OK;
    }
    for (k = 0; k < n; ++k) w->rhs[k] = (w->fs[k] - w->f0[k]) / h0;
    d2 = scaled_norm(n, w->rhs, x, NULL, opt, NULL);
    if (d1 > d2) d2 = d1;
    h1 = (d2 <= 1e-15) ? fmax(ROS_H0_SMALL, h0 * 1e-3) : pow(0.01 / d2, 1.0 / (q + 1));
    *h_out = fmin(ROS_H0_GROWTH * h0, h1);
    if (!isfinite(*h_out) || !(*h_out > 0.0)) *h_out = h0;
    return ROS_OK;
}


/* One DOPRI5 step attempt of size h from (t, x), f(t, x) in w->f0 (valid): the solution in
   w->xnew, f at it in the last stage (w->U + 5 n, first same as last), the scaled error in *err
   and the estimate of h |lambda| of dopri5.f's stiffness test in *hlamb. Stages 2-7 in w->U; stage 6's
   argument stays in w->xs. With final = 1 (a fixed step that ends the call: no error control,
   and the next call starts from new inputs) the last stage is not evaluated: the solution needs
   stages 1-6 only, *err and *hlamb are 0 and the last stage is not valid. */
static int erk_step(RosWork *w, RosStats *st, const RosOptions *opt, RosRhs rhs, void *ctx,
                    double t, const double *x, double h, int final, double *err, double *hlamb)
{
    const int n = w->n;
    const double *K[7];
    double num = 0.0, den = 0.0;
    int i, j, k;
    K[0] = w->f0;
    for (i = 1; i < 7; ++i) K[i] = w->U + (size_t)(i - 1) * n;
    for (i = 1; i < 7; ++i) {
        double *arg = i < 6 ? w->xs : w->xnew;
        for (k = 0; k < n; ++k) {
            double v = 0.0;
            for (j = 0; j < i; ++j) v += dp_a[i][j] * K[j][k];
            arg[k] = x[k] + h * v;
        }
        if (i == 6 && final) {
            *err = 0.0;
            *hlamb = 0.0;
            return all_finite(n, w->xnew) ? STEP_DONE : STEP_STAGE_FAIL;
        }
        if (opt->set_time) opt->set_time(ctx, t + dp_c[i] * h);
        st->rhs++;
        if (rhs(ctx, arg, (double *)K[i]) != 0 || !all_finite(n, K[i])) return STEP_STAGE_FAIL;
    }
    if (!all_finite(n, w->xnew)) return STEP_STAGE_FAIL;
    for (k = 0; k < n; ++k) {
        /* in the error norm's weights, so that the estimate sees the components that count */
        const double ax = fabs(x[k]), ay = fabs(w->xnew[k]);
        const double sc = opt->atol[k] + opt->rtol * (ax > ay ? ax : ay);
        double e = 0.0, dk = (K[6][k] - K[5][k]) / sc, dx = (w->xnew[k] - w->xs[k]) / sc;
        for (j = 0; j < 7; ++j) e += dp_e[j] * K[j][k];
        w->rhs[k] = h * e;
        num += dk * dk;
        den += dx * dx;
    }
    /* no estimate from differences at the level of round-off (a state at rest) */
    *hlamb = n > 0 && sqrt(den / n) >= ERK_HLAMB_MIN_DX ? h * sqrt(num / den) : 0.0;
    {
        int worst = 0;
        *err = scaled_norm(n, w->rhs, x, w->xnew, opt, &worst);
        if (n > 0) w->limit_count[worst]++;
    }
    return isfinite(*err) ? STEP_DONE : STEP_STAGE_FAIL;
}

/* Spectral radius of J (in w->J), by power iteration on D^-1 J D with D = diag(atol) (the
   eigenvalues are those of J; the scaling balances pressures against displacements), from a
   fixed start vector so that the result depends on J only. A lower estimate when the largest
   eigenvalues nearly tie in modulus. Uses w->xs and w->fs as scratch. */
static double spectral_radius(RosWork *w, const RosOptions *opt)
{
    const int n = w->n;
    double *v = w->xs, *y = w->fs, logsum = 0.0;
    int it, i, j;
    if (n < 1) return 0.0;
    /* alternating signs: J v = 0 for v = (1, ..., 1) when J's rows sum to zero (pressures that
       equalise through a restriction) */
    for (i = 0; i < n; ++i) v[i] = (i % 2 ? -1.0 : 1.0) * (1.0 + (double)i / n) / sqrt((double)n);
    for (it = 0; it < ROS_POWER_ITERS; ++it) {
        double nrm = 0.0;
        for (i = 0; i < n; ++i) y[i] = 0.0;
        for (j = 0; j < n; ++j) {
            const double dj = opt->atol[j] > 0.0 ? opt->atol[j] : 1.0;
            const double vj = dj * v[j];
            const double *col = w->J + (size_t)j * n;
            for (i = 0; i < n; ++i) y[i] += col[i] * vj;
        }
        for (i = 0; i < n; ++i) {
            y[i] /= opt->atol[i] > 0.0 ? opt->atol[i] : 1.0;
            nrm += y[i] * y[i];
        }
        nrm = sqrt(nrm);
        if (!isfinite(nrm)) return INFINITY;
        if (!(nrm > 0.0)) { /* v in the null space of J: the Gershgorin bound (0 only if J = 0) */
            double big = 0.0;
            for (i = 0; i < n; ++i) {
                double row = 0.0;
                for (j = 0; j < n; ++j) {
                    const double dj = opt->atol[j] > 0.0 ? opt->atol[j] : 1.0;
                    row += fabs(w->J[(size_t)j * n + i]) * dj;
                }
                row /= opt->atol[i] > 0.0 ? opt->atol[i] : 1.0;
                if (row > big) big = row;
            }
            return big;
        }
        for (i = 0; i < n; ++i) v[i] = y[i] / nrm;
        if (it >= ROS_POWER_WARMUP) logsum += log(nrm);
    }
    return exp(logsum / (double)(ROS_POWER_ITERS - ROS_POWER_WARMUP));
}

/* f(t, x) into w->f0 unless valid; 0 = success. */
static int ensure_f0(RosWork *w, RosStats *st, const RosOptions *opt, RosRhs rhs, void *ctx,
                     double t, const double *x)
{
    if (w->f0_valid) return 0;
    if (opt->set_time) opt->set_time(ctx, t);
    st->rhs++;
    if (rhs(ctx, x, w->f0) != 0 || !all_finite(w->n, w->f0)) return -1;
    w->f0_valid = 1;
    return 0;
}

/* After an accepted DOPRI5 step: f at the new solution (the last stage) serves as the next
   step's first, unless the projection moved the solution. */
static void erk_after_accept(RosWork *w, const RosOptions *opt)
{
    memcpy(w->f0, w->U + (size_t)5 * w->n, sizeof(double) * (size_t)w->n);
    w->f0_valid = opt->project == NULL;
}

/* One step of the classical fourth-order Runge-Kutta method of size h from (t, x), f(t, x) in
   w->f0 (valid): the solution in w->xnew; stages 2-4 in w->U, their arguments in w->xs. 4 f per
   step, no error estimate (fixed steps only). Stable while h lambda stays in its region: to
   2.79 on the negative real axis and 2.83 on the imaginary one (Hairer, Norsett & Wanner I,
   IV.2), against DOPRI5's 3.31 and about 1.0 (lightly damped modes sit near the imaginary
   axis, where RK4 allows the longer fixed step). */
static int rk4_step(RosWork *w, RosStats *st, const RosOptions *opt, RosRhs rhs, void *ctx,
                    double t, const double *x, double h)
{
    static const double c[4] = {0.0, 0.5, 0.5, 1.0};
    const int n = w->n;
    const double *K[4];
    int i, k;
    K[0] = w->f0;
    for (i = 1; i < 4; ++i) K[i] = w->U + (size_t)(i - 1) * n;
    for (i = 1; i < 4; ++i) {
        for (k = 0; k < n; ++k) w->xs[k] = x[k] + c[i] * h * K[i - 1][k];
        if (opt->set_time) opt->set_time(ctx, t + c[i] * h);
        st->rhs++;
        if (rhs(ctx, w->xs, (double *)K[i]) != 0 || !all_finite(n, K[i])) return STEP_STAGE_FAIL;
    }
    for (k = 0; k < n; ++k)
        w->xnew[k] = x[k] + h * (K[0][k] + 2.0 * (K[1][k] + K[2][k]) + K[3][k]) / 6.0;
    return all_finite(n, w->xnew) ? STEP_DONE : STEP_STAGE_FAIL;
}

/* 1 if the caller gave its span (opt->span) and the call from t to t1 is all of it (t1 - t
   within rounding of opt->span). */
static int nominal_span(const RosOptions *opt, double t, double t1)
{
    return opt->span > 0.0 && fabs((t1 - t) - opt->span) <= ROS_SPAN_RTOL * opt->span;
}

static RosStatus integrate_fixed(const RosCoeffs *co, RosWork *w, RosMemory *mem,
                                 RosStats *st, const RosOptions *opt, RosRhs rhs, RosJac jac,
                                 void *ctx, double t0, double t1, double *x, char *msg,
                                 size_t msg_len)
{
    const int n = w->n;
    const int rosenbrock = co->explicit_mode == ROS_EXPLICIT_NONE ||
                           co->explicit_mode == ROS_EXPLICIT_AUTO;
    /* the Rosenbrock steps from the caller's span (the communication step), so that the same
       step, and with a kept Jacobian its LU, serves every call of that span */
    double span = rosenbrock && nominal_span(opt, t0, t1) ? opt->span : t1 - t0, h, err = 0.0;
    long nsub = (long)ceil(span / opt->h_fixed - ROS_FIXED_COUNT_RTOL), k;
    if (nsub < 1) nsub = 1;
    h = span / (double)nsub;
    for (k = 0; k < nsub; ++k) {
        const int erk = co->explicit_mode == ROS_EXPLICIT_ONLY;
        const int rk4 = co->explicit_mode == ROS_EXPLICIT_RK4;
        double hlamb;
        int code;
        if ((erk || rk4) && ensure_f0(w, st, opt, rhs, ctx, t0 + (double)k * h, x) != 0)
            code = STEP_BASE_FAIL;
        else if (rk4)
            code = rk4_step(w, st, opt, rhs, ctx, t0 + (double)k * h, x, h);
        else
            code = erk ? erk_step(w, st, opt, rhs, ctx, t0 + (double)k * h, x, h, k == nsub - 1,
                                  &err, &hlamb)
                       : ros_step(co, w, mem, st, opt, rhs, jac, ctx, t0 + (double)k * h, x, h,
                                  &err);
        if (code != STEP_DONE) {
            st->rejected++;
            snprintf(msg, msg_len,
                     "fixed step h = %.6g s failed at t = %.16g s: %s", h, t0 + (double)k * h,
                     code == STEP_SINGULAR ? "iteration matrix singular"
                                           : "right-hand side or Jacobian not finite");
            return code == STEP_SINGULAR ? ROS_FAIL_SINGULAR : ROS_FAIL_RHS;
        }
        if (opt->project && opt->project(ctx, t0 + (double)(k + 1) * h, w->xnew) != 0) {
            st->rejected++;
            snprintf(msg, msg_len, "fixed step h = %.6g s at t = %.16g s: projection onto the "
                     "invariants failed", h, t0 + (double)k * h);
            return ROS_FAIL_PROJECT;
        }
        memcpy(x, w->xnew, sizeof(double) * (size_t)n);
        st->steps++;
        if (rk4) {
            w->f0_valid = 0;
            st->explicit_steps++;
        } else if (erk) {
            if (k < nsub - 1)
                erk_after_accept(w, opt);
            else
                w->f0_valid = 0; /* the last stage was not evaluated */
            st->explicit_steps++;
        } else {
            w->f0_valid = 0;
            jac_after_accept(co, mem, opt);
        }
    }
    return ROS_OK;
}

/* AUTO, after an accepted Rosenbrock step with mem->h_next set: 1 (and the memory set for
   DOPRI5, the switch counted) if the step's Jacobian is fresh, the Rosenbrock method has run
   ROS_AUTO_MIN_DWELL steps, and DOPRI5 would be stable at the next step (ROS_AUTO_RETURN). */
static int auto_back(RosWork *w, RosMemory *mem, RosStats *stats, const RosOptions *opt)
{
    if (mem->dwell < ROS_AUTO_MIN_DWELL) mem->dwell++; /* saturates: part of the FMU state */
    if (mem->dwell < ROS_AUTO_MIN_DWELL || mem->jac_age != 1) return 0;
    if (fmin(mem->h_next, opt->h_max) * spectral_radius(w, opt) > ROS_AUTO_RETURN) return 0;
    mem->stiff = 0;
    mem->stiff_hits = 0;
    mem->calm_hits = 0;
    mem->dwell = 0;
    mem->err_acc = ERK_FACOLD_MIN;
    stats->switches++;
    return 1;
}

/* ---- the adaptive loops' shared bookkeeping ------------------------------------------------- */

/* The next step of an adaptive loop at t from the controller's *h: capped at h_max and ending
   exactly on t1 (*last), or the last two balanced instead of leaving a sliver; *h_prop receives
   the controller's step before the cut. ROS_OK, or the failure once the step falls below the
   smallest allowed (ROS_FAIL_BOUND when the steps shrank onto a bound the solution reaches). */
static RosStatus plan_step(const RosWork *w, const RosOptions *opt, double t, double t1,
                           int bound_last, double *h, double *h_prop, int *last, char *msg,
                           size_t msg_len)
{
    const double remaining = t1 - t, h_min = ROS_H_MIN_REL * fmax(fabs(t1), 1.0);
    if (*h > opt->h_max) *h = opt->h_max;
    *h_prop = *h;
    *last = 0;
    if (*h >= remaining * (1.0 - ROS_LAST_STEP_RTOL)) {
        *h = remaining;
        *last = 1;
    } else if (*h > 0.5 * remaining) {
        *h = 0.5 * remaining;
    }
    if (*h < h_min && !*last) {
        if (bound_last) {
            snprintf(msg, msg_len,
                     "step size %.3g s below the minimum %.3g s at t = %.16g s: steps keep "
                     "ending with state %d below its bound %.6g",
                     *h, h_min, t, w->bound_state, opt->x_min[w->bound_state]);
            return ROS_FAIL_BOUND;
        }
        snprintf(msg, msg_len, "step size %.3g s below the minimum %.3g s at t = %.16g s", *h,
                 h_min, t);
        return ROS_FAIL_HMIN;
    }
    return ROS_OK;
}

/* Outcomes of screen_step. */
enum { SCREEN_OK = 0, SCREEN_PROJECT = 1, SCREEN_BOUND = 2 };

/* A step from t whose error passed, ending at t_end with w->xnew: projected onto the invariants
   (opt->project), then checked against the bounds (opt->x_min). SCREEN_OK: the step stands.
   SCREEN_PROJECT: the invariants could not be restored (not finite, no convergence), rejected
   like a failed stage. SCREEN_BOUND: within the tolerance but below a physical bound (an
   absolute pressure below 0), rejected as CVODE's inequality constraints do; w->bound_state
   names the state. A rejection is counted in stats and *nreject; past ROS_MAX_REJECT in a row
   *fail receives the failure (message written), else ROS_OK. */
static int screen_step(RosWork *w, RosStats *st, const RosOptions *opt, void *ctx, double t,
                       double t_end, double h, int *nreject, RosStatus *fail, char *msg,
                       size_t msg_len)
{
    int ib;
    *fail = ROS_OK;
    if (opt->project && opt->project(ctx, t_end, w->xnew) != 0) {
        st->rejected++;
        if (++*nreject > ROS_MAX_REJECT) {
            snprintf(msg, msg_len,
                     "%d rejected steps in a row at t = %.16g s (h = %.3g s): projection "
                     "onto the invariants failed", *nreject, t, h);
            *fail = ROS_FAIL_PROJECT;
        }
        return SCREEN_PROJECT;
    }
    if ((ib = below_bound(w->n, w->xnew, opt->x_min)) >= 0) {
        w->bound_state = ib;
        st->rejected++;
        if (++*nreject > ROS_MAX_REJECT) {
            snprintf(msg, msg_len,
                     "%d rejected steps in a row at t = %.16g s (h = %.3g s): state %d "
                     "below its bound %.6g (ends at %.6g)",
                     *nreject, t, h, ib, opt->x_min[ib], w->xnew[ib]);
            *fail = ROS_FAIL_BOUND;
        }
        return SCREEN_BOUND;
    }
    return SCREEN_OK;
}

/* An accepted step at t counted against ROS_MAX_STEPS per call: ROS_OK, or ROS_FAIL_MAXSTEPS
   with the message written once the count passes it. */
static RosStatus count_step(long *nsteps, double t, char *msg, size_t msg_len)
{
    if (++*nsteps <= ROS_MAX_STEPS) return ROS_OK;
    snprintf(msg, msg_len, "more than %ld steps in one call, stopped at t = %.16g s",
             ROS_MAX_STEPS, t);
    return ROS_FAIL_MAXSTEPS;
}

/* A step from t of size h rejected for its error err: counted; ROS_FAIL_REJECTS (message
   written) past ROS_MAX_REJECT in a row, else ROS_OK and in *h_new the retry step: the
   controller's *h_new, shrunk harder after a rejected first step of a run or a second
   rejection in a row. */
static RosStatus retry_after_error(RosStats *st, int *nreject, int first_step, double t,
                                   double h, double err, double *h_new, char *msg,
                                   size_t msg_len)
{
    st->rejected++;
    if (++*nreject > ROS_MAX_REJECT) {
        snprintf(msg, msg_len,
                 "%d rejected steps in a row at t = %.16g s (h = %.3g s, error %.3g)", *nreject,
                 t, h, err);
        return ROS_FAIL_REJECTS;
    }
    if (first_step)
        *h_new = h * ROS_FIRST_REJECT_SHRINK;
    else if (*nreject >= 2 && *h_new > h * ROS_REPEAT_REJECT_SHRINK)
        *h_new = h * ROS_REPEAT_REJECT_SHRINK;
    return ROS_OK;
}

/* W-methods: the rest of the call in equal steps (see ros_adaptive). The rest from t to t1 is
   divided into the fewest equal steps no longer than *h (the controller's step, capped at
   h_max), from the caller's span when the call starts here (nominal_span), so that a call of
   the same span with the same controller step takes steps of the same size bitwise; a division
   into as many steps as *n_left, those still planned, keeps the planned step *h_div. ROS_OK
   and the step in *h (*last: it ends on t1; *n_div: the steps of the division it belongs to),
   or plan_step's failures; *h_prop receives the controller's step. */
static RosStatus plan_step_div(const RosWork *w, const RosOptions *opt, double t, double t1,
                               int bound_last, long *n_left, long *n_div, double *h_div,
                               double *h, double *h_prop, int *last, char *msg, size_t msg_len)
{
    const double rest = t1 - t, h_min = ROS_H_MIN_REL * fmax(fabs(t1), 1.0);
    const double span = nominal_span(opt, t, t1) ? opt->span : rest;
    double q;
    long n;
    if (*h > opt->h_max) *h = opt->h_max;
    *h_prop = *h;
    q = span / *h;
    if (!(q < (double)ROS_MAX_STEPS) || !(*h >= h_min)) { /* far below the span: as plan_step */
        *n_left = 0;
        *n_div = 0;
        return plan_step(w, opt, t, t1, bound_last, h, h_prop, last, msg, msg_len);
    }
    n = (long)ceil(q - ROS_SPAN_RTOL);
    if (n < 1) n = 1;
    if (n != *n_left) {
        *n_left = *n_div = n;
        *h_div = span / (double)n;
    }
    *h = *h_div;
    *last = *n_left == 1;
    return ROS_OK;
}

/* Adaptive Rosenbrock steps from *tp to t1. may_switch (ROS_EXPLICIT_AUTO): return
   ROS_SWITCH, with *tp and x at the end of the last accepted step, once DOPRI5 would be stable
   at the step the controller proposes (ROS_AUTO_RETURN).
   W-methods divide the call into equal steps (plan_step_div) instead of cutting its last step
   short: a kept Jacobian then serves with the same LU from step to step and from one
   communication point to the next (measured: a fresh LU at every 10 ms communication step of
   the ISO road at rtol 1e-2 before), and the controller's step carries over unchanged. A
   growth of the step below ROS_KEEP_H_MAX keeps the division; a shrink, a rejection or a larger
   growth divides the rest anew. */
static RosStatus ros_adaptive(const RosCoeffs *co, RosWork *w, RosMemory *mem, RosStats *stats,
                              const RosOptions *opt, RosRhs rhs, RosJac jac, void *ctx,
                              double *tp, double t1, double *x, char *msg, size_t msg_len,
                              int may_switch)
{
    const int n = w->n;
    const int divide = co->tab->w_method;
    const double expo = 1.0 / (co->q + 1);
    const double t0 = *tp;
    double t = t0, h, err = 0.0, h_div = 0.0;
    long nsteps = 0, n_left = 0, n_div = 0; /* the division's steps still planned, and all */
    int nreject = 0, last_rejected = 0, first;
    int bound_last = 0; /* 1: the last attempted step was rejected for a bound */

    first = !(mem->h_next > 0.0);
    if (!first) {
        h = mem->h_next;
    } else if (initial_step(co->q, w, stats, opt, rhs, ctx, t0, x, &h) != ROS_OK) {
        snprintf(msg, msg_len, "right-hand side not finite at t = %.16g s", t0);
        return ROS_FAIL_RHS;
    }

    for (;;) {
        double fac, h_new, h_prop;
        int last, code, scr;
        RosStatus fail = divide ? plan_step_div(w, opt, t, t1, bound_last, &n_left, &n_div,
                                                &h_div, &h, &h_prop, &last, msg, msg_len)
                                : plan_step(w, opt, t, t1, bound_last, &h, &h_prop, &last, msg,
                                            msg_len);
        /* cut short: a last step shorter than the controller's (without the division, the
           remainder of the call; with it, a call shorter than one step) */
        const int cut = last && h < h_prop && (!divide || n_div <= 1);
        if (fail != ROS_OK) return fail;
        code = ros_step(co, w, mem, stats, opt, rhs, jac, ctx, t, x, h, &err);
        bound_last = 0; /* set again below if this step ends below a bound */
        if (code == STEP_BASE_FAIL) {
            snprintf(msg, msg_len, "right-hand side or Jacobian not finite at t = %.16g s", t);
            return ROS_FAIL_RHS;
        }
        if (code != STEP_DONE) {
            stats->rejected++;
            if (++nreject > ROS_MAX_REJECT) {
                snprintf(msg, msg_len,
                         "%d step failures in a row at t = %.16g s (last h = %.3g s): %s",
                         nreject, t, h,
                         code == STEP_SINGULAR ? "iteration matrix singular"
                                               : "stage evaluation not finite");
                return code == STEP_SINGULAR ? ROS_FAIL_SINGULAR : ROS_FAIL_RHS;
            }
            if (mem->jac_age > 0) mem->jac_valid = 0;
            h *= ROS_FAIL_SHRINK;
            last_rejected = 1;
            continue;
        }
        if (err <= 1.0 && (scr = screen_step(w, stats, opt, ctx, t, last ? t1 : t + h, h,
                                              &nreject, &fail, msg, msg_len)) != SCREEN_OK) {
            if (fail != ROS_OK) return fail;
            /* Below a bound, the usual cause is a W-method step with a reused Jacobian
               (measured: -11 to -103 kPa at rtol 1e-4 into the bump stops, issue 12), so a
               reused Jacobian is refreshed as well; and after a failed projection. */
            if (mem->jac_age > 0 && (scr == SCREEN_PROJECT || co->tab->w_method))
                mem->jac_valid = 0;
            bound_last = scr == SCREEN_BOUND;
            h *= scr == SCREEN_BOUND ? ROS_BOUND_SHRINK : ROS_FAIL_SHRINK;
            last_rejected = 1;
            continue;
        }
        fac = pow(err, expo) / ROS_SAFETY;
        fac = fmax(1.0 / ROS_FAC_MAX, fmin(1.0 / ROS_FAC_MIN, fac));
        h_new = h / fac;
        if (err <= 1.0) {
            memcpy(x, w->xnew, sizeof(double) * (size_t)n);
            t = last ? t1 : t + h;
            w->f0_valid = 0;
            stats->steps++;
            jac_after_accept(co, mem, opt);
            nreject = 0;
            if (n_left > 0) n_left--;
            if (cut) {
                /* A step cut short to end on t1 (down to a 1e-300 s communication step) must
                   not shrink the next one through the growth limit ROS_FAC_MAX (found by
                   tests/fuzz: after a tiny step every later step fell below the minimum).
                   The next step is the controller's own, unless this step's error asks for
                   less: max(h_new, min(h_prop, h_opt)) with h_opt the unclipped optimum. Not
                   recorded for the predictive controller. (With the division of W-methods:
                   a call shorter than the controller's step, taken in one step.) */
                const double h_opt = err > 0.0 ? h * ROS_SAFETY * pow(err, -expo) : h_prop;
                double h_keep;
                if (last_rejected && h_new > h) h_new = h;
                h_keep = fmax(h_new, fmin(h_prop, h_opt));
                mem->h_next = isfinite(h_keep) && h_keep > 0.0 ? h_keep : h; /* FMU state: finite */
                if (may_switch) auto_back(w, mem, stats, opt);
                return ROS_OK;
            }
            if (mem->h_acc > 0.0) { /* Gustafsson's predictive controller (rodas.f, PRED) */
                double facgus = (mem->h_acc / h) * pow(err * err / mem->err_acc, expo) / ROS_SAFETY;
                facgus = fmax(1.0 / ROS_FAC_MAX, fmin(1.0 / ROS_FAC_MIN, facgus));
                fac = fmax(fac, facgus);
                h_new = h / fac;
            }
            mem->h_acc = h;
            mem->err_acc = fmax(ROS_ERRACC_MIN, err);
            if (last_rejected && h_new > h) h_new = h;
            /* keep the LU (decided on the FMU state only, not on whether the LU is at hand,
               so that a run restored by fmi2SetFMUstate steps exactly as the original) */
            if (co->tab->w_method && mem->jac_valid && h_new > h && h_new < ROS_KEEP_H_MAX * h)
                h_new = h;
            last_rejected = 0;
            mem->h_next = h_new;
            if (may_switch && auto_back(w, mem, stats, opt) && !last) {
                *tp = t;
                return ROS_SWITCH;
            }
            if (last) return ROS_OK;
            h = h_new;
            fail = count_step(&nsteps, t, msg, msg_len);
            if (fail != ROS_OK) return fail;
        } else {
            fail = retry_after_error(stats, &nreject, first && nsteps == 0, t, h, err, &h_new,
                                     msg, msg_len);
            if (fail != ROS_OK) return fail;
            if (co->tab->w_method && mem->jac_age > 0 && nreject >= ROS_STALE_JAC_REJECTS)
                mem->jac_valid = 0;
            h = h_new;
            last_rejected = 1;
        }
    }
}

/* Adaptive DOPRI5 steps from *tp to t1 (Hairer, Norsett & Wanner I, II.4; Hairer & Wanner II,
   IV.2). detect (ROS_EXPLICIT_AUTO):
   return ROS_SWITCH, with *tp and x at the end of the last accepted step, once the stiffness
   test (ERK_STIFF_GAIN) says the step is held by stability, not accuracy. */
static RosStatus erk_adaptive(RosWork *w, RosMemory *mem, RosStats *stats, const RosOptions *opt,
                              RosRhs rhs, void *ctx, double *tp, double t1, double *x, char *msg,
                              size_t msg_len, int detect)
{
    const int n = w->n;
    const double t0 = *tp;
    double t = t0, h, err = 0.0, hlamb = 0.0;
    double facold = mem->err_acc > 0.0 ? mem->err_acc : ERK_FACOLD_MIN;
    long nsteps = 0;
    int nreject = 0, last_rejected = 0, first, bound_last = 0;

    first = !(mem->h_next > 0.0);
    if (!first) {
        h = mem->h_next;
    } else if (initial_step(ERK_ORDER, w, stats, opt, rhs, ctx, t0, x, &h) != ROS_OK) {
        snprintf(msg, msg_len, "right-hand side not finite at t = %.16g s", t0);
        return ROS_FAIL_RHS;
    }
    for (;;) {
        double fac11, fac, h_new, h_prop;
        int last, code, scr, stiff_now = 0;
        RosStatus fail = plan_step(w, opt, t, t1, bound_last, &h, &h_prop, &last, msg, msg_len);
        if (fail != ROS_OK) return fail;
        if (ensure_f0(w, stats, opt, rhs, ctx, t, x) != 0) {
            snprintf(msg, msg_len, "right-hand side not finite at t = %.16g s", t);
            return ROS_FAIL_RHS;
        }
        code = erk_step(w, stats, opt, rhs, ctx, t, x, h, 0, &err, &hlamb);
        bound_last = 0;
        if (code != STEP_DONE) {
            stats->rejected++;
            if (++nreject > ROS_MAX_REJECT) {
                snprintf(msg, msg_len, "%d step failures in a row at t = %.16g s (last h = %.3g "
                         "s): stage evaluation not finite", nreject, t, h);
                return ROS_FAIL_RHS;
            }
            h *= ROS_FAIL_SHRINK;
            last_rejected = 1;
            continue;
        }
        if (err <= 1.0 && (scr = screen_step(w, stats, opt, ctx, t, last ? t1 : t + h, h,
                                              &nreject, &fail, msg, msg_len)) != SCREEN_OK) {
            if (fail != ROS_OK) return fail;
            bound_last = scr == SCREEN_BOUND;
            h *= scr == SCREEN_BOUND ? ROS_BOUND_SHRINK : ROS_FAIL_SHRINK;
            last_rejected = 1;
            continue;
        }
        fac11 = pow(err, ERK_EXPO1);
        if (err <= 1.0) {
            fac = fac11 / pow(facold, ERK_BETA) / ROS_SAFETY;
            fac = fmax(1.0 / ERK_FAC_MAX, fmin(1.0 / ROS_FAC_MIN, fac));
            h_new = h / fac;
            facold = fmax(err, ERK_FACOLD_MIN);
            mem->err_acc = facold;
            memcpy(x, w->xnew, sizeof(double) * (size_t)n);
            t = last ? t1 : t + h;
            erk_after_accept(w, opt);
            stats->steps++;
            stats->explicit_steps++;
            nreject = 0;
            if (last_rejected && h_new > h) h_new = h;
            last_rejected = 0;
            if (last && h < h_prop) { /* cut short to end on t1: as in ros_adaptive */
                const double h_opt = err > 0.0 ? h * ROS_SAFETY * pow(err, -0.2) : h_prop;
                const double h_keep = fmax(h_new, fmin(h_prop, h_opt));
                h_new = isfinite(h_keep) && h_keep > 0.0 ? h_keep : h;
            }
            if (hlamb > 0.0) { /* the stability cap, and the stiffness test */
                const double h_stab = fmax(h * ERK_HLAMB_MAX / hlamb, ERK_CAP_SHRINK * h);
                const double h_err = err > 0.0 ? h * ROS_SAFETY * pow(err, -0.2) : INFINITY;
                if (detect && fmin(h_err, opt->h_max) >= ERK_STIFF_GAIN * h_stab) {
                    mem->calm_hits = 0;
                    stiff_now = ++mem->stiff_hits >= ERK_STIFF_HITS;
                } else if (detect && mem->calm_hits < ERK_CALM_HITS &&
                           ++mem->calm_hits >= ERK_CALM_HITS) {
                    mem->stiff_hits = 0;
                }
                if (h_new > h_stab) h_new = h_stab;
            } else if (detect && mem->calm_hits < ERK_CALM_HITS &&
                       ++mem->calm_hits >= ERK_CALM_HITS) {
                mem->stiff_hits = 0;
            }
            mem->h_next = h_new;
            if (stiff_now) { /* the Rosenbrock tableau takes over, with a fresh Jacobian */
                mem->stiff = 1;
                mem->dwell = 0;
                mem->stiff_hits = 0;
                mem->calm_hits = 0;
                mem->jac_valid = 0;
                mem->h_acc = 0.0;
                stats->switches++;
                *tp = t;
                return last ? ROS_OK : ROS_SWITCH;
            }
            if (last) return ROS_OK;
            h = h_new;
            fail = count_step(&nsteps, t, msg, msg_len);
            if (fail != ROS_OK) return fail;
        } else {
            h_new = h / fmin(1.0 / ROS_FAC_MIN, fac11 / ROS_SAFETY);
            fail = retry_after_error(stats, &nreject, first && nsteps == 0, t, h, err, &h_new,
                                     msg, msg_len);
            if (fail != ROS_OK) return fail;
            h = h_new;
            last_rejected = 1;
        }
    }
}

RosStatus ros_integrate(const RosCoeffs *co, RosWork *w, RosMemory *mem, RosStats *stats,
                        const RosOptions *opt, RosRhs rhs, RosJac jac, void *ctx,
                        double t0, double t1, double *x, char *msg, size_t msg_len)
{
    double t = t0;
    w->f0_valid = 0; /* inputs may have changed since the last call */
    w->bound_state = -1;
    w->ft_valid = 0;
    if (msg && msg_len) msg[0] = '\0';
    if (!(t1 > t0)) return ROS_OK;
    if (opt->h_fixed > 0.0)
        return integrate_fixed(co, w, mem, stats, opt, rhs, jac, ctx, t0, t1, x, msg, msg_len);
    if (co->explicit_mode == ROS_EXPLICIT_RK4) { /* no error estimate: the caller refuses this */
        if (msg && msg_len)
            snprintf(msg, msg_len, "RK4 takes fixed steps only (h_fixed > 0)");
        return ROS_FAIL_HMIN;
    }
    if (co->explicit_mode == ROS_EXPLICIT_NONE)
        return ros_adaptive(co, w, mem, stats, opt, rhs, jac, ctx, &t, t1, x, msg, msg_len, 0);
    for (;;) {
        RosStatus rs;
        if (co->explicit_mode == ROS_EXPLICIT_ONLY || !mem->stiff)
            rs = erk_adaptive(w, mem, stats, opt, rhs, ctx, &t, t1, x, msg, msg_len,
                              co->explicit_mode == ROS_EXPLICIT_AUTO);
        else
            rs = ros_adaptive(co, w, mem, stats, opt, rhs, jac, ctx, &t, t1, x, msg, msg_len, 1);
        if (rs != ROS_SWITCH) return rs;
    }
}
