/*
 * The ME container's plumbing (included by me_container.c, one translation unit): its plan,
 * its units loaded and instantiated, their messages to the host, the connections propagated.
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
