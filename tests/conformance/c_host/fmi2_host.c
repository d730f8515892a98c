/*
 * A plain C FMI 2.0 co-simulation host, the smallest a user would write: load one unpacked
 * FMU, set Real parameters, initialise, step with a fixed h and print Real values as CSV.
 *
 *   fmi2_host DIR MODEL_ID GUID H N [set VR=VALUE ...] get VR [VR ...]
 *
 * DIR is the unpacked FMU. Prints "time,v1,v2,..." per communication point to stdout and
 * every FMU log message to stderr; exits 0, or 2 on a usage error, or 3 + the status of the
 * first call that does not return fmi2OK (the message names the call and the time).
 * Our FMUs need libpython in the process: run it with LD_PRELOAD and PYTHONPATH (docs/fmus.md).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] [status %d] [%s] ", name, (int)status, category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void *must(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "fmi2_host: %s is missing: %s\n", name, dlerror());
        exit(3 + fmi2Fatal);
    }
    return f;
}

#define CHECK(call, what, t) do { fmi2Status st_ = (call); if (st_ != fmi2OK) { \
    fprintf(stderr, "fmi2_host: %s returned status %d at t = %g s\n", what, (int)st_, t); \
    if (c != NULL) free_instance(c); return 3 + (int)st_; } } while (0)

int main(int argc, char **argv) {
    char path[4096], uri[4200];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference set_vr[64], get_vr[64];
    fmi2Real set_val[64], values[64];
    size_t n_set = 0, n_get = 0;
    int i, k, reading = 0;
    fmi2Component c = NULL;

    if (argc < 8) {
        fprintf(stderr, "usage: %s DIR MODEL_ID GUID H N [set VR=VALUE ...] get VR [VR ...]\n", argv[0]);
        return 2;
    }
    double h = atof(argv[4]);
    int n = atoi(argv[5]);
    for (i = 6; i < argc; i++) {
        if (strcmp(argv[i], "set") == 0) { reading = 0; continue; }
        if (strcmp(argv[i], "get") == 0) { reading = 1; continue; }
        if (reading && n_get < 64) {
            get_vr[n_get++] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        } else if (!reading && n_set < 64) {
            char *eq = strchr(argv[i], '=');
            if (eq == NULL) { fprintf(stderr, "fmi2_host: expected VR=VALUE, got %s\n", argv[i]); return 2; }
            set_vr[n_set] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            set_val[n_set++] = atof(eq + 1);
        }
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) { fprintf(stderr, "fmi2_host: cannot load %s: %s\n", path, dlerror()); return 3 + fmi2Fatal; }

    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)must(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)must(lib, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)must(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)must(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)must(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)must(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)must(lib, "fmi2GetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)must(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)must(lib, "fmi2Terminate");

    c = instantiate("host", fmi2CoSimulation, argv[3], uri, &cb, fmi2False, fmi2False);
    if (c == NULL) { fprintf(stderr, "fmi2_host: fmi2Instantiate failed\n"); return 3 + fmi2Fatal; }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2True, h * n), "fmi2SetupExperiment", 0.0);
    CHECK(enter(c), "fmi2EnterInitializationMode", 0.0);
    if (n_set) CHECK(set_real(c, set_vr, n_set, set_val), "fmi2SetReal", 0.0);
    CHECK(leave(c), "fmi2ExitInitializationMode", 0.0);
    for (k = 0; k <= n; k++) {
        double t = k * h;  /* from the step count: no accumulated drift */
        CHECK(get_real(c, get_vr, n_get, values), "fmi2GetReal", t);
        printf("%.17g", t);
        for (i = 0; i < (int)n_get; i++) printf(",%.17g", values[i]);
        printf("\n");
        if (k < n) CHECK(do_step(c, t, h, fmi2True), "fmi2DoStep", t);
    }
    CHECK(terminate(c), "fmi2Terminate", n * h);
    free_instance(c);
    dlclose(lib);
    return 0;
}
