/* fmi2_probe: a hostile-call FMI 2.0 co-simulation host in plain C (dlopen, no FMI
 * library, no headers but libc's). It runs ONE scenario per process against one FMU
 * (and, for some scenarios, a second one loaded into the same process), prints one
 * line per FMI call with the status it returned, every message the FMU logs, each
 * expectation it checks, and a final RESULT line.
 *
 * usage: fmi2_probe SCENARIO STEPS --fmu A... [--fmu B...]
 *   each --fmu takes 8 arguments:
 *     DIR        an unpacked FMU folder (binaries/linux64/MODEL_ID.so, resources/)
 *     MODEL_ID   modelIdentifier
 *     GUID       guid of modelDescription.xml
 *     DT         the communication step size the FMU expects
 *     IN_VRS     comma-separated Real input value references ("-" for none)
 *     IN_VALUES  their values, set before every step
 *     OUT_VRS    comma-separated Real output value references to compare
 *     PARAMS     Real parameters "vr=value,..." set before initialization ("-" for none)
 *   STEPS is the number of steps taken before the hostile part of a scenario.
 *
 * Exit status: 0 every expectation held; 1 at least one failed; 2 usage or load error
 * (a missing fmi2 function included). A crash shows as the signal (e.g. 139).
 * Lines:  CALL <instance> <function>(<args>) -> <status>
 *         LOG <instance> <status> <category>: <message>   (printed during the call, so
 *                                     before that call's CALL line)
 *         EXPECT ok|FAIL: <what>
 *         RESULT PASS|FAIL <scenario> (<n> expectations, <k> failed)
 */
#define _XOPEN_SOURCE 700
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* --- the FMI 2.0 types this host needs (plain C, ABI of fmi2FunctionTypes.h) --------------- */
typedef void *Comp;
typedef void *FmuState;
typedef unsigned int VR;
enum { OK = 0, WARNING = 1, DISCARD = 2, ERROR = 3, FATAL = 4, PENDING = 5 };
typedef struct {
    void (*logger)(void *env, const char *instance, int status, const char *category, const char *message, ...);
    void *(*allocate)(size_t n, size_t size);
    void (*release)(void *p);
    void (*step_finished)(void *env, int status);
    void *env;
} Callbacks;

typedef struct {
    const char *(*get_types_platform)(void);
    const char *(*get_version)(void);
    int (*set_debug_logging)(Comp, int, size_t, const char *const[]);
    Comp (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*free_instance)(Comp);
    int (*setup)(Comp, int, double, double, int, double);
    int (*enter_init)(Comp);
    int (*exit_init)(Comp);
    int (*terminate)(Comp);
    int (*reset)(Comp);
    int (*get_real)(Comp, const VR *, size_t, double *);
    int (*set_real)(Comp, const VR *, size_t, const double *);
    int (*do_step)(Comp, double, double, int);
    int (*get_state)(Comp, FmuState *);
    int (*set_state)(Comp, FmuState);
    int (*free_state)(Comp, FmuState *);
    int (*state_size)(Comp, FmuState, size_t *);
    int (*serialize)(Comp, FmuState, char *, size_t);
    int (*deserialize)(Comp, const char *, size_t, FmuState *);
} Api;

#define MAX_VARS 64
typedef struct {
    const char *dir, *model, *guid;
    char abs_dir[PATH_MAX];
    double dt;
    VR in[MAX_VARS], out[MAX_VARS], par[MAX_VARS];
    double in_val[MAX_VARS], par_val[MAX_VARS];
    int nin, nout, npar;
    void *lib;
    Api api;
} Fmu;

typedef struct {
    Fmu *fmu;
    Comp c;
    char label[64];
    double t;
    int steps_done;
} Inst;

static int g_expectations, g_failures;
static long g_log_count;
static const char *g_scenario = "?";

/* --- output helpers ------------------------------------------------------------------------------- */
static const char *status_name(int s) {
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (s >= 0 && s <= 5) ? names[s] : "fmi2<invalid status>";
}

static void logger(void *env, const char *instance, int status, const char *category, const char *message, ...) {
    char text[4096];
    va_list ap;
    (void)env;
    va_start(ap, message);
    if (message) vsnprintf(text, sizeof text, message, ap);
    else snprintf(text, sizeof text, "(NULL message)");
    va_end(ap);
    for (char *p = text; *p; p++)
        if (*p == '\n' || *p == '\r') *p = ' ';
    printf("LOG %s %s %s: %s\n", instance ? instance : "(NULL)", status_name(status), category ? category : "(NULL)", text);
    g_log_count++;
}

static void expect(int ok, const char *fmt, ...) {
    va_list ap;
    g_expectations++;
    if (!ok) g_failures++;
    printf("EXPECT %s: ", ok ? "ok" : "FAIL");
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
    printf("\n");
}

static int finish(void) {
    printf("RESULT %s %s (%d expectations, %d failed)\n", g_failures ? "FAIL" : "PASS", g_scenario, g_expectations, g_failures);
    fflush(stdout);
    return g_failures ? 1 : 0;
}

/* A call the rest of the scenario depends on: stop the scenario if it did not succeed. */
static void need(int ok, const char *what) {
    if (ok) return;
    expect(0, "%s (needed to go on: scenario stopped)", what);
    exit(finish());
}

/* --- argument parsing -------------------------------------------------------------------------- */
static int parse_vrs(const char *s, VR *out) {
    int n = 0;
    if (!s || strcmp(s, "-") == 0) return 0;
    char *copy = strdup(s), *save = NULL;
    for (char *tok = strtok_r(copy, ",", &save); tok && n < MAX_VARS; tok = strtok_r(NULL, ",", &save))
        out[n++] = (VR)strtoul(tok, NULL, 10);
    free(copy);
    return n;
}

static int parse_values(const char *s, double *out) {
    int n = 0;
    if (!s || strcmp(s, "-") == 0) return 0;
    char *copy = strdup(s), *save = NULL;
    for (char *tok = strtok_r(copy, ",", &save); tok && n < MAX_VARS; tok = strtok_r(NULL, ",", &save))
        out[n++] = strtod(tok, NULL);
    free(copy);
    return n;
}

static int parse_params(const char *s, VR *vr, double *val) {
    int n = 0;
    if (!s || strcmp(s, "-") == 0) return 0;
    char *copy = strdup(s), *save = NULL;
    for (char *tok = strtok_r(copy, ",", &save); tok && n < MAX_VARS; tok = strtok_r(NULL, ",", &save)) {
        char *eq = strchr(tok, '=');
        if (!eq) { free(copy); return -1; }
        *eq = '\0';
        vr[n] = (VR)strtoul(tok, NULL, 10);
        val[n++] = strtod(eq + 1, NULL);
    }
    free(copy);
    return n;
}

#define SYM(field, name)                                                               \
    do {                                                                               \
        *(void **)(&f->api.field) = dlsym(f->lib, name);                               \
        if (!f->api.field) { printf("LOAD missing function %s in %s\n", name, so); missing++; } \
    } while (0)

static int load_fmu(Fmu *f) {
    char so[PATH_MAX + 128];
    int missing = 0;
    if (!realpath(f->dir, f->abs_dir)) { printf("LOAD cannot resolve folder %s\n", f->dir); return -1; }
    snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", f->abs_dir, f->model);
    f->lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { printf("LOAD cannot load %s: %s\n", so, dlerror()); return -1; }
    SYM(get_types_platform, "fmi2GetTypesPlatform"); SYM(get_version, "fmi2GetVersion");
    SYM(set_debug_logging, "fmi2SetDebugLogging"); SYM(instantiate, "fmi2Instantiate");
    SYM(free_instance, "fmi2FreeInstance"); SYM(setup, "fmi2SetupExperiment");
    SYM(enter_init, "fmi2EnterInitializationMode"); SYM(exit_init, "fmi2ExitInitializationMode");
    SYM(terminate, "fmi2Terminate"); SYM(reset, "fmi2Reset"); SYM(get_real, "fmi2GetReal");
    SYM(set_real, "fmi2SetReal"); SYM(do_step, "fmi2DoStep"); SYM(get_state, "fmi2GetFMUstate");
    SYM(set_state, "fmi2SetFMUstate"); SYM(free_state, "fmi2FreeFMUstate");
    SYM(state_size, "fmi2SerializedFMUstateSize"); SYM(serialize, "fmi2SerializeFMUstate");
    SYM(deserialize, "fmi2DeSerializeFMUstate");
    printf("LOAD %s: %s\n", so, missing ? "functions missing" : "ok");
    return missing ? -1 : 0;
}

/* --- resource URIs ------------------------------------------------------------------------------ */
enum UriForm { URI_TRIPLE_SLASH, URI_SINGLE_SLASH, URI_LOCALHOST, URI_LOWER_HEX, URI_ALL_ENCODED, URI_TRAILING_SLASH, URI_FORMS };
static const char *const URI_FORM_NAMES[URI_FORMS] = {
    "file:///<percent-encoded>", "file:/<percent-encoded>", "file://localhost/<percent-encoded>",
    "file:///<lower-case hex escapes>", "file:///<every byte but '/' escaped>", "file:///<percent-encoded>/ (trailing slash)"};

static void make_uri(const Fmu *f, enum UriForm form, char *out, size_t size) {
    char path[PATH_MAX + 16];
    snprintf(path, sizeof path, "%s/resources", f->abs_dir);
    const char *prefix = form == URI_SINGLE_SLASH ? "file:" : form == URI_LOCALHOST ? "file://localhost" : "file://";
    size_t k = (size_t)snprintf(out, size, "%s", prefix);
    const char *hex = form == URI_LOWER_HEX ? "0123456789abcdef" : "0123456789ABCDEF";
    for (const unsigned char *p = (const unsigned char *)path; *p && k + 4 < size; p++) {
        int unreserved = (*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') ||
                         strchr("-._~", *p) != NULL;
        if (*p == '/' || (unreserved && form != URI_ALL_ENCODED)) {
            out[k++] = (char)*p;
        } else {
            out[k++] = '%'; out[k++] = hex[*p >> 4]; out[k++] = hex[*p & 15];
        }
    }
    if (form == URI_TRAILING_SLASH && k + 1 < size) out[k++] = '/';
    out[k] = '\0';
}

/* --- traced FMI calls ---------------------------------------------------------------------------- */
static Callbacks g_callbacks = {logger, calloc, free, NULL, NULL};

static Comp call_instantiate(Fmu *f, const char *label, int type, const char *guid, const char *uri, const Callbacks *cb) {
    Comp c = f->api.instantiate(label, type, guid, uri, cb, 0, 1);
    printf("CALL %s fmi2Instantiate(type=%d, guid=%s, resources=%s) -> %s\n", label, type, guid ? guid : "NULL",
           uri ? uri : "NULL", c ? "instance" : "NULL");
    return c;
}

static int call_setup(Inst *x, int stop_defined, double stop) {
    int s = x->fmu->api.setup(x->c, 0, 0.0, 0.0, stop_defined, stop);
    printf("CALL %s fmi2SetupExperiment(start=0, stopDefined=%d, stop=%.17g) -> %s\n", x->label, stop_defined, stop, status_name(s));
    return s;
}

#define TRACED0(fn, field, fmi_name)                                                    \
    static int fn(Inst *x) {                                                            \
        int s = x->fmu->api.field(x->c);                                                \
        printf("CALL %s %s() -> %s\n", x->label, fmi_name, status_name(s));              \
        return s;                                                                       \
    }
TRACED0(call_enter_init, enter_init, "fmi2EnterInitializationMode")
TRACED0(call_exit_init, exit_init, "fmi2ExitInitializationMode")
TRACED0(call_terminate, terminate, "fmi2Terminate")
TRACED0(call_reset, reset, "fmi2Reset")

static int call_set_inputs(Inst *x) {
    if (!x->fmu->nin) return OK;
    int s = x->fmu->api.set_real(x->c, x->fmu->in, (size_t)x->fmu->nin, x->fmu->in_val);
    printf("CALL %s fmi2SetReal(%d inputs) -> %s\n", x->label, x->fmu->nin, status_name(s));
    return s;
}

static int call_get_outputs(Inst *x, double *y) {
    int s = x->fmu->api.get_real(x->c, x->fmu->out, (size_t)x->fmu->nout, y);
    printf("CALL %s fmi2GetReal(%d outputs) -> %s\n", x->label, x->fmu->nout, status_name(s));
    return s;
}

static int call_do_step(Inst *x, double t, double h) {
    int s = x->fmu->api.do_step(x->c, t, h, 1);
    printf("CALL %s fmi2DoStep(t=%.17g, h=%.17g) -> %s\n", x->label, t, h, status_name(s));
    return s;
}

static int call_get_state(Inst *x, FmuState *state, const char *what) {
    FmuState before = state ? *state : NULL;
    int s = x->fmu->api.get_state(x->c, state);
    printf("CALL %s fmi2GetFMUstate(%s, in=%p) -> %s, out=%p\n", x->label, what, before, status_name(s), state ? *state : NULL);
    return s;
}

static int call_set_state(Inst *x, FmuState state, const char *what) {
    int s = x->fmu->api.set_state(x->c, state);
    printf("CALL %s fmi2SetFMUstate(%s=%p) -> %s\n", x->label, what, state, status_name(s));
    return s;
}

static int call_free_state(Inst *x, FmuState *state, const char *what) {
    FmuState before = state ? *state : NULL;
    int s = x->fmu->api.free_state(x->c, state);
    printf("CALL %s fmi2FreeFMUstate(%s=%p) -> %s, after=%p\n", x->label, what, before, status_name(s), state ? *state : NULL);
    return s;
}

static int call_state_size(Inst *x, FmuState state, size_t *size, const char *what) {
    int s = x->fmu->api.state_size(x->c, state, size);
    printf("CALL %s fmi2SerializedFMUstateSize(%s=%p) -> %s, size=%zu\n", x->label, what, state, status_name(s), size ? *size : 0);
    return s;
}

static int call_serialize(Inst *x, FmuState state, char *buf, size_t size, const char *what) {
    int s = x->fmu->api.serialize(x->c, state, buf, size);
    printf("CALL %s fmi2SerializeFMUstate(%s=%p, size=%zu) -> %s\n", x->label, what, state, size, status_name(s));
    return s;
}

static int call_deserialize(Inst *x, const char *buf, size_t size, FmuState *state, const char *what) {
    int s = x->fmu->api.deserialize(x->c, buf, size, state);
    printf("CALL %s fmi2DeSerializeFMUstate(%s, size=%zu) -> %s, out=%p\n", x->label, what, size, status_name(s), state ? *state : NULL);
    return s;
}

/* A call that must be refused: exactly fmi2Error (not Fatal, not OK) with a logged message. */
#define REFUSED(call, ...)                                                                        \
    do {                                                                                          \
        long logs_before_ = g_log_count;                                                          \
        int st_ = (call);                                                                         \
        char what_[512];                                                                          \
        snprintf(what_, sizeof what_, __VA_ARGS__);                                               \
        expect(st_ == ERROR, "%s -> fmi2Error (got %s)", what_, status_name(st_));                \
        expect(g_log_count > logs_before_, "%s: the FMU logged why", what_);                      \
    } while (0)

/* --- instance helpers -------------------------------------------------------------------------- */
static void open_instance_with_uri(Inst *x, Fmu *f, const char *label, const char *uri, int stop_defined, double stop) {
    memset(x, 0, sizeof *x);
    x->fmu = f;
    snprintf(x->label, sizeof x->label, "%s", label);
    x->c = call_instantiate(f, x->label, 1 /* fmi2CoSimulation */, f->guid, uri, &g_callbacks);
    need(x->c != NULL, "fmi2Instantiate returns an instance");
    need(call_setup(x, stop_defined, stop) == OK, "fmi2SetupExperiment succeeds");
    if (f->npar) {
        int s = f->api.set_real(x->c, f->par, (size_t)f->npar, f->par_val);
        printf("CALL %s fmi2SetReal(%d parameters) -> %s\n", x->label, f->npar, status_name(s));
        need(s == OK, "setting the parameters succeeds");
    }
    need(call_enter_init(x) == OK, "fmi2EnterInitializationMode succeeds");
    need(call_set_inputs(x) == OK, "setting the inputs in initialization mode succeeds");
    need(call_exit_init(x) == OK, "fmi2ExitInitializationMode succeeds");
    x->t = 0.0;
}

static void open_instance(Inst *x, Fmu *f, const char *label) {
    char uri[4 * PATH_MAX];
    make_uri(f, URI_TRIPLE_SLASH, uri, sizeof uri);
    open_instance_with_uri(x, f, label, uri, 0, 0.0);
}

static void close_instance(Inst *x) {
    need(call_terminate(x) == OK, "fmi2Terminate succeeds");
    x->fmu->api.free_instance(x->c);
    printf("CALL %s fmi2FreeInstance() -> (void)\n", x->label);
    x->c = NULL;
}

/* One regular step: inputs, doStep(t, dt), outputs into y (may be NULL). */
static void step(Inst *x, double *y) {
    double scratch[MAX_VARS];
    need(call_set_inputs(x) == OK, "setting the inputs succeeds");
    need(call_do_step(x, x->t, x->fmu->dt) == OK, "a regular fmi2DoStep succeeds");
    x->t += x->fmu->dt;
    x->steps_done++;
    need(call_get_outputs(x, y ? y : scratch) == OK, "reading the outputs succeeds");
}

static void steps(Inst *x, int n) {
    for (int i = 0; i < n; i++) step(x, NULL);
}

static int same(const double *a, const double *b, int n) { return memcmp(a, b, sizeof(double) * (size_t)n) == 0; }

/* After a refused call: the instance must be exactly where `saved` (taken at t_saved) left
   it. Step on from the current state, then from the saved one; both must agree to the bit.
   Leaves the instance back at the saved state. */
static void check_unchanged(Inst *x, FmuState saved, double t_saved, const char *after) {
    double y_now[MAX_VARS], y_ref[MAX_VARS];
    int nout = x->fmu->nout;
    step(x, y_now);
    need(call_set_state(x, saved, "saved") == OK, "restoring the saved state succeeds");
    x->t = t_saved;
    step(x, y_ref);
    expect(same(y_now, y_ref, nout), "after %s the instance is unchanged and steps as before (bit-identical outputs)", after);
    need(call_set_state(x, saved, "saved") == OK, "restoring the saved state succeeds");
    x->t = t_saved;
}

static char *serialize_state(Inst *x, FmuState state, size_t *size) {
    need(call_state_size(x, state, size, "state") == OK, "fmi2SerializedFMUstateSize succeeds");
    need(*size > 0 && *size < ((size_t)1 << 30), "the serialized size is plausible (0 < size < 1 GiB)");
    char *buf = malloc(*size);
    need(buf != NULL, "the host can allocate the buffer");
    need(call_serialize(x, state, buf, *size, "state") == OK, "fmi2SerializeFMUstate succeeds");
    return buf;
}

static void unload(Fmu *f) {
    if (f->lib) {
        int r = dlclose(f->lib);
        printf("CALL dlclose(%s) -> %d\n", f->model, r);
        f->lib = NULL;
    }
}

/* --- scenarios --------------------------------------------------------------------------------- */
typedef struct {
    Fmu *a, *b;
    int steps;
} Ctx;

static void sc_normal(Ctx *ctx) {
    Inst x;
    double y1[MAX_VARS], y2[MAX_VARS], y3[MAX_VARS], y4[MAX_VARS], y5[MAX_VARS];
    const char *platform = ctx->a->api.get_types_platform(), *version = ctx->a->api.get_version();
    expect(platform && strcmp(platform, "default") == 0, "fmi2GetTypesPlatform is \"default\" (got %s)", platform ? platform : "NULL");
    expect(version && strcmp(version, "2.0") == 0, "fmi2GetVersion is \"2.0\" (got %s)", version ? version : "NULL");
    open_instance(&x, ctx->a, "normal");
    for (int n = 0; n < ctx->steps; n++) {
        step(&x, y1);
        printf("ROW %.17g", x.t);
        for (int i = 0; i < ctx->a->nout; i++) printf(",%.17g", y1[i]);
        printf("\n");
    }
    FmuState s = NULL, s2 = NULL;
    double t_s = x.t;
    need(call_get_state(&x, &s, "new") == OK && s != NULL, "fmi2GetFMUstate returns a state");
    step(&x, y1);
    need(call_set_state(&x, s, "s") == OK, "fmi2SetFMUstate succeeds");
    x.t = t_s;
    step(&x, y2);
    expect(same(y1, y2, ctx->a->nout), "a step repeated after fmi2SetFMUstate is bit-identical");
    /* Reusing a handle: *state non-NULL on entry updates that state to the current point. */
    double t_s_new = x.t;
    need(call_get_state(&x, &s, "reuse") == OK && s != NULL, "fmi2GetFMUstate updates a state given back to it");
    step(&x, y3);
    need(call_set_state(&x, s, "s") == OK, "fmi2SetFMUstate succeeds");
    x.t = t_s_new;
    step(&x, y4);
    expect(same(y3, y4, ctx->a->nout), "a step repeated after restoring the updated state is bit-identical");
    size_t size = 0;
    char *buf = serialize_state(&x, s, &size);
    need(call_deserialize(&x, buf, size, &s2, "bytes of s") == OK && s2 != NULL, "fmi2DeSerializeFMUstate succeeds");
    free(buf);
    need(call_set_state(&x, s2, "deserialized") == OK, "setting the deserialized state succeeds");
    x.t = t_s_new;
    step(&x, y5);
    expect(same(y3, y5, ctx->a->nout), "a step from the deserialized state is bit-identical");
    need(call_free_state(&x, &s2, "deserialized") == OK, "fmi2FreeFMUstate succeeds");
    expect(s2 == NULL, "fmi2FreeFMUstate sets the handle to NULL");
    need(call_free_state(&x, &s, "s") == OK, "fmi2FreeFMUstate succeeds");
    expect(s == NULL, "fmi2FreeFMUstate sets the handle to NULL");
    close_instance(&x);
}

static void sc_uri_forms(Ctx *ctx) {
    double first[MAX_VARS], y[MAX_VARS];
    char uri[4 * PATH_MAX];
    for (int form = 0; form < URI_FORMS; form++) {
        Inst x;
        char label[32];
        snprintf(label, sizeof label, "uri%d", form);
        make_uri(ctx->a, (enum UriForm)form, uri, sizeof uri);
        printf("URI %s: %s\n", URI_FORM_NAMES[form], uri);
        open_instance_with_uri(&x, ctx->a, label, uri, 0, 0.0);
        steps(&x, ctx->steps > 1 ? ctx->steps - 1 : 0);
        step(&x, y);
        if (form == 0) memcpy(first, y, sizeof y);
        else expect(same(first, y, ctx->a->nout), "%s gives the same outputs as %s", URI_FORM_NAMES[form], URI_FORM_NAMES[0]);
        close_instance(&x);
    }
    expect(1, "every resource URI form instantiated and stepped");
}

static void sc_set_after_free(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL, s = NULL, other = NULL;
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    need(call_get_state(&x, &s, "s") == OK, "fmi2GetFMUstate succeeds");
    FmuState stale = s;
    need(call_free_state(&x, &s, "s") == OK, "fmi2FreeFMUstate succeeds");
    expect(s == NULL, "fmi2FreeFMUstate sets the handle to NULL");
    REFUSED(call_set_state(&x, stale, "freed"), "fmi2SetFMUstate with a freed state");
    check_unchanged(&x, saved, x.t, "fmi2SetFMUstate(freed)");
    /* A new state may land in the freed one's memory: the stale handle must still be refused. */
    need(call_get_state(&x, &other, "other") == OK, "fmi2GetFMUstate succeeds");
    REFUSED(call_set_state(&x, stale, "freed"), "fmi2SetFMUstate with a freed state after another state was taken");
    check_unchanged(&x, saved, x.t, "fmi2SetFMUstate(freed) with a new state alive");
    need(call_free_state(&x, &other, "other") == OK, "fmi2FreeFMUstate succeeds");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_double_free(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL, s = NULL, fresh = NULL;
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    need(call_get_state(&x, &s, "s") == OK, "fmi2GetFMUstate succeeds");
    FmuState copy = s;
    need(call_free_state(&x, &s, "s") == OK, "fmi2FreeFMUstate succeeds");
    expect(s == NULL, "fmi2FreeFMUstate sets the handle to NULL");
    expect(call_free_state(&x, &s, "s (now NULL)") == OK, "a second fmi2FreeFMUstate through the same (NULL) handle is ignored");
    REFUSED(call_free_state(&x, &copy, "stale copy"), "fmi2FreeFMUstate with a stale copy of a freed handle");
    expect(copy != NULL, "a refused fmi2FreeFMUstate leaves the caller's pointer alone");
    check_unchanged(&x, saved, x.t, "freeing a stale copy");
    need(call_get_state(&x, &fresh, "fresh") == OK, "fmi2GetFMUstate succeeds");
    REFUSED(call_free_state(&x, &copy, "stale copy"), "fmi2FreeFMUstate with a stale copy while a new state is alive");
    expect(call_set_state(&x, fresh, "fresh") == OK, "the new state is intact after the refused free");
    check_unchanged(&x, saved, x.t, "freeing a stale copy twice");
    need(call_free_state(&x, &fresh, "fresh") == OK, "fmi2FreeFMUstate succeeds");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_foreign_state(Ctx *ctx) {
    Inst a, sibling, b;
    FmuState saved = NULL, s_sibling = NULL, s_b = NULL;
    char canary[4096];
    need(ctx->b != NULL, "foreign-state needs a second --fmu");
    open_instance(&a, ctx->a, "A");
    open_instance(&sibling, ctx->a, "A2");
    open_instance(&b, ctx->b, "B");
    steps(&a, ctx->steps);
    steps(&sibling, ctx->steps);
    steps(&b, ctx->steps);
    need(call_get_state(&a, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    need(call_get_state(&sibling, &s_sibling, "A2's") == OK, "fmi2GetFMUstate succeeds");
    need(call_get_state(&b, &s_b, "B's") == OK, "fmi2GetFMUstate succeeds");
    REFUSED(call_set_state(&a, s_b, "B's"), "fmi2SetFMUstate with a state of FMU B");
    check_unchanged(&a, saved, a.t, "fmi2SetFMUstate(B's state)");
    REFUSED(call_set_state(&a, s_sibling, "A2's"), "fmi2SetFMUstate with a state of another instance of the same FMU");
    check_unchanged(&a, saved, a.t, "fmi2SetFMUstate(A2's state)");
    size_t size = 0;
    REFUSED(call_state_size(&a, s_b, &size, "B's"), "fmi2SerializedFMUstateSize with a state of FMU B");
    memset(canary, 0xA5, sizeof canary);
    REFUSED(call_serialize(&a, s_b, canary, sizeof canary, "B's"), "fmi2SerializeFMUstate with a state of FMU B");
    int untouched = 1;
    for (size_t i = 0; i < sizeof canary; i++) untouched &= (unsigned char)canary[i] == 0xA5;
    expect(untouched, "a refused fmi2SerializeFMUstate writes nothing into the buffer");
    FmuState copy_b = s_b;
    REFUSED(call_free_state(&a, &s_b, "B's"), "fmi2FreeFMUstate with a state of FMU B");
    expect(s_b == copy_b, "a refused fmi2FreeFMUstate leaves the caller's pointer alone");
    check_unchanged(&a, saved, a.t, "fmi2FreeFMUstate(B's state)");
    expect(call_set_state(&b, s_b, "B's") == OK, "B's state still works in B");
    expect(call_free_state(&b, &s_b, "B's") == OK, "B frees its own state");
    expect(call_free_state(&sibling, &s_sibling, "A2's") == OK, "A2 frees its own state");
    need(call_free_state(&a, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&b);
    close_instance(&sibling);
    close_instance(&a);
}

static void sc_null_state(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL, null_state = NULL, out = NULL;
    size_t size = 0;
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    char *good = serialize_state(&x, saved, &size);
    REFUSED(call_set_state(&x, NULL, "NULL"), "fmi2SetFMUstate(NULL)");
    REFUSED(call_get_state(&x, NULL, "FMUstate* = NULL"), "fmi2GetFMUstate with a NULL FMUstate pointer");
    REFUSED(call_free_state(&x, NULL, "FMUstate* = NULL"), "fmi2FreeFMUstate with a NULL FMUstate pointer");
    expect(call_free_state(&x, &null_state, "NULL") == OK, "fmi2FreeFMUstate of a NULL state is ignored (fmi2OK)");
    REFUSED(call_state_size(&x, NULL, &size, "NULL"), "fmi2SerializedFMUstateSize(NULL state)");
    REFUSED(call_state_size(&x, saved, NULL, "saved, size* = NULL"), "fmi2SerializedFMUstateSize with a NULL size pointer");
    char *buf = malloc(size);
    need(buf != NULL, "the host can allocate a buffer");
    REFUSED(call_serialize(&x, NULL, buf, size, "NULL"), "fmi2SerializeFMUstate(NULL state)");
    REFUSED(call_serialize(&x, saved, NULL, size, "saved, bytes = NULL"), "fmi2SerializeFMUstate into a NULL buffer");
    REFUSED(call_deserialize(&x, NULL, size, &out, "bytes = NULL"), "fmi2DeSerializeFMUstate from NULL bytes");
    expect(out == NULL, "a refused fmi2DeSerializeFMUstate hands out no state");
    REFUSED(call_deserialize(&x, good, size, NULL, "good bytes, FMUstate* = NULL"),
            "fmi2DeSerializeFMUstate with a NULL FMUstate pointer");
    check_unchanged(&x, saved, x.t, "the NULL-state calls");
    free(buf);
    free(good);
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_serialize_big_buffer(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL, restored = NULL;
    size_t size = 0;
    const size_t extra = 256;
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    need(call_state_size(&x, saved, &size, "saved") == OK && size > 0 && size < ((size_t)1 << 30), "a plausible serialized size");
    unsigned char *big = malloc(size + extra), *small = malloc(size);
    need(big && small, "the host can allocate the buffers");
    memset(big, 0xA5, size + extra);
    need(call_serialize(&x, saved, (char *)big, size + extra, "saved") == OK, "serializing into a larger buffer succeeds");
    size_t touched = 0;
    for (size_t i = size; i < size + extra; i++) touched += big[i] != 0xA5;
    expect(touched == 0, "serializing into a buffer of %zu + %zu bytes writes only the %zu needed (%zu canary bytes changed)", size,
           extra, size, touched);
    need(call_deserialize(&x, (const char *)big, size, &restored, "bytes from the larger buffer") == OK, "they deserialize");
    need(call_set_state(&x, restored, "restored") == OK, "and set");
    check_unchanged(&x, saved, x.t, "a round trip through the larger buffer");
    memset(small, 0x5A, size);
    REFUSED(call_serialize(&x, saved, (char *)small, size - 1, "saved"), "fmi2SerializeFMUstate into a buffer one byte too small");
    touched = 0;
    for (size_t i = 0; i < size; i++) touched += small[i] != 0x5A;
    expect(touched == 0, "a refused fmi2SerializeFMUstate writes nothing (%zu bytes changed)", touched);
    REFUSED(call_serialize(&x, saved, (char *)small, 0, "saved"), "fmi2SerializeFMUstate into a buffer of 0 bytes");
    check_unchanged(&x, saved, x.t, "the too-small buffers");
    free(big);
    free(small);
    need(call_free_state(&x, &restored, "restored") == OK, "fmi2FreeFMUstate succeeds");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void try_bad_bytes(Inst *x, FmuState saved, const unsigned char *bytes, size_t size, const char *what) {
    FmuState out = NULL;
    REFUSED(call_deserialize(x, (const char *)bytes, size, &out, what), "fmi2DeSerializeFMUstate of %s", what);
    expect(out == NULL, "refusing %s hands out no state", what);
    if (out) call_free_state(x, &out, "unexpected");
    check_unchanged(x, saved, x->t, what);
}

static void sc_bad_bytes(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL, good_state = NULL;
    size_t size = 0;
    char what[128];
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    unsigned char *good = (unsigned char *)serialize_state(&x, saved, &size);
    unsigned char *bad = malloc(size + 1);
    need(bad != NULL, "the host can allocate a buffer");
    try_bad_bytes(&x, saved, good, 0, "empty bytes");
    try_bad_bytes(&x, saved, good, 1, "the first byte only");
    try_bad_bytes(&x, saved, good, size / 2, "the first half");
    try_bad_bytes(&x, saved, good, size - 1, "all but the last byte");
    memcpy(bad, good, size);
    bad[size] = 0;
    try_bad_bytes(&x, saved, bad, size + 1, "the bytes plus one trailing byte");
    memset(bad, 0, size);
    try_bad_bytes(&x, saved, bad, size, "zeros");
    uint64_t lcg = 0x9E3779B97F4A7C15u;
    for (size_t i = 0; i < size; i++) { lcg = lcg * 6364136223846793005u + 1442695040888963407u; bad[i] = (unsigned char)(lcg >> 56); }
    try_bad_bytes(&x, saved, bad, size, "random bytes");
    /* One byte flipped, at 34 positions spread over the whole state. */
    size_t last = (size_t)-1;
    for (int k = 0; k <= 33; k++) {
        size_t pos = (size - 1) * (size_t)k / 33;
        if (pos == last) continue;
        last = pos;
        memcpy(bad, good, size);
        bad[pos] ^= 0x01;
        snprintf(what, sizeof what, "the bytes with byte %zu of %zu flipped", pos, size);
        try_bad_bytes(&x, saved, bad, size, what);
    }
    if (ctx->b) {
        Inst other;
        FmuState s_other = NULL;
        size_t other_size = 0;
        open_instance(&other, ctx->b, "B");
        steps(&other, ctx->steps);
        need(call_get_state(&other, &s_other, "B's") == OK, "fmi2GetFMUstate succeeds");
        unsigned char *foreign = (unsigned char *)serialize_state(&other, s_other, &other_size);
        try_bad_bytes(&x, saved, foreign, other_size, "bytes serialized by FMU B");
        free(foreign);
        need(call_free_state(&other, &s_other, "B's") == OK, "fmi2FreeFMUstate succeeds");
        close_instance(&other);
    }
    expect(call_deserialize(&x, (const char *)good, size, &good_state, "the good bytes") == OK,
           "the good bytes still deserialize after all that");
    if (good_state) {
        need(call_set_state(&x, good_state, "good") == OK, "and set");
        check_unchanged(&x, saved, x.t, "the good bytes");
        call_free_state(&x, &good_state, "good");
    }
    free(good);
    free(bad);
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_freeinstance_null(Ctx *ctx) {
    Inst x;
    ctx->a->api.free_instance(NULL);
    printf("CALL - fmi2FreeInstance(NULL) -> (void)\n");
    expect(1, "fmi2FreeInstance(NULL) returned");
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    ctx->a->api.free_instance(NULL);
    printf("CALL - fmi2FreeInstance(NULL) -> (void)\n");
    steps(&x, 1);
    expect(1, "a live instance steps on after fmi2FreeInstance(NULL)");
    close_instance(&x);
}

static void sc_comm_point_jump(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL, s1 = NULL;
    double dt = ctx->a->dt;
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    double t = x.t;
    need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
    REFUSED(call_do_step(&x, t + dt, dt), "fmi2DoStep skipping one communication point (t + dt)");
    check_unchanged(&x, saved, t, "a forward jump");
    REFUSED(call_do_step(&x, t - dt, dt), "fmi2DoStep going back one step without fmi2SetFMUstate");
    check_unchanged(&x, saved, t, "a backward jump");
    REFUSED(call_do_step(&x, t + 0.5 * dt, dt), "fmi2DoStep from half a step ahead");
    check_unchanged(&x, saved, t, "a half-step jump");
    /* After fmi2SetFMUstate the FMU's time is the state's: stepping from there is right. */
    step(&x, NULL);
    double t1 = x.t;
    need(call_get_state(&x, &s1, "s1") == OK, "fmi2GetFMUstate succeeds");
    steps(&x, 2);
    need(call_set_state(&x, s1, "s1") == OK, "fmi2SetFMUstate succeeds");
    REFUSED(call_do_step(&x, t1 + 2 * dt, dt), "fmi2DoStep from the pre-restore time right after fmi2SetFMUstate");
    expect(call_do_step(&x, t1, dt) == OK, "fmi2DoStep from the restored state's time after fmi2SetFMUstate");
    x.t = t1 + dt;
    steps(&x, 1);
    need(call_free_state(&x, &s1, "s1") == OK, "fmi2FreeFMUstate succeeds");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_h_nan(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL;
    const double bad[] = {NAN, INFINITY, -INFINITY, 0.0, -ctx->a->dt};
    const char *names[] = {"NaN", "+inf", "-inf", "0", "-dt"};
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    for (int i = 0; i < 5; i++) {
        need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
        REFUSED(call_do_step(&x, x.t, bad[i]), "fmi2DoStep with h = %s", names[i]);
        check_unchanged(&x, saved, x.t, names[i]);
    }
    REFUSED(call_do_step(&x, NAN, ctx->a->dt), "fmi2DoStep with currentCommunicationPoint = NaN");
    check_unchanged(&x, saved, x.t, "t = NaN");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_h_wrong(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL;
    double dt = ctx->a->dt;
    const double bad[] = {2 * dt, 0.5 * dt, dt * (1 + 1e-6), dt * (1 - 1e-6)};
    const char *names[] = {"2 dt", "dt / 2", "dt (1 + 1e-6)", "dt (1 - 1e-6)"};
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    for (int i = 0; i < 4; i++) {
        need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
        REFUSED(call_do_step(&x, x.t, bad[i]), "fmi2DoStep with h = %s", names[i]);
        check_unchanged(&x, saved, x.t, names[i]);
    }
    /* A master's own round-off (fmpy steps by t0 + (n+1) dt - (t0 + n dt)) is not a wrong h. */
    need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
    expect(call_do_step(&x, x.t, dt * (1 + 1e-12)) == OK, "fmi2DoStep with h = dt (1 + 1e-12), round-off, is accepted");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_after_terminate(Ctx *ctx) {
    Inst x;
    double y_last[MAX_VARS], y[MAX_VARS];
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps > 0 ? ctx->steps - 1 : 0);
    step(&x, y_last);
    need(call_terminate(&x) == OK, "fmi2Terminate succeeds");
    REFUSED(call_do_step(&x, x.t, ctx->a->dt), "fmi2DoStep after fmi2Terminate");
    if (ctx->a->nin) REFUSED(call_set_inputs(&x), "fmi2SetReal of the inputs after fmi2Terminate");
    REFUSED(call_terminate(&x), "a second fmi2Terminate");
    REFUSED(call_setup(&x, 0, 0.0), "fmi2SetupExperiment after fmi2Terminate");
    REFUSED(call_enter_init(&x), "fmi2EnterInitializationMode after fmi2Terminate");
    REFUSED(call_exit_init(&x), "fmi2ExitInitializationMode after fmi2Terminate");
    expect(call_get_outputs(&x, y) == OK, "fmi2GetReal is allowed after fmi2Terminate");
    expect(same(y, y_last, ctx->a->nout), "the outputs are still those of the last step");
    x.fmu->api.free_instance(x.c);
    printf("CALL %s fmi2FreeInstance() -> (void)\n", x.label);
}

static void sc_before_init(Ctx *ctx) {
    Inst x;
    char uri[4 * PATH_MAX];
    Fmu *f = ctx->a;
    memset(&x, 0, sizeof x);
    x.fmu = f;
    snprintf(x.label, sizeof x.label, "A");
    make_uri(f, URI_TRIPLE_SLASH, uri, sizeof uri);
    x.c = call_instantiate(f, x.label, 1, f->guid, uri, &g_callbacks);
    need(x.c != NULL, "fmi2Instantiate returns an instance");
    REFUSED(call_do_step(&x, 0.0, f->dt), "fmi2DoStep right after fmi2Instantiate");
    REFUSED(call_exit_init(&x), "fmi2ExitInitializationMode before fmi2EnterInitializationMode");
    REFUSED(call_terminate(&x), "fmi2Terminate before initialization");
    need(call_setup(&x, 0, 0.0) == OK, "fmi2SetupExperiment succeeds");
    need(call_enter_init(&x) == OK, "fmi2EnterInitializationMode succeeds");
    need(call_set_inputs(&x) == OK, "setting the inputs in initialization mode succeeds");
    REFUSED(call_do_step(&x, 0.0, f->dt), "fmi2DoStep in initialization mode");
    REFUSED(call_terminate(&x), "fmi2Terminate in initialization mode");
    need(call_exit_init(&x) == OK, "fmi2ExitInitializationMode succeeds");
    x.t = 0.0;
    steps(&x, ctx->steps > 0 ? ctx->steps : 1);
    expect(1, "the instance steps normally once initialized");
    close_instance(&x);
}

/* --- beyond the list: the rest of the state table and the pointer arguments -------------- */
static void sc_illegal_calls(Ctx *ctx) {
    Inst x;
    char uri[4 * PATH_MAX];
    double y[MAX_VARS];
    Fmu *f = ctx->a;
    memset(&x, 0, sizeof x);
    x.fmu = f;
    snprintf(x.label, sizeof x.label, "A");
    make_uri(f, URI_TRIPLE_SLASH, uri, sizeof uri);
    x.c = call_instantiate(f, x.label, 1, f->guid, uri, &g_callbacks);
    need(x.c != NULL, "fmi2Instantiate returns an instance");
    if (f->nout) REFUSED(call_get_outputs(&x, y), "fmi2GetReal in state 'instantiated'");
    need(call_setup(&x, 0, 0.0) == OK, "fmi2SetupExperiment succeeds");
    need(call_enter_init(&x) == OK, "fmi2EnterInitializationMode succeeds");
    REFUSED(call_setup(&x, 0, 0.0), "fmi2SetupExperiment in initialization mode");
    REFUSED(call_enter_init(&x), "a second fmi2EnterInitializationMode");
    need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
    need(call_exit_init(&x) == OK, "fmi2ExitInitializationMode succeeds");
    REFUSED(call_exit_init(&x), "a second fmi2ExitInitializationMode");
    REFUSED(call_enter_init(&x), "fmi2EnterInitializationMode while stepping");
    if (f->npar) {
        int s = f->api.set_real(x.c, f->par, 1, f->par_val);
        printf("CALL %s fmi2SetReal(parameter %u) -> %s\n", x.label, f->par[0], status_name(s));
        expect(s == ERROR, "fmi2SetReal of a fixed parameter after initialization -> fmi2Error (got %s)", status_name(s));
    }
    if (f->nout) {
        double v = 1.0;
        int s = f->api.set_real(x.c, f->out, 1, &v);
        printf("CALL %s fmi2SetReal(output %u) -> %s\n", x.label, f->out[0], status_name(s));
        expect(s == ERROR, "fmi2SetReal of an output -> fmi2Error (got %s)", status_name(s));
    }
    VR unknown = 0x7FFFFFF0u;
    double v = 0.0;
    int s = f->api.get_real(x.c, &unknown, 1, &v);
    printf("CALL %s fmi2GetReal(vr %u) -> %s\n", x.label, unknown, status_name(s));
    expect(s == ERROR, "fmi2GetReal of an unknown value reference -> fmi2Error (got %s)", status_name(s));
    steps(&x, ctx->steps > 0 ? ctx->steps : 1);
    close_instance(&x);
}

static void sc_null_args(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL;
    double y[MAX_VARS];
    Fmu *f = ctx->a;
    open_instance(&x, f, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    int s = f->api.get_real(x.c, NULL, 1, y);
    printf("CALL %s fmi2GetReal(vr=NULL, n=1) -> %s\n", x.label, status_name(s));
    expect(s == ERROR, "fmi2GetReal with a NULL value-reference array -> fmi2Error (got %s)", status_name(s));
    if (f->nout) {
        s = f->api.get_real(x.c, f->out, 1, NULL);
        printf("CALL %s fmi2GetReal(value=NULL, n=1) -> %s\n", x.label, status_name(s));
        expect(s == ERROR, "fmi2GetReal into a NULL value array -> fmi2Error (got %s)", status_name(s));
    }
    if (f->nin) {
        s = f->api.set_real(x.c, f->in, 1, NULL);
        printf("CALL %s fmi2SetReal(value=NULL, n=1) -> %s\n", x.label, status_name(s));
        expect(s == ERROR, "fmi2SetReal from a NULL value array -> fmi2Error (got %s)", status_name(s));
    }
    s = f->api.set_debug_logging(x.c, 1, 1, NULL);
    printf("CALL %s fmi2SetDebugLogging(categories=NULL, n=1) -> %s\n", x.label, status_name(s));
    expect(s == ERROR, "fmi2SetDebugLogging with a NULL category array -> fmi2Error (got %s)", status_name(s));
    /* A NULL component: no instance to log with, but no crash and no fmi2OK either. */
    s = f->api.do_step(NULL, x.t, f->dt, 1);
    printf("CALL - fmi2DoStep(component=NULL) -> %s\n", status_name(s));
    expect(s == ERROR, "fmi2DoStep on a NULL component -> fmi2Error (got %s)", status_name(s));
    s = f->api.set_state(NULL, saved);
    printf("CALL - fmi2SetFMUstate(component=NULL) -> %s\n", status_name(s));
    expect(s == ERROR, "fmi2SetFMUstate on a NULL component -> fmi2Error (got %s)", status_name(s));
    s = f->api.terminate(NULL);
    printf("CALL - fmi2Terminate(component=NULL) -> %s\n", status_name(s));
    expect(s == ERROR, "fmi2Terminate on a NULL component -> fmi2Error (got %s)", status_name(s));
    check_unchanged(&x, saved, x.t, "the NULL-argument calls");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_garbage_state(Ctx *ctx) {
    Inst x;
    FmuState saved = NULL;
    open_instance(&x, ctx->a, "A");
    steps(&x, ctx->steps);
    need(call_get_state(&x, &saved, "saved") == OK, "fmi2GetFMUstate succeeds");
    /* Handles the FMU never returned: an uninitialised variable, a pointer into the host. */
    static double host_memory[64];
    FmuState made_up[2] = {(FmuState)(uintptr_t)0x1000, (FmuState)host_memory};
    for (int i = 0; i < 2; i++) {
        FmuState in = made_up[i];
        REFUSED(call_set_state(&x, in, "made-up"), "fmi2SetFMUstate with a handle the FMU never returned");
        REFUSED(call_get_state(&x, &in, "made-up"), "fmi2GetFMUstate with a made-up non-NULL *FMUstate");
        REFUSED(call_free_state(&x, &in, "made-up"), "fmi2FreeFMUstate with a handle the FMU never returned");
    }
    check_unchanged(&x, saved, x.t, "the made-up handles");
    need(call_free_state(&x, &saved, "saved") == OK, "fmi2FreeFMUstate succeeds");
    close_instance(&x);
}

static void sc_failed_instantiate(Ctx *ctx) {
    Inst x;
    char uri[4 * PATH_MAX];
    Fmu *f = ctx->a;
    make_uri(f, URI_TRIPLE_SLASH, uri, sizeof uri);
    long logs = g_log_count;
    Comp c = call_instantiate(f, "wrong-guid", 1, "{00000000-0000-0000-0000-000000000000}", uri, &g_callbacks);
    expect(c == NULL, "fmi2Instantiate with a wrong GUID returns NULL");
    expect(g_log_count > logs, "and the FMU logged why");
    f->api.free_instance(c);
    printf("CALL - fmi2FreeInstance(result of the failed instantiate) -> (void)\n");
    c = call_instantiate(f, "model-exchange", 0 /* fmi2ModelExchange */, f->guid, uri, &g_callbacks);
    expect(c == NULL, "fmi2Instantiate as model exchange (a co-simulation-only FMU) returns NULL");
    f->api.free_instance(c);
    c = call_instantiate(f, "no-callbacks", 1, f->guid, uri, NULL);
    expect(c == NULL, "fmi2Instantiate without callback functions returns NULL");
    f->api.free_instance(c);
    printf("CALL - fmi2FreeInstance(NULL) -> (void)\n");
    open_instance(&x, f, "A");
    steps(&x, ctx->steps);
    expect(1, "a correct fmi2Instantiate works after the failed ones");
    close_instance(&x);
}

static void sc_freed_component(Ctx *ctx) {
    Inst live, gone;
    Fmu *f = ctx->a;
    open_instance(&live, f, "live");
    open_instance(&gone, f, "gone");
    steps(&live, ctx->steps);
    need(call_terminate(&gone) == OK, "fmi2Terminate succeeds");
    Comp stale = gone.c;
    f->api.free_instance(gone.c);
    printf("CALL gone fmi2FreeInstance() -> (void)\n");
    int s = f->api.do_step(stale, 0.0, f->dt, 1);
    printf("CALL gone fmi2DoStep(freed component) -> %s\n", status_name(s));
    expect(s == ERROR, "fmi2DoStep on a freed component -> fmi2Error (got %s)", status_name(s));
    f->api.free_instance(stale);
    printf("CALL gone fmi2FreeInstance(freed component) -> (void)\n");
    expect(1, "a second fmi2FreeInstance of the same component returned");
    steps(&live, 1);
    close_instance(&live);
}

static void sc_stop_time(Ctx *ctx) {
    Inst x;
    char uri[4 * PATH_MAX];
    double dt = ctx->a->dt;
    make_uri(ctx->a, URI_TRIPLE_SLASH, uri, sizeof uri);
    open_instance_with_uri(&x, ctx->a, "A", uri, 1, 2 * dt);
    steps(&x, 2);
    need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
    REFUSED(call_do_step(&x, x.t, dt), "fmi2DoStep past the stopTime given to fmi2SetupExperiment");
    close_instance(&x);
}

static void sc_reset(Ctx *ctx) {
    Inst x;
    double first[MAX_VARS], again[MAX_VARS];
    Fmu *f = ctx->a;
    open_instance(&x, f, "A");
    steps(&x, ctx->steps > 0 ? ctx->steps - 1 : 0);
    step(&x, first);
    need(call_terminate(&x) == OK, "fmi2Terminate succeeds");
    need(call_reset(&x) == OK, "fmi2Reset after fmi2Terminate succeeds");
    need(call_setup(&x, 0, 0.0) == OK, "fmi2SetupExperiment after fmi2Reset succeeds");
    if (f->npar) need(f->api.set_real(x.c, f->par, (size_t)f->npar, f->par_val) == OK, "setting the parameters succeeds");
    need(call_enter_init(&x) == OK, "fmi2EnterInitializationMode succeeds");
    need(call_set_inputs(&x) == OK, "setting the inputs succeeds");
    need(call_exit_init(&x) == OK, "fmi2ExitInitializationMode succeeds");
    x.t = 0.0;
    steps(&x, ctx->steps > 0 ? ctx->steps - 1 : 0);
    step(&x, again);
    expect(same(first, again, f->nout), "after fmi2Reset the same run gives bit-identical outputs");
    close_instance(&x);
}

typedef struct {
    const char *name;
    void (*run)(Ctx *);
} Scenario;

static const Scenario SCENARIOS[] = {
    {"normal", sc_normal}, {"uri-forms", sc_uri_forms}, {"set-after-free", sc_set_after_free},
    {"double-free", sc_double_free}, {"foreign-state", sc_foreign_state}, {"null-state", sc_null_state},
    {"serialize-big-buffer", sc_serialize_big_buffer}, {"bad-bytes", sc_bad_bytes},
    {"freeinstance-null", sc_freeinstance_null}, {"comm-point-jump", sc_comm_point_jump}, {"h-nan", sc_h_nan},
    {"h-wrong", sc_h_wrong}, {"after-terminate", sc_after_terminate}, {"before-init", sc_before_init},
    {"illegal-calls", sc_illegal_calls}, {"null-args", sc_null_args}, {"garbage-state", sc_garbage_state},
    {"failed-instantiate", sc_failed_instantiate}, {"freed-component", sc_freed_component},
    {"stop-time", sc_stop_time}, {"reset", sc_reset},
};
#define N_SCENARIOS (sizeof SCENARIOS / sizeof SCENARIOS[0])

static int parse_fmu(Fmu *f, char **argv) {
    memset(f, 0, sizeof *f);
    f->dir = argv[0]; f->model = argv[1]; f->guid = argv[2];
    f->dt = strtod(argv[3], NULL);
    f->nin = parse_vrs(argv[4], f->in);
    int nval = parse_values(argv[5], f->in_val);
    f->nout = parse_vrs(argv[6], f->out);
    f->npar = parse_params(argv[7], f->par, f->par_val);
    if (!(f->dt > 0.0) || nval != f->nin || f->npar < 0) {
        printf("usage error: bad --fmu arguments for %s (dt %s, %d inputs but %d values, params %s)\n", f->dir, argv[3], f->nin,
               nval, argv[7]);
        return -1;
    }
    return 0;
}

int main(int argc, char **argv) {
    static Fmu fmus[2];
    int n_fmus = 0;
    setvbuf(stdout, NULL, _IOLBF, 0); /* every line out before a crash could eat it */
    if (argc < 3) {
        printf("usage: %s SCENARIO STEPS --fmu DIR MODEL_ID GUID DT IN_VRS IN_VALUES OUT_VRS PARAMS [--fmu ...]\nscenarios:", argv[0]);
        for (size_t i = 0; i < N_SCENARIOS; i++) printf(" %s", SCENARIOS[i].name);
        printf("\n");
        return 2;
    }
    const Scenario *scenario = NULL;
    for (size_t i = 0; i < N_SCENARIOS; i++)
        if (strcmp(argv[1], SCENARIOS[i].name) == 0) scenario = &SCENARIOS[i];
    if (!scenario) { printf("usage error: unknown scenario %s\n", argv[1]); return 2; }
    g_scenario = scenario->name;
    int steps_before = atoi(argv[2]);
    for (int i = 3; i < argc; i += 9) {
        if (strcmp(argv[i], "--fmu") != 0 || i + 8 >= argc || n_fmus == 2) {
            printf("usage error: expected --fmu and 8 arguments at argument %d (at most two FMUs)\n", i);
            return 2;
        }
        if (parse_fmu(&fmus[n_fmus], argv + i + 1) != 0) return 2;
        n_fmus++;
    }
    if (n_fmus == 0) { printf("usage error: no --fmu given\n"); return 2; }
    for (int i = 0; i < n_fmus; i++)
        if (load_fmu(&fmus[i]) != 0) return 2;
    Ctx ctx = {&fmus[0], n_fmus > 1 ? &fmus[1] : NULL, steps_before};
    printf("SCENARIO %s: %d steps first, FMU A %s%s%s\n", scenario->name, steps_before, fmus[0].model, n_fmus > 1 ? ", FMU B " : "",
           n_fmus > 1 ? fmus[1].model : "");
    scenario->run(&ctx);
    for (int i = n_fmus - 1; i >= 0; i--) unload(&fmus[i]);
    return finish();
}
