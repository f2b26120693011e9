/* The native plant FMU, FMI 2.0 co-simulation: values by reference (inputs 1..n_in, outputs after
   them; rt/fmi/plant_model.py), each doStep one exchange with the plant process (plant_link.c).
   Built by `beips fmu export` with -DPLANT_TOKEN="<guid>". */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>

#include "fmi2Functions.h"
#include "plant_link.h"

#ifndef PLANT_TOKEN
#define PLANT_TOKEN ""
#endif

#define VR_BUILTIN 900010u

typedef struct {
    PlantLink link;
    const fmi2CallbackFunctions *cb;
    char name[256];
    int started, terminated;
    double t;
} Inst;

static void say2(void *env, int error, const char *msg) {
    Inst *I = env;
    if (I->cb && I->cb->logger)
        I->cb->logger(I->cb->componentEnvironment, I->name, error ? fmi2Error : fmi2Warning,
                      error ? "logStatusError" : "logStatusWarning", "%s", msg);
}

static void err(Inst *I, const char *fmt, const char *a, unsigned b) {
    char m[512];
    snprintf(m, sizeof m, fmt, a, b);
    say2(I, 1, m);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats; return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible; (void)loggingOn;
    Inst *I = calloc(1, sizeof *I);
    if (!I) return NULL;
    I->cb = cb;
    snprintf(I->name, sizeof I->name, "%s", name ? name : "plant");
    if (type != fmi2CoSimulation) {
        say2(I, 1, "KlitsaPlant is a co-simulation FMU (no model exchange)");
        free(I); return NULL;
    }
    if (guid && strcmp(guid, PLANT_TOKEN) != 0) {
        say2(I, 1, "wrong GUID: this binary belongs to another KlitsaPlant export");
        free(I); return NULL;
    }
    char dir[4096];
    plant_uri_to_path(resources, dir, sizeof dir);
    if (plant_start(&I->link, dir, say2, I) != 0) { free(I); return NULL; }
    I->started = 1;
    return I;
}

void fmi2FreeInstance(fmi2Component c) {
    Inst *I = c;
    if (!I) return;
    plant_free(&I->link);
    free(I);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Inst *)c)->t = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *I = c;
    return plant_step(&I->link, 0.0) == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2Terminate(fmi2Component c) {
    Inst *I = c;
    plant_stop(&I->link);
    I->terminated = 1;
    return fmi2OK;
}
fmi2Status fmi2Reset(fmi2Component c) {
    Inst *I = c;
    say2(I, 1, "fmi2Reset: not supported (free the instance and instantiate it again)");
    return fmi2Error;
}

static double *slot(Inst *I, fmi2ValueReference vr, int writing) {
    PlantLink *p = &I->link;
    if (vr >= 1 && vr <= p->n_in) return &p->in[vr - 1];
    if (!writing && vr > p->n_in && vr <= p->n_in + p->n_out) return &p->out[vr - p->n_in - 1];
    err(I, "%svalue reference %u is not %s", writing ? "set: " : "get: ", vr);
    return NULL;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) { double *s = slot(c, vr[i], 0); if (!s) return fmi2Error; v[i] = *s; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    for (size_t i = 0; i < n; i++) { double *s = slot(c, vr[i], 0); if (!s) return fmi2Error; v[i] = (fmi2Integer)llround(*s); }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_BUILTIN) { v[i] = ((Inst *)c)->link.builtin; continue; }
        double *s = slot(c, vr[i], 0); if (!s) return fmi2Error; v[i] = *s != 0.0; }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v;
    if (n) { say2(c, 1, "the plant has no String variables"); return fmi2Error; }
    return fmi2OK;
}

static fmi2Status put(Inst *I, fmi2ValueReference vr, double x) {
    double *s = slot(I, vr, 1);
    if (!s) return fmi2Error;
    *s = x;
    I->link.given[vr - 1] = 1;
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) if (put(c, vr[i], v[i]) != fmi2OK) return fmi2Error;
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    for (size_t i = 0; i < n; i++) if (put(c, vr[i], (double)v[i]) != fmi2OK) return fmi2Error;
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_BUILTIN) { ((Inst *)c)->link.builtin = v[i] != 0; continue; }
        if (put(c, vr[i], v[i] ? 1.0 : 0.0) != fmi2OK) return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v;
    if (n) { say2(c, 1, "the plant has no String variables"); return fmi2Error; }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    Inst *I = c;
    if (h < 0) { say2(I, 1, "fmi2DoStep: negative communication step"); return fmi2Error; }
    if (fabs(t - I->t) > 1e-9 * (1.0 + fabs(t))) {
        char m[160];
        snprintf(m, sizeof m, "fmi2DoStep: at t = %.9g, but the plant is at %.9g (no rollback)", t, I->t);
        say2(I, 1, m);
        return fmi2Error;
    }
    if (plant_step(&I->link, h) != 0) return fmi2Error;
    I->t = t + h;
    return fmi2OK;
}

#define UNSUPPORTED(decl) decl { say2(c, 1, "not supported by KlitsaPlant"); return fmi2Error; }
UNSUPPORTED(fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s))
UNSUPPORTED(fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s))
UNSUPPORTED(fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s))
UNSUPPORTED(fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n))
UNSUPPORTED(fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n))
UNSUPPORTED(fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s))
UNSUPPORTED(fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
            const fmi2ValueReference b[], size_t nb, const fmi2Real dv[], fmi2Real df[]))
UNSUPPORTED(fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
            const fmi2Integer o[], const fmi2Real v[]))
UNSUPPORTED(fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
            const fmi2Integer o[], fmi2Real v[]))
UNSUPPORTED(fmi2Status fmi2CancelStep(fmi2Component c))
UNSUPPORTED(fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v))
UNSUPPORTED(fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v))
UNSUPPORTED(fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v))
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) { *v = ((Inst *)c)->t; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k == fmi2Terminated) { *v = ((Inst *)c)->terminated; return fmi2OK; }
    (void)c; return fmi2Discard;
}
