/* FMI 2.0 co-simulation interface of the C rigid body (model identifier
 * flapcosim_c_rigid_body). Value references mirror flapcosim.structure.fmu_slave:
 *   0-5 load.F/M (inputs), 6-17 state.p/theta/v/omega (outputs), 18-19 diag.mass,
 *   diag.inertia_mean (outputs), 20 mass, 21-26 inertia.xx..yz, 27 dt, 28 substeps
 *   (Integer), 29-40 initial.p/theta/v/omega, 41 vehicle_file (String, must be empty:
 *   this FMU cannot read vehicle files).
 * FLAPCOSIM_GUID is passed by the build from modelDescription.xml.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "rigid_body_dynamics.h"

#ifndef FLAPCOSIM_GUID
#error "build with -DFLAPCOSIM_GUID=\"...\" (the guid of modelDescription.xml)"
#endif

enum { VR_LOAD = 0, VR_OUT = 6, VR_DIAG = 18, VR_MASS = 20, VR_INERTIA = 21, VR_DT = 27, VR_SUBSTEPS = 28,
       VR_INITIAL = 29, VR_REAL_END = 41, VR_VEHICLE_FILE = 41 };
enum Phase { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED, PHASE_BROKEN };
#define SNAPSHOT_MAGIC 0x464c4150u /* "FLAP" */

/* Everything a rollback restores. */
typedef struct {
    double time;
    RbState body;
    double load[6];
    double out[12];
} Dynamic;

typedef struct {
    unsigned magic;
    unsigned size;
    Dynamic dyn;
} Snapshot;

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    enum Phase phase;
    double mass, inertia6[6], dt, initial[12];
    int substeps;
    char *vehicle_file;
    RbMassProperties mp;
    double diag[2];
    Dynamic dyn;
} Instance;

static void logf_(Instance *c, fmi2Status status, const char *fmt, ...) {
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (c->cb.logger && (c->logging || status >= fmi2Error)) {
        /* The message is the logger's format string: pass it with '%' doubled and no
           arguments, so it reads right whether or not the importer formats it. */
        char escaped[2 * sizeof msg];
        size_t k = 0;
        for (const char *p = msg; *p && k + 2 < sizeof escaped; p++) {
            if (*p == '%') escaped[k++] = '%';
            escaped[k++] = *p;
        }
        escaped[k] = '\0';
        const char *cat = status >= fmi2Error ? "logStatusError" : "logAll";
        c->cb.logger(c->cb.componentEnvironment, c->name, status, cat, escaped);
    }
}

static char *dup_string(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s ? s : "", n);
    return d;
}

static void set_defaults(Instance *c) {
    static const double j6[6] = {0.1, 0.2, 0.25, 0.0, 0.0, 0.0};
    c->mass = 1.0;
    memcpy(c->inertia6, j6, sizeof j6);
    c->dt = 0.01;
    c->substeps = 1;
    memset(c->initial, 0, sizeof c->initial);
    memset(&c->dyn, 0, sizeof c->dyn);
    c->dyn.body.quat[0] = 1.0;
    c->diag[0] = c->mass;
    c->diag[1] = (j6[0] + j6[1] + j6[2]) / 3.0;
    free(c->vehicle_file);
    c->vehicle_file = dup_string("");
    c->phase = PHASE_INSTANTIATED;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    ((Instance *)comp)->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible;
    if (!functions || !functions->logger) return NULL;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, FLAPCOSIM_GUID) != 0) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "flapcosim_c_rigid_body: wrong FMU type or guid (expected co-simulation, %s)", FLAPCOSIM_GUID);
        return NULL;
    }
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->cb = *functions;
    c->name = dup_string(name);
    c->logging = logging;
    set_defaults(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return;
    free(c->name);
    free(c->vehicle_file);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Instance *)comp)->dyn.time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    ((Instance *)comp)->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Instance *c = comp;
    char msg[512];
    if (c->vehicle_file[0] != '\0') {
        c->phase = PHASE_BROKEN;
        logf_(c, fmi2Error, "%s: vehicle_file = '%s': the C rigid body cannot read vehicle files; set mass and inertia.*",
              c->name, c->vehicle_file);
        return fmi2Error;
    }
    int bad_dt = !(isfinite(c->dt) && c->dt > 0.0), bad_sub = c->substeps < 1;
    if (bad_dt || bad_sub) {
        c->phase = PHASE_BROKEN;
        logf_(c, fmi2Error, "%s: invalid parameters: dt = %.17g s (must be > 0), substeps = %d (must be >= 1)", c->name,
              c->dt, c->substeps);
        return fmi2Error;
    }
    for (int i = 0; i < 12; i++) {
        if (!isfinite(c->initial[i])) {
            c->phase = PHASE_BROKEN;
            logf_(c, fmi2Error, "%s: invalid parameters: initial state entry %d is not finite (%.17g)", c->name, i + 1,
                  c->initial[i]);
            return fmi2Error;
        }
    }
    if (rb_set_mass_properties(&c->mp, c->mass, c->inertia6, msg, sizeof msg) != 0) {
        c->phase = PHASE_BROKEN;
        for (int i = 0; i < 12; i++) c->dyn.out[i] = NAN;
        c->diag[0] = c->diag[1] = NAN;
        logf_(c, fmi2Error, "%s: invalid parameters: %s", c->name, msg);
        return fmi2Error;
    }
    rb_from_state12(&c->dyn.body, c->initial);
    rb_to_state12(&c->dyn.body, c->dyn.out);
    c->diag[0] = c->mass;
    c->diag[1] = (c->inertia6[0] + c->inertia6[1] + c->inertia6[2]) / 3.0;
    c->phase = PHASE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ((Instance *)comp)->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    set_defaults((Instance *)comp);
    return fmi2OK;
}

static double *real_slot(Instance *c, fmi2ValueReference vr) {
    if (vr < VR_OUT) return &c->dyn.load[vr - VR_LOAD];
    if (vr < VR_DIAG) return &c->dyn.out[vr - VR_OUT];
    if (vr < VR_MASS) return &c->diag[vr - VR_DIAG];
    if (vr == VR_MASS) return &c->mass;
    if (vr < VR_DT) return &c->inertia6[vr - VR_INERTIA];
    if (vr == VR_DT) return &c->dt;
    if (vr >= VR_INITIAL && vr < VR_REAL_END) return &c->initial[vr - VR_INITIAL];
    return NULL;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *c = comp;
    for (size_t i = 0; i < n; i++) {
        double *slot = real_slot(c, vr[i]);
        if (!slot) { logf_(c, fmi2Error, "%s: no Real with value reference %u", c->name, vr[i]); return fmi2Error; }
        value[i] = *slot;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *c = comp;
    int can_set_parameters = c->phase == PHASE_INSTANTIATED || c->phase == PHASE_INIT;
    for (size_t i = 0; i < n; i++) {
        double *slot = real_slot(c, vr[i]);
        int is_input = vr[i] < VR_OUT, is_parameter = vr[i] >= VR_MASS;
        if (!slot || !(is_input || (is_parameter && can_set_parameters))) {
            logf_(c, fmi2Error, "%s: value reference %u cannot be set now (inputs 0-5 always, parameters 20-40 "
                  "before exitInitializationMode)", c->name, vr[i]);
            return fmi2Error;
        }
        *slot = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Instance *c = comp;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_SUBSTEPS) { logf_(c, fmi2Error, "%s: no Integer with value reference %u", c->name, vr[i]); return fmi2Error; }
        value[i] = c->substeps;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Instance *c = comp;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_SUBSTEPS || !(c->phase == PHASE_INSTANTIATED || c->phase == PHASE_INIT)) {
            logf_(c, fmi2Error, "%s: Integer value reference %u cannot be set now", c->name, vr[i]);
            return fmi2Error;
        }
        c->substeps = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    (void)vr; (void)value;
    if (n == 0) return fmi2OK;
    logf_(comp, fmi2Error, "%s: this FMU has no Boolean variables", ((Instance *)comp)->name);
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    (void)vr; (void)value;
    if (n == 0) return fmi2OK;
    logf_(comp, fmi2Error, "%s: this FMU has no Boolean variables", ((Instance *)comp)->name);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    Instance *c = comp;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_VEHICLE_FILE) { logf_(c, fmi2Error, "%s: no String with value reference %u", c->name, vr[i]); return fmi2Error; }
        value[i] = c->vehicle_file;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    Instance *c = comp;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_VEHICLE_FILE || !(c->phase == PHASE_INSTANTIATED || c->phase == PHASE_INIT)) {
            logf_(c, fmi2Error, "%s: String value reference %u cannot be set now", c->name, vr[i]);
            return fmi2Error;
        }
        char *copy = dup_string(value[i]);
        if (!copy) return fmi2Error;
        free(c->vehicle_file);
        c->vehicle_file = copy;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *c = comp;
    (void)noSetPrior;
    if (c->phase != PHASE_STEP) {
        logf_(c, fmi2Error, "%s: doStep needs an initialised instance with valid parameters", c->name);
        return fmi2Error;
    }
    /* The master passes dt itself: anything beyond round-off is a configuration error. */
    if (!(isfinite(h) && fabs(h - c->dt) <= 1e-9 * c->dt)) {
        logf_(c, fmi2Error, "%s: communication step size %.17g s differs from the FMU's dt = %.17g s; set the "
              "parameter dt to the master's step", c->name, h, c->dt);
        return fmi2Error;
    }
    for (int i = 0; i < 6; i++) {
        if (!isfinite(c->dyn.load[i])) {
            logf_(c, fmi2Error, "%s: non-finite wrench (F, M) = (%g, %g, %g, %g, %g, %g) at t = %.17g", c->name,
                  c->dyn.load[0], c->dyn.load[1], c->dyn.load[2], c->dyn.load[3], c->dyn.load[4], c->dyn.load[5], t);
            return fmi2Error;
        }
    }
    double sub = c->dt / c->substeps;
    for (int k = 0; k < c->substeps; k++) rb_rk4_step(&c->mp, &c->dyn.body, c->dyn.load, sub);
    c->dyn.time += c->dt;
    rb_to_state12(&c->dyn.body, c->dyn.out);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) { (void)comp; return fmi2Error; }

/* --- FMU state ------------------------------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = comp;
    Snapshot *s = *state ? (Snapshot *)*state : malloc(sizeof *s); /* reuse a handle given back to us */
    if (!s) { logf_(c, fmi2Error, "%s: out of memory for an FMU state", c->name); return fmi2Error; }
    s->magic = SNAPSHOT_MAGIC;
    s->size = sizeof(Dynamic);
    s->dyn = c->dyn;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    Instance *c = comp;
    const Snapshot *s = state;
    if (!s || s->magic != SNAPSHOT_MAGIC || s->size != sizeof(Dynamic)) {
        logf_(c, fmi2Error, "%s: setFMUstate got a state that is not this FMU's", c->name);
        return fmi2Error;
    }
    c->dyn = s->dyn; /* a copy: the snapshot stays intact for the next restore */
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    (void)comp;
    if (state && *state) { free(*state); *state = NULL; }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    (void)comp; (void)state;
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    Instance *c = comp;
    if (size < sizeof(Snapshot) || !state) { logf_(c, fmi2Error, "%s: serialize buffer too small", c->name); return fmi2Error; }
    memcpy(bytes, state, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    Instance *c = comp;
    Snapshot tmp;
    if (size != sizeof(Snapshot)) {
        logf_(c, fmi2Error, "%s: serialized state has %zu bytes, expected %zu", c->name, size, sizeof(Snapshot));
        return fmi2Error;
    }
    memcpy(&tmp, bytes, sizeof tmp);
    if (tmp.magic != SNAPSHOT_MAGIC || tmp.size != sizeof(Dynamic)) {
        logf_(c, fmi2Error, "%s: serialized state is not this FMU's", c->name);
        return fmi2Error;
    }
    return fmi2GetFMUstate(comp, state) == fmi2OK ? (memcpy(*state, &tmp, sizeof tmp), fmi2OK) : fmi2Error;
}

/* --- not supported ---------------------------------------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    logf_(comp, fmi2Error, "%s: directional derivatives are not provided", ((Instance *)comp)->name);
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    logf_(comp, fmi2Error, "%s: input derivatives are not supported", ((Instance *)comp)->name);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    logf_(comp, fmi2Error, "%s: output derivatives are not supported", ((Instance *)comp)->name);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)comp; (void)s; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Instance *c = comp;
    if (s == fmi2LastSuccessfulTime) { *value = c->dyn.time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)comp; (void)s; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)comp; (void)s; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)comp; (void)s; (void)value;
    return fmi2Discard;
}
