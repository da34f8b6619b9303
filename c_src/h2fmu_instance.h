/*
 * h2fmu_instance.h - one FMU instance: mutable simulation values, caches and work memory.
 *
 * Internal to the generic layer. The constant model (h2fmu_model.h) is shared by all
 * instances; everything an instance changes lives here, so several instances run side by side.
 * The "values" part is exactly what an FMU state snapshot (fmu_state.c) saves and restores.
 */
#ifndef H2FMU_INSTANCE_H
#define H2FMU_INSTANCE_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "h2fmu_model.h"
#include "rosenbrock.h"

#define H2_MSG_LEN 2048 /* longest logged message, characters */

/* FMI 2.0 state machine, one bit per state so that entry points list the states they allow. */
typedef enum H2Mode {
    H2_MODE_INSTANTIATED = 1 << 0,  /* after fmi2Instantiate or fmi2Reset */
    H2_MODE_INIT = 1 << 1,          /* initialisation mode */
    H2_MODE_EVENT = 1 << 2,         /* Model Exchange: event mode */
    H2_MODE_CONTINUOUS = 1 << 3,    /* Model Exchange: continuous-time mode */
    H2_MODE_STEP_COMPLETE = 1 << 4, /* Co-Simulation: ready for fmi2DoStep */
    H2_MODE_STEP_FAILED = 1 << 5,   /* Co-Simulation: last fmi2DoStep discarded, state rolled back */
    H2_MODE_TERMINATED = 1 << 6     /* after fmi2Terminate */
} H2Mode;

#define H2_MODE_ANY 0x7F /* every state */

/* Mutable simulation values: what fmi2GetFMUstate saves. Arrays are owned by the instance. */
typedef struct H2Values {
    int mode;                  /* H2Mode */
    int last_step_status;      /* fmi2Status of the last fmi2DoStep */
    double t;                  /* current time (CS: last communication point) [s] */
    double t_stop;             /* stop time from fmi2SetupExperiment [s] */
    int t_stop_defined;        /* 1: fmi2DoStep refuses to go past t_stop */
    double init_res;           /* scaled residual of the last initialisation solve [1] */
    double *x;                 /* continuous states (nx) */
    double *u;                 /* inputs (nu) at time t */
    double *udot;              /* their first derivatives (nu) [unit/s], from
                                  fmi2SetRealInputDerivatives: over a doStep the inputs are
                                  u + udot (tau - t); 0 = held constant */
    double *p;                 /* plant parameters (np) */
    double *ref;               /* reference values from initialisation (nref) */
    double sp[H2_SP_COUNT];    /* solver parameters (H2SolverParam) as given: start values and
                                  what the master set (the values in effect: sp_eff) */
    double sp_set[H2_SP_COUNT]; /* how each got its value (H2SetBy): what the preset fills */
    RosMemory rmem;            /* step-size and Jacobian memory of the integrator */
    double *Ju;                /* d f / d u columns kept with the Jacobian, column-major
                                  (nx x nu), for df/dt = Ju udot of ramped inputs */
    double *Ju_ok;             /* 1: column k of Ju is valid for the kept Jacobian (nu) */
    RosStats stats;            /* work counters since instantiation */
    double *ev_side;           /* Model Exchange: side of each event indicator (nz) at the
                                  last event or initialisation: -1 (z < 0), 0, +1 (z > 0); an
                                  indicator that has changed side since is a crossing that
                                  fmi2NewDiscreteStates reports as a restart (see there) */
} H2Values;

/* CasADi calling memory shared by all generated functions (used one call at a time). */
typedef struct H2CasadiWork {
    const casadi_real **arg;   /* argument pointers (max sz_arg) */
    casadi_real **res;         /* result pointers (max sz_res) */
    casadi_int *iw;            /* integer work (max sz_iw) */
    casadi_real *w;            /* real work (max sz_w) */
    int mem_ode;               /* checkout() slots of ode, par, jac, out, init, dirder, ... */
    int mem_par;
    int mem_jac;
    int mem_out;
    int mem_init;
    int mem_dirder;
    int mem_checks;
    int mem_events;
    int mem_inv_w;
    int mem_inv;
    int mem_inv_g;
    const casadi_int *jac_sp;  /* sparsity of the Jacobian result: [n, n, colind, row] */
    double *jac_nz;            /* Jacobian nonzeros as returned by CasADi (nnz) */
    double *seed_x;            /* directional derivative seeds dx (nx) and du (nu) */
    double *seed_u;
    double *sens_x;            /* directional derivative results dxdot (nx) and dy (ny) */
    double *sens_y;
    double *checks_g;          /* results of the parameter checks (nchecks) */
    int *color;                /* column colour of the Jacobian pattern, for differences (nx) */
    int ncolor;                /* number of colours: f evaluations per differenced Jacobian */
    double *fd_x;              /* perturbed state, f at x and at the perturbed state (nx each) */
    double *fd_f0;
    double *fd_f1;
} H2CasadiWork;

/* One FMU instance. */
typedef struct H2Instance {
    /* constant after fmi2Instantiate */
    const H2Model *model;           /* the variant, read-only and shared */
    fmi2Type type;                  /* fmi2ModelExchange or fmi2CoSimulation */
    char *name;                     /* instance name (owned copy) */
    fmi2CallbackLogger logger;      /* environment's logger, may be NULL */
    fmi2ComponentEnvironment env;   /* first argument of logger */
    int log_on[H2_LOG_COUNT];       /* 1: category enabled */

    /* simulation values (saved by FMU state snapshots) */
    H2Values v;                     /* rw.J, the Jacobian kept by the integrator, is saved too */

    /* caches, recomputed lazily after a setter marked them dirty */
    double *y;                      /* outputs (ny) */
    double *xdot;                   /* state derivatives (nx) */
    double *pd;                     /* the right-hand side's parameter part par(p) (npd) */
    int pd_valid;                   /* 1: pd matches p (recomputed at the next f otherwise) */
    int y_valid;                    /* 1: y matches x, u, p, ref */
    int xdot_valid;                 /* 1: xdot matches x, u, p */
    int init_valid;                 /* 1: x, ref hold init(u, p) for the current u, p (init mode) */
    /* Model Exchange: fmi2SetTime refuses a time before this one, the time of the last accepted
     * point (start of the run, the last event, the last completed integrator step or a restored
     * FMU state); the importer's trial and root-finding points lie after it (FMI 2.0, 3.2.2). */
    double t_floor;
    /* Co-Simulation discards, kept by the instance (not in FMU states, so that restoring one
     * and retrying cannot loop): a master that retries a step the FMU cannot complete (fmpy
     * retries the same step for as long as fmi2Terminated is false) is told to stop. Cleared
     * by a completed fmi2DoStep and by fmi2Reset. */
    int terminated;                 /* 1: fmi2GetBooleanStatus(fmi2Terminated) is fmi2True */
    double discard_t;               /* communication point of the last discarded step [s] */
    int discard_count;              /* discards from discard_t since the last completed step */
    double *ev_z;                   /* event indicators at the current point (nz), scratch */

    /* solver */
    double sp_eff[H2_SP_COUNT];     /* solver parameters in effect: v.sp with the preset
                                       applied (h2_apply_preset, at fmi2ExitInitializationMode
                                       and fmi2SetFMUstate); what the solver reads */
    RosCoeffs coeffs;               /* tableau of sp_eff[H2_SP_METHOD], set at initialisation */
    int jac_reuse;                  /* steps one Jacobian may serve (W-methods), from sp */
    int jac_fd;                     /* 1: Jacobian by coloured forward differences (W-methods) */
    RosWork rw;                     /* integrator work memory, including the kept Jacobian J */
    double *rw_d;                   /* backing store of rw (ros_work_doubles(nx)) */
    int *rw_i;                      /* backing store of rw (ros_work_ints(nx)) */
    double *atol;                   /* absolute tolerances atol * x_nominal (nx) */
    double *x_lo;                   /* the solver's lower bound of each state (nx): for a
                                       state with x_floor_param >= 0, max(x_min,
                                       p[x_floor_param] + x_floor_offset); else -INFINITY */
    double *x_save;                 /* states at the start of a doStep, for roll-back (nx) */
    double *u_ramp;                 /* inputs at the solver's current time in a doStep (nu) */
    double t_ramp0;                 /* communication point the ramps start from [s] */
    double h_ramp;                  /* communication step of the ramps [s] */
    /* invariant projection (cosim.c): the oil mass per sub-circuit held to its value at the
       start of each doStep */
    double *inv_g0;                 /* invariants at the start of the doStep (ninv) */
    double *inv_g;                  /* invariants at the state being projected (ninv) */
    double *inv_G;                  /* their gradient, dense column-major (ninv x nx) */
    double *inv_M;                  /* G D G^T and its LU (ninv x ninv) */
    double *inv_lam;                /* multipliers (ninv) */
    double *inv_d;                  /* scale of each invariant in the convergence test (ninv) */
    int *inv_piv;                   /* pivots of the LU of inv_M (ninv) */
    double *inv_x;                  /* the state before the projection (nx) */
    double *inv_w;                  /* inv_w at the state being projected (ninv_w) */
    double *inv_dx;                 /* Newton step of the projection (nx) */
    double *inv_xt;                 /* trial state of its damping (nx) */
    int *inv_cols;                  /* the columns of inv_G with a nonzero (nx) */
    double *inv_gc;                 /* invariants at the end state of the last doStep (ninv) ... */
    double *inv_xc;                 /* ... and that state (nx): the next doStep's reference while
                                       v.x is still this state (cosim.c, proj_start) */
    int inv_gc_valid;               /* 1: inv_gc, inv_xc hold such a pair (0 after anything that
                                       may change the parameters or reference values) */
    char proj_why[160];             /* why the last projection failed */
    double proj_max;                /* largest correction of this doStep, in units of the
                                       error tolerance (RMS over the corrected states) */

    H2CasadiWork cw;                /* CasADi call memory */
    char msg[H2_MSG_LEN];           /* scratch for messages */
} H2Instance;

/* ---- model_eval.c: the callbacks into the generated code ---------------------------------- */
int h2_casadi_setup(H2Instance *S);      /* checkout, work sizes, shape checks; 0 = ok */
void h2_casadi_teardown(H2Instance *S);  /* release and free */
int h2_eval_ode(H2Instance *S, const double *x, double *xdot);
int h2_eval_jac(H2Instance *S, const double *x, double *J);  /* dense column-major nx x nx */
int h2_eval_out(H2Instance *S, double *y);                   /* at S->v.x */
int h2_eval_init(H2Instance *S, double *x0, double *ref, double *res);
int h2_eval_checks(H2Instance *S, double *g);                /* parameter relations at S->v.p */
int h2_eval_events(H2Instance *S, double *z);                /* event indicators at S->v.x */
/* What the invariants take from the uncorrected states of x (ninv_w), then the invariants g
   (ninv) at x with those and their gradient G (ninv x nx, dense column-major). */
int h2_eval_inv_w(H2Instance *S, const double *x, double *w);
int h2_eval_inv(H2Instance *S, const double *x, const double *w, double *g, double *G);
int h2_eval_inv_g(H2Instance *S, const double *x, const double *w, double *g); /* g alone */
int h2_eval_dirder(H2Instance *S, const double *dx, const double *du, double *dxdot, double *dy);
/* The same at explicit inputs u (nu) instead of S->v.u (ramped inputs inside a doStep). */
int h2_eval_ode_u(H2Instance *S, const double *x, const double *u, double *xdot);
int h2_eval_jac_u(H2Instance *S, const double *x, const double *u, double *J);
/* The Jacobian by forward differences of f, one f per colour of its sparsity pattern plus one:
   cw.ncolor + 1 evaluations of f instead of one evaluation of the AD Jacobian. */
int h2_eval_jac_fd(H2Instance *S, const double *x, const double *u, double *J);

/* ---- fmi2_functions.c: logging shared with the other files -------------------------------- */
void h2_log(H2Instance *S, fmi2Status status, H2LogCategory cat, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* ---- fmu_state.c ------------------------------------------------------------------------- */
size_t h2_state_size(const H2Model *m);  /* bytes of one serialised FMU state */
void h2_state_write(const H2Instance *S, unsigned char *buf);  /* buf: h2_state_size bytes */
/* Check buf (size bytes) and load it into S; 0 on success, else msg holds the reason. */
int h2_state_check(const H2Instance *S, const unsigned char *buf, size_t size, char *msg,
                   size_t msg_len);
int h2_state_mode(const unsigned char *buf);                  /* H2Mode stored in a checked buf */
void h2_state_read(H2Instance *S, const unsigned char *buf);  /* buf passed h2_state_check */

/* ---- cosim.c ----------------------------------------------------------------------------- */
int h2_solver_prepare(H2Instance *S);  /* coefficients and tolerances from sp; 0 = ok */
/* The solver parameters in effect, sp_eff: each one the master set with fmi2SetReal /
   fmi2SetInteger keeps its value; the others take the value of the preset v.sp[H2_SP_PRESET]
   where it gives one, else their own (start value, or fmi2SetupExperiment's tolerance, which
   only a preset the master chose replaces). A function of the FMU state only; 0, or -1 (logged)
   for a preset the model does not have. */
int h2_apply_preset(H2Instance *S);
/* 0 if the solver parameters go together (RK4 needs fixed steps in Co-Simulation); else logs
   the refusal. Checked at fmi2ExitInitializationMode, before the initial equilibrium solve. */
int h2_solver_check(H2Instance *S);
fmi2Status h2_do_step(H2Instance *S, double t0, double h);

#endif /* H2FMU_INSTANCE_H */
