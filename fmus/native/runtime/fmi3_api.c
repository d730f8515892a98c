/* FMI 3.0 co-simulation functions over the varload runtime (beside fmi2_api.c: one model, two
 * FMI wrappers, as the Modelica Reference-FMUs do).
 *
 * Types: FMI 2 Real, Integer and Boolean are fmi3Float64, fmi3Int32 and fmi3Boolean here; a unit
 * has no variable of any other type and no arrays (nValues == nValueReferences). FMI 3 wants
 * exactly one independent variable: "time", value reference VL_N_VARIABLES (after the model's
 * 0 .. n-1), read-only; fmus/native/fmi3.py writes it so into the modelDescription. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "varload_runtime.h"

#define VR_TIME ((fmi3ValueReference)VL_N_VARIABLES)

/* a copy of the host's logger, so the FMU does not depend on the host's arguments staying alive */
typedef struct {
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
} Host;

static const char *type_names[] = {"Float64", "Int32", "Boolean"};

/* VlLogger (env, instance, status, category, message) -> FMI 3 (env, status, category, message);
 * the runtime's error messages already start with the instance name */
static void host_log(void *env, const char *instance, int status, const char *category,
                     const char *message)
{
    const Host *host = env;
    (void)instance;
    if (host->logger) host->logger(host->env, (fmi3Status)status, category, message);
}

/* Every call starts with a clean call_failed: its status is that of this call only. */
static VlInstance *begin(fmi3Instance instance, const char *name)
{
    VlInstance *m = instance;
    if (m) vl_begin(m, name);
    return m;
}

/* the instance, or NULL (an error naming the state is logged) if the state forbids ``call`` */
static VlInstance *enter(fmi3Instance instance, const char *name, VlCall call)
{
    VlInstance *m = begin(instance, name);
    return m && !vl_refused_in_state(m, call) ? m : NULL;
}

static fmi3Status status(const VlInstance *m)
{
    return m->call_failed ? fmi3Error : fmi3OK;
}

static fmi3Status unsupported(fmi3Instance instance, const char *function)
{
    VlInstance *m = begin(instance, function);
    if (!m) return fmi3Error;
    vl_refuse(m, "%s is not supported by this FMU (Model Exchange and co-simulation without event "
              "mode, clocks, adjoint or output derivatives)", function);
    return fmi3Error;
}

static VlType type_of(fmi3ValueReference vr)  /* vr <= VR_TIME */
{
    return vr == VR_TIME ? VL_REAL : vl_variables[vr].type;
}

static const char *name_of(fmi3ValueReference vr)  /* vr <= VR_TIME */
{
    return vr == VR_TIME ? "time" : vl_variables[vr].name;
}

/* 1 (logged) if nvr > 0 but an array is missing, or nValues is not nvr (all variables scalar) */
static int bad_arrays(VlInstance *m, const char *function, size_t nvr, const void *vr,
                      const void *values, size_t n_values)
{
    if (nvr > 0 && !(vr && values)) {
        vl_refuse(m, "%s: NULL value reference or value array", function);
        return 1;
    }
    if (n_values != nvr) {
        vl_refuse(m, "%s: nValues = %zu but nValueReferences = %zu (%s has no array variables)",
                  function, n_values, nvr, VL_MODEL_IDENTIFIER);
        return 1;
    }
    return 0;
}

/* 1 (logged) if vr is a variable of another type; unknown references are vl_get's and vl_set's */
static int wrong_type(VlInstance *m, const char *function, fmi3ValueReference vr, VlType type)
{
    if (vr > VR_TIME || type_of(vr) == type) return 0;
    vl_refuse(m, "%s: variable %s is of type %s, not %s", function, name_of(vr),
              type_names[type_of(vr)], type_names[type]);
    return 1;
}

/* the getters and setters of the types no unit has: fmi3Error as soon as anything is asked */
static fmi3Status no_variables(fmi3Instance instance, const char *function, const char *type,
                               const fmi3ValueReference vr[], size_t nvr)
{
    VlInstance *m = enter(instance, function, strncmp(function, "fmi3Get", 7) == 0 ? VL_CALL_GET : VL_CALL_SET);
    if (!m) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    if (vr && vr[0] <= VR_TIME)
        vl_refuse(m, "%s: %s has no %s variables (value reference %lu is %s, a %s)", function,
                  VL_MODEL_IDENTIFIER, type, (unsigned long)vr[0], name_of(vr[0]),
                  type_names[type_of(vr[0])]);
    else
        vl_refuse(m, "%s: %s has no %s variables", function, VL_MODEL_IDENTIFIER, type);
    return fmi3Error;
}

/* -- common functions ---------------------------------------------------------------------- */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    VlInstance *m = enter(instance, "fmi3SetDebugLogging", VL_CALL_SET_DEBUG_LOGGING);
    if (!m) return fmi3Error;
    vl_set_logging(m, loggingOn, nCategories, (const char *const *)categories);
    return status(m);
}

/* an error before there is an instance: straight to the host's logger (which may be NULL) */
static void host_error(fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                       const char *name, const char *format, ...)
{
    char what[VL_MESSAGE_MAX], message[2 * VL_MESSAGE_MAX];
    va_list args;
    if (!logger) return;
    va_start(args, format);
    vsnprintf(what, sizeof what, format, args);
    va_end(args);
    snprintf(message, sizeof message, "%s: %s", name, what);
    logger(env, fmi3Error, "logStatusError", message);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn,
        (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    host_error(instanceEnvironment, logMessage, instanceName ? instanceName : "",
               "%s is a co-simulation FMU only (no scheduled execution)", VL_MODEL_IDENTIFIER);
    return NULL;
}

/* an instance for Model Exchange (me) or co-simulation, after the token is checked */
static fmi3Instance instantiate(fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
                                fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                fmi3LogMessageCallback logMessage, int me)
{
    const char *name = instanceName ? instanceName : "";
    Host *host;
    VlInstance *m;
    if (!instantiationToken || strcmp(instantiationToken, VL_GUID) != 0) {
        host_error(instanceEnvironment, logMessage, name,
                   "instantiation token %s does not match %s's %s",
                   instantiationToken ? instantiationToken : "(null)", VL_MODEL_IDENTIFIER, VL_GUID);
        return NULL;
    }
    host = malloc(sizeof *host);
    m = host ? vl_instantiate(name, resourcePath, host_log, host, loggingOn, 1, me) : NULL;
    if (!m) {
        free(host);
        host_error(instanceEnvironment, logMessage, name, "%s", "out of memory");
        return NULL;
    }
    host->logger = logMessage;
    host->env = instanceEnvironment;
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)visible;
    return instantiate(instanceName, instantiationToken, resourcePath, loggingOn, instanceEnvironment,
                       logMessage, 1);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    /* never returns early and provides no intermediate update: those arguments change nothing */
    (void)visible, (void)earlyReturnAllowed, (void)requiredIntermediateVariables,
        (void)nRequiredIntermediateVariables, (void)intermediateUpdate;
    if (eventModeUsed) {
        host_error(instanceEnvironment, logMessage, instanceName ? instanceName : "",
                   "%s has no event mode (hasEventMode = false): instantiate it with "
                   "eventModeUsed = false", VL_MODEL_IDENTIFIER);
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, resourcePath, loggingOn, instanceEnvironment,
                       logMessage, 0);
}

void fmi3FreeInstance(fmi3Instance instance)
{
    VlInstance *m = instance;
    Host *host;
    if (!m) return;
    host = m->log_env;
    vl_free(m);
    free(host);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    VlInstance *m = enter(instance, "fmi3EnterInitializationMode", VL_CALL_ENTER_INITIALIZATION);
    (void)toleranceDefined, (void)tolerance; /* fixed-step RK4 or exact: no tolerance to meet */
    if (!m || vl_setup(m, startTime, stopTimeDefined, stopTime)) return fmi3Error;
    vl_enter_initialization(m);
    return status(m);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    VlInstance *m = enter(instance, "fmi3ExitInitializationMode", VL_CALL_EXIT_INITIALIZATION);
    if (!m) return fmi3Error;
    vl_exit_initialization(m);
    return status(m);
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    VlInstance *m = enter(instance, "fmi3Terminate", VL_CALL_TERMINATE);
    if (!m) return fmi3Error;
    vl_terminate(m);
    return status(m);
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    VlInstance *m = enter(instance, "fmi3Reset", VL_CALL_RESET);
    if (!m) return fmi3Error;
    vl_reset(m);
    return status(m);
}

/* -- variables: every value is a double in s.v; a failed element does not stop the others -- */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    VlInstance *m = enter(instance, "fmi3GetFloat64", VL_CALL_GET);
    size_t i;
    if (!m || bad_arrays(m, "fmi3GetFloat64", nValueReferences, valueReferences, values, nValues))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (valueReferences[i] == VR_TIME)
            values[i] = m->s.time;
        else if (!vl_get_real_fast(m, valueReferences[i], &values[i]) &&
                 !wrong_type(m, "fmi3GetFloat64", valueReferences[i], VL_REAL))
            vl_get(m, valueReferences[i], &values[i]);
    return status(m);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    VlInstance *m = enter(instance, "fmi3GetInt32", VL_CALL_GET);
    double v;
    size_t i;
    if (!m || bad_arrays(m, "fmi3GetInt32", nValueReferences, valueReferences, values, nValues))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (!wrong_type(m, "fmi3GetInt32", valueReferences[i], VL_INTEGER) &&
            !vl_get(m, valueReferences[i], &v))
            values[i] = (fmi3Int32)v;
    return status(m);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    VlInstance *m = enter(instance, "fmi3GetBoolean", VL_CALL_GET);
    double v;
    size_t i;
    if (!m || bad_arrays(m, "fmi3GetBoolean", nValueReferences, valueReferences, values, nValues))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (!wrong_type(m, "fmi3GetBoolean", valueReferences[i], VL_BOOLEAN) &&
            !vl_get(m, valueReferences[i], &v))
            values[i] = v != 0.0 ? fmi3True : fmi3False;
    return status(m);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    VlInstance *m = enter(instance, "fmi3SetFloat64", VL_CALL_SET);
    size_t i;
    if (!m || bad_arrays(m, "fmi3SetFloat64", nValueReferences, valueReferences, values, nValues))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (valueReferences[i] == VR_TIME)
            vl_refuse(m, "fmi3SetFloat64: cannot set the independent variable time");
        else if (!vl_set_real_fast(m, valueReferences[i], values[i]) &&
                 !wrong_type(m, "fmi3SetFloat64", valueReferences[i], VL_REAL))
            vl_set(m, valueReferences[i], values[i]);
    return status(m);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    VlInstance *m = enter(instance, "fmi3SetInt32", VL_CALL_SET);
    size_t i;
    if (!m || bad_arrays(m, "fmi3SetInt32", nValueReferences, valueReferences, values, nValues))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (!wrong_type(m, "fmi3SetInt32", valueReferences[i], VL_INTEGER))
            vl_set(m, valueReferences[i], (double)values[i]);
    return status(m);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    VlInstance *m = enter(instance, "fmi3SetBoolean", VL_CALL_SET);
    size_t i;
    if (!m || bad_arrays(m, "fmi3SetBoolean", nValueReferences, valueReferences, values, nValues))
        return fmi3Error;
    for (i = 0; i < nValueReferences; i++)
        if (!wrong_type(m, "fmi3SetBoolean", valueReferences[i], VL_BOOLEAN))
            vl_set(m, valueReferences[i], values[i] ? 1.0 : 0.0);
    return status(m);
}

/* the types no unit has */
#define NO_GETTER(Type, T)                                                                    \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, T values[], size_t nValues)            \
    {                                                                                         \
        (void)values, (void)nValues;                                                          \
        return no_variables(instance, "fmi3Get" #Type, #Type, valueReferences, nValueReferences); \
    }
#define NO_SETTER(Type, T)                                                                    \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const T values[], size_t nValues)      \
    {                                                                                         \
        (void)values, (void)nValues;                                                          \
        return no_variables(instance, "fmi3Set" #Type, #Type, valueReferences, nValueReferences); \
    }
#define NO_TYPE(Type, T) NO_GETTER(Type, T) NO_SETTER(Type, T)

NO_TYPE(Float32, fmi3Float32)
NO_TYPE(Int8, fmi3Int8)
NO_TYPE(UInt8, fmi3UInt8)
NO_TYPE(Int16, fmi3Int16)
NO_TYPE(UInt16, fmi3UInt16)
NO_TYPE(UInt32, fmi3UInt32)
NO_TYPE(Int64, fmi3Int64)
NO_TYPE(UInt64, fmi3UInt64)
NO_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return no_variables(instance, "fmi3GetBinary", "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return no_variables(instance, "fmi3SetBinary", "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return no_variables(instance, "fmi3GetClock", "Clock", valueReferences, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return no_variables(instance, "fmi3SetClock", "Clock", valueReferences, nValueReferences);
}

/* -- variable dependencies: the modelDescription's, no per-element ones -------------------- */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference, (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents,
        (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

/* -- FMU state: a malloc'd copy of VlSaved ------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    VlInstance *m = enter(instance, "fmi3GetFMUState", VL_CALL_FMU_STATE);
    VlSaved *saved;
    if (!m) return fmi3Error;
    if (!FMUState) {
        vl_refuse(m, "fmi3GetFMUState: NULL FMUState pointer");
        return fmi3Error;
    }
    saved = *FMUState ? *FMUState : malloc(sizeof *saved); /* FMI: a non-NULL state is reused */
    if (!saved) {
        vl_refuse(m, "fmi3GetFMUState: out of memory");
        return fmi3Error;
    }
    *saved = m->s;
    *FMUState = saved;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    char t[32];
    VlInstance *m = enter(instance, "fmi3SetFMUState", VL_CALL_FMU_STATE);
    if (!m) return fmi3Error;
    if (!FMUState) {
        vl_refuse(m, "fmi3SetFMUState: NULL FMUState");
        return fmi3Error;
    }
    m->s = *(const VlSaved *)FMUState;
    vl_after_state_restore(m);
    if (vl_log_shown(m->log_enabled, 0)) /* vl_repr costs microseconds: a rollback master restores often */
        vl_log(m, 0, "%s: restored a state in %s at t = %s s", m->call, vl_state_name(m->fmi3, m->s.state),
               vl_repr(m->s.time, t));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    if (!enter(instance, "fmi3FreeFMUState", VL_CALL_FMU_STATE)) return fmi3Error;
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    (void)FMUState;
    if (!enter(instance, "fmi3SerializedFMUStateSize", VL_CALL_FMU_STATE) || !size) return fmi3Error;
    *size = vl_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    VlInstance *m = enter(instance, "fmi3SerializeFMUState", VL_CALL_FMU_STATE);
    if (!m) return fmi3Error;
    if (!FMUState || !serializedState ||
        vl_serialize_state(FMUState, (char *)serializedState, size)) {
        vl_refuse(m, "fmi3SerializeFMUState: needs a state and a buffer of %zu bytes (got %zu)",
                  vl_serialized_size(), size);
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    VlInstance *m = enter(instance, "fmi3DeserializeFMUState", VL_CALL_FMU_STATE);
    VlSaved *saved;
    if (!m) return fmi3Error;
    if (!serializedState || !FMUState) {
        vl_refuse(m, "fmi3DeserializeFMUState: NULL buffer or FMUState pointer");
        return fmi3Error;
    }
    saved = *FMUState ? *FMUState : malloc(sizeof *saved);
    if (!saved) {
        vl_refuse(m, "fmi3DeserializeFMUState: out of memory");
        return fmi3Error;
    }
    if (vl_deserialize_state(m, (const char *)serializedState, size, saved)) {
        if (saved != *FMUState) free(saved);
        return fmi3Error;
    }
    *FMUState = saved;
    return fmi3OK;
}

/* -- partial derivatives (directional; no adjoint), configuration mode, clocks ------------ */
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    VlInstance *m = enter(instance, "fmi3GetDirectionalDerivative", VL_CALL_DIRECTIONAL);
    size_t u[VL_N_VARIABLES + 1], k[VL_N_VARIABLES + 1], i;
    if (!m) return fmi3Error;
    if (nSeed != nKnowns || nSensitivity != nUnknowns || nUnknowns > VL_N_VARIABLES || nKnowns > VL_N_VARIABLES) {
        vl_refuse(m, "fmi3GetDirectionalDerivative: nSeed = %zu for %zu knowns, nSensitivity = %zu for %zu "
                  "unknowns (all variables are scalars)", nSeed, nKnowns, nSensitivity, nUnknowns);
        return fmi3Error;
    }
    if ((nUnknowns && !unknowns) || (nKnowns && !knowns)) {
        vl_refuse(m, "fmi3GetDirectionalDerivative: NULL value reference array");
        return fmi3Error;
    }
    for (i = 0; i < nUnknowns; i++) u[i] = unknowns[i];
    for (i = 0; i < nKnowns; i++) k[i] = knowns[i];
    vl_directional(m, u, nUnknowns, k, nKnowns, seed, sensitivity);
    return status(m);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed,
        (void)sensitivity, (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions,
        (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

/* -- co-simulation ------------------------------------------------------------------------- */
/* from Event Mode into Step Mode: no unit has Event Mode, fmi3ExitInitializationMode enters Step Mode */
fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return enter(instance, "fmi3EnterStepMode", VL_CALL_ENTER_STEP_MODE) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

/* never an event, never early: the step is done (time + h) or failed (time stays) */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    VlInstance *m = enter(instance, "fmi3DoStep", VL_CALL_DO_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (m) vl_do_step(m, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime && instance) *lastSuccessfulTime = ((VlInstance *)instance)->s.time;
    return m ? status(m) : fmi3Error;
}

/* -- scheduled execution (never instantiated) ---------------------------------------------- */
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}
