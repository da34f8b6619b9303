/*
 * rosenbrock.h - adaptive, error-controlled, L-stable Rosenbrock / W-methods for x' = f(x).
 *
 * One engine, several tableaus (named constant data in rosenbrock.c, each with its reference).
 * The system may be autonomous (inputs held over a communication step) or not (inputs ramped,
 * FMI 2.0 input interpolation): then it is solved as the autonomous system (x, t)' = (f, 1),
 * whose Jacobian has the extra column df/dt (exact, or any approximation for W-methods).
 *
 * Stage equations in the transformed form of Hairer & Wanner, Solving ODEs II, 2nd ed.,
 * Springer 1996, section IV.7, eq. (7.25):
 *     (I/(h gamma) - J) U_i = f(x_n + sum_{j<i} a_ij U_j) + sum_{j<i} (c_ij / h) U_j
 *     x_{n+1} = x_n + sum_i m_i U_i,   error estimate  sum_i e_i U_i.
 * J is the exact Jacobian (Rosenbrock methods) or a recent one (W-methods).
 */
#ifndef H2FMU_ROSENBROCK_H
#define H2FMU_ROSENBROCK_H

#include <stddef.h>

#define ROS_MAX_STAGES 6 /* largest number of stages of any tableau below */

/* How a tableau's coefficients are written in its reference. */
typedef enum RosForm {
    ROS_FORM_ALPHA_GAMMA = 0, /* alpha_ij, gamma_ij (Gamma with its diagonal), b_i, bhat_i */
    ROS_FORM_TRANSFORMED = 1  /* a_ij, c_ij, m_i, mhat_i of eq. (7.25) */
} RosForm;

/* A Rosenbrock tableau, exactly as printed in its reference. */
typedef struct RosTableau {
    const char *name;        /* method name, e.g. "ROS34PW2" */
    const char *reference;   /* where the coefficients come from */
    int stages;              /* s <= ROS_MAX_STAGES */
    int order;               /* order of the propagated solution */
    int order_embedded;      /* order of the embedded solution used for the error estimate */
    int w_method;            /* 1: order kept with any Jacobian approximation (W-method) */
    RosForm form;            /* how A, G, b, bhat below are to be read */
    double gamma;            /* diagonal coefficient gamma_ii */
    double A[ROS_MAX_STAGES][ROS_MAX_STAGES]; /* alpha_ij or a_ij, strictly lower part used */
    double G[ROS_MAX_STAGES][ROS_MAX_STAGES]; /* gamma_ij (lower incl. diagonal) or c_ij (strictly lower) */
    double b[ROS_MAX_STAGES];                 /* b_i or m_i */
    double bhat[ROS_MAX_STAGES];              /* bhat_i or mhat_i (embedded solution) */
} RosTableau;

/* Values of the FMU parameter "method". */
typedef enum RosMethod {
    ROS_METHOD_DEFAULT = 0,  /* chosen by measurement: ros_default_method() */
    ROS_METHOD_ROS34PW2 = 1, /* Rang & Angermann 2005, W-method, 4 stages, order 3(2) */
    ROS_METHOD_RODAS4 = 2,   /* Hairer & Wanner 1996, 6 stages, order 4(3) */
    ROS_METHOD_RODAS3 = 3,   /* Sandu et al. 1997, 4 stages (3 f evaluations), order 3(2) */
    ROS_METHOD_DOPRI5 = 4,   /* Dormand & Prince 1980, explicit Runge-Kutta, order 5(4), for
                                non-stiff systems only */
    ROS_METHOD_AUTO = 5,     /* DOPRI5 while the system is not stiff at the step size the
                                tolerance asks for; ROS34PW2 once DOPRI5 detects stiffness, back
                                to DOPRI5 when the Jacobian's spectral radius allows it */
    ROS_METHOD_RK4 = 6,      /* the classical Runge-Kutta method (Kutta 1901), explicit, order 4,
                                4 f per step, no error estimate: fixed steps only (real time) */
    ROS_METHOD_COUNT = 7
} RosMethod;

/* How a method integrates: with its Rosenbrock tableau only, explicitly only, or both. */
typedef enum RosExplicit {
    ROS_EXPLICIT_NONE = 0, /* Rosenbrock tableau (co->tab) */
    ROS_EXPLICIT_ONLY = 1, /* DOPRI5 throughout (adaptive or fixed steps); co->tab unused */
    ROS_EXPLICIT_AUTO = 2, /* DOPRI5, switching to co->tab (ROS34PW2) and back on stiffness */
    ROS_EXPLICIT_RK4 = 3   /* classical RK4 on fixed steps (opt->h_fixed > 0) only */
} RosExplicit;

/* The measured default method and Jacobian reuse for adaptive (fixed_step = 0) or fixed-step
   integration. */
int ros_default_method(int fixed_step);
int ros_default_jac_reuse(int fixed_step);

/* Rosenbrock tableau of a method (ROS_METHOD_DEFAULT: the adaptive default; DOPRI5, AUTO and
   RK4: ROS34PW2, the stiff method AUTO switches to, unused by the other two); NULL if unknown. */
const RosTableau *ros_tableau(int method);

/* How method integrates (RosExplicit); ROS_EXPLICIT_NONE for the Rosenbrock tableaus and for
   unknown methods. */
int ros_method_explicit(int method);

/* Coefficients of eq. (7.25), derived once from a tableau. */
typedef struct RosCoeffs {
    const RosTableau *tab;                    /* source tableau */
    int s;                                    /* number of stages */
    int q;                                    /* error estimator order: min(order, embedded) */
    double gamma;                             /* diagonal coefficient */
    double a[ROS_MAX_STAGES][ROS_MAX_STAGES]; /* stage argument weights a_ij (j < i) */
    double c[ROS_MAX_STAGES][ROS_MAX_STAGES]; /* stage coupling c_ij (j < i) */
    double m[ROS_MAX_STAGES];                 /* solution weights m_i */
    double e[ROS_MAX_STAGES];                 /* error weights m_i - mhat_i */
    int new_f[ROS_MAX_STAGES];                /* 0: stage argument equals the previous one, f reused */
    int explicit_mode;                        /* RosExplicit; ros_coeffs sets NONE */
} RosCoeffs;

/* Name of the integration method of co: the tableau's, "DOPRI5", "AUTO (DOPRI5 / ROS34PW2)" or
   "RK4 (fixed steps)". */
const char *ros_method_name(const RosCoeffs *co);

/* Fill co from tab; returns 0, or -1 if the tableau is malformed (zero diagonal). */
int ros_coeffs(const RosTableau *tab, RosCoeffs *co);

/* Right-hand side f(x) -> xdot and its Jacobian (dense, column-major n x n); 0 = success. */
typedef int (*RosRhs)(void *ctx, const double *x, double *xdot);
typedef int (*RosJac)(void *ctx, const double *x, double *J);
/* Non-autonomous systems: the time of the next f, J or df/dt evaluation [s]. */
typedef void (*RosSetTime)(void *ctx, double t);
/* df/dt at (t, x) (t from the last RosSetTime) -> ft (n), given f = f(t, x); 0 = success.
   Any approximation will do for W-methods. Called after each Jacobian and once per call of
   ros_integrate; it counts its own f evaluations, if any, in the stats. */
typedef int (*RosFt)(void *ctx, const double *x, const double *f, double *ft);

/* Projection onto invariants of the ODE (a conserved mass): called with the solution x (n) of
   each step that passed the error test, at its end time t; corrects x in place. 0 = success;
   nonzero rejects the step like a failed stage evaluation (smaller step, then ROS_FAIL_PROJECT).
   Hairer, Lubich & Wanner, Geometric Numerical Integration, 2nd ed., Springer 2006, IV.4
   ("standard projection method"): the order of the method is kept. */
typedef int (*RosProject)(void *ctx, double t, double *x);

/* Tolerances and limits of one integration. */
typedef struct RosOptions {
    double rtol;          /* relative tolerance [1] */
    const double *atol;   /* absolute tolerance of each component (n) [state units] */
    double h_max;         /* largest step [s] */
    double h_fixed;       /* > 0: fixed-step mode with this step [s]; 0: adaptive */
    int jac_reuse;        /* W-methods: steps one Jacobian may serve (>= 1) */
    const double *x_min;  /* NULL, or a lower bound per state (n; -INFINITY: none): an adaptive
                             step that ends below one is rejected like a step with too large an
                             error (CVODE's inequality constraints); fixed steps do not check */
    RosSetTime set_time;  /* NULL: autonomous system (f does not depend on t) */
    RosFt ft;             /* with set_time: df/dt, evaluated with each Jacobian and once per
                             call; NULL: taken as 0 (keeps the order of W-methods only) */
    RosProject project;   /* NULL, or the projection of every accepted solution (before the
                             bounds x_min are checked) */
    double span;          /* the call's span as the caller knows it (the master's
                             communication step), or 0: t1 - t0. W-methods divide it into equal
                             steps, so that steps of the same size, and the LU of I/(h gamma) - J,
                             carry over from one call to the next (t1 - t0 differs from the
                             communication step in its last bits, by more the later the time) */
} RosOptions;

/* Integrator memory that survives between calls (part of the FMU state). */
typedef struct RosMemory {
    double h_next;   /* proposed next step [s]; 0: choose one at the next call */
    double h_acc;    /* last accepted step, for the predictive controller [s]; 0: none */
    double err_acc;  /* scaled error of the last accepted step [1] */
    int jac_valid;   /* 1: J (in RosWork) holds a Jacobian usable for the next step */
    int jac_age;     /* accepted steps since J was evaluated */
    int stiff;       /* ROS_EXPLICIT_AUTO: 1 while the Rosenbrock tableau integrates */
    int stiff_hits;  /* DOPRI5 steps held by its stability cap, not by the error, recently */
    int calm_hits;   /* DOPRI5 steps since the last such step (saturates) */
    int dwell;       /* accepted Rosenbrock steps since the switch to it (saturates) */
} RosMemory;

/* Work counters, cumulative since instantiation (part of the FMU state). */
typedef struct RosStats {
    long steps;      /* accepted steps */
    long rejected;   /* rejected steps (error too large or evaluation failure) */
    long rhs;        /* evaluations of f */
    long jac;        /* evaluations of J */
    long lu;         /* LU factorisations of I/(h gamma) - J */
    long explicit_steps; /* of the accepted steps, those taken by DOPRI5 or RK4 */
    long switches;   /* ROS_EXPLICIT_AUTO: switches between DOPRI5 and the Rosenbrock tableau */
} RosStats;

/* Work memory of one integrator (n states); allocated by the caller with ros_work_size(). */
typedef struct RosWork {
    int n;           /* number of states */
    double *J;       /* Jacobian, column-major (n*n) */
    double *W;       /* LU factors of I/(h gamma) - J, column-major (n*n) */
    int *piv;        /* pivot rows of the LU (n) */
    int *lu_ptr;     /* nonzero pattern of the LU factors (lu_pattern, 2n + 2) ... */
    int *lu_idx;     /* ... and their rows (n*n): each solve touches the nonzeros only */
    double *U;       /* stage increments U_i (ROS_MAX_STAGES*n) */
    double *xs;      /* stage argument (n) */
    double *fs;      /* f at the stage argument (n) */
    double *rhs;     /* right-hand side / solution of one stage solve (n) */
    double *xnew;    /* candidate solution (n) */
    double *f0;      /* f(x_n), reused after a rejected step; after a DOPRI5 step the last
                        stage, f at the new solution (n), except after a call's last fixed
                        step, which does not evaluate it (f0_valid = 0) */
    double *ft;      /* df/dt kept with J (non-autonomous systems), column-major extra column (n) */
    int *limit_count; /* steps in which each component had the largest scaled error (n);
                         a diagnostic of what limits the step size, not part of the state */
    double lu_h;     /* step h the LU was computed for; 0: LU invalid */
    int ft_valid;    /* 1: ft holds df/dt for this call's input ramps */
    int f0_valid;    /* 1: f0 holds f(x_n) for the current x_n */
    int bound_state; /* the state of the last step rejected for ending below its bound, or -1;
                        a diagnostic, not part of the state */
} RosWork;

/* Doubles and ints ros_work_bind needs for n states. */
size_t ros_work_doubles(int n);
size_t ros_work_ints(int n);
/* Lay out w over caller-owned buffers d (ros_work_doubles(n)) and iv (ros_work_ints(n)). */
void ros_work_bind(RosWork *w, int n, double *d, int *iv);

/* Result codes of ros_integrate. */
typedef enum RosStatus {
    ROS_OK = 0,
    ROS_FAIL_RHS = 1,        /* f or J failed or was not finite at the accepted state */
    ROS_FAIL_REJECTS = 2,    /* too many rejections in a row */
    ROS_FAIL_HMIN = 3,       /* step fell below the smallest allowed */
    ROS_FAIL_MAXSTEPS = 4,   /* too many steps in one call */
    ROS_FAIL_SINGULAR = 5,   /* I/(h gamma) - J singular even for tiny h */
    ROS_FAIL_BOUND = 6,      /* every retry ended with a state below its bound (opt->x_min) */
    ROS_FAIL_PROJECT = 7,    /* the projection (opt->project) failed at every retry */
    ROS_SWITCH = 8           /* internal: ROS_EXPLICIT_AUTO changes method (never returned) */
} RosStatus;

/*
 * Integrate x from t0 to t1 (> t0), ending exactly on t1, with the method of co (co->tab, or
 * DOPRI5, or both, or RK4 on fixed steps: co->explicit_mode; RK4 without opt->h_fixed > 0
 * fails with ROS_FAIL_HMIN and a message). x (n) is overwritten with x(t1) on
 * success and left unspecified on failure (the caller keeps a copy). msg receives a one-line
 * reason on failure. mem and stats are updated.
 */
RosStatus ros_integrate(const RosCoeffs *co, RosWork *w, RosMemory *mem, RosStats *stats,
                        const RosOptions *opt, RosRhs rhs, RosJac jac, void *ctx,
                        double t0, double t1, double *x, char *msg, size_t msg_len);

#endif /* H2FMU_ROSENBROCK_H */
