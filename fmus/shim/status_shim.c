/*
 * varload status shim: the FMI 2.0 entry points of every varload FMU on linux64.
 *
 * pythonfmu 0.7's export library has only two ways to fail: a Python exception becomes
 * fmi2Fatal (and destroys the Python instance), a False from do_step becomes fmi2Discard; and
 * with loggingOn = false it drops every message, errors included. This shim loads that library
 * (shipped beside it as varload-pythonfmu-export.so) and forwards every call, with two changes:
 *
 *   1. a call during which the unit logged a message with status fmi2Error returns fmi2Error
 *      (the varload slaves report bad input by logging fmi2Error and never raise);
 *   2. the inner library always logs; the shim forwards messages of status >= fmi2Warning to
 *      the host's logger always, and fmi2OK messages only when the host enabled logging.
 *
 * Everything else (state, values, time) passes through unchanged.
 *
 * It also works around a teardown bug of that library. Its C++ static `pyState` (a
 * shared_ptr) is destroyed by the exit handlers, and afterwards its ELF destructor
 * `onLibraryUnload` assigns nullptr to the destroyed shared_ptr: a read of freed memory and,
 * depending on what was reallocated there, a double free ("corrupted double-linked list" at
 * exit; valgrind: invalid read in finalizePythonInterpreter of a block freed by
 * __run_exit_handlers). Only a copy of the library that stays mapped until exit is hit: the
 * first one a process loads is pinned by its STB_GNU_UNIQUE symbols. When the last instance
 * of this shim's copy is freed and that copy is still mapped, the shim pins itself and
 * registers an exit handler that calls the library's own finalizePythonInterpreter() first,
 * while the shared_ptr is alive; the later destructors then find it empty.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <libgen.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define INNER_NAME "varload-pythonfmu-export.so"

typedef struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} Inner;

typedef struct {
    void *handle;
    Inner f;
    fmi2Component inner;
    fmi2CallbackFunctions host;   /* the host's callbacks, copied */
    fmi2CallbackFunctions mine;   /* what the inner library gets: our logger */
    int host_logging;
    int error_seen;               /* an fmi2Error message arrived during the current call */
} Shim;

typedef void finalize_fn(void);
static int live_instances;            /* instances created through this copy of the shim */
static char inner_path[PATH_MAX];
static finalize_fn *inner_finalize;   /* the inner library's finalizePythonInterpreter */
static finalize_fn *pinned_finalize;  /* set once the inner copy is known to stay until exit */
static int exit_handler_registered;

static void finalize_pinned_inner(void) {
    if (pinned_finalize != NULL) pinned_finalize();
    pinned_finalize = NULL;
}

/* After the last instance: if the inner library is still mapped it stays until exit. */
static void guard_inner_teardown(void) {
    Dl_info self;
    void *inner, *me;
    if (live_instances > 0 || inner_finalize == NULL) return;
    inner = dlopen(inner_path, RTLD_NOW | RTLD_NOLOAD);
    if (inner == NULL) return;  /* unloaded normally: its destructors already ran, in order */
    if (!exit_handler_registered && dladdr((void *)&finalize_pinned_inner, &self) && self.dli_fname != NULL) {
        me = dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);  /* keep the handler mapped */
        if (me != NULL) {
            if (atexit(finalize_pinned_inner) == 0) exit_handler_registered = 1;
            dlclose(me);
        }
    }
    if (exit_handler_registered) pinned_finalize = inner_finalize;
    dlclose(inner);
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = (Shim *)env;
    if (status >= fmi2Error) s->error_seen = 1;
    if (status == fmi2OK && !s->host_logging) return;
    if (s->host.logger == NULL || message == NULL) return;
    /* the inner library passes the text as the format: never let a '%' in it be read as one */
    if (strchr(message, '%') != NULL)
        s->host.logger(s->host.componentEnvironment, name, status, category, "%s", message);
    else
        s->host.logger(s->host.componentEnvironment, name, status, category, message);
}

static fmi2Status mapped(Shim *s, fmi2Status st) {
    if (st != fmi2Fatal && s->error_seen && st < fmi2Error) st = fmi2Error;
    s->error_seen = 0;
    return st;
}

static int load_inner(Shim *s) {
    Dl_info info;
    char dir[PATH_MAX], path[PATH_MAX];
    if (!dladdr((void *)&shim_logger, &info) || info.dli_fname == NULL) return 0;
    strncpy(dir, info.dli_fname, sizeof dir - 1);
    dir[sizeof dir - 1] = '\0';
    snprintf(path, sizeof path, "%s/%s", dirname(dir), INNER_NAME);
    s->handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (s->handle == NULL) return 0;
    memcpy(inner_path, path, sizeof inner_path);
    inner_finalize = (finalize_fn *)dlsym(s->handle, "finalizePythonInterpreter");  /* optional */
#define LOAD(name) if (!(s->f.name = (fmi2##name##TYPE *)dlsym(s->handle, "fmi2" #name))) return 0
    LOAD(Instantiate); LOAD(FreeInstance); LOAD(SetDebugLogging); LOAD(SetupExperiment);
    LOAD(EnterInitializationMode); LOAD(ExitInitializationMode); LOAD(Terminate); LOAD(Reset);
    LOAD(GetReal); LOAD(GetInteger); LOAD(GetBoolean); LOAD(GetString);
    LOAD(SetReal); LOAD(SetInteger); LOAD(SetBoolean); LOAD(SetString);
    LOAD(GetFMUstate); LOAD(SetFMUstate); LOAD(FreeFMUstate); LOAD(SerializedFMUstateSize);
    LOAD(SerializeFMUstate); LOAD(DeSerializeFMUstate); LOAD(GetDirectionalDerivative);
    LOAD(SetRealInputDerivatives); LOAD(GetRealOutputDerivatives); LOAD(DoStep); LOAD(CancelStep);
    LOAD(GetStatus); LOAD(GetRealStatus); LOAD(GetIntegerStatus); LOAD(GetBooleanStatus);
    LOAD(GetStringStatus);
#undef LOAD
    return 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (s == NULL) return NULL;
    if (functions != NULL) s->host = *functions;
    s->host_logging = loggingOn;
    if (!load_inner(s)) {
        const char *why = dlerror();
        const char *hint = (why != NULL && strstr(why, "undefined symbol: _Py") != NULL)
            ? " -- the host process has no libpython: start it with LD_PRELOAD=<libpython3.x.so> and "
              "PYTHONPATH=<site-packages with numpy and scipy> (README: Using the FMUs in other tools)" : "";
        if (s->host.logger)
            s->host.logger(s->host.componentEnvironment, instanceName, fmi2Fatal, "logStatusFatal",
                           "varload shim: cannot load %s beside the FMU binary: %s%s", INNER_NAME,
                           why ? why : "unknown error", hint);
        if (s->handle) dlclose(s->handle);
        free(s);
        return NULL;
    }
    s->mine = s->host;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->inner = s->f.Instantiate(instanceName, fmuType, guid, resources, &s->mine, visible, fmi2True);
    if (s->inner == NULL) {
        dlclose(s->handle);
        free(s);
        return NULL;
    }
    s->error_seen = 0;
    live_instances++;
    return s;
}

void fmi2FreeInstance(fmi2Component c) {
    Shim *s = (Shim *)c;
    if (s == NULL) return;
    s->f.FreeInstance(s->inner);
    dlclose(s->handle);
    free(s);
    live_instances--;
    guard_inner_teardown();
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    Shim *s = (Shim *)c;
    (void)n; (void)cats;
    if (s == NULL) return fmi2Error;  /* categories are not filtered: errors must always reach the host */
    s->host_logging = loggingOn;
    return fmi2OK;
}

#define S ((Shim *)c)
/* a host that ignores a failed fmi2Instantiate passes NULL on: answer fmi2Error, do not crash */
#define FORWARD(call) do { if (c == NULL) return fmi2Error; S->error_seen = 0; return mapped(S, S->f.call); } while (0)

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{ FORWARD(SetupExperiment(S->inner, td, tol, t0, sd, t1)); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD(EnterInitializationMode(S->inner)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD(ExitInitializationMode(S->inner)); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(Terminate(S->inner)); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD(Reset(S->inner)); }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{ FORWARD(GetReal(S->inner, vr, n, v)); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{ FORWARD(GetInteger(S->inner, vr, n, v)); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{ FORWARD(GetBoolean(S->inner, vr, n, v)); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{ FORWARD(GetString(S->inner, vr, n, v)); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{ FORWARD(SetReal(S->inner, vr, n, v)); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{ FORWARD(SetInteger(S->inner, vr, n, v)); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{ FORWARD(SetBoolean(S->inner, vr, n, v)); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{ FORWARD(SetString(S->inner, vr, n, v)); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st) { FORWARD(GetFMUstate(S->inner, st)); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st) { FORWARD(SetFMUstate(S->inner, st)); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st) { FORWARD(FreeFMUstate(S->inner, st)); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *size)
{ FORWARD(SerializedFMUstateSize(S->inner, st, size)); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t size)
{ FORWARD(SerializeFMUstate(S->inner, st, b, size)); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *st)
{ FORWARD(DeSerializeFMUstate(S->inner, b, size, st)); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{ FORWARD(GetDirectionalDerivative(S->inner, u, nu, z, nz, dv, dz)); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{ FORWARD(SetRealInputDerivatives(S->inner, vr, n, order, v)); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[])
{ FORWARD(GetRealOutputDerivatives(S->inner, vr, n, order, v)); }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior)
{ FORWARD(DoStep(S->inner, t, h, noPrior)); }
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(CancelStep(S->inner)); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { FORWARD(GetStatus(S->inner, k, v)); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { FORWARD(GetRealStatus(S->inner, k, v)); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{ FORWARD(GetIntegerStatus(S->inner, k, v)); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{ FORWARD(GetBooleanStatus(S->inner, k, v)); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{ FORWARD(GetStringStatus(S->inner, k, v)); }
