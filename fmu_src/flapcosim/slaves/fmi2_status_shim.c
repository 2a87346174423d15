/* flapcosim FMI 2.0 co-simulation status shim.
 *
 * pythonfmu 0.7 cannot make a Python slave return fmi2Error: an exception becomes
 * fmi2Fatal, do_step() -> False becomes fmi2Discard, and the result of
 * exit_initialization_mode is ignored. This library sits in front of pythonfmu's
 * export library (renamed <modelIdentifier>_pythonfmu.so in the same folder) and
 * forwards every fmi2 call to it unchanged, except:
 *   - fmi2DoStep: fmi2Discard -> fmi2Error. Our slaves return False from do_step
 *     only after logging an error (they never discard for any other reason).
 *   - fmi2ExitInitializationMode: fmi2Error when the slave's Integer error flag
 *     (value reference read from resources/flapcosim_status.txt) is set.
 * The component pointer is the inner library's own; the shim keeps no per-instance
 * data, only the flag's value reference, which is the same for every instance of
 * the FMU this copy of the library belongs to.
 *
 * Build: gcc -shared -fPIC -O2 -I<fmi2 headers> fmi2_status_shim.c -o X.so -ldl -pthread
 */
#define _GNU_SOURCE
#include <ctype.h>
#include <dlfcn.h>
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define STATUS_FILE "flapcosim_status.txt"
#define FLAG_KEY "error_flag_vr"
#define INNER_SUFFIX "_pythonfmu.so"

/* One pointer per forwarded function, resolved from the inner library. */
#define SHIM_FUNCTIONS(X)                                                   \
    X(Instantiate) X(FreeInstance) X(SetDebugLogging) X(SetupExperiment)    \
    X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate)       \
    X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString)            \
    X(SetReal) X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate)      \
    X(SetFMUstate) X(FreeFMUstate) X(SerializedFMUstateSize)                \
    X(SerializeFMUstate) X(DeSerializeFMUstate) X(GetDirectionalDerivative) \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep)        \
    X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus)         \
    X(GetBooleanStatus) X(GetStringStatus)

static struct {
#define X(name) fmi2##name##TYPE *name;
    SHIM_FUNCTIONS(X)
#undef X
} inner;

static void *inner_handle;
static char load_error[1200];
static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static pthread_mutex_t flag_lock = PTHREAD_MUTEX_INITIALIZER;
static fmi2ValueReference error_flag_vr;
static int error_flag_known;

/* Load <this library's name without .so>_pythonfmu.so from this library's folder.
 * RTLD_LOCAL keeps its fmi2* symbols out of the global scope, where they would
 * clash with ours; RTLD_NOW reports missing symbols here, with a message. */
static void load_inner(void) {
    Dl_info info;
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "status shim: cannot find its own file (dladdr)");
        return;
    }
    const char *self = info.dli_fname;
    size_t n = strlen(self);
    if (n < 3 || strcmp(self + n - 3, ".so") != 0 || n + sizeof INNER_SUFFIX > 1024) {
        snprintf(load_error, sizeof load_error, "status shim: unexpected library name '%s'", self);
        return;
    }
    char path[1024];
    memcpy(path, self, n - 3);
    strcpy(path + n - 3, INNER_SUFFIX);
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
        snprintf(load_error, sizeof load_error, "status shim: cannot load %s: %s", path, dlerror());
        return;
    }
#define X(name)                                                                                 \
    inner.name = (fmi2##name##TYPE *)dlsym(handle, "fmi2" #name);                               \
    if (!inner.name) {                                                                          \
        snprintf(load_error, sizeof load_error, "status shim: %s lacks fmi2" #name, path);      \
        dlclose(handle);                                                                        \
        return;                                                                                 \
    }
    SHIM_FUNCTIONS(X)
#undef X
    inner_handle = handle;
}

/* Unload the inner library when the host unloads us, as it would have unloaded it. */
__attribute__((destructor)) static void unload_inner(void) {
    if (inner_handle) dlclose(inner_handle);
    inner_handle = NULL;
}

static int hex_value(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    c = tolower(c);
    return (c >= 'a' && c <= 'f') ? c - 'a' + 10 : -1;
}

/* Folder path of a file URI: file:///p, file://localhost/p and file:/p (seen in the
 * wild) give /p, percent-decoded. 0 on success. */
static int uri_to_path(const char *uri, char *out, size_t size) {
    const char *p;
    if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/') p = uri + 5;
    else return -1;
    size_t k = 0;
    for (; *p; ++p) {
        int c = (unsigned char)*p;
        if (c == '%') {
            int hi = hex_value((unsigned char)p[1]), lo = hi < 0 ? -1 : hex_value((unsigned char)p[2]);
            if (hi < 0 || lo < 0) return -1;
            c = hi * 16 + lo;
            p += 2;
        }
        if (c == 0 || k + 1 >= size) return -1;
        out[k++] = (char)c;
    }
    out[k] = '\0';
    return 0;
}

/* Read `error_flag_vr = N` from <resources>/flapcosim_status.txt ('#' starts a comment). */
static int read_flag_vr(const char *resources_uri, fmi2ValueReference *vr, char *why, size_t why_size) {
    char path[1100];
    if (!resources_uri || uri_to_path(resources_uri, path, 1000) != 0) {
        snprintf(why, why_size, "fmuResourceLocation '%s' is not a local file URI",
                 resources_uri ? resources_uri : "(null)");
        return -1;
    }
    size_t n = strlen(path);
    if (n > 0 && path[n - 1] == '/') path[--n] = '\0';
    strcat(path, "/" STATUS_FILE);
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(why, why_size, "cannot read %s: %s", path, strerror(errno));
        return -1;
    }
    char line[256];
    int found = -1;
    while (fgets(line, sizeof line, f)) {
        char *s = line;
        while (isspace((unsigned char)*s)) ++s;
        if (strncmp(s, FLAG_KEY, strlen(FLAG_KEY)) != 0) continue;
        s += strlen(FLAG_KEY);
        while (isspace((unsigned char)*s)) ++s;
        if (*s++ != '=') break;
        char *end;
        errno = 0;
        unsigned long value = strtoul(s, &end, 10);
        while (isspace((unsigned char)*end)) ++end;
        if (errno == 0 && end != s && (*end == '\0' || *end == '#') && value <= 0xFFFFFFFFul) {
            *vr = (fmi2ValueReference)value;
            found = 0;
        }
        break;
    }
    fclose(f);
    if (found != 0) snprintf(why, why_size, "%s has no valid line '" FLAG_KEY " = <value reference>'", path);
    return found;
}

static void shim_log(const fmi2CallbackFunctions *functions, fmi2String name, const char *message) {
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, name ? name : "", fmi2Error, "logStatusError",
                          "%s", message);
}

/* ------------------------------------------------------------------ answered here */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* ------------------------------------------------------------------ translated */
fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    pthread_once(&load_once, load_inner);
    if (!inner_handle) {
        shim_log(functions, instanceName, load_error);
        return NULL;
    }
    fmi2ValueReference vr;
    char why[1300], message[1400];
    if (read_flag_vr(fmuResourceLocation, &vr, why, sizeof why) != 0) {
        /* Without the flag a failed initialization would pass as fmi2OK: refuse. */
        snprintf(message, sizeof message, "status shim: %s", why);
        shim_log(functions, instanceName, message);
        return NULL;
    }
    pthread_mutex_lock(&flag_lock);
    error_flag_vr = vr;
    error_flag_known = 1;
    pthread_mutex_unlock(&flag_lock);
    return inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    fmi2Status status = inner.ExitInitializationMode(c);
    if (status != fmi2OK && status != fmi2Warning) return status;
    pthread_mutex_lock(&flag_lock);
    fmi2ValueReference vr = error_flag_vr;
    int known = error_flag_known;
    pthread_mutex_unlock(&flag_lock);
    if (!known) return fmi2Error; /* unreachable: fmi2Instantiate refused without it */
    fmi2Integer flag = 0;
    fmi2Status read = inner.GetInteger(c, &vr, 1, &flag);
    if (read != fmi2OK && read != fmi2Warning) return read == fmi2Fatal ? fmi2Fatal : fmi2Error;
    return flag ? fmi2Error : status;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    fmi2Status status = inner.DoStep(c, t, h, noSetPrior);
    return status == fmi2Discard ? fmi2Error : status;
}

/* ------------------------------------------------------------------ forwarded */
void fmi2FreeInstance(fmi2Component c) { inner.FreeInstance(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    return inner.SetDebugLogging(c, on, n, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDefined, fmi2Real tStop) {
    return inner.SetupExperiment(c, tolDefined, tol, t0, stopDefined, tStop);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return inner.EnterInitializationMode(c); }
fmi2Status fmi2Terminate(fmi2Component c) { return inner.Terminate(c); }
fmi2Status fmi2Reset(fmi2Component c) { return inner.Reset(c); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    return inner.GetReal(c, vr, n, v);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    return inner.GetInteger(c, vr, n, v);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return inner.GetBoolean(c, vr, n, v);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    return inner.GetString(c, vr, n, v);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    return inner.SetReal(c, vr, n, v);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    return inner.SetInteger(c, vr, n, v);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    return inner.SetBoolean(c, vr, n, v);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    return inner.SetString(c, vr, n, v);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return inner.GetFMUstate(c, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return inner.SetFMUstate(c, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return inner.FreeFMUstate(c, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    return inner.SerializedFMUstateSize(c, s, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    return inner.SerializeFMUstate(c, s, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    return inner.DeSerializeFMUstate(c, bytes, size, s);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    return inner.GetDirectionalDerivative(c, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    return inner.SetRealInputDerivatives(c, vr, n, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    return inner.GetRealOutputDerivatives(c, vr, n, order, value);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return inner.CancelStep(c); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    return inner.GetStatus(c, s, v);
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    return inner.GetRealStatus(c, s, v);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    return inner.GetIntegerStatus(c, s, v);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    return inner.GetBooleanStatus(c, s, v);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    return inner.GetStringStatus(c, s, v);
}
