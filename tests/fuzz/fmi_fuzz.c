/*
 * fmi_fuzz.c - random FMI 2.0 call sequences against one FMU, checked against a model of the
 * FMI 2.0 state machine.
 *
 * Linked directly with one FMU's C sources (the generated <id>_casadi.c, <id>_model.c and
 * c_src/, as the FMU's CMakeLists.txt compiles them), so that AddressSanitizer,
 * UndefinedBehaviorSanitizer or valgrind see every access of the FMU. Build and run:
 *
 *   gcc -std=c99 -g -O1 -fsanitize=address,undefined,float-cast-overflow \
 *       -fno-sanitize-recover=all -I <fmu>/sources <fmu>/sources/\*.c tests/fuzz/fmi_fuzz.c \
 *       -lm -o fmi_fuzz
 *   ./fmi_fuzz --seed 1 --sequences 1000
 *
 * Each sequence is reproducible from (seed, sequence index): `--only K` replays sequence K,
 * `--trace` prints every call. The program prints one summary line of counts and exits with 1
 * if it found anything (a status other than the expected one, a state change after a refused
 * call, a refused call that logged nothing, an unescaped '%' in a log message, a non-finite
 * state), 0 otherwise. Crashes and sanitizer findings stop the program with their own report.
 *
 * The oracle: for every call, the set of statuses the FMU may return, from
 *   - the FMI 2.0 state machine (standard section 3.2.3 for Model Exchange, 4.2.4 for
 *     Co-Simulation): a call outside the states that allow it must return fmi2Error;
 *   - the arguments: unknown value references, wrong types, wrong array sizes, NULL arrays
 *     with n > 0, non-finite or out-of-range values must return fmi2Error;
 *   - the model: calls that evaluate the model (initialisation, outputs, derivatives) may fail
 *     with fmi2Error once a parameter, input or state was moved away from its start value, and
 *     fmi2DoStep may return fmi2Discard; otherwise they must succeed.
 * Two documented extensions of this FMU beyond the standard's table are part of the model:
 * fmi2DoStep is accepted in "step failed" (a discarded step is rolled back, so a smaller step
 * may be retried), and a refused call leaves the instance usable with nothing changed (the
 * standard would put it in its error state, where only getters, fmi2Reset and
 * fmi2FreeInstance are allowed). Half of the sequences play a strict master that keeps to
 * those calls after an fmi2Error; the other half go on and check that nothing changed.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "h2fmu_instance.h"

#ifndef H2_FUZZ_MAX_INST
#define H2_FUZZ_MAX_INST 3 /* instances alive at once in one sequence */
#endif
#define N_SLOTS 4           /* FMU state handles shared by the instances of a sequence */
#define N_SER 2             /* serialised state buffers */
#define MAX_FIXED_SUBSTEPS 1e6 /* fmi2DoStep refuses more fixed substeps (fmi2_functions.c) */

/* status bits of the oracle */
#define S_OK (1 << fmi2OK)
#define S_WARN (1 << fmi2Warning)
#define S_DISC (1 << fmi2Discard)
#define S_ERR (1 << fmi2Error)

#define M_I H2_MODE_INSTANTIATED
#define M_N H2_MODE_INIT
#define M_E H2_MODE_EVENT
#define M_C H2_MODE_CONTINUOUS
#define M_SC H2_MODE_STEP_COMPLETE
#define M_SF H2_MODE_STEP_FAILED
#define M_T H2_MODE_TERMINATED
#define M_ALL (M_I | M_N | M_E | M_C | M_SC | M_SF | M_T)

/* ---- random numbers: splitmix64, one stream per sequence ----------------------------------- */

static uint64_t rng_state;

static uint64_t rnd64(void)
{
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
static int rnd(int n) { return (int)(rnd64() % (uint64_t)n); }
static double unif(void) { return (double)(rnd64() >> 11) * (1.0 / 9007199254740992.0); }
static int chance(double p) { return unif() < p; }

/* ---- counters and findings ----------------------------------------------------------------- */

enum {
    F_GetTypesPlatform, F_GetVersion, F_SetDebugLogging, F_Instantiate, F_FreeInstance,
    F_SetupExperiment, F_EnterInitializationMode, F_ExitInitializationMode, F_Terminate,
    F_Reset, F_GetReal, F_GetInteger, F_GetBoolean, F_GetString, F_SetReal, F_SetInteger,
    F_SetBoolean, F_SetString, F_GetFMUstate, F_SetFMUstate, F_FreeFMUstate,
    F_SerializedFMUstateSize, F_SerializeFMUstate, F_DeSerializeFMUstate,
    F_GetDirectionalDerivative, F_EnterEventMode, F_NewDiscreteStates,
    F_EnterContinuousTimeMode, F_CompletedIntegratorStep, F_SetTime, F_SetContinuousStates,
    F_GetDerivatives, F_GetEventIndicators, F_GetContinuousStates,
    F_GetNominalsOfContinuousStates, F_SetRealInputDerivatives, F_GetRealOutputDerivatives,
    F_DoStep, F_CancelStep, F_GetStatus, F_GetRealStatus, F_GetIntegerStatus,
    F_GetBooleanStatus, F_GetStringStatus, F_COUNT
};

static const char *fname[F_COUNT] = {
    "GetTypesPlatform", "GetVersion", "SetDebugLogging", "Instantiate", "FreeInstance",
    "SetupExperiment", "EnterInitializationMode", "ExitInitializationMode", "Terminate",
    "Reset", "GetReal", "GetInteger", "GetBoolean", "GetString", "SetReal", "SetInteger",
    "SetBoolean", "SetString", "GetFMUstate", "SetFMUstate", "FreeFMUstate",
    "SerializedFMUstateSize", "SerializeFMUstate", "DeSerializeFMUstate",
    "GetDirectionalDerivative", "EnterEventMode", "NewDiscreteStates",
    "EnterContinuousTimeMode", "CompletedIntegratorStep", "SetTime", "SetContinuousStates",
    "GetDerivatives", "GetEventIndicators", "GetContinuousStates",
    "GetNominalsOfContinuousStates", "SetRealInputDerivatives", "GetRealOutputDerivatives",
    "DoStep", "CancelStep", "GetStatus", "GetRealStatus", "GetIntegerStatus",
    "GetBooleanStatus", "GetStringStatus"};

static long n_calls, n_status[5], n_findings, n_null_component, n_instances, n_instantiate_refused;
static long n_per_func[F_COUNT], n_extension_calls, n_strict_after_error, n_step_ok, n_step_discard;
static int seq_index, call_index, trace, nz_expected;
static unsigned long long base_seed;

static void finding(const char *fmt, ...)
{
    va_list ap;
    ++n_findings;
    if (n_findings > 50) return; /* the count still grows */
    fprintf(stderr, "FINDING seed %llu sequence %d call %d: ", base_seed, seq_index, call_index);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

/* ---- logger -------------------------------------------------------------------------------- */

typedef struct LogSink {
    int errors;   /* messages at fmi2Error or worse since the last reset */
    int discards; /* messages at fmi2Discard */
    char name[64];
} LogSink;

static void logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    LogSink *sink = (LogSink *)env;
    char buf[4096];
    const char *p;
    va_list ap;
    if (!message || !category || !instanceName) {
        finding("logger called with a NULL string");
        return;
    }
    for (p = message; *p; ++p) { /* the message is a format string: no conversion unescaped */
        if (*p != '%') continue;
        if (p[1] != '%') {
            finding("log message with an unescaped '%%': %.200s", message);
            return;
        }
        ++p;
    }
    va_start(ap, message);
    vsnprintf(buf, sizeof(buf), message, ap);
    va_end(ap);
    if (trace) fprintf(stderr, "    log [%d %s] %.300s\n", (int)status, category, buf);
    if (!sink) return;
    if (status >= fmi2Error) sink->errors++;
    if (status == fmi2Discard) sink->discards++;
}

/* ---- shadow of one instance ---------------------------------------------------------------- */

typedef struct Vals {    /* what an FMU state snapshot carries, as the oracle sees it */
    int mode;
    int perturbed;       /* a value left its start: model evaluations may legitimately fail */
    double t;
    int t_stop_defined;
    double t_stop;
} Vals;

typedef struct Shadow {
    fmi2Component c;     /* NULL: slot unused */
    fmi2Type type;
    Vals v;
    int has_logger;
    int err_log_on, disc_log_on;
    int in_error;        /* strict master: an fmi2Error was returned, not reset since */
    LogSink sink;
} Shadow;

typedef struct Slot {    /* an FMU state handle */
    fmi2FMUstate st;
    Vals v;
    fmi2Type type;       /* interface of the instance that saved it */
} Slot;

typedef struct Ser {     /* serialised bytes */
    unsigned char *buf;
    size_t size;
    Vals v;
    fmi2Type type;
} Ser;

static Shadow inst[H2_FUZZ_MAX_INST];
static Slot slots[N_SLOTS];
static Ser sers[N_SER];
static const H2Model *M = &h2fmu_model;
static int strict_master;

static H2Instance *I_of(Shadow *s) { return (H2Instance *)s->c; }

/* ---- variable table helpers ---------------------------------------------------------------- */

static int vr_count(void) { return M->nvars; }

static const H2VarInfo *var_of(fmi2ValueReference vr)
{
    return vr < (fmi2ValueReference)M->nvars ? &M->vars[vr] : NULL;
}

/* a value reference: mostly a real one, sometimes unknown */
static fmi2ValueReference pick_vr(void)
{
    switch (rnd(16)) {
    case 0: return (fmi2ValueReference)M->nvars;
    case 1: return (fmi2ValueReference)UINT_MAX;
    case 2: return (fmi2ValueReference)(M->nvars + rnd(1000));
    default: return (fmi2ValueReference)rnd(vr_count());
    }
}

/* a value reference of a variable of the given kind, or a random one if there is none */
static fmi2ValueReference pick_vr_kind(H2VarKind kind)
{
    int k, n = 0;
    for (k = 0; k < M->nvars; ++k) n += (M->vars[k].kind == kind);
    if (n == 0) return pick_vr();
    n = rnd(n);
    for (k = 0; k < M->nvars; ++k)
        if (M->vars[k].kind == kind && n-- == 0) return (fmi2ValueReference)k;
    return 0;
}

/* within range by the FMU's documented rule (H2_RANGE_RTOL = 1e-12 relative to the limit) */
static int in_range(const H2VarInfo *vi, double v)
{
    return isfinite(v) && !(v < vi->min - 1e-12 * fabs(vi->min)) &&
           !(v > vi->max + 1e-12 * fabs(vi->max));
}

/* solver parameters: values at which a 10-50 ms step completes in bounded work (the
   parameters' extreme limits, e.g. max_step = 1e-9 s, are the violent-input matrix's job) */
static double solver_value(const H2VarInfo *vi)
{
    static const double rtol[] = {1e-4, 1e-6, 1e-3, 0.1, 1e-8};
    static const double atol[] = {1e-4, 1e-6, 1e-2, 1.0, 1e-10};
    static const double max_step[] = {0.01, 1e-3, 0.05, 1.0, INFINITY};
    /* fixed steps: a few substeps per call, or so many that fmi2DoStep must refuse */
    static const double fixed[] = {0.0, 0.0, 1e-3, 0.01, 1.0, 1e-300, 5e-324, 1e-12};
    switch (vi->index) {
    case H2_SP_RTOL: return rtol[rnd(5)];
    case H2_SP_ATOL: return atol[rnd(5)];
    case H2_SP_MAX_STEP: return max_step[rnd(5)];
    case H2_SP_FIXED_STEP: return fixed[rnd(8)];
    case H2_SP_METHOD: return (double)rnd(7); /* every method, DOPRI5, AUTO and RK4 included */
    case H2_SP_JAC_REUSE: return (double)(rnd(3) == 0 ? 1000 : rnd(40));
    }
    return vi->start;
}

/* a value for variable vi: mostly valid, often hostile */
static double pick_value(const H2VarInfo *vi)
{
    const double lo = isfinite(vi->min) ? vi->min : -1e3, hi = isfinite(vi->max) ? vi->max : 1e3;
    int r = rnd(24);
    if (vi->kind == H2_KIND_SOLVER) { /* bounded-work values, or ones outside the range */
        if (r < 14) return solver_value(vi);
        r = 11 + rnd(11);
    }
    switch (r) {
    case 0: case 1: case 2: case 3: return vi->start;
    case 4: return vi->min;
    case 5: return vi->max;
    case 6: case 7: case 8: return lo + (hi - lo) * unif();
    case 9: return nextafter(vi->max, INFINITY);   /* rounding past a limit: taken as it */
    case 10: return nextafter(vi->min, -INFINITY);
    case 11: return vi->max + 1e-6 * fabs(vi->max) + 1e-6;
    case 12: return vi->min - 1e-6 * fabs(vi->min) - 1e-6;
    case 13: return NAN;
    case 14: return INFINITY;
    case 15: return -INFINITY;
    case 16: return DBL_MAX;
    case 17: return -DBL_MAX;
    case 18: return 5e-324;
    case 19: return -0.0;
    case 20: return 1e300;
    case 21: return -1.0;
    default: return vi->start * (1.0 + 1e-3 * (unif() - 0.5));
    }
}

static double hostile_double(void)
{
    static const double v[] = {NAN, INFINITY, -INFINITY, DBL_MAX, -DBL_MAX, 5e-324, -5e-324,
                               0.0, -0.0, 1e300, -1e300, 1.0, -1.0, 1e-300};
    return v[rnd((int)(sizeof(v) / sizeof(v[0])))];
}

/* ---- snapshot of an instance, for "a refused call changes nothing" -------------------------- */

typedef struct Snap {
    double *x, *u, *p, *sp;
    double t, t_stop;
    int t_stop_defined, mode;
} Snap;

static void snap_take(Snap *z, Shadow *s)
{
    H2Instance *S = I_of(s);
    z->x = malloc(sizeof(double) * ((size_t)M->nx + 1));
    z->u = malloc(sizeof(double) * ((size_t)M->nu + 1));
    z->p = malloc(sizeof(double) * ((size_t)M->np + 1));
    z->sp = malloc(sizeof(double) * H2_SP_COUNT);
    memcpy(z->x, S->v.x, sizeof(double) * (size_t)M->nx);
    memcpy(z->u, S->v.u, sizeof(double) * (size_t)M->nu);
    memcpy(z->p, S->v.p, sizeof(double) * (size_t)M->np);
    memcpy(z->sp, S->v.sp, sizeof(double) * H2_SP_COUNT);
    z->t = S->v.t;
    z->t_stop = S->v.t_stop;
    z->t_stop_defined = S->v.t_stop_defined;
    z->mode = S->v.mode;
}

static void snap_free(Snap *z)
{
    free(z->x);
    free(z->u);
    free(z->p);
    free(z->sp);
}

/* 1 if S still holds what z saved (x only if check_x) */
static int snap_same(const Snap *z, Shadow *s, int check_x, const char **what)
{
    H2Instance *S = I_of(s);
    *what = "";
    if (check_x && memcmp(z->x, S->v.x, sizeof(double) * (size_t)M->nx)) *what = "states";
    else if (memcmp(z->u, S->v.u, sizeof(double) * (size_t)M->nu)) *what = "inputs";
    else if (memcmp(z->p, S->v.p, sizeof(double) * (size_t)M->np)) *what = "parameters";
    else if (memcmp(z->sp, S->v.sp, sizeof(double) * H2_SP_COUNT)) *what = "solver parameters";
    else if (memcmp(&z->t, &S->v.t, sizeof(double))) *what = "time";
    else if (z->t_stop_defined != S->v.t_stop_defined ||
             memcmp(&z->t_stop, &S->v.t_stop, sizeof(double)))
        *what = "stop time";
    else if (z->mode != S->v.mode) *what = "mode";
    return (*what)[0] == '\0';
}

/* ---- calling sequence helpers -------------------------------------------------------------- */

static int alive(void)
{
    int k, n = 0;
    for (k = 0; k < H2_FUZZ_MAX_INST; ++k) n += inst[k].c != NULL;
    return n;
}

static Shadow *any_alive(void)
{
    int k, start = rnd(H2_FUZZ_MAX_INST);
    for (k = 0; k < H2_FUZZ_MAX_INST; ++k) {
        Shadow *s = &inst[(start + k) % H2_FUZZ_MAX_INST];
        if (s->c) return s;
    }
    return NULL;
}

static const fmi2CallbackFunctions *callbacks_for(Shadow *s, int variant)
{
    static fmi2CallbackFunctions fn[H2_FUZZ_MAX_INST], fn_nolog[H2_FUZZ_MAX_INST];
    int k = (int)(s - inst);
    fn[k].logger = logger;
    fn[k].allocateMemory = calloc;
    fn[k].freeMemory = free;
    fn[k].stepFinished = NULL;
    fn[k].componentEnvironment = &s->sink;
    fn_nolog[k] = fn[k];
    fn_nolog[k].logger = NULL;
    return variant == 0 ? &fn[k] : variant == 1 ? &fn_nolog[k] : NULL;
}

/* the allowed interface and states of each function, by the FMI 2.0 tables */
static int type_ok(int f, fmi2Type type)
{
    switch (f) {
    case F_EnterEventMode: case F_NewDiscreteStates: case F_EnterContinuousTimeMode:
    case F_CompletedIntegratorStep: case F_SetTime: case F_SetContinuousStates:
    case F_GetDerivatives: case F_GetEventIndicators: case F_GetContinuousStates:
    case F_GetNominalsOfContinuousStates:
        return type == fmi2ModelExchange;
    case F_SetRealInputDerivatives: case F_GetRealOutputDerivatives: case F_DoStep:
    case F_CancelStep: case F_GetStatus: case F_GetRealStatus: case F_GetIntegerStatus:
    case F_GetBooleanStatus: case F_GetStringStatus:
        return type == fmi2CoSimulation;
    }
    return 1;
}

static int modes_of(int f)
{
    switch (f) {
    case F_SetDebugLogging: case F_Reset: case F_GetFMUstate: case F_SetFMUstate:
    case F_FreeFMUstate: case F_SerializedFMUstateSize: case F_SerializeFMUstate:
    case F_DeSerializeFMUstate:
        return M_ALL;
    case F_GetNominalsOfContinuousStates: return M_ALL; /* constant data */
    case F_SetupExperiment: case F_EnterInitializationMode: return M_I;
    case F_ExitInitializationMode: return M_N;
    case F_Terminate: return M_E | M_C | M_SC | M_SF;
    case F_GetReal: case F_GetInteger: case F_GetBoolean: case F_GetString:
        return M_N | M_E | M_C | M_SC | M_SF | M_T;
    case F_SetReal: case F_SetInteger: case F_SetBoolean: case F_SetString:
        return M_I | M_N | M_E | M_C | M_SC;
    /* FMI 2.0 allows it in initialisation mode too; this FMU refuses it there (see report) */
    case F_GetDirectionalDerivative: return M_E | M_C | M_SC | M_SF | M_T;
    case F_EnterEventMode: return M_E | M_C;
    case F_NewDiscreteStates: case F_EnterContinuousTimeMode: return M_E;
    case F_CompletedIntegratorStep: case F_SetContinuousStates: return M_C;
    case F_SetTime: return M_E | M_C;
    case F_GetDerivatives: case F_GetEventIndicators: case F_GetContinuousStates:
        return M_N | M_E | M_C | M_T;
    case F_SetRealInputDerivatives: return M_I | M_N | M_SC; /* canInterpolateInputs, order 1 */
    case F_GetRealOutputDerivatives: return 0; /* maxOutputDerivativeOrder = 0 */
    case F_DoStep: return M_SC | M_SF;         /* M_SF: extension, see the file comment */
    case F_CancelStep: return 0;               /* no step is ever in progress */
    case F_GetStatus: case F_GetRealStatus: case F_GetIntegerStatus: case F_GetBooleanStatus:
    case F_GetStringStatus:
        return M_N | M_SC | M_SF | M_T;
    }
    return 0;
}

/* calls a strict master still makes after an fmi2Error (FMI 2.0, state "error") */
static int allowed_after_error(int f)
{
    switch (f) {
    case F_GetReal: case F_GetInteger: case F_GetBoolean: case F_GetString:
    case F_GetFMUstate: case F_FreeFMUstate: case F_SerializedFMUstateSize:
    case F_SerializeFMUstate: case F_Reset: case F_FreeInstance: case F_SetDebugLogging:
    case F_GetDirectionalDerivative: case F_GetContinuousStates: case F_GetDerivatives:
    case F_GetNominalsOfContinuousStates: case F_GetEventIndicators: case F_GetStatus:
    case F_GetRealStatus: case F_GetBooleanStatus: case F_GetStringStatus:
    case F_GetIntegerStatus:
        return 1;
    }
    return 0;
}

/* the next function to try: a likely valid one for the mode, or any */
static int pick_function(Shadow *s)
{
    static const int cs_flow[] = {F_DoStep, F_DoStep, F_DoStep, F_SetReal, F_GetReal,
                                  F_GetFMUstate, F_SetFMUstate, F_GetStatus, F_GetRealStatus,
                                  F_SerializeFMUstate, F_DeSerializeFMUstate};
    static const int me_flow[] = {F_EnterContinuousTimeMode, F_SetTime, F_SetContinuousStates,
                                  F_GetDerivatives, F_CompletedIntegratorStep,
                                  F_EnterEventMode, F_NewDiscreteStates, F_SetReal, F_GetReal,
                                  F_SerializeFMUstate, F_DeSerializeFMUstate};
    int f;
    for (;;) {
        if (strict_master && s->in_error && chance(0.1)) return F_Reset;
        if (chance(0.3)) {
            f = rnd(F_COUNT);
        } else if (s->v.mode == M_I) {
            static const int fl[] = {F_SetupExperiment, F_EnterInitializationMode, F_SetReal,
                                     F_SetInteger};
            f = fl[rnd(4)];
        } else if (s->v.mode == M_N) {
            static const int fl[] = {F_ExitInitializationMode, F_ExitInitializationMode,
                                     F_SetReal, F_GetReal, F_GetContinuousStates};
            f = fl[rnd(5)];
        } else if (s->type == fmi2CoSimulation) {
            f = cs_flow[rnd(11)];
        } else {
            f = me_flow[rnd(11)];
        }
        if (f == F_GetTypesPlatform || f == F_GetVersion) return f;
        if (strict_master && s->in_error && !allowed_after_error(f)) continue;
        return f;
    }
}

/* ---- one call ------------------------------------------------------------------------------- */

static void free_slot_via(Shadow *s, int k)
{
    if (slots[k].st) {
        fmi2FreeFMUstate(s->c, &slots[k].st);
        if (slots[k].st) finding("fmi2FreeFMUstate did not set the handle to NULL");
    }
    slots[k].st = NULL;
}

static int instantiate_into(Shadow *s, int hostile)
{
    char longname[2048];
    const char *name = "fuzz", *guid = M->guid, *res = "file:///nonexistent";
    fmi2Type type = rnd(2) ? fmi2CoSimulation : fmi2ModelExchange;
    int cb = 0, expect_ok = 1;
    fmi2Component c;
    if (hostile) {
        switch (rnd(12)) {
        case 0: name = NULL; expect_ok = 0; break;
        case 1: name = ""; expect_ok = 0; break;
        case 2: guid = NULL; expect_ok = 0; break;
        case 3: guid = "{00000000-0000-0000-0000-000000000000}"; expect_ok = 0; break;
        case 4: guid = "%s%n%x{not a guid}%%"; expect_ok = 0; break;
        case 5: type = (fmi2Type)(7 + rnd(100)); expect_ok = 0; break;
        case 6:
            memset(longname, 'a', sizeof(longname) - 1);
            longname[sizeof(longname) - 1] = '\0';
            name = longname;
            break;
        case 7: name = "%s%s%n 100% fuzz"; break;
        case 8: cb = 1; break; /* no logger */
        case 9: cb = 2; break; /* NULL callback struct */
        case 10: res = NULL; break;
        default: break;
        }
    }
    memset(&s->sink, 0, sizeof(s->sink));
    c = fmi2Instantiate(name, type, guid, res, callbacks_for(s, cb), rnd(2), rnd(2));
    ++n_per_func[F_Instantiate];
    ++n_calls;
    if (trace) fprintf(stderr, "  Instantiate(type %d) -> %p\n", (int)type, (void *)c);
    if (!expect_ok) {
        ++n_instantiate_refused;
        if (c) {
            finding("fmi2Instantiate accepted invalid arguments");
            fmi2FreeInstance(c);
        }
        return 0;
    }
    if (!c) {
        finding("fmi2Instantiate refused valid arguments");
        return 0;
    }
    ++n_instances;
    s->c = c;
    s->type = type;
    s->v.mode = M_I;
    s->v.perturbed = 0;
    s->v.t = 0.0;
    s->v.t_stop_defined = 0;
    s->v.t_stop = 0.0;
    s->has_logger = (cb == 0);
    s->err_log_on = s->disc_log_on = 1;
    s->in_error = 0;
    return 1;
}

static void free_instance(Shadow *s)
{
    fmi2FreeInstance(s->c);
    s->c = NULL;
}

/* check the status against the oracle; returns the status */
static fmi2Status check(Shadow *s, int f, fmi2Status st, int expected, const Snap *z,
                        int check_x)
{
    const char *what;
    int bit = (st >= fmi2OK && st <= fmi2Pending) ? (1 << st) : 0;
    ++n_calls;
    ++n_per_func[f];
    if (st >= fmi2OK && st <= fmi2Pending) n_status[st]++;
    if (trace) fprintf(stderr, "  %s -> %d (expected mask %d)\n", fname[f], (int)st, expected);
    if (!(bit & expected)) {
        finding("fmi2%s returned %d, expected one of mask %d (mode %d, type %d, perturbed %d)",
                fname[f], (int)st, expected, z ? z->mode : -1, s ? (int)s->type : -1,
                s ? s->v.perturbed : -1);
    }
    if (!s) return st;
    if (st == fmi2Error) {
        if (s->has_logger && s->err_log_on && s->sink.errors == 0)
            finding("fmi2%s returned fmi2Error without logging a message", fname[f]);
        if (z && !snap_same(z, s, check_x, &what))
            finding("refused fmi2%s changed the instance's %s", fname[f], what);
        if (strict_master) s->in_error = 1;
    }
    if (st == fmi2Discard && f == F_DoStep && s->has_logger && s->disc_log_on &&
        s->sink.discards == 0)
        finding("fmi2DoStep returned fmi2Discard without logging a message");
    return st;
}

/* after each call on a live instance: the FMU's state matches the oracle's, states finite */
static void invariants(Shadow *s, int f)
{
    H2Instance *S;
    int k;
    if (!s || !s->c) return;
    S = I_of(s);
    if (S->v.mode != s->v.mode)
        finding("after fmi2%s the instance is in mode %d, the FMI state machine says %d",
                fname[f], S->v.mode, s->v.mode);
    for (k = 0; k < M->nx; ++k)
        if (!isfinite(S->v.x[k])) {
            finding("after fmi2%s state %d is %g", fname[f], k, S->v.x[k]);
            break;
        }
    s->v.mode = S->v.mode; /* resynchronise so that one finding is reported once */
}

static int mode_ok(Shadow *s, int f) { return type_ok(f, s->type) && (modes_of(f) & s->v.mode); }

/* SetReal/SetInteger oracle for one (vr, value) */
static int settable(Shadow *s, fmi2ValueReference vr, double value, H2VarType type)
{
    const H2VarInfo *vi = var_of(vr);
    int mode = s->v.mode;
    if (!vi || vi->type != type) return 0;
    if (vi->kind == H2_KIND_PARAM || vi->kind == H2_KIND_SOLVER) {
        if (!(mode & (M_I | M_N))) return 0;
    } else if (vi->kind == H2_KIND_INPUT) {
        if (!(mode & (M_I | M_N | M_E | M_C | M_SC))) return 0;
    } else {
        return 0;
    }
    return in_range(vi, value);
}

static void do_set(Shadow *s, int integer)
{
    const int f = integer ? F_SetInteger : F_SetReal;
    size_t n = (size_t)rnd(5), i;
    fmi2ValueReference *vr = malloc(sizeof(*vr) * (n + 1));
    double *vd = malloc(sizeof(double) * (n + 1));
    fmi2Integer *vi_ = malloc(sizeof(fmi2Integer) * (n + 1));
    int ok = mode_ok(s, f), null_vr = 0, null_val = 0, changes = 0;
    Snap z;
    fmi2Status st;
    for (i = 0; i < n; ++i) {
        const H2VarInfo *vi;
        vr[i] = rnd(3) ? pick_vr_kind(rnd(2) ? H2_KIND_INPUT : (rnd(2) ? H2_KIND_PARAM
                                                                     : H2_KIND_SOLVER))
                       : pick_vr();
        vi = var_of(vr[i]);
        if (integer) {
            static const fmi2Integer hi[] = {INT_MIN, INT_MAX, -1, 0, 1, 3, 4, 1000, 1001};
            vi_[i] = (vi && vi->kind == H2_KIND_SOLVER && vi->type == H2_TYPE_INTEGER && rnd(2))
                         ? (fmi2Integer)solver_value(vi)
                         : hi[rnd(9)];
            vd[i] = (double)vi_[i];
        } else {
            vd[i] = vi ? pick_value(vi) : hostile_double();
        }
        if (!settable(s, vr[i], vd[i], integer ? H2_TYPE_INTEGER : H2_TYPE_REAL)) ok = 0;
        else if (vi && fmin(fmax(vd[i], vi->min), vi->max) != vi->start) changes = 1;
    }
    if (n > 0 && chance(0.05)) { null_vr = 1; ok = 0; }
    if (n > 0 && chance(0.05)) { null_val = 1; ok = 0; }
    snap_take(&z, s);
    s->sink.errors = 0;
    st = integer ? fmi2SetInteger(s->c, null_vr ? NULL : vr, n, null_val ? NULL : vi_)
                 : fmi2SetReal(s->c, null_vr ? NULL : vr, n, null_val ? NULL : vd);
    check(s, f, st, ok ? S_OK : S_ERR, &z, 1);
    if (trace && st == fmi2OK)
        for (i = 0; i < n; ++i)
            fprintf(stderr, "    set %s = %.17g\n", var_of(vr[i])->name, vd[i]);
    if (st == fmi2OK && changes) s->v.perturbed = 1;
    snap_free(&z);
    free(vr);
    free(vd);
    free(vi_);
}

static void do_get(Shadow *s, int f)
{
    size_t n = (size_t)rnd(6), i;
    fmi2ValueReference *vr = malloc(sizeof(*vr) * (n + 1));
    void *val = malloc(16 * (n + 1));
    int ok = mode_ok(s, f), model_eval = 0, null_arg = 0;
    H2VarType want = f == F_GetInteger ? H2_TYPE_INTEGER : H2_TYPE_REAL;
    Snap z;
    fmi2Status st;
    for (i = 0; i < n; ++i) {
        const H2VarInfo *vi;
        vr[i] = rnd(4) ? (fmi2ValueReference)rnd(vr_count()) : pick_vr();
        vi = var_of(vr[i]);
        if (f == F_GetBoolean || f == F_GetString || !vi || vi->type != want) {
            ok = 0;
        } else if (vi->kind == H2_KIND_OUTPUT || vi->kind == H2_KIND_DERIVATIVE ||
                   (vi->kind == H2_KIND_STATE && s->v.mode == M_N)) {
            model_eval = 1;
        }
    }
    if (n > 0 && chance(0.05)) { null_arg = 1 + rnd(2); ok = 0; }
    snap_take(&z, s);
    s->sink.errors = 0;
    switch (f) {
    case F_GetReal:
        st = fmi2GetReal(s->c, null_arg == 1 ? NULL : vr, n, null_arg == 2 ? NULL : val);
        break;
    case F_GetInteger:
        st = fmi2GetInteger(s->c, null_arg == 1 ? NULL : vr, n, null_arg == 2 ? NULL : val);
        break;
    case F_GetBoolean:
        st = fmi2GetBoolean(s->c, null_arg == 1 ? NULL : vr, n, null_arg == 2 ? NULL : val);
        break;
    default:
        st = fmi2GetString(s->c, null_arg == 1 ? NULL : vr, n, null_arg == 2 ? NULL : val);
        break;
    }
    if (n == 0 && mode_ok(s, f)) ok = 1; /* nothing asked: nothing wrong */
    check(s, f, st,
          ok ? (S_OK | ((model_eval && s->v.perturbed) ? S_ERR : 0)) : S_ERR, &z,
          z.mode != M_N);
    if (st == fmi2OK && f == F_GetReal && !null_arg)
        for (i = 0; i < n; ++i)
            if (!isfinite(((double *)val)[i])) finding("fmi2GetReal gave a non-finite value");
    snap_free(&z);
    free(vr);
    free(val);
}

static void do_debug_logging(Shadow *s)
{
    static const char *names[] = {"logStatusError", "logStatusDiscard", "logStatusWarning",
                                  "logSolver", "logFmiCall", "logNonsense", "%s%n", ""};
    const char *cats[4];
    size_t n = (size_t)rnd(4), i;
    int ok = 1, on = rnd(2), null_arr = 0;
    Snap z;
    fmi2Status st;
    for (i = 0; i < n; ++i) {
        int r = rnd(12), k, known = 0;
        cats[i] = r < 8 ? names[r < 5 ? r : rnd(8)] : (r == 8 ? NULL : names[rnd(5)]);
        if (!cats[i]) {
            ok = 0;
            continue;
        }
        for (k = 0; k < 5; ++k) known |= strcmp(cats[i], names[k]) == 0;
        if (!known) ok = 0;
    }
    /* silencing errors hides the messages the oracle counts: rarely, and only when asked */
    if (n > 0 && chance(0.05)) { null_arr = 1; ok = 0; }
    snap_take(&z, s);
    s->sink.errors = 0;
    st = fmi2SetDebugLogging(s->c, on, n, null_arr ? NULL : cats);
    check(s, F_SetDebugLogging, st, ok ? S_OK : S_ERR, &z, 1);
    if (st == fmi2OK)
        for (i = 0; i < n; ++i) {
            if (strcmp(cats[i], "logStatusError") == 0) s->err_log_on = on;
            if (strcmp(cats[i], "logStatusDiscard") == 0) s->disc_log_on = on;
        }
    snap_free(&z);
}

static void do_setup(Shadow *s)
{
    int tol_def = rnd(2), stop_def = rnd(2), ok = mode_ok(s, F_SetupExperiment);
    double tol = rnd(3) ? 1e-4 * pow(10.0, rnd(5) - 2) : hostile_double();
    double t0 = rnd(4) ? 0.0 : (rnd(2) ? 10.0 * unif() : hostile_double());
    double t1 = rnd(3) ? t0 + 1.0 + 10.0 * unif() : (rnd(2) ? t0 - 1.0 : hostile_double());
    const H2VarInfo *rv = NULL;
    int k;
    Snap z;
    fmi2Status st;
    for (k = 0; k < M->nvars; ++k)
        if (M->vars[k].kind == H2_KIND_SOLVER && M->vars[k].index == H2_SP_RTOL) rv = &M->vars[k];
    if (!isfinite(t0)) ok = 0;
    if (stop_def && !(isfinite(t1) && t1 >= t0)) ok = 0;
    if (tol_def && !(rv && in_range(rv, tol))) ok = 0;
    snap_take(&z, s);
    s->sink.errors = 0;
    st = fmi2SetupExperiment(s->c, tol_def, tol, t0, stop_def, t1);
    check(s, F_SetupExperiment, st, ok ? S_OK : S_ERR, &z, 1);
    if (st == fmi2OK) {
        s->v.t = t0;
        s->v.t_stop_defined = stop_def;
        s->v.t_stop = stop_def ? t1 : 0.0;
        if (tol_def && fmin(fmax(tol, rv->min), rv->max) != rv->start) s->v.perturbed = 1;
    }
    snap_free(&z);
}

static void do_fmu_state(Shadow *s, int f)
{
    const size_t size = h2_state_size(M);
    int k = rnd(N_SLOTS), j = rnd(N_SER), ok = 1;
    Snap z;
    fmi2Status st = fmi2OK;
    snap_take(&z, s);
    s->sink.errors = 0;
    switch (f) {
    case F_GetFMUstate:
        if (chance(0.05)) {
            st = fmi2GetFMUstate(s->c, NULL);
            ok = 0;
        } else {
            st = fmi2GetFMUstate(s->c, &slots[k].st);
            if (st == fmi2OK) {
                slots[k].v = s->v;
                slots[k].type = s->type;
            }
        }
        break;
    case F_SetFMUstate: {
        const Slot *sl = &slots[k];
        if (!sl->st) {
            ok = 0;
        } else {
            int specific_other = s->type == fmi2CoSimulation ? (M_E | M_C) : (M_SC | M_SF);
            if (sl->v.mode & specific_other) ok = 0;
        }
        st = fmi2SetFMUstate(s->c, sl->st);
        if (st == fmi2OK) s->v = sl->v;
        break;
    }
    case F_FreeFMUstate:
        if (chance(0.1)) {
            st = fmi2FreeFMUstate(s->c, NULL);
        } else {
            st = fmi2FreeFMUstate(s->c, &slots[k].st);
            if (slots[k].st) finding("fmi2FreeFMUstate did not set the handle to NULL");
        }
        break;
    case F_SerializedFMUstateSize: {
        size_t got = 0;
        int null_size = chance(0.1);
        if (!slots[k].st || null_size) ok = 0;
        st = fmi2SerializedFMUstateSize(s->c, slots[k].st, null_size ? NULL : &got);
        if (st == fmi2OK && got != size)
            finding("fmi2SerializedFMUstateSize gave %lu, expected %lu", (unsigned long)got,
                    (unsigned long)size);
        break;
    }
    case F_SerializeFMUstate: {
        size_t give = size;
        unsigned char *buf;
        int r = rnd(8), i;
        for (i = 0; i < N_SLOTS && !slots[k].st && rnd(4); ++i) k = (k + 1) % N_SLOTS;
        if (r == 0) give = size - 1 - (size_t)rnd(16);
        if (r == 1) give = (size_t)rnd(8);
        if (r == 2) give = size + (size_t)rnd(64);
        buf = malloc(give + 1);
        if (!slots[k].st || give < size) ok = 0;
        if (r == 3) ok = 0;
        st = fmi2SerializeFMUstate(s->c, slots[k].st, r == 3 ? NULL : (fmi2Byte *)buf, give);
        if (st == fmi2OK && slots[k].st) {
            free(sers[j].buf);
            sers[j].buf = buf;
            sers[j].size = size; /* the state's own bytes */
            sers[j].v = slots[k].v;
            sers[j].type = slots[k].type;
        } else {
            free(buf);
        }
        break;
    }
    case F_DeSerializeFMUstate: {
        unsigned char *bytes;
        size_t n;
        int r = rnd(10), specific_other;
        if (!sers[j].buf && sers[1 - j].buf && rnd(4)) j = 1 - j;
        if (!sers[j].buf) {
            n = size;
            bytes = calloc(n, 1);
            r = -1;
            ok = 0;
        } else {
            n = sers[j].size;
            if (r == 1) n = (size_t)rnd((int)n);       /* truncated */
            if (r == 2) n = n + 1 + (size_t)rnd(32);   /* trailing bytes */
            bytes = malloc(n + 1);
            memcpy(bytes, sers[j].buf, n < sers[j].size ? n : sers[j].size);
            if (n > sers[j].size) memset(bytes + sers[j].size, 0, n - sers[j].size);
            if (r == 1 || r == 2) ok = 0;
            if (r == 3 || r == 4) { /* one bit flipped anywhere: must be detected */
                size_t pos = (size_t)rnd((int)n);
                bytes[pos] ^= (unsigned char)(1u << rnd(8));
                ok = 0;
            }
            if (r == 5) { /* random bytes */
                size_t i;
                for (i = 0; i < n; ++i) bytes[i] = (unsigned char)rnd(256);
                ok = 0;
            }
            specific_other = s->type == fmi2CoSimulation ? (M_E | M_C) : (M_SC | M_SF);
            if (sers[j].v.mode & specific_other) ok = 0;
        }
        if (r == 6) {
            st = fmi2DeSerializeFMUstate(s->c, NULL, n, &slots[k].st);
            ok = 0;
        } else if (r == 7) {
            st = fmi2DeSerializeFMUstate(s->c, (fmi2Byte *)bytes, n, NULL);
            ok = 0;
        } else {
            st = fmi2DeSerializeFMUstate(s->c, (fmi2Byte *)bytes, n, &slots[k].st);
        }
        if (st == fmi2OK) {
            slots[k].v = sers[j].v;
            slots[k].type = sers[j].type;
        }
        free(bytes);
        break;
    }
    }
    check(s, f, st, ok ? S_OK : S_ERR, &z, 1);
    snap_free(&z);
}

static void do_dirder(Shadow *s)
{
    size_t nu = (size_t)rnd(4), nk = (size_t)rnd(4), i;
    fmi2ValueReference vu[4], vk[4];
    double dk[4], du_[4];
    int ok = mode_ok(s, F_GetDirectionalDerivative), null_arg = 0;
    Snap z;
    fmi2Status st;
    for (i = 0; i < nk; ++i) {
        const H2VarInfo *vi;
        vk[i] = rnd(4) ? pick_vr_kind(rnd(2) ? H2_KIND_STATE : H2_KIND_INPUT) : pick_vr();
        dk[i] = rnd(6) ? 2.0 * unif() - 1.0 : hostile_double();
        vi = var_of(vk[i]);
        if (!vi || vi->type != H2_TYPE_REAL ||
            (vi->kind != H2_KIND_STATE && vi->kind != H2_KIND_INPUT) || !isfinite(dk[i]))
            ok = 0;
    }
    for (i = 0; i < nu; ++i) {
        const H2VarInfo *vi;
        vu[i] = rnd(4) ? pick_vr_kind(rnd(2) ? H2_KIND_DERIVATIVE : H2_KIND_OUTPUT) : pick_vr();
        vi = var_of(vu[i]);
        if (!vi || vi->type != H2_TYPE_REAL ||
            (vi->kind != H2_KIND_DERIVATIVE && vi->kind != H2_KIND_OUTPUT))
            ok = 0;
    }
    if ((nu || nk) && chance(0.05)) { null_arg = 1 + rnd(4); ok = 0; }
    if (null_arg == 1 && nu == 0) null_arg = 0;
    if (null_arg == 2 && nk == 0) null_arg = 0;
    if (null_arg == 3 && nk == 0) null_arg = 0;
    if (null_arg == 4 && nu == 0) null_arg = 0;
    snap_take(&z, s);
    s->sink.errors = 0;
    st = fmi2GetDirectionalDerivative(s->c, null_arg == 1 ? NULL : vu, nu,
                                      null_arg == 2 ? NULL : vk, nk, null_arg == 3 ? NULL : dk,
                                      null_arg == 4 ? NULL : du_);
    if (!null_arg && ok == 0 && mode_ok(s, F_GetDirectionalDerivative)) ok = 0;
    check(s, F_GetDirectionalDerivative, st,
          ok ? (S_OK | (s->v.perturbed ? S_ERR : 0)) : S_ERR, &z, 1);
    snap_free(&z);
}

/* nx-sized ME calls with a right or wrong size, a heap buffer of exactly that size */
static void do_me_vector(Shadow *s, int f)
{
    size_t n = rnd(5) ? (size_t)M->nx : (size_t)rnd(M->nx + 3);
    double *buf = malloc(sizeof(double) * (n + 1));
    int ok = mode_ok(s, f), null_arg = n > 0 && chance(0.05), model_eval = 0;
    Snap z;
    fmi2Status st;
    size_t i;
    if (f == F_GetEventIndicators) n = rnd(3) ? (size_t)nz_expected : (size_t)rnd(4);
    if (f == F_GetEventIndicators) {
        free(buf);
        buf = malloc(sizeof(double) * (n + 1));
        if (n != (size_t)nz_expected) ok = 0;
        if (null_arg && n > 0) ok = 0;
    } else {
        if (n != (size_t)M->nx) ok = 0;
        if (null_arg) ok = 0;
    }
    if (f == F_GetDerivatives) model_eval = 1;
    if (f == F_GetContinuousStates && s->v.mode == M_N) model_eval = 1;
    /* in initialisation mode the indicators need the initial state: the init solve, which may
       fail for perturbed values (found on H2Road, 2026-12-21: refused with fmi2Error) */
    if (f == F_GetEventIndicators && s->v.mode == M_N && n > 0) model_eval = 1;
    if (f == F_SetContinuousStates && I_of(s)) {
        int r = rnd(4);
        for (i = 0; i < n; ++i) {
            double xi = i < (size_t)M->nx ? I_of(s)->v.x[i] : 0.0;
            buf[i] = r == 0 ? xi : r == 1 ? xi * (1.0 + 1e-3 * (unif() - 0.5))
                             : r == 2 ? hostile_double() : xi + M->x_nominal[i % M->nx];
            if (!isfinite(buf[i])) ok = 0;
        }
        if (r != 0) model_eval = 2; /* states moved */
    }
    snap_take(&z, s);
    s->sink.errors = 0;
    switch (f) {
    case F_SetContinuousStates: st = fmi2SetContinuousStates(s->c, null_arg ? NULL : buf, n); break;
    case F_GetDerivatives: st = fmi2GetDerivatives(s->c, null_arg ? NULL : buf, n); break;
    case F_GetEventIndicators: st = fmi2GetEventIndicators(s->c, null_arg ? NULL : buf, n); break;
    case F_GetContinuousStates: st = fmi2GetContinuousStates(s->c, null_arg ? NULL : buf, n); break;
    default: st = fmi2GetNominalsOfContinuousStates(s->c, null_arg ? NULL : buf, n); break;
    }
    check(s, f, st,
          ok ? (S_OK | ((model_eval == 1 && s->v.perturbed) ? S_ERR : 0)) : S_ERR, &z,
          z.mode != M_N);
    if (st == fmi2OK && model_eval == 2) s->v.perturbed = 1;
    if (st == fmi2OK && f == F_GetNominalsOfContinuousStates)
        for (i = 0; i < n; ++i)
            if (!(buf[i] > 0.0)) finding("nominal of state %lu is %g", (unsigned long)i, buf[i]);
    snap_free(&z);
    free(buf);
}

static void do_step(Shadow *s)
{
    static const double typical[] = {1e-3, 5e-3, 0.01, 0.01, 0.02, 0.05};
    H2Instance *S = I_of(s);
    double t0 = s->v.t, h = typical[rnd(6)], eps, fixed;
    int ok = mode_ok(s, F_DoStep), r = rnd(16);
    Snap z;
    fmi2Status st;
    if (r == 0) h = hostile_double();
    if (r == 1) h = -h;
    if (r == 2) t0 = t0 + 1e-3;              /* wrong communication point */
    if (r == 3) t0 = hostile_double();
    if (r == 4) t0 = nextafter(t0, INFINITY); /* rounding: accepted */
    if (r == 5) h = 1e-300;
    eps = 1e-12 * (1.0 + fabs(s->v.t));
    if (!(isfinite(h) && h > 0.0)) ok = 0;
    if (!(fabs(t0 - s->v.t) <= eps)) ok = 0;
    if (ok && s->v.t_stop_defined && t0 + h > s->v.t_stop + eps) ok = 0;
    if (ok && !isfinite(t0 + h)) ok = 0;
    fixed = S->v.sp[H2_SP_FIXED_STEP];
    if (ok && fixed > 0.0 && !(h / fixed <= MAX_FIXED_SUBSTEPS)) ok = 0;
    snap_take(&z, s);
    s->sink.errors = 0;
    s->sink.discards = 0;
    st = fmi2DoStep(s->c, t0, h, rnd(2));
    if (ok && s->v.mode == M_SF) ++n_extension_calls;
    check(s, F_DoStep, st, ok ? (S_OK | S_DISC) : S_ERR, &z, 1);
    if (st == fmi2OK) {
        ++n_step_ok;
        s->v.t = t0 + h;
        s->v.mode = M_SC;
    } else if (st == fmi2Discard) {
        const char *what;
        ++n_step_discard;
        s->v.mode = M_SF;
        z.mode = M_SF;
        if (!snap_same(&z, s, 1, &what))
            finding("a discarded fmi2DoStep left the instance's %s changed", what);
    }
    snap_free(&z);
}

static void do_status(Shadow *s, int f)
{
    int kind = rnd(5) ? rnd(4) : (rnd(2) ? -1 : 99), null_val = chance(0.1);
    int ok = mode_ok(s, f), expect;
    union { fmi2Status st; fmi2Real r; fmi2Integer i; fmi2Boolean b; fmi2String str; } v;
    Snap z;
    fmi2Status st;
    snap_take(&z, s);
    s->sink.errors = 0;
    switch (f) {
    case F_GetStatus:
        st = fmi2GetStatus(s->c, (fmi2StatusKind)kind, null_val ? NULL : &v.st);
        expect = kind == fmi2DoStepStatus ? (null_val ? S_ERR : S_OK) : (null_val ? S_ERR : S_DISC);
        break;
    case F_GetRealStatus:
        st = fmi2GetRealStatus(s->c, (fmi2StatusKind)kind, null_val ? NULL : &v.r);
        expect = null_val ? S_ERR : kind == fmi2LastSuccessfulTime ? S_OK : S_DISC;
        if (st == fmi2OK && v.r != s->v.t) finding("fmi2LastSuccessfulTime %g, expected %g",
                                                   v.r, s->v.t);
        break;
    case F_GetIntegerStatus:
        st = fmi2GetIntegerStatus(s->c, (fmi2StatusKind)kind, null_val ? NULL : &v.i);
        expect = S_DISC; /* no integer status exists */
        break;
    case F_GetBooleanStatus:
        st = fmi2GetBooleanStatus(s->c, (fmi2StatusKind)kind, null_val ? NULL : &v.b);
        expect = null_val ? S_ERR : kind == fmi2Terminated ? S_OK : S_DISC;
        break;
    default:
        st = fmi2GetStringStatus(s->c, (fmi2StatusKind)kind, null_val ? NULL : &v.str);
        expect = null_val ? S_ERR : kind == fmi2PendingStatus ? S_OK : S_DISC;
        if (st == fmi2OK && (!v.str || strlen(v.str) > 1000)) finding("bad pending status");
        break;
    }
    check(s, f, st, ok ? expect : S_ERR, &z, 1);
    snap_free(&z);
}

/* every function with a NULL component: fmi2Error (or nothing at all for fmi2FreeInstance) */
static void null_component_call(void)
{
    fmi2ValueReference vr[1] = {0};
    double d[4] = {0};
    fmi2Integer iv[1] = {0};
    fmi2Boolean b[1] = {0};
    fmi2String str[1] = {NULL};
    fmi2FMUstate fs = NULL;
    fmi2EventInfo ei;
    fmi2Status st = fmi2Error, sv;
    size_t sz;
    fmi2Byte bytes[8] = {0};
    int f = rnd(F_COUNT);
    switch (f) {
    case F_SetDebugLogging: st = fmi2SetDebugLogging(NULL, 1, 0, NULL); break;
    case F_FreeInstance: fmi2FreeInstance(NULL); break;
    case F_SetupExperiment: st = fmi2SetupExperiment(NULL, 0, 0, 0, 0, 0); break;
    case F_EnterInitializationMode: st = fmi2EnterInitializationMode(NULL); break;
    case F_ExitInitializationMode: st = fmi2ExitInitializationMode(NULL); break;
    case F_Terminate: st = fmi2Terminate(NULL); break;
    case F_Reset: st = fmi2Reset(NULL); break;
    case F_GetReal: st = fmi2GetReal(NULL, vr, 1, d); break;
    case F_GetInteger: st = fmi2GetInteger(NULL, vr, 1, iv); break;
    case F_GetBoolean: st = fmi2GetBoolean(NULL, vr, 1, b); break;
    case F_GetString: st = fmi2GetString(NULL, vr, 1, str); break;
    case F_SetReal: st = fmi2SetReal(NULL, vr, 1, d); break;
    case F_SetInteger: st = fmi2SetInteger(NULL, vr, 1, iv); break;
    case F_SetBoolean: st = fmi2SetBoolean(NULL, vr, 1, b); break;
    case F_SetString: st = fmi2SetString(NULL, vr, 1, str); break;
    case F_GetFMUstate: st = fmi2GetFMUstate(NULL, &fs); break;
    case F_SetFMUstate: st = fmi2SetFMUstate(NULL, NULL); break;
    case F_FreeFMUstate: st = fmi2FreeFMUstate(NULL, &fs); break;
    case F_SerializedFMUstateSize: st = fmi2SerializedFMUstateSize(NULL, NULL, &sz); break;
    case F_SerializeFMUstate: st = fmi2SerializeFMUstate(NULL, NULL, bytes, 8); break;
    case F_DeSerializeFMUstate: st = fmi2DeSerializeFMUstate(NULL, bytes, 8, &fs); break;
    case F_GetDirectionalDerivative:
        st = fmi2GetDirectionalDerivative(NULL, vr, 1, vr, 1, d, d + 1);
        break;
    case F_EnterEventMode: st = fmi2EnterEventMode(NULL); break;
    case F_NewDiscreteStates: st = fmi2NewDiscreteStates(NULL, &ei); break;
    case F_EnterContinuousTimeMode: st = fmi2EnterContinuousTimeMode(NULL); break;
    case F_CompletedIntegratorStep: st = fmi2CompletedIntegratorStep(NULL, 0, b, b); break;
    case F_SetTime: st = fmi2SetTime(NULL, 0.0); break;
    case F_SetContinuousStates: st = fmi2SetContinuousStates(NULL, d, 1); break;
    case F_GetDerivatives: st = fmi2GetDerivatives(NULL, d, 1); break;
    case F_GetEventIndicators: st = fmi2GetEventIndicators(NULL, d, 1); break;
    case F_GetContinuousStates: st = fmi2GetContinuousStates(NULL, d, 1); break;
    case F_GetNominalsOfContinuousStates: st = fmi2GetNominalsOfContinuousStates(NULL, d, 1); break;
    case F_SetRealInputDerivatives: st = fmi2SetRealInputDerivatives(NULL, vr, 1, iv, d); break;
    case F_GetRealOutputDerivatives: st = fmi2GetRealOutputDerivatives(NULL, vr, 1, iv, d); break;
    case F_DoStep: st = fmi2DoStep(NULL, 0.0, 0.01, 0); break;
    case F_CancelStep: st = fmi2CancelStep(NULL); break;
    case F_GetStatus: st = fmi2GetStatus(NULL, fmi2DoStepStatus, &sv); break;
    case F_GetRealStatus: st = fmi2GetRealStatus(NULL, fmi2LastSuccessfulTime, d); break;
    case F_GetIntegerStatus: st = fmi2GetIntegerStatus(NULL, fmi2DoStepStatus, iv); break;
    case F_GetBooleanStatus: st = fmi2GetBooleanStatus(NULL, fmi2Terminated, b); break;
    case F_GetStringStatus: st = fmi2GetStringStatus(NULL, fmi2PendingStatus, str); break;
    default: return;
    }
    ++n_null_component;
    check(NULL, f, st, S_ERR, NULL, 0);
}

static void one_call(void)
{
    Shadow *s;
    int f, k;
    if (chance(0.03)) {
        null_component_call();
        return;
    }
    if (alive() == 0 || (alive() < H2_FUZZ_MAX_INST && chance(0.02))) {
        for (k = 0; k < H2_FUZZ_MAX_INST; ++k)
            if (!inst[k].c) break;
        instantiate_into(&inst[k], chance(0.3));
        return;
    }
    s = any_alive();
    f = pick_function(s);
    if (f == F_Instantiate) f = F_GetReal; /* instantiation is chosen above */
    if (strict_master && s->in_error) ++n_strict_after_error;
    switch (f) {
    case F_GetTypesPlatform:
        ++n_calls; ++n_per_func[f];
        if (strcmp(fmi2GetTypesPlatform(), "default") != 0) finding("types platform");
        return;
    case F_GetVersion:
        ++n_calls; ++n_per_func[f];
        if (strcmp(fmi2GetVersion(), "2.0") != 0) finding("version");
        return;
    case F_FreeInstance: {
        int j;
        if (!chance(0.15)) { /* keep instances alive for longer sequences */
            f = F_GetReal;
            break;
        }
        for (j = 0; j < N_SLOTS; ++j) /* states freed via this or another instance */
            if (slots[j].st && rnd(2)) free_slot_via(s, j);
        ++n_calls; ++n_per_func[f];
        free_instance(s);
        if (alive() == 0)
            for (j = 0; j < N_SLOTS; ++j)
                if (slots[j].st) { /* keep one alive to free the states through */
                    for (k = 0; k < H2_FUZZ_MAX_INST; ++k)
                        if (!inst[k].c) break;
                    if (instantiate_into(&inst[k], 0)) free_slot_via(&inst[k], j);
                }
        return;
    }
    default: break;
    }
    {
        Snap z;
        fmi2Status st;
        int ok = mode_ok(s, f);
        switch (f) {
        case F_SetDebugLogging: do_debug_logging(s); break;
        case F_SetupExperiment: do_setup(s); break;
        case F_EnterInitializationMode:
            snap_take(&z, s);
            s->sink.errors = 0;
            st = check(s, f, fmi2EnterInitializationMode(s->c), ok ? S_OK : S_ERR, &z, 1);
            if (st == fmi2OK) s->v.mode = M_N;
            snap_free(&z);
            break;
        case F_ExitInitializationMode:
            snap_take(&z, s);
            s->sink.errors = 0;
            st = check(s, f, fmi2ExitInitializationMode(s->c),
                       ok ? (S_OK | (s->v.perturbed ? S_ERR : 0)) : S_ERR, &z, 0);
            if (st == fmi2OK) s->v.mode = s->type == fmi2CoSimulation ? M_SC : M_E;
            snap_free(&z);
            break;
        case F_Terminate:
            snap_take(&z, s);
            s->sink.errors = 0;
            st = check(s, f, fmi2Terminate(s->c), ok ? S_OK : S_ERR, &z, 1);
            if (st == fmi2OK) s->v.mode = M_T;
            snap_free(&z);
            break;
        case F_Reset:
            s->sink.errors = 0;
            st = check(s, f, fmi2Reset(s->c), S_OK, NULL, 0);
            if (st == fmi2OK) {
                s->v.mode = M_I;
                s->v.perturbed = 0;
                s->v.t = 0.0;
                s->v.t_stop_defined = 0;
                s->v.t_stop = 0.0;
                s->in_error = 0;
            }
            break;
        case F_GetReal: case F_GetInteger: case F_GetBoolean: case F_GetString:
            do_get(s, f);
            break;
        case F_SetReal: do_set(s, 0); break;
        case F_SetInteger: do_set(s, 1); break;
        case F_SetBoolean: case F_SetString: {
            fmi2ValueReference vr[3];
            fmi2Boolean bv[3] = {fmi2True, fmi2False, 7};
            fmi2String sv[3] = {"a", NULL, "%s"};
            size_t n = (size_t)rnd(4), i;
            for (i = 0; i < n; ++i) vr[i] = pick_vr();
            snap_take(&z, s);
            s->sink.errors = 0;
            st = f == F_SetBoolean ? fmi2SetBoolean(s->c, vr, n, bv)
                                   : fmi2SetString(s->c, vr, n, sv);
            check(s, f, st, (ok && n == 0) ? S_OK : S_ERR, &z, 1);
            snap_free(&z);
            break;
        }
        case F_GetFMUstate: case F_SetFMUstate: case F_FreeFMUstate:
        case F_SerializedFMUstateSize: case F_SerializeFMUstate: case F_DeSerializeFMUstate:
            do_fmu_state(s, f);
            break;
        case F_GetDirectionalDerivative: do_dirder(s); break;
        case F_EnterEventMode:
            snap_take(&z, s);
            s->sink.errors = 0;
            st = check(s, f, fmi2EnterEventMode(s->c), ok ? S_OK : S_ERR, &z, 1);
            if (st == fmi2OK) s->v.mode = M_E;
            snap_free(&z);
            break;
        case F_NewDiscreteStates: {
            fmi2EventInfo ei;
            int null_arg = chance(0.1);
            snap_take(&z, s);
            s->sink.errors = 0;
            st = fmi2NewDiscreteStates(s->c, null_arg ? NULL : &ei);
            check(s, f, st, (ok && !null_arg) ? S_OK : S_ERR, &z, 1);
            snap_free(&z);
            break;
        }
        case F_EnterContinuousTimeMode:
            snap_take(&z, s);
            s->sink.errors = 0;
            st = check(s, f, fmi2EnterContinuousTimeMode(s->c), ok ? S_OK : S_ERR, &z, 1);
            if (st == fmi2OK) s->v.mode = M_C;
            snap_free(&z);
            break;
        case F_CompletedIntegratorStep: {
            fmi2Boolean a, b;
            int null_arg = chance(0.1) ? 1 + rnd(2) : 0;
            snap_take(&z, s);
            s->sink.errors = 0;
            st = fmi2CompletedIntegratorStep(s->c, rnd(2), null_arg == 1 ? NULL : &a,
                                             null_arg == 2 ? NULL : &b);
            check(s, f, st, (ok && !null_arg) ? S_OK : S_ERR, &z, 1);
            snap_free(&z);
            break;
        }
        case F_SetTime: {
            double t = rnd(4) ? s->v.t + 0.01 * unif() : hostile_double();
            snap_take(&z, s);
            s->sink.errors = 0;
            st = fmi2SetTime(s->c, t);
            /* forward (or the same time): accepted; backwards: refused below the last accepted
               time (start, event, completed integrator step, restored state), which this model
               does not track, so either answer is legal there */
            check(s, f, st,
                  (ok && isfinite(t)) ? (t >= s->v.t ? S_OK : (S_OK | S_ERR)) : S_ERR, &z, 1);
            if (st == fmi2OK) s->v.t = t;
            snap_free(&z);
            break;
        }
        case F_SetContinuousStates: case F_GetDerivatives: case F_GetEventIndicators:
        case F_GetContinuousStates: case F_GetNominalsOfContinuousStates:
            do_me_vector(s, f);
            break;
        case F_SetRealInputDerivatives: case F_GetRealOutputDerivatives: {
            fmi2ValueReference vr[2] = {rnd(2) ? pick_vr_kind(H2_KIND_INPUT) : pick_vr(),
                                        rnd(2) ? pick_vr_kind(H2_KIND_INPUT) : pick_vr()};
            fmi2Integer order[2] = {1, rnd(3)};
            double val[2] = {rnd(2) ? 0.1 * unif() : hostile_double(), 1.0};
            const size_t nvr = (size_t)rnd(3);
            int valid = ok && f == F_SetRealInputDerivatives;
            size_t i;
            /* order-1 derivatives of Real inputs, finite: accepted (Co-Simulation only) */
            for (i = 0; i < nvr && valid; ++i) {
                const H2VarInfo *vi = vr[i] < (fmi2ValueReference)M->nvars ? &M->vars[vr[i]] : NULL;
                valid = vi && vi->kind == H2_KIND_INPUT && vi->type == H2_TYPE_REAL &&
                        order[i] == 1 && isfinite(val[i]);
            }
            snap_take(&z, s);
            s->sink.errors = 0;
            st = f == F_SetRealInputDerivatives
                     ? fmi2SetRealInputDerivatives(s->c, vr, nvr, order, val)
                     : fmi2GetRealOutputDerivatives(s->c, vr, nvr, order, val);
            check(s, f, st, valid ? S_OK : S_ERR, &z, 1);
            snap_free(&z);
            break;
        }
        case F_DoStep: do_step(s); break;
        case F_CancelStep:
            snap_take(&z, s);
            s->sink.errors = 0;
            check(s, f, fmi2CancelStep(s->c), S_ERR, &z, 1);
            snap_free(&z);
            break;
        case F_GetStatus: case F_GetRealStatus: case F_GetIntegerStatus:
        case F_GetBooleanStatus: case F_GetStringStatus:
            do_status(s, f);
            break;
        default: break;
        }
    }
    invariants(s, f);
}

static void end_sequence(void)
{
    int k, j;
    Shadow *s = any_alive();
    if (!s && (slots[0].st || slots[1].st || slots[2].st || slots[3].st))
        if (instantiate_into(&inst[0], 0)) s = &inst[0];
    for (j = 0; j < N_SLOTS; ++j)
        if (slots[j].st && s) free_slot_via(s, j);
    for (k = 0; k < H2_FUZZ_MAX_INST; ++k)
        if (inst[k].c) free_instance(&inst[k]);
    for (j = 0; j < N_SER; ++j) {
        free(sers[j].buf);
        sers[j].buf = NULL;
    }
}

/* Every single-bit corruption of a serialised state must be refused (and nothing crash). */
static long n_bitflips, n_bitflips_accepted;

static void bitflip_check(void)
{
    Shadow *s = &inst[0];
    fmi2FMUstate st = NULL, back = NULL;
    unsigned char *buf, *bad;
    size_t size = h2_state_size(M), bit;
    for (;;) { /* a Co-Simulation instance */
        if (!instantiate_into(s, 0)) return;
        if (s->type == fmi2CoSimulation) break;
        free_instance(s);
    }
    if (fmi2SetupExperiment(s->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        fmi2EnterInitializationMode(s->c) != fmi2OK ||
        fmi2ExitInitializationMode(s->c) != fmi2OK || fmi2DoStep(s->c, 0.0, 0.01, 0) > fmi2Discard) {
        finding("bit-flip check: the instance does not initialise and step");
        free_instance(s);
        return;
    }
    buf = malloc(size);
    bad = malloc(size);
    fmi2GetFMUstate(s->c, &st);
    if (fmi2SerializeFMUstate(s->c, st, (fmi2Byte *)buf, size) != fmi2OK ||
        fmi2DeSerializeFMUstate(s->c, (fmi2Byte *)buf, size, &back) != fmi2OK)
        finding("bit-flip check: a serialised state does not load back");
    s->has_logger = 0; /* thousands of refusals: do not count their messages */
    for (bit = 0; bit < 8 * size; ++bit) {
        memcpy(bad, buf, size);
        bad[bit / 8] ^= (unsigned char)(1u << (bit % 8));
        ++n_bitflips;
        ++n_calls;
        if (fmi2DeSerializeFMUstate(s->c, (fmi2Byte *)bad, size, &back) != fmi2Error) {
            ++n_bitflips_accepted;
            if (n_bitflips_accepted <= 3)
                finding("a serialised state with bit %lu (byte %lu) flipped was accepted",
                        (unsigned long)bit, (unsigned long)(bit / 8));
        }
    }
    fmi2FreeFMUstate(s->c, &st);
    fmi2FreeFMUstate(s->c, &back);
    free(buf);
    free(bad);
    free_instance(s);
}

int main(int argc, char **argv)
{
    long sequences = 1000, k;
    int max_calls = 200, only = -1, quiet = 0, a;
    base_seed = 1;
    for (a = 1; a < argc; ++a) {
        if (!strcmp(argv[a], "--seed") && a + 1 < argc) base_seed = strtoull(argv[++a], NULL, 10);
        else if (!strcmp(argv[a], "--sequences") && a + 1 < argc) sequences = atol(argv[++a]);
        else if (!strcmp(argv[a], "--max-calls") && a + 1 < argc) max_calls = atoi(argv[++a]);
        else if (!strcmp(argv[a], "--only") && a + 1 < argc) only = atoi(argv[++a]);
        else if (!strcmp(argv[a], "--nz") && a + 1 < argc) nz_expected = atoi(argv[++a]);
        else if (!strcmp(argv[a], "--trace")) trace = 1;
        else if (!strcmp(argv[a], "--quiet")) quiet = 1;
        else {
            fprintf(stderr,
                    "usage: %s [--seed N] [--sequences N] [--max-calls N] [--only K] [--nz N] "
                    "[--trace] [--quiet]\n"
                    "  random FMI 2.0 call sequences against the FMU linked in (%s);\n"
                    "  --only K replays sequence K of the seed; --nz: event indicators;\n"
                    "  exit status 1 if anything was found\n",
                    argv[0], M->identifier);
            return 2;
        }
    }
    for (k = 0; k < sequences; ++k) {
        int n, c;
        if (only >= 0 && k != only) continue;
        seq_index = (int)k;
        rng_state = base_seed * 0x100000001B3ull + (uint64_t)k * 0x9E3779B97F4A7C15ull;
        strict_master = rnd(2);
        n = 20 + rnd(max_calls > 20 ? max_calls - 19 : 1);
        if (trace) fprintf(stderr, "sequence %ld (%s master), %d calls\n", k,
                           strict_master ? "strict" : "lenient", n);
        for (c = 0; c < n; ++c) {
            call_index = c;
            one_call();
        }
        end_sequence();
    }
    if (only < 0) bitflip_check();
    printf("fmu=%s seed=%llu sequences=%ld calls=%ld null_component_calls=%ld instances=%ld "
           "instantiate_refused=%ld ok=%ld warning=%ld discard=%ld error=%ld "
           "do_step_ok=%ld do_step_discard=%ld extension_calls=%ld strict_calls_after_error=%ld "
           "state_bitflips=%ld state_bitflips_accepted=%ld findings=%ld\n",
           M->identifier, base_seed, only >= 0 ? 1L : sequences, n_calls, n_null_component,
           n_instances, n_instantiate_refused, n_status[fmi2OK], n_status[fmi2Warning],
           n_status[fmi2Discard], n_status[fmi2Error], n_step_ok, n_step_discard, n_extension_calls,
           n_strict_after_error, n_bitflips, n_bitflips_accepted, n_findings);
    if (!quiet) {
        int f;
        printf("calls per function:");
        for (f = 0; f < F_COUNT; ++f) printf(" %s=%ld", fname[f], n_per_func[f]);
        printf("\n");
    }
    return n_findings ? 1 : 0;
}
