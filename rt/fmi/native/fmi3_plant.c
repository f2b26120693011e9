/* The native plant FMU, FMI 3.0 co-simulation with an FMI-LS-BUS CAN terminal: values by reference
   (inputs 1..n_in, outputs after them; the terminal's variables at 900001.. - rt/fmi/plant_model.py),
   each doStep one exchange with the plant process (plant_link.c). Tx_Data holds the plant's frames since
   the last Tx_Clock tick (the clock is periodic at the plant step); Rx_Data's frames reach the plant with
   the next step. Built by `beips fmu export` with -DPLANT_TOKEN="<token>". */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "plant_link.h"

#ifndef PLANT_TOKEN
#define PLANT_TOKEN ""
#endif

enum { VR_RX_DATA = 900001, VR_RX_CLOCK, VR_TX_DATA, VR_TX_CLOCK, VR_BUS_NOTIF, VR_BUILTIN = 900010 };

typedef struct {
    PlantLink link;
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    char name[256];
    int event_mode, terminated, tx_active;
    int bus_notifications;
    int announce;                            /* the next Tx tick not yet told (interval queries) */
    double t;
    uint8_t *view; size_t view_len;          /* what the host read as Tx_Data in this event */
} Inst;

static void say3(void *e, int error, const char *msg) {
    Inst *I = e;
    if (I->logger) I->logger(I->env, error ? fmi3Error : fmi3Warning, error ? "logStatusError" : "logStatusWarning", msg);
}

static fmi3Status fail(Inst *I, const char *what, unsigned vr) {
    char m[256];
    snprintf(m, sizeof m, "%s: value reference %u", what, vr);
    say3(I, 1, m);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    (void)c; (void)on; (void)n; (void)cats; return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
        fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
        const fmi3ValueReference req[], size_t nReq, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
        fmi3IntermediateUpdateCallback iu) {
    (void)visible; (void)loggingOn; (void)earlyReturnAllowed; (void)req; (void)nReq; (void)iu;
    Inst *I = calloc(1, sizeof *I);
    if (!I) return NULL;
    I->logger = logger;
    I->env = env;
    snprintf(I->name, sizeof I->name, "%s", name ? name : "plant");
    if (token && strcmp(token, PLANT_TOKEN) != 0) {
        say3(I, 1, "wrong instantiation token: this binary belongs to another KlitsaPlant export");
        free(I); return NULL;
    }
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", resources ? resources : "");
    size_t n = strlen(dir);
    while (n > 1 && dir[n - 1] == '/') dir[--n] = 0;
    if (plant_start(&I->link, dir, say3, I) != 0) { free(I); return NULL; }
    I->event_mode = eventModeUsed != 0;
    I->announce = 1;
    I->link.want_tx = I->event_mode;          /* without Event Mode there is no Tx clock to read frames at */
    return I;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String a, fmi3String b, fmi3String c, fmi3Boolean d, fmi3Boolean e,
        fmi3InstanceEnvironment env, fmi3LogMessageCallback logger) {
    (void)a; (void)b; (void)c; (void)d; (void)e;
    if (logger) logger(env, fmi3Error, "logStatusError", "KlitsaPlant is a co-simulation FMU (no model exchange)");
    return NULL;
}
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String a, fmi3String b, fmi3String c, fmi3Boolean d, fmi3Boolean e,
        fmi3InstanceEnvironment env, fmi3LogMessageCallback logger, fmi3ClockUpdateCallback u,
        fmi3LockPreemptionCallback l, fmi3UnlockPreemptionCallback ul) {
    (void)a; (void)b; (void)c; (void)d; (void)e; (void)u; (void)l; (void)ul;
    if (logger) logger(env, fmi3Error, "logStatusError", "KlitsaPlant is a co-simulation FMU (no scheduled execution)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    Inst *I = c;
    if (!I) return;
    plant_free(&I->link);
    free(I->view);
    free(I);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean stopDef, fmi3Float64 stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Inst *)c)->t = t0;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Inst *I = c;
    return plant_step(&I->link, 0.0) == 0 ? fmi3OK : fmi3Error;     /* the outputs (and frames) at the start */
}
fmi3Status fmi3EnterEventMode(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) {
    Inst *I = c;
    plant_stop(&I->link);
    I->terminated = 1;
    return fmi3OK;
}
fmi3Status fmi3Reset(fmi3Instance c) { say3(c, 1, "fmi3Reset: not supported (free the instance and instantiate it again)"); return fmi3Error; }

static double *slot(Inst *I, fmi3ValueReference vr, int writing) {
    PlantLink *p = &I->link;
    if (vr == 0 && !writing) return &I->t;                /* time, the independent variable */
    if (vr >= 1 && vr <= p->n_in) return &p->in[vr - 1];
    if (!writing && vr > p->n_in && vr <= p->n_in + p->n_out) return &p->out[vr - p->n_in - 1];
    return NULL;
}

#define GETTER(NAME, T, CONV) \
fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, T v[], size_t nv) { \
    (void)nv; \
    for (size_t i = 0; i < nvr; i++) { double *s = slot(c, vr[i], 0); if (!s) return fail(c, "get " #NAME, vr[i]); \
        v[i] = (T)(CONV(*s)); } \
    return fmi3OK; }
#define SETTER(NAME, T) \
fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const T v[], size_t nv) { \
    (void)nv; Inst *I = c; \
    for (size_t i = 0; i < nvr; i++) { double *s = slot(I, vr[i], 1); if (!s) return fail(I, "set " #NAME, vr[i]); \
        *s = (double)v[i]; I->link.given[vr[i] - 1] = 1; } \
    return fmi3OK; }
#define ID(x) (x)
GETTER(Float64, fmi3Float64, ID)  SETTER(Float64, fmi3Float64)
GETTER(Float32, fmi3Float32, ID)  SETTER(Float32, fmi3Float32)
GETTER(Int8, fmi3Int8, llround)   SETTER(Int8, fmi3Int8)
GETTER(UInt8, fmi3UInt8, llround) SETTER(UInt8, fmi3UInt8)
GETTER(Int16, fmi3Int16, llround) SETTER(Int16, fmi3Int16)
GETTER(UInt16, fmi3UInt16, llround) SETTER(UInt16, fmi3UInt16)
GETTER(Int32, fmi3Int32, llround) SETTER(Int32, fmi3Int32)
GETTER(UInt32, fmi3UInt32, llround) SETTER(UInt32, fmi3UInt32)
GETTER(Int64, fmi3Int64, llround) SETTER(Int64, fmi3Int64)
GETTER(UInt64, fmi3UInt64, llround) SETTER(UInt64, fmi3UInt64)

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean v[], size_t nv) {
    (void)nv; Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_BUS_NOTIF) { v[i] = I->bus_notifications; continue; }
        if (vr[i] == VR_BUILTIN) { v[i] = I->link.builtin; continue; }
        double *s = slot(I, vr[i], 0);
        if (!s) return fail(I, "get Boolean", vr[i]);
        v[i] = *s != 0.0;
    }
    return fmi3OK;
}
fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean v[], size_t nv) {
    (void)nv; Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_BUS_NOTIF) { I->bus_notifications = v[i] != 0; continue; }
        if (vr[i] == VR_BUILTIN) { I->link.builtin = v[i] != 0; continue; }
        double *s = slot(I, vr[i], 1);
        if (!s) return fail(I, "set Boolean", vr[i]);
        *s = v[i] ? 1.0 : 0.0;
        I->link.given[vr[i] - 1] = 1;
    }
    return fmi3OK;
}
fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3String v[], size_t nv) {
    (void)v; (void)nv; return nvr ? fail(c, "get String", vr[0]) : fmi3OK;
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3String v[], size_t nv) {
    (void)v; (void)nv; return nvr ? fail(c, "set String", vr[0]) : fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[], fmi3Binary v[], size_t nv) {
    (void)nv; Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_TX_DATA) return fail(I, "get Binary", vr[i]);
        if (!I->tx_active) { sizes[i] = 0; v[i] = NULL; continue; }    /* no tick: nothing to transmit */
        free(I->view);
        I->view_len = I->link.tx_len;
        I->view = malloc(I->view_len ? I->view_len : 1);
        if (I->view_len) memcpy(I->view, I->link.tx, I->view_len);
        sizes[i] = I->view_len;
        v[i] = I->view;
    }
    return fmi3OK;
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[], const fmi3Binary v[], size_t nv) {
    (void)nv; Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_RX_DATA) return fail(I, "set Binary", vr[i]);
        if (sizes[i] && plant_append(&I->link.rx, &I->link.rx_len, &I->link.rx_cap, v[i], sizes[i]) != 0) return fmi3Error;
    }
    return fmi3OK;
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock v[]) {
    Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_TX_CLOCK) v[i] = I->tx_active;
        else if (vr[i] == VR_RX_CLOCK) v[i] = fmi3ClockInactive;
        else return fail(I, "get Clock", vr[i]);
    }
    return fmi3OK;
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock v[]) {
    Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_TX_CLOCK) { if (v[i]) I->tx_active = 1; }
        else if (vr[i] != VR_RX_CLOCK) return fail(I, "set Clock", vr[i]);
    }
    return fmi3OK;
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 iv[], fmi3IntervalQualifier q[]) {
    Inst *I = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_TX_CLOCK) return fail(I, "get interval", vr[i]);
        iv[i] = I->link.dt;
        q[i] = I->announce ? fmi3IntervalChanged : fmi3IntervalUnchanged;   /* a countdown reading: next tick in dt */
        I->announce = 0;
    }
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *need, fmi3Boolean *term, fmi3Boolean *nom,
                                    fmi3Boolean *val, fmi3Boolean *nextDef, fmi3Float64 *next) {
    Inst *I = c;
    if (I->tx_active) { I->link.tx_len = 0; I->announce = 1; }   /* the frames of this tick were read: sent */
    I->tx_active = 0;
    if (need) *need = fmi3False;
    if (term) *term = fmi3False;
    if (nom) *nom = fmi3False;
    if (val) *val = fmi3False;
    if (nextDef) *nextDef = fmi3False;
    if (next) *next = 0.0;
    return fmi3OK;
}
fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    Inst *I = c;
    if (I->tx_active) I->link.tx_len = 0;
    I->tx_active = 0;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet, fmi3Boolean *eventNeeded,
                      fmi3Boolean *term, fmi3Boolean *early, fmi3Float64 *last) {
    (void)noSet;
    Inst *I = c;
    if (eventNeeded) *eventNeeded = fmi3False;
    if (term) *term = fmi3False;
    if (early) *early = fmi3False;
    if (h < 0 || fabs(t - I->t) > 1e-9 * (1.0 + fabs(t))) {
        char m[200];
        snprintf(m, sizeof m, "fmi3DoStep: at t = %.9g with step %.9g, but the plant is at %.9g (no rollback)", t, h, I->t);
        say3(I, 1, m);
        if (last) *last = I->t;
        return fmi3Error;
    }
    if (plant_step(&I->link, h) != 0) { if (last) *last = I->t; return fmi3Error; }
    I->t = t + h;
    if (last) *last = I->t;
    return fmi3OK;
}

#define UNSUPPORTED(decl) decl { say3(c, 1, "not supported by KlitsaPlant"); return fmi3Error; }
UNSUPPORTED(fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n))
UNSUPPORTED(fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference d, size_t a[], fmi3ValueReference b[],
            size_t e[], fmi3DependencyKind k[], size_t n))
UNSUPPORTED(fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s))
UNSUPPORTED(fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s))
UNSUPPORTED(fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s))
UNSUPPORTED(fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *n))
UNSUPPORTED(fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n))
UNSUPPORTED(fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s))
UNSUPPORTED(fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference a[], size_t na,
            const fmi3ValueReference b[], size_t nb, const fmi3Float64 s[], size_t ns, fmi3Float64 r[], size_t nr))
UNSUPPORTED(fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference a[], size_t na,
            const fmi3ValueReference b[], size_t nb, const fmi3Float64 s[], size_t ns, fmi3Float64 r[], size_t nr))
UNSUPPORTED(fmi3Status fmi3EnterConfigurationMode(fmi3Instance c))
UNSUPPORTED(fmi3Status fmi3ExitConfigurationMode(fmi3Instance c))
UNSUPPORTED(fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 a[],
            fmi3UInt64 b[], fmi3IntervalQualifier q[]))
UNSUPPORTED(fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]))
UNSUPPORTED(fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 a[], fmi3UInt64 b[]))
UNSUPPORTED(fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[]))
UNSUPPORTED(fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
            const fmi3UInt64 b[]))
UNSUPPORTED(fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[]))
UNSUPPORTED(fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
            const fmi3UInt64 b[]))
UNSUPPORTED(fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c))
UNSUPPORTED(fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c))
UNSUPPORTED(fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean a, fmi3Boolean *b, fmi3Boolean *d))
UNSUPPORTED(fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t))
UNSUPPORTED(fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n))
UNSUPPORTED(fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 d[], size_t n))
UNSUPPORTED(fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 e[], size_t n))
UNSUPPORTED(fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n))
UNSUPPORTED(fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n))
UNSUPPORTED(fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n))
UNSUPPORTED(fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n))
UNSUPPORTED(fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 o[],
            fmi3Float64 v[], size_t nv))
UNSUPPORTED(fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference vr, fmi3Float64 t))
