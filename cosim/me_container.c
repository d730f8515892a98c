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
#include <dlfcn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define NAME 256
#define PLAN_MAGIC "varload-me-container"

#define UNIT_FUNCTIONS(X)                                                                          \
    X(Instantiate) X(FreeInstance) X(SetDebugLogging) X(SetupExperiment) X(EnterInitializationMode) \
    X(ExitInitializationMode) X(Terminate) X(Reset) X(GetReal) X(GetInteger) X(GetBoolean)         \
    X(SetReal) X(SetInteger) X(SetBoolean) X(EnterEventMode) X(NewDiscreteStates)                  \
    X(EnterContinuousTimeMode) X(CompletedIntegratorStep) X(SetTime) X(SetContinuousStates)       \
    X(GetDerivatives) X(GetEventIndicators) X(GetContinuousStates) X(GetNominalsOfContinuousStates)

typedef struct Container Container;

typedef struct {
    char name[NAME], id[NAME], guid[NAME];
    size_t nx, nz, x0, z0; /* sizes and offsets in the container's vectors */
    void *lib;
    fmi2Component c;
    fmi2CallbackFunctions cb;
    Container *owner;
#define FIELD(f) fmi2##f##TYPE *f;
    UNIT_FUNCTIONS(FIELD)
#undef FIELD
} Unit;

typedef struct { size_t from, to; fmi2ValueReference out, in; double last; } Link;
typedef struct { char type; size_t unit; fmi2ValueReference vr; } Var;
typedef struct { size_t unit; char type; fmi2ValueReference vr; double real; long integer; } Param;

struct Container {
    char instance[NAME], guid[NAME];
    fmi2CallbackFunctions host;
    fmi2Boolean logging;
    Unit *units; Link *links; Var *vars; Param *params;
    size_t n_units, n_links, n_vars, n_params, nx, nz;
    int dirty; /* time, states or a value changed since the last propagation */
};

static void emit(Container *c, fmi2Status status, const char *category, const char *format, ...)
{
    char text[4096];
    va_list args;
    if (!c->host.logger || (status == fmi2OK && !c->logging)) return; /* warnings and errors always */
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args); /* only %s, %zu and %d here: no locale's decimal point */
    va_end(args);
    c->host.logger(c->host.componentEnvironment, c->instance, status, category, text);
}

/* the container of an FMI call, or fmi2Error for a NULL one */
#define SELF(c, c_) Container *c = (c_); if (!c) return fmi2Error

#define ERROR(c, ...) emit((c), fmi2Error, "logStatusError", __VA_ARGS__)

/* a unit's message, with the unit's name in front unless the unit put it there */
static void unit_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Unit *u = env;
    char text[4096];
    size_t n = strlen(u->name);
    va_list args;
    (void)instance;
    if (!u->owner->host.logger) return;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    if (strncmp(text, u->name, n) == 0 && text[n] == ':')
        u->owner->host.logger(u->owner->host.componentEnvironment, u->owner->instance, status, category, text);
    else {
        char line[4096 + NAME];
        snprintf(line, sizeof line, "%s: %s", u->name, text);
        u->owner->host.logger(u->owner->host.componentEnvironment, u->owner->instance, status, category, line);
    }
}

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (unsigned)s < 6 ? names[s] : "an unknown status";
}

/* the unit's status; a failure is logged with the unit and the call */
static fmi2Status checked(Container *c, const Unit *u, const char *call, fmi2Status s)
{
    if (s > fmi2Warning)
        ERROR(c, "unit %s (%s): %s returned %s", u->name, u->id, call, status_name(s));
    return s;
}

#define CALL(c, u, f, ...) checked((c), (u), "fmi2" #f, (u)->f((u)->c, __VA_ARGS__))
#define CALL0(c, u, f) checked((c), (u), "fmi2" #f, (u)->f((u)->c))
/* the call on every unit in turn; the first failure returns */
#define EACH(c, expr)                                                 \
    do {                                                              \
        size_t k_;                                                    \
        fmi2Status w_ = fmi2OK, s_;                                   \
        for (k_ = 0; k_ < (c)->n_units; k_++) {                       \
            Unit *u = &(c)->units[k_];                                \
            if ((s_ = (expr)) > w_) w_ = s_;                          \
            if (w_ > fmi2Warning) return w_;                          \
        }                                                             \
        return w_;                                                    \
    } while (0)

/* -- the plan ---------------------------------------------------------------------------- */
static int hex_char(int ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* a file: URI (file:///p, file://localhost/p, file:/p) as a path, %XX decoded */
static int uri_path(const char *uri, char *path, size_t size)
{
    size_t n = 0;
    if (!uri || strncmp(uri, "file:", 5) != 0) return 1;
    uri += 5;
    if (strncmp(uri, "//", 2) == 0) {
        uri += 2;
        if (strncmp(uri, "localhost", 9) == 0) uri += 9;
        if (*uri != '/') return 1; /* another host */
    }
    for (; *uri && n + 1 < size; uri++) {
        if (uri[0] == '%' && hex_char(uri[1]) >= 0 && hex_char(uri[2]) >= 0) {
            path[n++] = (char)(hex_char(uri[1]) * 16 + hex_char(uri[2]));
            uri += 2;
        } else
            path[n++] = *uri;
    }
    path[n] = '\0';
    while (n > 1 && path[n - 1] == '/') path[--n] = '\0';
    return *uri != '\0';
}

static int expect(FILE *f, const char *word, size_t *count)
{
    char got[NAME];
    return fscanf(f, "%255s", got) != 1 || strcmp(got, word) != 0 || fscanf(f, "%zu", count) != 1;
}

static double from_bits(unsigned long long bits)
{
    uint64_t b = bits;
    double d;
    memcpy(&d, &b, sizeof d);
    return d;
}

static int read_plan(Container *c, const char *file)
{
    FILE *f = fopen(file, "r");
    size_t version, k, x0 = 0, z0 = 0;
    int bad = 0;
    if (!f) return ERROR(c, "cannot open the plan %s", file), 1;
    if (expect(f, PLAN_MAGIC, &version) || version != 1 || fscanf(f, " guid %255s", c->guid) != 1 ||
        expect(f, "units", &c->n_units) || !(c->units = calloc(c->n_units + 1, sizeof *c->units)))
        bad = 1;
    for (k = 0; !bad && k < c->n_units; k++) {
        Unit *u = &c->units[k];
        bad = fscanf(f, "%255s %255s %255s %zu %zu", u->name, u->id, u->guid, &u->nx, &u->nz) != 5;
        u->x0 = x0, u->z0 = z0, u->owner = c;
        x0 += u->nx, z0 += u->nz;
    }
    c->nx = x0, c->nz = z0;
    if (!bad && (expect(f, "links", &c->n_links) || !(c->links = calloc(c->n_links + 1, sizeof *c->links)))) bad = 1;
    for (k = 0; !bad && k < c->n_links; k++) {
        Link *l = &c->links[k];
        bad = fscanf(f, "%zu %u %zu %u", &l->from, &l->out, &l->to, &l->in) != 4 || l->from >= c->n_units ||
              l->to >= c->n_units;
    }
    if (!bad && (expect(f, "vars", &c->n_vars) || !(c->vars = calloc(c->n_vars + 1, sizeof *c->vars)))) bad = 1;
    for (k = 0; !bad && k < c->n_vars; k++) {
        Var *v = &c->vars[k];
        bad = fscanf(f, " %c %zu %u", &v->type, &v->unit, &v->vr) != 3 || v->unit >= c->n_units;
    }
    if (!bad && (expect(f, "params", &c->n_params) || !(c->params = calloc(c->n_params + 1, sizeof *c->params))))
        bad = 1;
    for (k = 0; !bad && k < c->n_params; k++) {
        Param *p = &c->params[k];
        unsigned long long bits = 0;
        bad = fscanf(f, "%zu %c %u", &p->unit, &p->type, &p->vr) != 3 || p->unit >= c->n_units ||
              (p->type == 'R' ? fscanf(f, "%llx", &bits) != 1 : fscanf(f, "%ld", &p->integer) != 1);
        p->real = from_bits(bits);
    }
    fclose(f);
    if (bad) ERROR(c, "%s: not a plan of version 1 (" PLAN_MAGIC ")", file);
    return bad;
}

/* -- the units ----------------------------------------------------------------------------- */
static int load_unit(Container *c, Unit *u, const char *resources, const char *uri, fmi2Boolean visible)
{
    char path[4096 + 2 * NAME], unit_uri[8192];
#ifdef RTLD_DEEPBIND
    const int mode = RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND; /* its fmi2 calls to itself, not to the container */
#else
    const int mode = RTLD_NOW | RTLD_LOCAL;
#endif
    snprintf(path, sizeof path, "%s/%s/binaries/linux64/%s.so", resources, u->name, u->id);
    if (!(u->lib = dlopen(path, mode))) return ERROR(c, "unit %s: cannot load %s: %s", u->name, path, dlerror()), 1;
#define LOAD(f)                                                                                  \
    if (!(u->f = (fmi2##f##TYPE *)dlsym(u->lib, "fmi2" #f)))                                    \
        return ERROR(c, "unit %s (%s): the library has no fmi2" #f, u->name, u->id), 1;
    UNIT_FUNCTIONS(LOAD)
#undef LOAD
    u->cb.logger = unit_logger;
    u->cb.allocateMemory = calloc;
    u->cb.freeMemory = free;
    u->cb.componentEnvironment = u;
    snprintf(unit_uri, sizeof unit_uri, "%s%s%s/resources", uri, uri[strlen(uri) - 1] == '/' ? "" : "/", u->name);
    u->c = u->Instantiate(u->name, fmi2ModelExchange, u->guid, unit_uri, &u->cb, visible, c->logging);
    if (!u->c) return ERROR(c, "unit %s (%s): fmi2Instantiate failed", u->name, u->id), 1;
    return 0;
}

static fmi2Status set_parameters(Container *c)
{
    size_t k;
    fmi2Status s = fmi2OK;
    for (k = 0; k < c->n_params && s <= fmi2Warning; k++) {
        const Param *p = &c->params[k];
        Unit *u = &c->units[p->unit];
        fmi2Integer i = (fmi2Integer)p->integer;
        fmi2Boolean b = p->integer != 0;
        if (p->type == 'R') s = CALL(c, u, SetReal, &p->vr, 1, &p->real);
        else if (p->type == 'I') s = CALL(c, u, SetInteger, &p->vr, 1, &i);
        else s = CALL(c, u, SetBoolean, &p->vr, 1, &b);
    }
    return s;
}

static void free_container(Container *c)
{
    size_t k;
    if (!c) return;
    for (k = 0; c->units && k < c->n_units; k++) {
        Unit *u = &c->units[k];
        if (u->c) u->FreeInstance(u->c);
        if (u->lib) dlclose(u->lib);
    }
    free(c->units), free(c->links), free(c->vars), free(c->params), free(c);
}

/* the connections in their order; ``changed``: whether any input got a new value */
static fmi2Status propagate(Container *c, int *changed)
{
    size_t k;
    for (k = 0; k < c->n_links; k++) {
        Link *l = &c->links[k];
        double v;
        fmi2Status s = CALL(c, &c->units[l->from], GetReal, &l->out, 1, &v);
        if (s > fmi2Warning) return s;
        if (changed && memcmp(&v, &l->last, sizeof v) != 0) *changed = 1;
        l->last = v;
        if ((s = CALL(c, &c->units[l->to], SetReal, &l->in, 1, &v)) > fmi2Warning) return s;
    }
    c->dirty = 0;
    return fmi2OK;
}

static fmi2Status sync(Container *c)
{
    return c->dirty ? propagate(c, NULL) : fmi2OK;
}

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
            emit(c, fmi2Warning, "logStatusWarning", "unit %s (%s): fmi2NewDiscreteStates asks to terminate the simulation",
                 u->name, u->id);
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
            emit(c, fmi2Warning, "logStatusWarning", "unit %s (%s): fmi2CompletedIntegratorStep asks to terminate the simulation",
                 u->name, u->id);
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
