/*
 * h2fmu_model.h - what one FMU variant is, as seen by the generic FMI 2.0 layer.
 *
 * The generic layer (fmi2_functions.c, cosim.c, fmu_state.c, model_eval.c, rosenbrock.c,
 * dense_lu.c) is never edited per variant. Everything that differs between variants is the
 * constant H2Model below, generated from the Python variable table by h2plant.fmu.glue into
 * <identifier>_model.c, and the CasADi-generated functions it points to.
 *
 * Constant model data (this header) is kept apart from the mutable instance (h2fmu_instance.h).
 * The model is read-only: several instances share it.
 */
#ifndef H2FMU_MODEL_H
#define H2FMU_MODEL_H

/* Same defaults as the CasADi-generated code; both must agree. */
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif

/* CasADi entry points of one generated function f (documented CasADi C API). */
typedef int (*H2CasadiEval)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                            casadi_real *w, int mem);
typedef int (*H2CasadiWorkSizes)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                            casadi_int *sz_w);
typedef const casadi_int *(*H2CasadiSparsity)(casadi_int i);
typedef casadi_int (*H2CasadiCount)(void);
typedef int (*H2CasadiCheckout)(void);
typedef void (*H2CasadiRelease)(int mem);
typedef void (*H2CasadiRef)(void);

/* One CasADi-generated function. */
typedef struct H2CasadiFunction {
    const char *name;              /* generated C name, for messages */
    H2CasadiEval eval;             /* f(arg, res, iw, w, mem): 0 on success */
    H2CasadiWorkSizes work;           /* f_work: sizes of arg, res, iw, w */
    H2CasadiSparsity sparsity_in;  /* f_sparsity_in(i): [nrow, ncol, colind[ncol+1], row[nnz]] */
    H2CasadiSparsity sparsity_out; /* f_sparsity_out(i), same compressed-column layout */
    H2CasadiCount n_in;            /* f_n_in: number of arguments */
    H2CasadiCount n_out;           /* f_n_out: number of results */
    H2CasadiCheckout checkout;     /* f_checkout: memory slot for one caller */
    H2CasadiRelease release;       /* f_release(mem) */
    H2CasadiRef incref;            /* f_incref: called once per instance */
    H2CasadiRef decref;            /* f_decref: called once per freed instance */
} H2CasadiFunction;

/* Which vector a variable's value lives in. */
typedef enum H2VarKind {
    H2_KIND_TIME = 0,       /* the independent variable t [s] */
    H2_KIND_PARAM = 1,      /* plant parameter p[index], fixed after initialisation */
    H2_KIND_SOLVER = 2,     /* solver parameter sp[index] (H2SolverParam), fixed */
    H2_KIND_INPUT = 3,      /* input u[index], held constant over a doStep */
    H2_KIND_OUTPUT = 4,     /* output y[index], computed lazily */
    H2_KIND_STATE = 5,      /* continuous state x[index] */
    H2_KIND_DERIVATIVE = 6  /* state derivative xdot[index], computed lazily */
} H2VarKind;

/* FMI base type of a variable. */
typedef enum H2VarType {
    H2_TYPE_REAL = 0,
    H2_TYPE_INTEGER = 1
} H2VarType;

/*
 * Solver parameters owned by the generic layer. The Python table
 * (h2plant.fmu.table.SOLVER_PARAMS) lists the same names in the same order; the generated
 * glue refers to these enumerators by name and checks H2_SP_COUNT at compile time, so the two
 * cannot drift apart.
 */
typedef enum H2SolverParam {
    H2_SP_RTOL = 0,        /* relative tolerance [1] */
    H2_SP_ATOL = 1,        /* absolute tolerance, relative to each state's nominal [1] */
    H2_SP_MAX_STEP = 2,    /* largest internal step [s] */
    H2_SP_FIXED_STEP = 3,  /* 0: adaptive; > 0: fixed internal step for real-time use [s] */
    H2_SP_METHOD = 4,      /* integration method (RosMethod in rosenbrock.h), 0 = default */
    H2_SP_JAC_REUSE = 5,   /* W-methods: steps one Jacobian may serve, 1 = fresh every step */
    H2_SP_MAX_WALL_TIME = 6, /* stall guard: wall-time limit of one fmi2DoStep [s] */
    H2_SP_PROJECT = 7,     /* hold the invariants (H2Model.inv) by projection: 0 never, 1 at
                              the end of each doStep, 2 after every internal step */
    H2_SP_PRESET = 8,      /* solver preset (H2Model.presets): 0 = trace, the start values; 1 =
                              task; fills in the solver parameters the master did not set */
    H2_SP_COUNT = 9
} H2SolverParam;

/* How a solver parameter got its value (H2Values.sp_set): what a preset may replace. */
typedef enum H2SetBy {
    H2_SET_START = 0,      /* its start value: a preset replaces it */
    H2_SET_EXPERIMENT = 1, /* rtol from fmi2SetupExperiment's tolerance: replaced only by a
                              preset the master chose with fmi2SetInteger (importers pass the
                              DefaultExperiment tolerance, the trace rtol, unasked) */
    H2_SET_MASTER = 2      /* fmi2SetReal / fmi2SetInteger: never replaced */
} H2SetBy;

/*
 * Log categories; their names (modelDescription.xml LogCategories) are generated into
 * H2Model.log_categories from h2plant.fmu.table.LOG_CATEGORIES, indexed by these enumerators.
 */
typedef enum H2LogCategory {
    H2_LOG_ERROR = 0,   /* refused calls and failures (fmi2Error) */
    H2_LOG_DISCARD = 1, /* discarded steps (fmi2Discard) */
    H2_LOG_WARNING = 2, /* suspicious but accepted calls (fmi2Warning) */
    H2_LOG_SOLVER = 3,  /* solver statistics per doStep and at termination */
    H2_LOG_CALL = 4,    /* every FMI call with its arguments */
    H2_LOG_COUNT = 5
} H2LogCategory;

/* One row of the variable table; the value reference is the row index. */
typedef struct H2VarInfo {
    const char *name;  /* FMI variable name */
    const char *unit;  /* SI unit, for messages ("1" when dimensionless) */
    H2VarKind kind;    /* vector the value lives in */
    H2VarType type;    /* FMI base type */
    int index;         /* index within that vector */
    double start;      /* start value (parameters, inputs); 0 otherwise */
    double min;        /* smallest accepted value (-INFINITY when unbounded) */
    double max;        /* largest accepted value (INFINITY when unbounded) */
} H2VarInfo;

/* One FMU variant: sizes, variable table and generated functions. Read-only. */
typedef struct H2Model {
    const char *identifier;     /* FMI modelIdentifier */
    const char *guid;           /* must equal the fmuGUID passed to fmi2Instantiate */
    int nx;                     /* number of continuous states */
    int nu;                     /* number of real inputs */
    int np;                     /* number of plant parameters */
    int ny;                     /* number of real outputs */
    int nref;                   /* number of reference values computed at initialisation */
    int nvars;                  /* rows of vars */
    const H2VarInfo *vars;      /* variable table (nvars), indexed by value reference */
    const double *x_nominal;    /* typical magnitude of each state (nx), > 0 */
    const double *x_min;        /* physical lower bound of each state (nx), -INFINITY if none */
    const int *x_floor_param;   /* per state: parameter p[k] of a further bound, or -1 (nx) */
    const double *x_floor_offset; /* ... x_i >= p[k] + offset_i, for the solver only (nx) */
    const char *const *log_categories; /* category names (H2_LOG_COUNT), by H2LogCategory */
    int npresets;               /* number of solver presets (values of H2_SP_PRESET), >= 1 */
    const double *presets;      /* npresets x H2_SP_COUNT, row-major: the value preset k gives
                                   solver parameter i, NAN where it keeps the start value (row 0,
                                   trace, is all NAN) */
    double init_tol;            /* largest accepted residual of the initialisation solve */
    double default_step;        /* DefaultExperiment stepSize, for messages [s] */
    H2CasadiFunction ode;       /* (x[nx], u[nu], p[np], pd[npd]) -> xdot[nx] */
    int npd;                    /* size of pd, the right-hand side's parameter part */
    H2CasadiFunction par;       /* (p[np]) -> pd[npd]: what ode computes from the parameters
                                   alone, evaluated once per parameter change */
    H2CasadiFunction jac;       /* (x, u, p) -> d xdot / d x, nx x nx, compressed column */
    H2CasadiFunction out;       /* (x, u, p, ref[nref]) -> y[ny] */
    H2CasadiFunction init;      /* (u, p) -> (x0[nx], ref[nref], res[1]) */
    H2CasadiFunction dirder;    /* (x, u, p, ref, dx[nx], du[nu]) -> (dxdot[nx], dy[ny]) */
    int nchecks;                /* number of parameter relations */
    const char *const *check_texts; /* what each relation states (nchecks) */
    H2CasadiFunction checks;    /* (p) -> g[nchecks]; the parameters are valid iff all g > 0 */
    int nz;                     /* number of event indicators (numberOfEventIndicators) */
    H2CasadiFunction events;    /* (x, u, p) -> z[nz]: state events where a z_i changes sign */
    int ninv;                   /* number of invariants of the ODE (oil mass per sub-circuit) */
    int ninv_w;                 /* size of w below */
    H2CasadiFunction inv_w;     /* (x, p, ref) -> w[ninv_w]: what the invariants take from the
                                   states the solver does not correct (the strokes) */
    H2CasadiFunction inv;       /* (x, w, p, ref) -> (g[ninv], G[ninv x nx] dense column-major):
                                   the invariants and their gradient, 0 in the columns of
                                   states the Co-Simulation solver must not correct */
    H2CasadiFunction inv_g;     /* (x, w, p, ref) -> g[ninv]: the invariants alone */
} H2Model;

/* Defined by the generated <identifier>_model.c of the variant this library is built for. */
extern const H2Model h2fmu_model;

#endif /* H2FMU_MODEL_H */
