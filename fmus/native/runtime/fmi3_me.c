/* FMI 3.0 Model Exchange functions over the varload runtime (varload_me.c); the instance comes
 * from fmi3InstantiateModelExchange (fmi3_api.c). */
#include <stddef.h>

#include "fmi3Functions.h"
#include "varload_runtime.h"

/* the instance, or NULL (an error naming the state is logged) if the state forbids ``call`` */
static VlInstance *enter(fmi3Instance instance, const char *name, VlCall call)
{
    VlInstance *m = instance;
    if (!m) return NULL;
    vl_begin(m, name);
    return vl_refused_in_state(m, call) ? NULL : m;
}

static fmi3Status status(const VlInstance *m)
{
    return m->call_failed ? fmi3Error : fmi3OK;
}

/* 1 (logged) if an array the call writes or reads is missing */
static int missing(VlInstance *m, size_t n, const void *array)
{
    if (n == 0 || array) return 0;
    vl_refuse(m, "%s: NULL array", m->call);
    return 1;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    VlInstance *m = enter(instance, "fmi3EnterEventMode", VL_CALL_ENTER_EVENT_MODE);
    if (!m) return fmi3Error;
    if (m->s.state != VL_EVENT_MODE) vl_transition(m, VL_EVENT_MODE);
    return fmi3OK;
}

/* no discrete states, no clocks: nothing to evaluate */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    VlInstance *m = enter(instance, "fmi3EvaluateDiscreteStates", VL_CALL_NEW_DISCRETE_STATES);
    return m ? fmi3OK : fmi3Error;
}

/* One pass: the domain is checked (a crossed indicator ends the run with the step's message)
 * and the next time event (the reference's step) is announced. */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    VlInstance *m = enter(instance, "fmi3UpdateDiscreteStates", VL_CALL_NEW_DISCRETE_STATES);
    double next = 0.0;
    if (!m) return fmi3Error;
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        vl_refuse(m, "fmi3UpdateDiscreteStates: NULL result pointer");
        return fmi3Error;
    }
    *discreteStatesNeedUpdate = *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = *valuesOfContinuousStatesChanged = fmi3False;
    if (vl_check_domain(m)) return fmi3Error;
    *nextEventTimeDefined = vl_next_event_time(m, &next) ? fmi3True : fmi3False;
    *nextEventTime = next;
    return status(m);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    VlInstance *m = enter(instance, "fmi3EnterContinuousTimeMode", VL_CALL_ENTER_CONTINUOUS_TIME_MODE);
    if (!m) return fmi3Error;
    vl_transition(m, VL_CONTINUOUS_TIME_MODE);
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    VlInstance *m = enter(instance, "fmi3CompletedIntegratorStep", VL_CALL_COMPLETED_INTEGRATOR_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!m) return fmi3Error;
    if (!enterEventMode || !terminateSimulation) {
        vl_refuse(m, "fmi3CompletedIntegratorStep: NULL enterEventMode or terminateSimulation");
        return fmi3Error;
    }
    *enterEventMode = *terminateSimulation = fmi3False;
    vl_check_domain(m);
    return status(m);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    VlInstance *m = enter(instance, "fmi3SetTime", VL_CALL_SET_TIME);
    if (!m) return fmi3Error;
    vl_set_time(m, time);
    return status(m);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    VlInstance *m = enter(instance, "fmi3SetContinuousStates", VL_CALL_SET_STATES);
    if (!m || missing(m, nContinuousStates, continuousStates)) return fmi3Error;
    vl_set_states(m, continuousStates, nContinuousStates);
    return status(m);
}

/* the getters that fill one array of the state's size (or the indicators') */
static fmi3Status fill(fmi3Instance instance, const char *name, double *array, size_t n,
                       int (*get)(VlInstance *, double *, size_t))
{
    VlInstance *m = enter(instance, name, VL_CALL_GET_STATES);
    if (!m || missing(m, n, array)) return fmi3Error;
    get(m, array, n);
    return status(m);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    return fill(instance, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates, vl_get_derivatives);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    return fill(instance, "fmi3GetEventIndicators", eventIndicators, nEventIndicators, vl_get_indicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    return fill(instance, "fmi3GetContinuousStates", continuousStates, nContinuousStates, vl_get_states);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    VlInstance *m = enter(instance, "fmi3GetNominalsOfContinuousStates", VL_CALL_GET_STATES);
    size_t i;
    if (!m || missing(m, nContinuousStates, nominals)) return fmi3Error;
    if (nContinuousStates != VL_N_STATES) {
        vl_refuse(m, "fmi3GetNominalsOfContinuousStates: %zu nominals asked, %s has %d states",
                  nContinuousStates, VL_MODEL_IDENTIFIER, VL_N_STATES);
        return fmi3Error;
    }
    for (i = 0; i < nContinuousStates; i++) nominals[i] = vl_nominals[i];
    return fmi3OK;
}

/* the numbers do not depend on the parameters' values: allowed in every state, as FMI 3 says */
static fmi3Status count(fmi3Instance instance, const char *name, size_t *out, size_t value)
{
    VlInstance *m = instance;
    if (!m) return fmi3Error;
    vl_begin(m, name);
    if (missing(m, 1, out)) return fmi3Error;
    *out = value;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    return count(instance, "fmi3GetNumberOfEventIndicators", nEventIndicators, VL_N_INDICATORS);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    return count(instance, "fmi3GetNumberOfContinuousStates", nContinuousStates, VL_N_STATES);
}
