/* A C host for the native plant FMU, as another tool would load it: dlopen the binary, look the FMI
   functions up by name, instantiate (FMI 2.0 or 3.0 co-simulation), set the Boolean parameter given by
   value reference, step with a fixed communication step and print the Real/Float64 outputs asked for.
   No Python, no FMI library: the FMI headers only (tests/fmi/reference/include).

   usage: plant_host DIR VERSION SECONDS STEP PARAM_VR VR...   (DIR: the unzipped FMU)
   prints "vr value" per VR at the end, and "steps N" */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

static void *lib;
static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "plant_host: no symbol %s\n", name); exit(3); }
    return f;
}

static void logger2(fmi2ComponentEnvironment e, fmi2String name, fmi2Status s, fmi2String cat, fmi2String msg, ...) {
    (void)e; (void)cat;
    va_list ap;
    va_start(ap, msg);
    fprintf(stderr, "[%s] status %d: ", name, (int)s);
    vfprintf(stderr, msg, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}
static void logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String cat, fmi3String msg) {
    (void)e; (void)cat;
    fprintf(stderr, "[plant] status %d: %s\n", (int)s, msg);
}

#define CHECK(x) do { int st_ = (int)(x); if (st_ > 1) { fprintf(stderr, "plant_host: %s -> %d\n", #x, st_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc < 7) { fprintf(stderr, "usage: plant_host DIR VERSION SECONDS STEP PARAM_VR VR...\n"); return 2; }
    const char *dir = argv[1];
    int version = atoi(argv[2]);
    double seconds = atof(argv[3]), h = atof(argv[4]);
    unsigned param = (unsigned)strtoul(argv[5], NULL, 10);
    int nv = argc - 6;
    unsigned *vrs = calloc((size_t)nv, sizeof *vrs);
    for (int i = 0; i < nv; i++) vrs[i] = (unsigned)strtoul(argv[6 + i], NULL, 10);
    char so[4096], res[4200], token[256] = {0};
    snprintf(so, sizeof so, "%s/binaries/%s/KlitsaPlant.so", dir, version == 2 ? "linux64" : "x86_64-linux");
    lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "plant_host: dlopen %s: %s\n", so, dlerror()); return 3; }
    /* the GUID / instantiation token from modelDescription.xml */
    char md[4200];
    snprintf(md, sizeof md, "%s/modelDescription.xml", dir);
    FILE *f = fopen(md, "r");
    char line[65536];
    const char *key = version == 2 ? "guid=\"" : "instantiationToken=\"";
    while (f && fgets(line, sizeof line, f)) {
        char *p = strstr(line, key);
        if (p) { p += strlen(key); size_t n = strcspn(p, "\""); memcpy(token, p, n < 255 ? n : 255); break; }
    }
    if (f) fclose(f);
    long steps = (long)(seconds / h + 0.5);
    double *out = calloc((size_t)nv, sizeof *out);
    if (version == 2) {
        snprintf(res, sizeof res, "file://%s/resources", dir);
        fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
        fmi2Component c = ((fmi2InstantiateTYPE *)sym("fmi2Instantiate"))("plant", fmi2CoSimulation, token, res, &cb, fmi2False, fmi2False);
        if (!c) { fprintf(stderr, "plant_host: fmi2Instantiate failed\n"); return 4; }
        fmi2Boolean on = fmi2True;
        CHECK(((fmi2SetBooleanTYPE *)sym("fmi2SetBoolean"))(c, &param, 1, &on));
        CHECK(((fmi2SetupExperimentTYPE *)sym("fmi2SetupExperiment"))(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(((fmi2EnterInitializationModeTYPE *)sym("fmi2EnterInitializationMode"))(c));
        CHECK(((fmi2ExitInitializationModeTYPE *)sym("fmi2ExitInitializationMode"))(c));
        fmi2DoStepTYPE *doStep = sym("fmi2DoStep");
        for (long k = 0; k < steps; k++) CHECK(doStep(c, (double)k * h, h, fmi2True));
        CHECK(((fmi2GetRealTYPE *)sym("fmi2GetReal"))(c, vrs, (size_t)nv, out));
        CHECK(((fmi2TerminateTYPE *)sym("fmi2Terminate"))(c));
        ((fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance"))(c);
    } else {
        snprintf(res, sizeof res, "%s/resources/", dir);
        fmi3Instance c = ((fmi3InstantiateCoSimulationTYPE *)sym("fmi3InstantiateCoSimulation"))(
            "plant", token, res, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
        if (!c) { fprintf(stderr, "plant_host: fmi3InstantiateCoSimulation failed\n"); return 4; }
        fmi3Boolean on = fmi3True;
        CHECK(((fmi3SetBooleanTYPE *)sym("fmi3SetBoolean"))(c, &param, 1, &on, 1));
        CHECK(((fmi3EnterInitializationModeTYPE *)sym("fmi3EnterInitializationMode"))(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        CHECK(((fmi3ExitInitializationModeTYPE *)sym("fmi3ExitInitializationMode"))(c));
        fmi3DoStepTYPE *doStep = sym("fmi3DoStep");
        for (long k = 0; k < steps; k++) {
            fmi3Boolean ev, term, early;
            fmi3Float64 last;
            CHECK(doStep(c, (double)k * h, h, fmi3True, &ev, &term, &early, &last));
        }
        CHECK(((fmi3GetFloat64TYPE *)sym("fmi3GetFloat64"))(c, vrs, (size_t)nv, out, (size_t)nv));
        CHECK(((fmi3TerminateTYPE *)sym("fmi3Terminate"))(c));
        ((fmi3FreeInstanceTYPE *)sym("fmi3FreeInstance"))(c);
    }
    for (int i = 0; i < nv; i++) printf("%u %.9g\n", vrs[i], out[i]);
    printf("steps %ld\n", steps);
    dlclose(lib);
    return 0;
}
