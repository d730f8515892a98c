/* FMI 2.0 co-simulation functions over the varload runtime. */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "varload_runtime.h"

/* a copy of the host's logger, so the FMU does not depend on the callback struct staying alive */
typedef struct {
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
} Host;

static const char *type_names[] = {"Real", "Integer", "Boolean"};

static void host_log(void *env, const char *instance, int status, const char *category,
                     const char *message)
{
    const Host *host = env;
    char escaped[2 * VL_MESSAGE_MAX + 64];
    if (!host->logger) return;
    host->logger(host->env, instance, (fmi2Status)status, category,
                 vl_fmi2_escape(message, escaped, sizeof escaped));
}

/* Every call starts with a clean call_failed: its status is that of this call only. */
static VlInstance *begin(fmi2Component c, const char *name)
{
    VlInstance *m = c;
    if (m) vl_begin(m, name);
    return m;
}

/* the instance, or NULL (an error naming the state is logged) if the state forbids ``call`` */
static VlInstance *enter(fmi2Component c, const char *name, VlCall call)
{
    VlInstance *m = begin(c, name);
    return m && !vl_refused_in_state(m, call) ? m : NULL;
}

static fmi2Status status(const VlInstance *m)
{
    return m->call_failed ? fmi2Error : fmi2OK;
}

static fmi2Status unsupported(fmi2Component c, const char *function)
{
    VlInstance *m = begin(c, function);
    if (!m) return fmi2Error;
    vl_refuse(m, "%s is not supported by this FMU", function);
    return fmi2Error;
}

/* 1 (logged) if nvr > 0 but an array is missing */
static int missing(VlInstance *m, const char *function, size_t nvr, const void *vr,
                   const void *values)
{
    if (nvr == 0 || (vr && values)) return 0;
    vl_refuse(m, "%s: NULL value reference or value array", function);
    return 1;
}

/* 1 (logged) if vr is a variable of another type; unknown references are vl_get's and vl_set's */
static int wrong_type(VlInstance *m, const char *function, fmi2ValueReference vr, VlType type)
{
    if (vr >= VL_N_VARIABLES || vl_variables[vr].type == type) return 0;
    vl_refuse(m, "%s: variable %s is of type %s, not %s", function, vl_variables[vr].name,
            type_names[vl_variables[vr].type], type_names[type]);
    return 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    VlInstance *m = enter(c, "fmi2SetDebugLogging", VL_CALL_SET_DEBUG_LOGGING);
    if (!m) return fmi2Error;
    vl_set_logging(m, loggingOn, nCategories, (const char *const *)categories);
    return status(m);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    const char *name = instanceName ? instanceName : "";
    Host *host;
    VlInstance *m;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "%s: fmuType %d is neither fmi2ModelExchange nor fmi2CoSimulation", name, (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, VL_GUID) != 0) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "%s: GUID %s does not match %s's %s", name, fmuGUID ? fmuGUID : "(null)",
                          VL_MODEL_IDENTIFIER, VL_GUID);
        return NULL;
    }
    host = malloc(sizeof *host);
    m = host ? vl_instantiate(name, fmuResourceLocation, host_log, host, loggingOn, 0,
                                  fmuType == fmi2ModelExchange) : NULL;
    if (!m) {
        free(host);
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "%s: out of memory", name);
        return NULL;
    }
    host->logger = functions->logger;
    host->env = functions->componentEnvironment;
    return m;
}

void fmi2FreeInstance(fmi2Component c)
{
    VlInstance *m = c;
    Host *host;
    if (!m) return;
    host = m->log_env;
    vl_free(m);
    free(host);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    VlInstance *m = enter(c, "fmi2SetupExperiment", VL_CALL_SETUP_EXPERIMENT);
    (void)toleranceDefined, (void)tolerance; /* fixed-step RK4 or exact: no tolerance to meet */
    if (!m) return fmi2Error;
    vl_setup(m, startTime, stopTimeDefined, stopTime);
    return status(m);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    VlInstance *m = enter(c, "fmi2EnterInitializationMode", VL_CALL_ENTER_INITIALIZATION);
    if (!m) return fmi2Error;
    vl_enter_initialization(m);
    return status(m);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    VlInstance *m = enter(c, "fmi2ExitInitializationMode", VL_CALL_EXIT_INITIALIZATION);
    if (!m) return fmi2Error;
    vl_exit_initialization(m);
    return status(m);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    VlInstance *m = enter(c, "fmi2Terminate", VL_CALL_TERMINATE);
    if (!m) return fmi2Error;
    vl_terminate(m);
    return status(m);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    VlInstance *m = enter(c, "fmi2Reset", VL_CALL_RESET);
    if (!m) return fmi2Error;
    vl_reset(m);
    return status(m);
}

/* -- variables: every value is a double in s.v; a failed element does not stop the others -- */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    VlInstance *m = enter(c, "fmi2GetReal", VL_CALL_GET);
    size_t i;
    if (!m || missing(m, "fmi2GetReal", nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (!vl_get_real_fast(m, vr[i], &value[i]) && !wrong_type(m, "fmi2GetReal", vr[i], VL_REAL))
            vl_get(m, vr[i], &value[i]);
    return status(m);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    VlInstance *m = enter(c, "fmi2GetInteger", VL_CALL_GET);
    double v;
    size_t i;
    if (!m || missing(m, "fmi2GetInteger", nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (!wrong_type(m, "fmi2GetInteger", vr[i], VL_INTEGER) && !vl_get(m, vr[i], &v))
            value[i] = (fmi2Integer)v;
    return status(m);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    VlInstance *m = enter(c, "fmi2GetBoolean", VL_CALL_GET);
    double v;
    size_t i;
    if (!m || missing(m, "fmi2GetBoolean", nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (!wrong_type(m, "fmi2GetBoolean", vr[i], VL_BOOLEAN) && !vl_get(m, vr[i], &v))
            value[i] = v != 0.0 ? fmi2True : fmi2False;
    return status(m);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    VlInstance *m = enter(c, "fmi2GetString", VL_CALL_GET);
    (void)vr, (void)value;
    if (!m) return fmi2Error;
    if (nvr > 0) vl_refuse(m, "fmi2GetString: %s has no String variables", VL_MODEL_IDENTIFIER);
    return status(m);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    VlInstance *m = enter(c, "fmi2SetReal", VL_CALL_SET);
    size_t i;
    if (!m || missing(m, "fmi2SetReal", nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (!vl_set_real_fast(m, vr[i], value[i]) && !wrong_type(m, "fmi2SetReal", vr[i], VL_REAL))
            vl_set(m, vr[i], value[i]);
    return status(m);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    VlInstance *m = enter(c, "fmi2SetInteger", VL_CALL_SET);
    size_t i;
    if (!m || missing(m, "fmi2SetInteger", nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (!wrong_type(m, "fmi2SetInteger", vr[i], VL_INTEGER))
            vl_set(m, vr[i], (double)value[i]);
    return status(m);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    VlInstance *m = enter(c, "fmi2SetBoolean", VL_CALL_SET);
    size_t i;
    if (!m || missing(m, "fmi2SetBoolean", nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (!wrong_type(m, "fmi2SetBoolean", vr[i], VL_BOOLEAN))
            vl_set(m, vr[i], value[i] ? 1.0 : 0.0);
    return status(m);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    VlInstance *m = enter(c, "fmi2SetString", VL_CALL_SET);
    (void)vr, (void)value;
    if (!m) return fmi2Error;
    if (nvr > 0) vl_refuse(m, "fmi2SetString: %s has no String variables", VL_MODEL_IDENTIFIER);
    return status(m);
}

/* -- FMU state: a malloc'd copy of VlSaved ------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    VlInstance *m = enter(c, "fmi2GetFMUstate", VL_CALL_FMU_STATE);
    VlSaved *saved;
    if (!m) return fmi2Error;
    if (!FMUstate) {
        vl_refuse(m, "fmi2GetFMUstate: NULL FMUstate pointer");
        return fmi2Error;
    }
    saved = *FMUstate ? *FMUstate : malloc(sizeof *saved); /* FMI: a non-NULL state is reused */
    if (!saved) {
        vl_refuse(m, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    *saved = m->s;
    *FMUstate = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    char t[32];
    VlInstance *m = enter(c, "fmi2SetFMUstate", VL_CALL_FMU_STATE);
    if (!m) return fmi2Error;
    if (!FMUstate) {
        vl_refuse(m, "fmi2SetFMUstate: NULL FMUstate");
        return fmi2Error;
    }
    m->s = *(const VlSaved *)FMUstate;
    vl_after_state_restore(m);
    if (vl_log_shown(m->log_enabled, 0)) /* vl_repr costs microseconds: a rollback master restores often */
        vl_log(m, 0, "%s: restored a state in %s at t = %s s", m->call, vl_state_name(m->fmi3, m->s.state),
               vl_repr(m->s.time, t));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    if (!enter(c, "fmi2FreeFMUstate", VL_CALL_FMU_STATE)) return fmi2Error;
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    if (!enter(c, "fmi2SerializedFMUstateSize", VL_CALL_FMU_STATE) || !size) return fmi2Error;
    *size = vl_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    VlInstance *m = enter(c, "fmi2SerializeFMUstate", VL_CALL_FMU_STATE);
    if (!m) return fmi2Error;
    if (!FMUstate || !serializedState || vl_serialize_state(FMUstate, serializedState, size)) {
        vl_refuse(m, "fmi2SerializeFMUstate: needs a state and a buffer of %zu bytes (got %zu)",
                vl_serialized_size(), size);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    VlInstance *m = enter(c, "fmi2DeSerializeFMUstate", VL_CALL_FMU_STATE);
    VlSaved *saved;
    if (!m) return fmi2Error;
    if (!serializedState || !FMUstate) {
        vl_refuse(m, "fmi2DeSerializeFMUstate: NULL buffer or FMUstate pointer");
        return fmi2Error;
    }
    saved = *FMUstate ? *FMUstate : malloc(sizeof *saved);
    if (!saved) {
        vl_refuse(m, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    if (vl_deserialize_state(m, serializedState, size, saved)) {
        if (saved != *FMUstate) free(saved);
        return fmi2Error;
    }
    *FMUstate = saved;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    VlInstance *m = enter(c, "fmi2GetDirectionalDerivative", VL_CALL_DIRECTIONAL);
    size_t unknowns[VL_N_VARIABLES], knowns[VL_N_VARIABLES], i;
    if (!m) return fmi2Error;
    if (nUnknown > VL_N_VARIABLES || nKnown > VL_N_VARIABLES) {
        vl_refuse(m, "fmi2GetDirectionalDerivative: %zu unknowns and %zu knowns, more than the %d variables",
                  nUnknown, nKnown, VL_N_VARIABLES);
        return fmi2Error;
    }
    if ((nUnknown && !vUnknown_ref) || (nKnown && !vKnown_ref)) {
        vl_refuse(m, "fmi2GetDirectionalDerivative: NULL value reference array");
        return fmi2Error;
    }
    for (i = 0; i < nUnknown; i++) unknowns[i] = vUnknown_ref[i];
    for (i = 0; i < nKnown; i++) knowns[i] = vKnown_ref[i];
    vl_directional(m, unknowns, nUnknown, knowns, nKnown, dvKnown, dvUnknown);
    return status(m);
}

/* -- co-simulation ------------------------------------------------------------------------- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    VlInstance *m = enter(c, "fmi2DoStep", VL_CALL_DO_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!m) {
        if (c) ((VlInstance *)c)->last_step_status = fmi2Error;
        return fmi2Error;
    }
    vl_do_step(m, currentCommunicationPoint, communicationStepSize);
    m->last_step_status = status(m);
    return status(m);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep");
}

/* fmi2DoStep is synchronous (never fmi2Pending) and never fmi2Discard: each kind has one answer.
 * A kind the function does not serve is fmi2Discard ("not able to return the status"). */
static fmi2Status status_kind(VlInstance *m, const char *function, fmi2StatusKind s, fmi2StatusKind served,
                              const void *value)
{
    static const char *kinds[] = {"fmi2DoStepStatus", "fmi2PendingStatus", "fmi2LastSuccessfulTime",
                                  "fmi2Terminated"};
    if (!value) {
        vl_refuse(m, "%s: NULL value pointer", function);
        return fmi2Error;
    }
    if ((int)s == (int)served) return fmi2OK;
    vl_log(m, fmi2Discard, "%s: no status of kind %s%s", function,
           (unsigned)s < 4 ? kinds[s] : "(unknown)", (unsigned)s < 4 ? " here" : "");
    return fmi2Discard;
}

/* the status of the last fmi2DoStep (fmi2OK, or fmi2Error if it was refused) */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    VlInstance *m = enter(c, "fmi2GetStatus", VL_CALL_GET_STATUS);
    fmi2Status answer;
    if (!m) return fmi2Error;
    if ((answer = status_kind(m, "fmi2GetStatus", s, fmi2DoStepStatus, value)) == fmi2OK)
        *value = (fmi2Status)m->last_step_status;
    return answer;
}

/* the end of the last completed step (the start time before the first) */
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    VlInstance *m = enter(c, "fmi2GetRealStatus", VL_CALL_GET_STATUS);
    fmi2Status answer;
    if (!m) return fmi2Error;
    if ((answer = status_kind(m, "fmi2GetRealStatus", s, fmi2LastSuccessfulTime, value)) == fmi2OK)
        *value = m->s.time;
    return answer;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    VlInstance *m = enter(c, "fmi2GetIntegerStatus", VL_CALL_GET_STATUS);
    if (!m) return fmi2Error;
    return status_kind(m, "fmi2GetIntegerStatus", s, (fmi2StatusKind)-1, value); /* FMI 2 has no kind for it */
}

/* fmi2Terminated: the unit never asks the master to end the simulation */
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    VlInstance *m = enter(c, "fmi2GetBooleanStatus", VL_CALL_GET_STATUS);
    fmi2Status answer;
    if (!m) return fmi2Error;
    if ((answer = status_kind(m, "fmi2GetBooleanStatus", s, fmi2Terminated, value)) == fmi2OK)
        *value = fmi2False;
    return answer;
}

/* fmi2PendingStatus: nothing is ever pending */
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    VlInstance *m = enter(c, "fmi2GetStringStatus", VL_CALL_GET_STATUS);
    fmi2Status answer;
    if (!m) return fmi2Error;
    if ((answer = status_kind(m, "fmi2GetStringStatus", s, fmi2PendingStatus, value)) == fmi2OK)
        *value = "no fmi2DoStep is pending (the FMU steps synchronously)";
    return answer;
}
