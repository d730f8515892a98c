/*
 * An FMI 2.0 Model Exchange FMU made of other Model Exchange FMUs (cosim/me_container.py
 * writes its modelDescription.xml and the plan it reads at instantiation).
 *
 * Every unit is an FMU unzipped into resources/<unit>/, loaded with dlopen and instantiated as
 * fmi2ModelExchange. The container's continuous states, derivatives and event indicators are
 * the units' ones concatenated. Before anything that depends on them is read, the connections
 * are propagated output -> input in the order the builder worked out (each connection after
 * every one that feeds, through feedthrough, the output it reads), so that one pass makes the
 * units consistent at the current time, states and parameters: no input is held.
 *
 * The plan (resources/container.txt, integers and doubles as the hex of their IEEE 754 bits,
 * read alike in every locale):
 *
 *   varload-me-container 1  guid <GUID>
 *   units <N>   N x (<name> <modelIdentifier> <guid> <nx> <nz>)
 *   links <K>   K x (<from unit> <output vr> <to unit> <input vr>)
 *   vars <V>    V x (<R|I|B> <unit> <vr>)             container value reference = row
 *   params <P>  P x (<unit> <R|I|B> <vr> <bits|int>)  set after each instantiation and reset
 *
 * Errors: a unit's failing call is returned as it is and logged with the unit's name; the
 * units' own messages reach the host's logger prefixed with the unit's name.
 */
#include "me_container_units.c"

/* -- the FMI 2.0 functions ----------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Container *c = calloc(1, sizeof *c);
    char resources[4096], plan[4096 + 32];
    size_t k;
    if (!c) return NULL;
    snprintf(c->instance, sizeof c->instance, "%s", instanceName ? instanceName : "");
    if (functions) c->host = *functions; /* a copy: the host's struct need not outlive this call */
    c->logging = loggingOn;
    c->dirty = 1;
    if (fmuType != fmi2ModelExchange) {
        ERROR(c, "fmi2Instantiate: this container is Model Exchange only (fmuType = %d)", (int)fmuType);
        return free_container(c), NULL;
    }
    if (uri_path(fmuResourceLocation, resources, sizeof resources)) {
        ERROR(c, "fmi2Instantiate: fmuResourceLocation %s is not a local file: URI",
              fmuResourceLocation ? fmuResourceLocation : "(NULL)");
        return free_container(c), NULL;
    }
    snprintf(plan, sizeof plan, "%s/container.txt", resources);
    if (read_plan(c, plan)) return free_container(c), NULL;
    if (!fmuGUID || strcmp(fmuGUID, c->guid) != 0) {
        ERROR(c, "fmi2Instantiate: GUID %s is not the container's %s", fmuGUID ? fmuGUID : "(NULL)", c->guid);
        return free_container(c), NULL;
    }
    for (k = 0; k < c->n_units; k++)
        if (load_unit(c, &c->units[k], resources, fmuResourceLocation, visible)) return free_container(c), NULL;
    if (set_parameters(c) > fmi2Warning) return free_container(c), NULL;
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free_container(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c_, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    SELF(c, c_);
    c->logging = loggingOn;
    EACH(c, CALL(c, u, SetDebugLogging, loggingOn, nCategories, categories));
}

fmi2Status fmi2SetupExperiment(fmi2Component c_, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    SELF(c, c_);
    EACH(c, CALL(c, u, SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c_)
{
    SELF(c, c_);
    c->dirty = 1;
    EACH(c, CALL0(c, u, EnterInitializationMode));
}

/* the units leave initialisation with their inputs consistent with the start values */
fmi2Status fmi2ExitInitializationMode(fmi2Component c_)
{
    SELF(c, c_);
    fmi2Status s = sync(c);
    if (s > fmi2Warning) return s;
    c->dirty = 1;
    EACH(c, CALL0(c, u, ExitInitializationMode));
}

fmi2Status fmi2Terminate(fmi2Component c_)
{
    SELF(c, c_);
    fmi2Status w = fmi2OK, s;
    size_t k;
    for (k = 0; k < c->n_units; k++) /* every unit, even after one failed */
        if ((s = CALL0(c, &c->units[k], Terminate)) > w) w = s;
    return w;
}

fmi2Status fmi2Reset(fmi2Component c_)
{
    SELF(c, c_);
    size_t k;
    for (k = 0; k < c->n_units; k++)
        if (CALL0(c, &c->units[k], Reset) > fmi2Warning) return fmi2Error;
    c->dirty = 1;
    return set_parameters(c); /* a reset unit is back at its own start values */
}

/* the container variables vr[0..n) of ``type``, or an error naming the first that is not */
static int wrong(Container *c, const char *call, const fmi2ValueReference vr[], size_t n, char type)
{
    size_t i;
    for (i = 0; i < n; i++)
        if (vr[i] >= c->n_vars || c->vars[vr[i]].type != type) {
            ERROR(c, "%s: value reference %u is not a %s variable of the container", call, vr[i],
                  type == 'R' ? "Real" : type == 'I' ? "Integer" : "Boolean");
            return 1;
        }
    return 0;
}

#define GETTER(Type, ctype, letter)                                                              \
    fmi2Status fmi2Get##Type(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr, ctype value[]) \
    {                                                                                            \
        SELF(c, c_);                                                                     \
        size_t i;                                                                                \
        fmi2Status s = fmi2OK;                                                                   \
        if (wrong(c, "fmi2Get" #Type, vr, nvr, letter) || (s = sync(c)) > fmi2Warning) return fmi2Error; \
        for (i = 0; i < nvr && s <= fmi2Warning; i++) {                                          \
            const Var *v = &c->vars[vr[i]];                                                      \
            s = CALL(c, &c->units[v->unit], Get##Type, &v->vr, 1, &value[i]);                    \
        }                                                                                        \
        return s;                                                                                \
    }
#define SETTER(Type, ctype, letter)                                                              \
    fmi2Status fmi2Set##Type(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr, const ctype value[]) \
    {                                                                                            \
        SELF(c, c_);                                                                     \
        size_t i;                                                                                \
        fmi2Status s = fmi2OK;                                                                   \
        if (wrong(c, "fmi2Set" #Type, vr, nvr, letter)) return fmi2Error;                        \
        c->dirty = 1;                                                                            \
        for (i = 0; i < nvr && s <= fmi2Warning; i++) {                                          \
            const Var *v = &c->vars[vr[i]];                                                      \
            s = CALL(c, &c->units[v->unit], Set##Type, &v->vr, 1, &value[i]);                    \
        }                                                                                        \
        return s;                                                                                \
    }
GETTER(Real, fmi2Real, 'R')
GETTER(Integer, fmi2Integer, 'I')
GETTER(Boolean, fmi2Boolean, 'B')
SETTER(Real, fmi2Real, 'R')
SETTER(Integer, fmi2Integer, 'I')
SETTER(Boolean, fmi2Boolean, 'B')

static fmi2Status unsupported(fmi2Component c, const char *call)
{
    if (c) ERROR((Container *)c, "%s: not supported by this container", call);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr, (void)value;
    return nvr ? unsupported(c, "fmi2GetString") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)vr, (void)value;
    return nvr ? unsupported(c, "fmi2SetString") : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{
    (void)s, (void)n;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    (void)s, (void)b, (void)n;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{
    (void)s, (void)b, (void)n;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)dz, (void)dv;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* -- Model Exchange -------------------------------------------------------------------------- */
fmi2Status fmi2EnterEventMode(fmi2Component c_)
{
    SELF(c, c_);
    EACH(c, CALL0(c, u, EnterEventMode));
}

/* One pass over the units; the connections are then propagated again, and if an input moved
 * (a unit's outputs jumped at the event) the host is asked for another iteration. */
fmi2Status fmi2NewDiscreteStates(fmi2Component c_, fmi2EventInfo *info)
{
    SELF(c, c_);
    fmi2Status s = sync(c);
    size_t k;
    int changed = 0;
    if (!info) return ERROR(c, "fmi2NewDiscreteStates: NULL fmi2EventInfo"), fmi2Error;
    if (s > fmi2Warning) return s;
    memset(info, 0, sizeof *info);
    for (k = 0; k < c->n_units; k++) {
        Unit *u = &c->units[k];
        fmi2EventInfo e;
        memset(&e, 0, sizeof e);
        if ((s = CALL(c, u, NewDiscreteStates, &e)) > fmi2Warning) return s;
        info->newDiscreteStatesNeeded |= e.newDiscreteStatesNeeded;
        info->nominalsOfContinuousStatesChanged |= e.nominalsOfContinuousStatesChanged;
        info->valuesOfContinuousStatesChanged |= e.valuesOfContinuousStatesChanged;
        if (e.terminateSimulation) {
            info->terminateSimulation = fmi2True;
            emit(c, fmi2Warning, "logStatusWarning",
                 "unit %s (%s): fmi2NewDiscreteStates asks to terminate the simulation", u->name, u->id);
        }
        if (e.nextEventTimeDefined && (!info->nextEventTimeDefined || e.nextEventTime < info->nextEventTime)) {
            info->nextEventTimeDefined = fmi2True;
            info->nextEventTime = e.nextEventTime;
        }
    }
    if ((s = propagate(c, &changed)) > fmi2Warning) return s;
    if (changed) info->newDiscreteStatesNeeded = fmi2True;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c_)
{
    SELF(c, c_);
    EACH(c, CALL0(c, u, EnterContinuousTimeMode));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c_, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    SELF(c, c_);
    fmi2Status s = sync(c);
    size_t k;
    if (!enterEventMode || !terminateSimulation)
        return ERROR(c, "fmi2CompletedIntegratorStep: NULL enterEventMode or terminateSimulation"), fmi2Error;
    if (s > fmi2Warning) return s;
    *enterEventMode = *terminateSimulation = fmi2False;
    for (k = 0; k < c->n_units; k++) {
        Unit *u = &c->units[k];
        fmi2Boolean event = fmi2False, stop = fmi2False;
        if ((s = CALL(c, u, CompletedIntegratorStep, noSetFMUStatePriorToCurrentPoint, &event, &stop)) > fmi2Warning)
            return s;
        *enterEventMode |= event;
        if (stop) {
            *terminateSimulation = fmi2True;
            emit(c, fmi2Warning, "logStatusWarning",
                 "unit %s (%s): fmi2CompletedIntegratorStep asks to terminate the simulation", u->name, u->id);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c_, fmi2Real time)
{
    SELF(c, c_);
    c->dirty = 1;
    EACH(c, CALL(c, u, SetTime, time));
}

static int wrong_size(Container *c, const char *call, size_t n, size_t expected, const char *what)
{
    if (n == expected) return 0;
    ERROR(c, "%s: %zu %s, but the container has %zu", call, n, what, expected);
    return 1;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c_, const fmi2Real x[], size_t nx)
{
    SELF(c, c_);
    if (wrong_size(c, "fmi2SetContinuousStates", nx, c->nx, "continuous states")) return fmi2Error;
    c->dirty = 1;
    EACH(c, u->nx ? CALL(c, u, SetContinuousStates, x + u->x0, u->nx) : fmi2OK);
}

/* a vector of the container: the units' slices, after the connections are propagated */
#define SLICES(name, f, n, total, offset, what)                                              \
    fmi2Status fmi2##name(fmi2Component c_, fmi2Real out[], size_t n_)                       \
    {                                                                                        \
        SELF(c, c_);                                                                 \
        fmi2Status s;                                                                        \
        if (wrong_size(c, "fmi2" #name, n_, c->total, what)) return fmi2Error;              \
        if ((s = sync(c)) > fmi2Warning) return s;                                           \
        EACH(c, u->n ? CALL(c, u, f, out + u->offset, u->n) : fmi2OK);                       \
    }
SLICES(GetDerivatives, GetDerivatives, nx, nx, x0, "derivatives")
SLICES(GetEventIndicators, GetEventIndicators, nz, nz, z0, "event indicators")
SLICES(GetContinuousStates, GetContinuousStates, nx, nx, x0, "continuous states")
SLICES(GetNominalsOfContinuousStates, GetNominalsOfContinuousStates, nx, nx, x0, "nominals")
