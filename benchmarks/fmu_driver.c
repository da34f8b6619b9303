/*
 * fmu_driver.c - a minimal FMI 2.0 Co-Simulation / Model Exchange driver for h2plant FMUs.
 *
 * Loads <unzipped FMU>/binaries/linux64/<identifier>.so with dlopen and runs it with no other
 * dependency, for timing without Python in the loop (real-time factor inside the FMU) and for
 * valgrind (memory errors and leaks over instantiate / simulate / free cycles).
 *
 *   fmu_driver DIR IDENTIFIER GUID [--stop T] [--step H] [--set VR=VALUE]... [--seti VR=N]...
 *              [--get VR]... [--cycles N] [--exercise] [--me NX] [--quiet]
 *              [--inputs FILE] [--read VR]... [--times FILE]
 *
 * Prints one line "wall_s=... sim_s=... rtf=... steps=..." and the --get values at the end.
 * --inputs FILE: per-step inputs, as a closed loop hands them over: the first line is the
 * number of input value references m and the m references, then one line of m values per
 * communication step (row k is set with fmi2SetReal before the doStep from t_k; the first row
 * is also set before initialisation; rows run out: the last is held). --read VR: outputs read
 * with one fmi2GetReal after every doStep (a closed loop's sensors). --times FILE: the wall
 * time of every step of the last cycle [s], one a line (set + doStep + get). The stepping loop
 * is the function step_loop, so that valgrind --tool=callgrind --collect-atstart=no
 * --toggle-collect=step_loop counts the communication steps alone.
 * --exercise also calls the FMU-state, serialisation, directional-derivative and refused-call
 * paths once per cycle. --me NX runs a Model Exchange instance (NX states) with tiny explicit
 * Euler steps (a call-path check, not an accurate integration). Exit status: 0 ok, 1 FMU failure,
 * 2 usage.
 * Build: gcc -std=c99 -O2 -I<dir with fmi2Functions.h> fmu_driver.c -ldl -o fmu_driver
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_SET 256 /* most --set / --seti / --get options */

typedef struct Api {
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2GetDirectionalDerivativeTYPE *dirder;
    fmi2EnterContinuousTimeModeTYPE *enter_ct;
    fmi2SetTimeTYPE *set_time;
    fmi2SetContinuousStatesTYPE *set_x;
    fmi2GetContinuousStatesTYPE *get_x;
    fmi2GetDerivativesTYPE *get_xdot;
    fmi2CompletedIntegratorStepTYPE *completed;
    fmi2NewDiscreteStatesTYPE *new_discrete;
} Api;

static int g_quiet = 0;   /* 1: suppress log output */
static int g_errors = 0;  /* messages logged with status >= fmi2Error (expected in --exercise) */

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    if (status >= fmi2Error) g_errors++;
    if (!g_quiet) fprintf(stderr, "[%s] %s: %s\n", category, name, message);
}

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(1);
    }
    return p;
}

static void load(Api *a, const char *dir, const char *id)
{
    char path[4096];
    snprintf(path, sizeof(path), "%s/binaries/linux64/%s.so", dir, id);
    a->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!a->lib) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        exit(1);
    }
#define LOAD(field, name) *(void **)(&a->field) = sym(a->lib, name)
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(setup, "fmi2SetupExperiment");
    LOAD(enter_init, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(set_real, "fmi2SetReal");
    LOAD(get_real, "fmi2GetReal");
    LOAD(set_integer, "fmi2SetInteger");
    LOAD(do_step, "fmi2DoStep");
    LOAD(get_state, "fmi2GetFMUstate");
    LOAD(set_state, "fmi2SetFMUstate");
    LOAD(free_state, "fmi2FreeFMUstate");
    LOAD(state_size, "fmi2SerializedFMUstateSize");
    LOAD(serialize, "fmi2SerializeFMUstate");
    LOAD(deserialize, "fmi2DeSerializeFMUstate");
    LOAD(dirder, "fmi2GetDirectionalDerivative");
    LOAD(enter_ct, "fmi2EnterContinuousTimeMode");
    LOAD(set_time, "fmi2SetTime");
    LOAD(set_x, "fmi2SetContinuousStates");
    LOAD(get_x, "fmi2GetContinuousStates");
    LOAD(get_xdot, "fmi2GetDerivatives");
    LOAD(completed, "fmi2CompletedIntegratorStep");
    LOAD(new_discrete, "fmi2NewDiscreteStates");
#undef LOAD
}

static double now(void);
static int exercise(const Api *a, fmi2Component c, double t);

typedef struct Options {
    const char *dir, *id, *guid;
    const char *times_file;  /* --times: per-step wall times of the last cycle, or NULL */
    double stop, step;
    int nset, nseti, nget, nread, cycles, exercise, me, nx;
    fmi2ValueReference set_vr[MAX_SET], seti_vr[MAX_SET], get_vr[MAX_SET], read_vr[MAX_SET];
    fmi2Real set_val[MAX_SET];
    fmi2Integer seti_val[MAX_SET];
    int nin;                 /* --inputs: number of input value references (0: none) */
    long nrows;              /* ... and of rows */
    fmi2ValueReference in_vr[MAX_SET];
    double *in_rows;         /* nrows x nin, row-major */
} Options;

/* Read an --inputs file into o; 0 on success. */
static int read_inputs(Options *o, const char *path)
{
    FILE *f = fopen(path, "r");
    long cap = 1024, k;
    int i;
    unsigned vr;
    if (!f) return -1;
    if (fscanf(f, "%d", &o->nin) != 1 || o->nin < 1 || o->nin > MAX_SET) { fclose(f); return -1; }
    for (i = 0; i < o->nin; ++i) {
        if (fscanf(f, "%u", &vr) != 1) { fclose(f); return -1; }
        o->in_vr[i] = vr;
    }
    o->in_rows = (double *)malloc(sizeof(double) * (size_t)cap * (size_t)o->nin);
    for (k = 0; o->in_rows; ++k) {
        if (k == cap) {
            double *more = (double *)realloc(o->in_rows, sizeof(double) * (size_t)(2 * cap) *
                                                             (size_t)o->nin);
            if (!more) break;
            o->in_rows = more;
            cap *= 2;
        }
        for (i = 0; i < o->nin; ++i)
            if (fscanf(f, "%lf", &o->in_rows[k * o->nin + i]) != 1) break;
        if (i < o->nin) break;
    }
    fclose(f);
    o->nrows = k;
    return o->in_rows && k > 0 && i == 0 ? 0 : -1;
}

/* The communication steps: inputs set, doStep, outputs read; each step's wall time into
   times (NULL: not kept). Not inlined: the callgrind measurements toggle on it. */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
static int step_loop(const Api *a, const Options *o, fmi2Component c, long n, double *times)
{
    double t = 0.0, out[MAX_SET];
    long k;
    for (k = 0; k < n; ++k) {
        const double tic = times ? now() : 0.0;
        if (o->nin) {
            const long row = k < o->nrows ? k : o->nrows - 1;
            if (a->set_real(c, o->in_vr, (size_t)o->nin, o->in_rows + row * o->nin) != fmi2OK)
                return 1;
        }
        if (a->do_step(c, t, o->step, fmi2True) != fmi2OK) return 1;
        if (o->nread && a->get_real(c, o->read_vr, (size_t)o->nread, out) != fmi2OK) return 1;
        t = (k + 1) * o->step;
        if (times) times[k] = now() - tic;
        if (o->exercise && k == n / 2 && exercise(a, c, t) != 0) return 1;
    }
    return 0;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* FMU state paths and a few refused calls (their messages are expected). */
static int exercise(const Api *a, fmi2Component c, double t)
{
    fmi2FMUstate st = NULL, st2 = NULL;
    size_t size = 0;
    fmi2Byte *bytes;
    fmi2ValueReference vr0 = 0;
    fmi2Real nan_value = 0.0 / 0.0, dv = 1.0, out = 0.0;
    int bad = 0;
    if (a->get_state(c, &st) != fmi2OK || a->state_size(c, st, &size) != fmi2OK) return 1;
    bytes = (fmi2Byte *)malloc(size);
    if (a->serialize(c, st, bytes, size) != fmi2OK) bad = 1;
    if (a->deserialize(c, bytes, size, &st2) != fmi2OK) bad = 1;
    if (a->set_state(c, st2) != fmi2OK) bad = 1;
    bytes[size / 2] ^= 0x5A; /* corrupted copy must be refused */
    if (a->deserialize(c, bytes, size, &st2) != fmi2Error) bad = 1;
    if (a->deserialize(c, bytes, 7, &st2) != fmi2Error) bad = 1;
    free(bytes);
    a->free_state(c, &st);
    a->free_state(c, &st2);
    if (a->do_step(c, t + 1.0, 0.01, fmi2True) != fmi2Error) bad = 1;   /* wrong time */
    if (a->do_step(c, t, -1.0, fmi2True) != fmi2Error) bad = 1;         /* negative step */
    if (a->set_real(c, &vr0, 1, &nan_value) != fmi2Error) bad = 1;      /* time not settable */
    {
        fmi2ValueReference unknown = 999999;
        if (a->get_real(c, &unknown, 1, &out) != fmi2Error) bad = 1;
    }
    /* directional derivative w.r.t. time is refused, with a message */
    if (a->dirder(c, &vr0, 1, &vr0, 1, &dv, &out) != fmi2Error) bad = 1;
    return bad;
}

static int run_cs(const Api *a, const Options *o, long *steps_out, double *wall_out,
                  double *values, double *times)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = a->instantiate("driver", fmi2CoSimulation, o->guid, "", &cb, fmi2False,
                                     fmi2False);
    double t0;
    long n = (long)(o->stop / o->step + 0.5);
    if (!c) return 1;
    if (a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 1;
    if (o->nset && a->set_real(c, o->set_vr, (size_t)o->nset, o->set_val) != fmi2OK) return 1;
    if (o->nseti && a->set_integer(c, o->seti_vr, (size_t)o->nseti, o->seti_val) != fmi2OK)
        return 1;
    if (o->nin && a->set_real(c, o->in_vr, (size_t)o->nin, o->in_rows) != fmi2OK) return 1;
    if (a->enter_init(c) != fmi2OK || a->exit_init(c) != fmi2OK) return 1;
    t0 = now();
    if (step_loop(a, o, c, n, times) != 0) return 1;
    *wall_out += now() - t0;
    *steps_out += n;
    if (o->nget && a->get_real(c, o->get_vr, (size_t)o->nget, values) != fmi2OK) return 1;
    if (a->terminate(c) != fmi2OK) return 1;
    a->free_instance(c);
    return 0;
}

static int run_me(const Api *a, const Options *o)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = a->instantiate("driver_me", fmi2ModelExchange, o->guid, "", &cb,
                                     fmi2False, fmi2False);
    fmi2EventInfo ev;
    double x[1024], xd[1024], t = 0.0;
    fmi2Boolean enter, term;
    long k, n = (long)(o->stop / o->step + 0.5);
    const size_t nx = (size_t)o->nx;
    if (!c || nx < 1 || nx > 1024) return 1;
    if (o->nset && a->set_real(c, o->set_vr, (size_t)o->nset, o->set_val) != fmi2OK) return 1;
    if (a->enter_init(c) != fmi2OK || a->exit_init(c) != fmi2OK) return 1;
    if (a->new_discrete(c, &ev) != fmi2OK || a->enter_ct(c) != fmi2OK) return 1;
    if (a->get_x(c, x, nx) != fmi2OK) return 1;
    for (k = 0; k < n; ++k) { /* explicit Euler: exercises the ME call sequence */
        size_t i;
        if (a->get_xdot(c, xd, nx) != fmi2OK) return 1;
        for (i = 0; i < nx; ++i) x[i] += 1e-6 * xd[i];
        t += 1e-6;
        if (a->set_time(c, t) != fmi2OK || a->set_x(c, x, nx) != fmi2OK) return 1;
        if (a->completed(c, fmi2True, &enter, &term) != fmi2OK) return 1;
    }
    a->terminate(c);
    a->free_instance(c);
    return 0;
}

int main(int argc, char **argv)
{
    Options o;
    Api a;
    double wall = 0.0, values[MAX_SET], *times = NULL;
    long steps = 0;
    int i, cyc;
    memset(&o, 0, sizeof(o));
    o.stop = 1.0;
    o.step = 1e-3;
    o.cycles = 1;
    if (argc < 4) {
        fprintf(stderr, "usage: %s DIR IDENTIFIER GUID [options]\n", argv[0]);
        return 2;
    }
    o.dir = argv[1];
    o.id = argv[2];
    o.guid = argv[3];
    for (i = 4; i < argc; ++i) {
        const char *s = argv[i];
        if (!strcmp(s, "--stop") && i + 1 < argc) o.stop = atof(argv[++i]);
        else if (!strcmp(s, "--step") && i + 1 < argc) o.step = atof(argv[++i]);
        else if (!strcmp(s, "--cycles") && i + 1 < argc) o.cycles = atoi(argv[++i]);
        else if (!strcmp(s, "--exercise")) o.exercise = 1;
        else if (!strcmp(s, "--me") && i + 1 < argc) {
            o.me = 1;
            o.nx = atoi(argv[++i]);
        }
        else if (!strcmp(s, "--quiet")) g_quiet = 1;
        else if (!strcmp(s, "--set") && i + 1 < argc && o.nset < MAX_SET) {
            unsigned vr;
            double v;
            if (sscanf(argv[++i], "%u=%lf", &vr, &v) != 2) return 2;
            o.set_vr[o.nset] = vr;
            o.set_val[o.nset++] = v;
        } else if (!strcmp(s, "--seti") && i + 1 < argc && o.nseti < MAX_SET) {
            unsigned vr;
            int v;
            if (sscanf(argv[++i], "%u=%d", &vr, &v) != 2) return 2;
            o.seti_vr[o.nseti] = vr;
            o.seti_val[o.nseti++] = v;
        } else if (!strcmp(s, "--get") && i + 1 < argc && o.nget < MAX_SET) {
            o.get_vr[o.nget++] = (fmi2ValueReference)atoi(argv[++i]);
        } else if (!strcmp(s, "--read") && i + 1 < argc && o.nread < MAX_SET) {
            o.read_vr[o.nread++] = (fmi2ValueReference)atoi(argv[++i]);
        } else if (!strcmp(s, "--inputs") && i + 1 < argc) {
            if (read_inputs(&o, argv[++i]) != 0) {
                fprintf(stderr, "--inputs %s: expected m, m value references, then rows of m "
                        "numbers\n", argv[i]);
                return 2;
            }
        } else if (!strcmp(s, "--times") && i + 1 < argc) {
            o.times_file = argv[++i];
        } else {
            fprintf(stderr, "unknown option %s\n", s);
            return 2;
        }
    }
    load(&a, o.dir, o.id);
    if (o.times_file) {
        times = (double *)calloc((size_t)(o.stop / o.step + 1.5), sizeof(double));
        if (!times) return 1;
    }
    for (cyc = 0; cyc < o.cycles; ++cyc) {
        if (run_cs(&a, &o, &steps, &wall, values, times) != 0) {
            fprintf(stderr, "Co-Simulation run failed in cycle %d\n", cyc);
            dlclose(a.lib);
            return 1;
        }
        if (o.me && run_me(&a, &o) != 0) {
            fprintf(stderr, "Model Exchange run failed in cycle %d\n", cyc);
            dlclose(a.lib);
            return 1;
        }
    }
    if (times) {
        FILE *f = fopen(o.times_file, "w");
        long k, n = (long)(o.stop / o.step + 0.5);
        if (!f) return 1;
        for (k = 0; k < n; ++k) fprintf(f, "%.9g\n", times[k]);
        fclose(f);
        free(times);
    }
    free(o.in_rows);
    printf("wall_s=%.6g sim_s=%.6g rtf=%.6g doSteps=%ld logged_errors=%d\n", wall,
           o.stop * o.cycles, wall > 0 ? o.stop * o.cycles / wall : 0.0, steps, g_errors);
    for (i = 0; i < o.nget; ++i) printf("vr%u=%.17g\n", (unsigned)o.get_vr[i], values[i]);
    dlclose(a.lib);
    return 0;
}
