/* FMI 2.0 Model Exchange functions over the varload runtime (varload_me.c). */
#include <stddef.h>

#include "fmi2Functions.h"
#include "varload_runtime.h"

/* the instance, or NULL (an error naming the state is logged) if the state forbids ``call`` */
static VlInstance *enter(fmi2Component c, const char *name, VlCall call)
{
    VlInstance *m = c;
    if (!m) return NULL;
    vl_begin(m, name);
    return vl_refused_in_state(m, call) ? NULL : m;
}

static fmi2Status status(const VlInstance *m)
{
    return m->call_failed ? fmi2Error : fmi2OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    VlInstance *m = enter(c, "fmi2EnterEventMode", VL_CALL_ENTER_EVENT_MODE);
    if (!m) return fmi2Error;
    if (m->s.state != VL_EVENT_MODE) vl_transition(m, VL_EVENT_MODE);
    return fmi2OK;
}

/* No discrete states: one pass. The domain is checked here (an indicator crossed ends the run
 * with the step's message) and the next time event (the reference's step) is announced. */
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    VlInstance *m = enter(c, "fmi2NewDiscreteStates", VL_CALL_NEW_DISCRETE_STATES);
    double next = 0.0;
    if (!m) return fmi2Error;
    if (!info) {
        vl_refuse(m, "fmi2NewDiscreteStates: NULL fmi2EventInfo");
        return fmi2Error;
    }
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    if (vl_check_domain(m)) return fmi2Error;
    info->nextEventTimeDefined = vl_next_event_time(m, &next) ? fmi2True : fmi2False;
    info->nextEventTime = next;
    return status(m);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    VlInstance *m = enter(c, "fmi2EnterContinuousTimeMode", VL_CALL_ENTER_CONTINUOUS_TIME_MODE);
    if (!m) return fmi2Error;
    vl_transition(m, VL_CONTINUOUS_TIME_MODE);
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    VlInstance *m = enter(c, "fmi2CompletedIntegratorStep", VL_CALL_COMPLETED_INTEGRATOR_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!m) return fmi2Error;
    if (!enterEventMode || !terminateSimulation) {
        vl_refuse(m, "fmi2CompletedIntegratorStep: NULL enterEventMode or terminateSimulation");
        return fmi2Error;
    }
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    vl_check_domain(m);
    return status(m);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    VlInstance *m = enter(c, "fmi2SetTime", VL_CALL_SET_TIME);
    if (!m) return fmi2Error;
    vl_set_time(m, time);
    return status(m);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    VlInstance *m = enter(c, "fmi2SetContinuousStates", VL_CALL_SET_STATES);
    if (!m) return fmi2Error;
    if (nx && !x) {
        vl_refuse(m, "fmi2SetContinuousStates: NULL state array");
        return fmi2Error;
    }
    vl_set_states(m, x, nx);
    return status(m);
}

/* the getters that fill one array of the state's size (or the indicators') */
static fmi2Status fill(fmi2Component c, const char *name, double *array, size_t n,
                       int (*get)(VlInstance *, double *, size_t))
{
    VlInstance *m = enter(c, name, VL_CALL_GET_STATES);
    if (!m) return fmi2Error;
    if (n && !array) {
        vl_refuse(m, "%s: NULL array", name);
        return fmi2Error;
    }
    get(m, array, n);
    return status(m);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    return fill(c, "fmi2GetDerivatives", derivatives, nx, vl_get_derivatives);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    return fill(c, "fmi2GetEventIndicators", eventIndicators, ni, vl_get_indicators);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    return fill(c, "fmi2GetContinuousStates", x, nx, vl_get_states);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    VlInstance *m = enter(c, "fmi2GetNominalsOfContinuousStates", VL_CALL_GET_STATES);
    size_t i;
    if (!m) return fmi2Error;
    if (nx != VL_N_STATES || (nx && !x_nominal)) {
        vl_refuse(m, "fmi2GetNominalsOfContinuousStates: %zu nominals asked, %s has %d states", nx,
                  VL_MODEL_IDENTIFIER, VL_N_STATES);
        return fmi2Error;
    }
    for (i = 0; i < nx; i++) x_nominal[i] = vl_nominals[i];
    return fmi2OK;
}
