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
 *   2. the inner library always logs; the shim forwards a message to the host's logger when the
 *      host enabled its category (fmi2SetDebugLogging), errors always, the text escaped as
 *      FMI 2 wants ('%' and '#' doubled);
 *   3. the FMI 2.0 call-sequence state machine of the native units (fmus/native/runtime/
 *      vl_lifecycle.h, the same table): a call its state does not allow returns fmi2Error with
 *      a message naming the function and the state, and never reaches the unit. The unit
 *      (fmus/base.py) tells the shim when a model error latches it, by a message of the private
 *      category "vlLatched" that the host never sees: the shim is then in state "error".
 *      fmi2Get*Status are answered here; the FMU state carries the shim's state and time.
 *
 * Everything else (values, the unit's own checks of time and step size) passes through.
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
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "vl_lifecycle.h"

#define INNER_NAME "varload-pythonfmu-export.so"
#define LATCH_CATEGORY "vlLatched" /* fmus/base.py LATCH_CATEGORY */
#define MESSAGE_MAX 2048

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
    int error_seen;               /* an fmi2Error message arrived during the current call */
    unsigned log_enabled;         /* VlLogCategory bits the host switched on */
    unsigned state;               /* VlState */
    double time;                  /* where the last step ended (the start time before) */
    fmi2Status last_step;         /* fmi2DoStepStatus */
    char name[256];               /* the instance name, for the shim's own messages */
    char failure[MESSAGE_MAX];    /* the message that latched the unit */
} Shim;

/* what the shim's fmi2FMUstate points to: the unit's state and the shim's */
typedef struct {
    fmi2FMUstate inner;
    unsigned state;
    double time;
} ShimState;

#define SHIM_STATE_MAGIC "VSH1"
#define SHIM_STATE_HEADER 16      /* magic, uint32 state, double time */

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

/* a message to the host, if its category is enabled (errors always), escaped for FMI 2 */
static void to_host(Shim *s, fmi2String name, fmi2Status status, const char *message) {
    char escaped[2 * MESSAGE_MAX + 64];
    if (s->host.logger == NULL || message == NULL || !vl_log_shown(s->log_enabled, (int)status)) return;
    s->host.logger(s->host.componentEnvironment, name, status,
                   vl_log_category_name(vl_log_category_of((int)status)),
                   vl_fmi2_escape(message, escaped, sizeof escaped));
}

/* the inner library passes each text as the format, without arguments */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = (Shim *)env;
    if (category != NULL && strcmp(category, LATCH_CATEGORY) == 0) {  /* base.py: a model error latched */
        s->state = VL_ERROR;
        if (message != NULL) snprintf(s->failure, sizeof s->failure, "%s", message);
        return;
    }
    if (status >= fmi2Error) s->error_seen = 1;
    to_host(s, name, status, message);
}

/* an error of the shim's own: "<instance>: <message>" */
static void refuse(Shim *s, const char *format, ...) {
    char message[MESSAGE_MAX], line[MESSAGE_MAX + 300];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    snprintf(line, sizeof line, "%s: %s", s->name, message);
    to_host(s, s->name, fmi2Error, line);
}

/* 1 (logged) if the state forbids ``call`` -- the native runtime's vl_refused_in_state */
static int refused(Shim *s, const char *function, VlCall call) {
    char allowed[160];
    unsigned mask = vl_allowed_states[0][call];
    if (vl_allowed(0, call, s->state)) return 0;
    vl_state_list(0, mask, allowed, sizeof allowed);
    if (s->state == VL_ERROR)
        refuse(s, "%s is not allowed in state error (only in %s): refused after an earlier error: %s",
               function, allowed, s->failure);
    else
        refuse(s, "%s is not allowed in state %s (only in %s)", function, vl_state_name(0, s->state), allowed);
    return 1;
}

/* a logEvents message "<instance>: <format>", format taking a state name, then the time */
static void log_event(Shim *s, const char *format, const char *state) {
    char message[256], line[600], t[40], *p;
    if (!vl_log_shown(s->log_enabled, fmi2OK)) return;
    snprintf(t, sizeof t, "%.17g", s->time);
    for (p = t; *p; p++)
        if (*p == ',') *p = '.';  /* a comma-decimal locale's point: the messages are C-locale */
    snprintf(message, sizeof message, format, state, t);
    snprintf(line, sizeof line, "%s: %s", s->name, message);
    to_host(s, s->name, fmi2OK, line);
}

static void transition(Shim *s, const char *function, unsigned to) {
    char format[200];
    snprintf(format, sizeof format, "%s: %s -> %%s at t = %%s s", function, vl_state_name(0, s->state));
    log_event(s, format, vl_state_name(0, to));
    s->state = to;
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
    s->log_enabled = loggingOn ? VL_LOG_ALL : 0;
    s->state = VL_INSTANTIATED;
    snprintf(s->name, sizeof s->name, "%s", instanceName ? instanceName : "");
    if (!load_inner(s)) {
        const char *why = dlerror();
        const char *hint = (why != NULL && strstr(why, "undefined symbol: _Py") != NULL)
            ? " -- the host process has no libpython: start it with LD_PRELOAD=<libpython3.x.so> and "
              "PYTHONPATH=<site-packages with numpy and scipy> (varload's docs/fmus.md: Using the FMUs in other tools)" : "";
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
    size_t bad = 0;
    if (s == NULL) return fmi2Error;
    if (refused(s, "fmi2SetDebugLogging", VL_CALL_SET_DEBUG_LOGGING)) return fmi2Error;
    if (vl_set_debug_logging(&s->log_enabled, loggingOn, n, (const char *const *)cats, &bad)) {
        refuse(s, "fmi2SetDebugLogging: unknown log category %s (categories[%zu]); this FMU has logEvents, "
               "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logStatusPending and logAll",
               cats && cats[bad] ? cats[bad] : "(null)", bad);
        return fmi2Error;
    }
    return fmi2OK;
}

#define S ((Shim *)c)
/* a host that ignores a failed fmi2Instantiate passes NULL on: answer fmi2Error, do not crash */
#define FORWARD(call) do { if (c == NULL) return fmi2Error; S->error_seen = 0; return mapped(S, S->f.call); } while (0)
/* the same after the state machine's check */
#define CHECKED(name, kind, call) do { \
        if (c == NULL || refused(S, "fmi2" #name, kind)) return fmi2Error; \
        FORWARD(call); \
    } while (0)
/* a call that moves the state machine when the unit accepts it (an error latched: see shim_logger) */
#define MOVING(name, kind, to, call) do { \
        fmi2Status st_; \
        if (c == NULL || refused(S, "fmi2" #name, kind)) return fmi2Error; \
        S->error_seen = 0; \
        st_ = mapped(S, S->f.call); \
        if (st_ <= fmi2Warning) transition(S, "fmi2" #name, to); \
        return st_; \
    } while (0)

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2SetupExperiment", VL_CALL_SETUP_EXPERIMENT)) return fmi2Error;
    S->error_seen = 0;
    st = mapped(S, S->f.SetupExperiment(S->inner, td, tol, t0, sd, t1));
    if (st <= fmi2Warning) S->time = t0;
    return st;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{ MOVING(EnterInitializationMode, VL_CALL_ENTER_INITIALIZATION, VL_INITIALIZATION_MODE, EnterInitializationMode(S->inner)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{ MOVING(ExitInitializationMode, VL_CALL_EXIT_INITIALIZATION, VL_STEP_MODE, ExitInitializationMode(S->inner)); }
fmi2Status fmi2Terminate(fmi2Component c) { MOVING(Terminate, VL_CALL_TERMINATE, VL_TERMINATED, Terminate(S->inner)); }
fmi2Status fmi2Reset(fmi2Component c)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2Reset", VL_CALL_RESET)) return fmi2Error;
    S->error_seen = 0;
    st = mapped(S, S->f.Reset(S->inner));
    if (st <= fmi2Warning) {
        transition(S, "fmi2Reset", VL_INSTANTIATED);
        S->time = 0.0, S->last_step = fmi2OK, S->failure[0] = '\0';
    }
    return st;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{ CHECKED(GetReal, VL_CALL_GET, GetReal(S->inner, vr, n, v)); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{ CHECKED(GetInteger, VL_CALL_GET, GetInteger(S->inner, vr, n, v)); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{ CHECKED(GetBoolean, VL_CALL_GET, GetBoolean(S->inner, vr, n, v)); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{ CHECKED(GetString, VL_CALL_GET, GetString(S->inner, vr, n, v)); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{ CHECKED(SetReal, VL_CALL_SET, SetReal(S->inner, vr, n, v)); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{ CHECKED(SetInteger, VL_CALL_SET, SetInteger(S->inner, vr, n, v)); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{ CHECKED(SetBoolean, VL_CALL_SET, SetBoolean(S->inner, vr, n, v)); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{ CHECKED(SetString, VL_CALL_SET, SetString(S->inner, vr, n, v)); }

/* -- FMU state: the unit's, wrapped with the shim's state and time --------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st)
{
    ShimState *w;
    fmi2Status status;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2GetFMUstate", VL_CALL_FMU_STATE)) return fmi2Error;
    if (st == NULL) {
        refuse(S, "fmi2GetFMUstate: NULL FMUstate pointer");
        return fmi2Error;
    }
    w = *st ? (ShimState *)*st : (ShimState *)calloc(1, sizeof *w);  /* FMI: a non-NULL state is reused */
    if (w == NULL) {
        refuse(S, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    S->error_seen = 0;
    status = mapped(S, S->f.GetFMUstate(S->inner, &w->inner));
    if (status > fmi2Warning) {
        if (w != *st) free(w);
        return status;
    }
    w->state = S->state, w->time = S->time;
    *st = w;
    return status;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st)
{
    const ShimState *w = (const ShimState *)st;
    fmi2Status status;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2SetFMUstate", VL_CALL_FMU_STATE)) return fmi2Error;
    if (w == NULL) {
        refuse(S, "fmi2SetFMUstate: NULL FMUstate");
        return fmi2Error;
    }
    S->error_seen = 0;
    status = mapped(S, S->f.SetFMUstate(S->inner, w->inner));
    if (status <= fmi2Warning) {
        S->state = w->state, S->time = w->time;
        if (S->state != VL_ERROR) S->failure[0] = '\0';
        log_event(S, "fmi2SetFMUstate: restored a state in %s at t = %s s", vl_state_name(0, S->state));
    }
    return status;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st)
{
    ShimState *w;
    fmi2Status status;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2FreeFMUstate", VL_CALL_FMU_STATE)) return fmi2Error;
    if (st == NULL || *st == NULL) return fmi2OK;
    w = (ShimState *)*st;
    S->error_seen = 0;
    status = mapped(S, S->f.FreeFMUstate(S->inner, &w->inner));
    free(w);
    *st = NULL;
    return status;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *size)
{
    fmi2Status status;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2SerializedFMUstateSize", VL_CALL_FMU_STATE)) return fmi2Error;
    if (st == NULL || size == NULL) {
        refuse(S, "fmi2SerializedFMUstateSize: NULL FMUstate or size");
        return fmi2Error;
    }
    S->error_seen = 0;
    status = mapped(S, S->f.SerializedFMUstateSize(S->inner, ((ShimState *)st)->inner, size));
    if (status <= fmi2Warning) *size += SHIM_STATE_HEADER;
    return status;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t size)
{
    const ShimState *w = (const ShimState *)st;
    uint32_t state;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2SerializeFMUstate", VL_CALL_FMU_STATE)) return fmi2Error;
    if (w == NULL || b == NULL || size < SHIM_STATE_HEADER) {
        refuse(S, "fmi2SerializeFMUstate: needs a state and a buffer of fmi2SerializedFMUstateSize bytes (got %zu)", size);
        return fmi2Error;
    }
    state = w->state;
    memcpy(b, SHIM_STATE_MAGIC, 4);
    memcpy(b + 4, &state, 4);
    memcpy(b + 8, &w->time, 8);
    FORWARD(SerializeFMUstate(S->inner, w->inner, b + SHIM_STATE_HEADER, size - SHIM_STATE_HEADER));
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *st)
{
    ShimState *w;
    uint32_t state = 0;
    fmi2Status status;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2DeSerializeFMUstate", VL_CALL_FMU_STATE)) return fmi2Error;
    if (b != NULL && size >= SHIM_STATE_HEADER) memcpy(&state, b + 4, 4);
    if (b == NULL || st == NULL || size < SHIM_STATE_HEADER || memcmp(b, SHIM_STATE_MAGIC, 4) != 0 ||
        !(state == VL_INSTANTIATED || state == VL_INITIALIZATION_MODE || state == VL_STEP_MODE ||
          state == VL_TERMINATED || state == VL_ERROR)) {
        refuse(S, "fmi2DeSerializeFMUstate: %zu bytes that are not a state this FMU serialized", size);
        return fmi2Error;
    }
    w = *st ? (ShimState *)*st : (ShimState *)calloc(1, sizeof *w);
    if (w == NULL) {
        refuse(S, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    S->error_seen = 0;
    status = mapped(S, S->f.DeSerializeFMUstate(S->inner, b + SHIM_STATE_HEADER, size - SHIM_STATE_HEADER, &w->inner));
    if (status > fmi2Warning) {
        if (w != *st) free(w);
        return status;
    }
    w->state = state;
    memcpy(&w->time, b + 8, 8);
    *st = w;
    return status;
}

/* -- unsupported by every unit: pythonfmu's own answer ----------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{ FORWARD(GetDirectionalDerivative(S->inner, u, nu, z, nz, dv, dz)); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{ FORWARD(SetRealInputDerivatives(S->inner, vr, n, order, v)); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[])
{ FORWARD(GetRealOutputDerivatives(S->inner, vr, n, order, v)); }
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(CancelStep(S->inner)); }

/* the unit checks h and the time against its own (fmus/base.py do_step) */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if (refused(S, "fmi2DoStep", VL_CALL_DO_STEP)) {
        S->last_step = fmi2Error;
        return fmi2Error;
    }
    S->error_seen = 0;
    st = mapped(S, S->f.DoStep(S->inner, t, h, noPrior));
    if (st <= fmi2Warning) S->time = t + h;
    S->last_step = st;
    return st;
}

/* -- status: as the native units answer (fmi2_api.c), the unit is synchronous ------------------ */
static fmi2Status status_kind(Shim *s, const char *function, fmi2StatusKind k, int served, const void *value)
{
    static const char *kinds[] = {"fmi2DoStepStatus", "fmi2PendingStatus", "fmi2LastSuccessfulTime", "fmi2Terminated"};
    char line[512];
    if (refused(s, function, VL_CALL_GET_STATUS)) return fmi2Error;
    if (value == NULL) {
        refuse(s, "%s: NULL value pointer", function);
        return fmi2Error;
    }
    if ((int)k == served) return fmi2OK;
    snprintf(line, sizeof line, "%s: %s: no status of kind %s%s", s->name, function,
             (unsigned)k < 4 ? kinds[k] : "(unknown)", (unsigned)k < 4 ? " here" : "");
    to_host(s, s->name, fmi2Discard, line);
    return fmi2Discard;
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if ((st = status_kind(S, "fmi2GetStatus", k, fmi2DoStepStatus, v)) == fmi2OK) *v = S->last_step;
    return st;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if ((st = status_kind(S, "fmi2GetRealStatus", k, fmi2LastSuccessfulTime, v)) == fmi2OK) *v = S->time;
    return st;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    if (c == NULL) return fmi2Error;
    return status_kind(S, "fmi2GetIntegerStatus", k, -1, v);  /* FMI 2 has no kind for it */
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if ((st = status_kind(S, "fmi2GetBooleanStatus", k, fmi2Terminated, v)) == fmi2OK) *v = fmi2False;
    return st;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    fmi2Status st;
    if (c == NULL) return fmi2Error;
    if ((st = status_kind(S, "fmi2GetStringStatus", k, fmi2PendingStatus, v)) == fmi2OK)
        *v = "no fmi2DoStep is pending (the FMU steps synchronously)";
    return st;
}
