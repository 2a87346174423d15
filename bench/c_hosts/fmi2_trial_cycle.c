/* fmi2_trial_cycle: times the strong-coupling trial cycle of the aero FMU from a plain C
 * host, so that the FMU's own cost is measured without a Python host's (bench_aero_fmu.py).
 *
 * usage: fmi2_trial_cycle DIR MODEL_ID GUID DT ROWS CYCLES
 *   DIR: an unpacked FMU. Runs ROWS steps of the benchmark's prescribed motion, saves the
 *   state, then CYCLES trial cycles from it: fmi2SetFMUstate, fmi2SetReal(12),
 *   fmi2DoStep, fmi2GetReal(6). Prints one line per cycle: CLOCK_MONOTONIC ns at its
 *   start and at its end (the FMU worker's request profile uses the same clock).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *Comp;
typedef void *State;
typedef unsigned int VR;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocate)(size_t, size_t);
    void (*release)(void *);
    void (*step_finished)(void *, int);
    void *env;
} Callbacks;

static void logger(void *env, const char *inst, int status, const char *cat, const char *msg, ...) {
    (void)env; (void)inst;
    if (status > 0) fprintf(stderr, "FMU log (status %d, %s): %s\n", status, cat, msg);
}

static long long now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return f;
}

/* The benchmark's state at step n (bench_aero_fmu.state): x, z and u move, trial sets q. */
static void state_at(int n, int trial, double dt, double x[12]) {
    memset(x, 0, 12 * sizeof(double));
    x[0] = 3.0 * n * dt; x[4] = 0.05; x[6] = 3.0; x[8] = 0.01 * trial;
}

#define CHECK(call) do { int _s = (call); if (_s > 1) { fprintf(stderr, "%s -> %d\n", #call, _s); return 1; } } while (0)

int main(int argc, char **argv) {
    if (argc != 7) { fprintf(stderr, "usage: %s DIR MODEL_ID GUID DT ROWS CYCLES\n", argv[0]); return 2; }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    double dt = atof(argv[4]);
    int rows = atoi(argv[5]), cycles = atoi(argv[6]);
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    Comp (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int) = sym(lib, "fmi2Instantiate");
    int (*setup)(Comp, int, double, double, int, double) = sym(lib, "fmi2SetupExperiment");
    int (*enter_init)(Comp) = sym(lib, "fmi2EnterInitializationMode");
    int (*exit_init)(Comp) = sym(lib, "fmi2ExitInitializationMode");
    int (*set_real)(Comp, const VR *, size_t, const double *) = sym(lib, "fmi2SetReal");
    int (*get_real)(Comp, const VR *, size_t, double *) = sym(lib, "fmi2GetReal");
    int (*do_step)(Comp, double, double, int) = sym(lib, "fmi2DoStep");
    int (*get_state)(Comp, State *) = sym(lib, "fmi2GetFMUstate");
    int (*set_state)(Comp, State) = sym(lib, "fmi2SetFMUstate");
    int (*free_state)(Comp, State *) = sym(lib, "fmi2FreeFMUstate");
    int (*terminate)(Comp) = sym(lib, "fmi2Terminate");
    void (*free_instance)(Comp) = sym(lib, "fmi2FreeInstance");

    Callbacks cb = { logger, calloc, free, NULL, NULL };
    Comp c = instantiate("bench", 1 /* fmi2CoSimulation */, guid, uri, &cb, 0, 0);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 1; }
    VR in_vr[12], out_vr[6];
    for (int k = 0; k < 12; k++) in_vr[k] = (VR)k;
    for (int k = 0; k < 6; k++) out_vr[k] = (VR)(12 + k);
    double x[12], loads[6];
    CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(enter_init(c));
    state_at(0, 0, dt, x);
    CHECK(set_real(c, in_vr, 12, x));
    CHECK(exit_init(c));
    for (int n = 0; n < rows; n++) {
        state_at(n + 1, 0, dt, x);
        CHECK(set_real(c, in_vr, 12, x));
        CHECK(do_step(c, n * dt, dt, 0));
    }
    State saved = NULL;
    CHECK(get_state(c, &saved));
    double t_n = rows * dt;
    state_at(rows + 1, 1, dt, x);
    CHECK(set_real(c, in_vr, 12, x));
    CHECK(do_step(c, t_n, dt, 0));  /* the first trial of a step computes the wake transport */
    for (int k = 0; k < cycles; k++) {
        long long t0 = now_ns();
        CHECK(set_state(c, saved));
        CHECK(set_real(c, in_vr, 12, x));
        CHECK(do_step(c, t_n, dt, 0));
        CHECK(get_real(c, out_vr, 6, loads));
        long long t1 = now_ns();
        printf("%lld %lld\n", t0, t1);
    }
    CHECK(free_state(c, &saved));
    CHECK(terminate(c));
    free_instance(c);
    dlclose(lib);
    return 0;
}
