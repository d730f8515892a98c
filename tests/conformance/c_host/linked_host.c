/*
 * A C host with several units' *sources* linked into it (compiled with FMI2_FUNCTION_PREFIX or
 * FMI3_FUNCTION_PREFIX = "<modelIdentifier>_"), as an embedded or HIL integrator builds them:
 * tests/conformance/test_linked_sources.py writes units.h and the plan, compiles, runs, reads.
 *
 *   cc -DFMI_VERSION=2|3 -I<units.h dir> -I<FMI headers> linked_host.c <units' objects> -lm
 *   linked_host LOCALE MODE < plan        (LOCALE: "-" keeps "C"; MODE: plain | rollback)
 *
 * units.h: #define VARLOAD_UNITS X(ScaraPlant_) X(...)  -- the prefixes, in table order.
 * The plan (whitespace separated; every double as the 16 hex digits of its bits: no locale):
 *   h n_steps n_units buffer_size
 *   per unit, in exchange order: table_index guid resource_uri
 *     n_parameters (type vr value)*   n_outputs first_slot vr*   n_early (vr slot)*
 *     n_late (vr slot)*   bad_parameter_vr (-1: none) bad_value
 * Per communication point it prints "row" and the buffer; then per unit the checks
 * ("check <unit> <what> <status>") and the FNV-1a hash of its serialised state; every log
 * message to stderr. MODE rollback: every step is GetFMUstate, DoStep, SetFMUstate, DoStep.
 * A test build with -DVL_COUNT_EXPM also prints each unit's matrix exponential count.
 */
#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "units.h"

#if FMI_VERSION == 2
#include "fmi2FunctionTypes.h"
#define FN(p, name) p##fmi2##name
#define X(p)                                                                                       \
    fmi2InstantiateTYPE FN(p, Instantiate); fmi2FreeInstanceTYPE FN(p, FreeInstance);              \
    fmi2SetupExperimentTYPE FN(p, SetupExperiment);                                                \
    fmi2EnterInitializationModeTYPE FN(p, EnterInitializationMode);                                \
    fmi2ExitInitializationModeTYPE FN(p, ExitInitializationMode); fmi2SetRealTYPE FN(p, SetReal); \
    fmi2SetIntegerTYPE FN(p, SetInteger); fmi2SetBooleanTYPE FN(p, SetBoolean);                    \
    fmi2GetRealTYPE FN(p, GetReal); fmi2DoStepTYPE FN(p, DoStep);                                  \
    fmi2GetFMUstateTYPE FN(p, GetFMUstate); fmi2SetFMUstateTYPE FN(p, SetFMUstate);                \
    fmi2FreeFMUstateTYPE FN(p, FreeFMUstate);                                                      \
    fmi2SerializedFMUstateSizeTYPE FN(p, SerializedFMUstateSize);                                  \
    fmi2SerializeFMUstateTYPE FN(p, SerializeFMUstate);                                            \
    fmi2DeSerializeFMUstateTYPE FN(p, DeSerializeFMUstate);
#else
#include "fmi3FunctionTypes.h"
#define FN(p, name) p##fmi3##name
#define X(p)                                                                                       \
    fmi3InstantiateCoSimulationTYPE FN(p, InstantiateCoSimulation);                                \
    fmi3FreeInstanceTYPE FN(p, FreeInstance);                                                      \
    fmi3EnterInitializationModeTYPE FN(p, EnterInitializationMode);                                \
    fmi3ExitInitializationModeTYPE FN(p, ExitInitializationMode);                                  \
    fmi3SetFloat64TYPE FN(p, SetFloat64); fmi3SetInt32TYPE FN(p, SetInt32);                        \
    fmi3SetBooleanTYPE FN(p, SetBoolean); fmi3GetFloat64TYPE FN(p, GetFloat64);                    \
    fmi3DoStepTYPE FN(p, DoStep); fmi3GetFMUStateTYPE FN(p, GetFMUState);                          \
    fmi3SetFMUStateTYPE FN(p, SetFMUState); fmi3FreeFMUStateTYPE FN(p, FreeFMUState);              \
    fmi3SerializedFMUStateSizeTYPE FN(p, SerializedFMUStateSize);                                  \
    fmi3SerializeFMUStateTYPE FN(p, SerializeFMUState);                                            \
    fmi3DeserializeFMUStateTYPE FN(p, DeserializeFMUState);
#endif
VARLOAD_UNITS /* declares every unit's prefixed functions */
#undef X

#ifdef VL_COUNT_EXPM
#define X(p) extern long p##vl_expm_count;
VARLOAD_UNITS
#undef X
#define X(p) &p##vl_expm_count,
static long *expm_counts[] = {VARLOAD_UNITS};
#undef X
#endif

/* one unit's calls, the same for both FMI versions (status: 0 ok, 3 error, ...) */
typedef struct {
    const char *prefix;
    void *(*instantiate)(const char *name, const char *guid, const char *resources);
    void (*free_instance)(void *c);
    int (*initialize)(void *c, int exit); /* setup + enter (exit = 0) or exit (exit = 1) */
    int (*set)(void *c, int type, unsigned vr, double value);
    int (*get)(void *c, unsigned vr, double *value);
    int (*step)(void *c, double t, double h);
    int (*get_state)(void *c, void **state);
    int (*set_state)(void *c, void *state);
    int (*free_state)(void *c, void **state);
    int (*serialize)(void *c, void *state, unsigned char **bytes, size_t *size);
    int (*deserialize)(void *c, const unsigned char *bytes, size_t size, void **state);
} Api;

#if FMI_VERSION == 2
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] [%d] [%s] ", name, (int)status, category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
#define X(p)                                                                                       \
    static void *p##inst(const char *n, const char *g, const char *r)                              \
    { return FN(p, Instantiate)(n, fmi2CoSimulation, g, r, &callbacks, fmi2False, fmi2False); }    \
    static void p##free(void *c) { FN(p, FreeInstance)(c); }                                       \
    static int p##init(void *c, int exit)                                                          \
    {                                                                                              \
        int s;                                                                                     \
        if (exit) return FN(p, ExitInitializationMode)(c);                                         \
        s = FN(p, SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);                        \
        return s ? s : (int)FN(p, EnterInitializationMode)(c);                                     \
    }                                                                                              \
    static int p##set(void *c, int type, unsigned vr, double v)                                    \
    {                                                                                              \
        fmi2ValueReference r = vr; fmi2Real x = v; fmi2Integer i = (fmi2Integer)v;                 \
        fmi2Boolean b = v != 0.0;                                                                  \
        return type == 0 ? FN(p, SetReal)(c, &r, 1, &x) : type == 1 ? FN(p, SetInteger)(c, &r, 1, &i) \
                                                                    : FN(p, SetBoolean)(c, &r, 1, &b); \
    }                                                                                              \
    static int p##get(void *c, unsigned vr, double *v)                                             \
    { fmi2ValueReference r = vr; return FN(p, GetReal)(c, &r, 1, v); }                              \
    static int p##step(void *c, double t, double h) { return FN(p, DoStep)(c, t, h, fmi2False); }  \
    static int p##gets(void *c, void **s) { return FN(p, GetFMUstate)(c, s); }                     \
    static int p##sets(void *c, void *s) { return FN(p, SetFMUstate)(c, s); }                      \
    static int p##frees(void *c, void **s) { return FN(p, FreeFMUstate)(c, s); }                   \
    static int p##ser(void *c, void *s, unsigned char **bytes, size_t *size)                       \
    {                                                                                              \
        int st = FN(p, SerializedFMUstateSize)(c, s, size);                                        \
        if (st) return st;                                                                         \
        *bytes = malloc(*size);                                                                    \
        return FN(p, SerializeFMUstate)(c, s, (fmi2Byte *)*bytes, *size);                          \
    }                                                                                              \
    static int p##des(void *c, const unsigned char *bytes, size_t size, void **s)                  \
    { return FN(p, DeSerializeFMUstate)(c, (const fmi2Byte *)bytes, size, s); }
#else
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d] [%s] %s\n", (int)status, category ? category : "", message);
}
#define X(p)                                                                                       \
    static void *p##inst(const char *n, const char *g, const char *r)                              \
    {                                                                                              \
        return FN(p, InstantiateCoSimulation)(n, g, r, fmi3False, fmi3False, fmi3False, fmi3False, \
                                              NULL, 0, NULL, logger, NULL);                        \
    }                                                                                              \
    static void p##free(void *c) { FN(p, FreeInstance)(c); }                                       \
    static int p##init(void *c, int exit)                                                          \
    {                                                                                              \
        if (exit) return FN(p, ExitInitializationMode)(c);                                         \
        return FN(p, EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0);             \
    }                                                                                              \
    static int p##set(void *c, int type, unsigned vr, double v)                                    \
    {                                                                                              \
        fmi3ValueReference r = vr; fmi3Float64 x = v; fmi3Int32 i = (fmi3Int32)v;                  \
        fmi3Boolean b = v != 0.0;                                                                  \
        return type == 0 ? FN(p, SetFloat64)(c, &r, 1, &x, 1)                                      \
               : type == 1 ? FN(p, SetInt32)(c, &r, 1, &i, 1) : FN(p, SetBoolean)(c, &r, 1, &b, 1); \
    }                                                                                              \
    static int p##get(void *c, unsigned vr, double *v)                                             \
    { fmi3ValueReference r = vr; return FN(p, GetFloat64)(c, &r, 1, v, 1); }                        \
    static int p##step(void *c, double t, double h)                                                \
    {                                                                                              \
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;                   \
        fmi3Float64 last = 0.0;                                                                    \
        return FN(p, DoStep)(c, t, h, fmi3False, &event, &terminate, &early, &last);               \
    }                                                                                              \
    static int p##gets(void *c, void **s) { return FN(p, GetFMUState)(c, s); }                     \
    static int p##sets(void *c, void *s) { return FN(p, SetFMUState)(c, s); }                      \
    static int p##frees(void *c, void **s) { return FN(p, FreeFMUState)(c, s); }                   \
    static int p##ser(void *c, void *s, unsigned char **bytes, size_t *size)                       \
    {                                                                                              \
        int st = FN(p, SerializedFMUStateSize)(c, s, size);                                        \
        if (st) return st;                                                                         \
        *bytes = malloc(*size);                                                                    \
        return FN(p, SerializeFMUState)(c, s, *bytes, *size);                                      \
    }                                                                                              \
    static int p##des(void *c, const unsigned char *bytes, size_t size, void **s)                  \
    { return FN(p, DeserializeFMUState)(c, bytes, size, s); }
#endif
VARLOAD_UNITS
#undef X
#define X(p) {#p, p##inst, p##free, p##init, p##set, p##get, p##step, p##gets, p##sets, p##frees, p##ser, p##des},
static const Api apis[] = {VARLOAD_UNITS};
#undef X

#define MAX_UNITS 8
#define MAX_PORTS 256

typedef struct {
    const Api *api;
    void *c;
    char guid[128], resources[4096];
    int n_par, par_type[MAX_PORTS];
    unsigned par_vr[MAX_PORTS];
    double par_value[MAX_PORTS];
    int n_out, out_slot;
    unsigned out_vr[MAX_PORTS];
    int n_early, n_late, early_slot[MAX_PORTS], late_slot[MAX_PORTS];
    unsigned early_vr[MAX_PORTS], late_vr[MAX_PORTS];
    long bad_vr;
    double bad_value;
} Unit;

static double read_double(void)
{
    unsigned long long bits = 0;
    double value;
    if (scanf("%llx", &bits) != 1) exit(2);
    memcpy(&value, &bits, sizeof value);
    return value;
}

static long read_int(void)
{
    long value;
    if (scanf("%ld", &value) != 1) exit(2);
    return value;
}

static int read_count(void)
{
    long n = read_int();
    if (n < 0 || n > MAX_PORTS) exit(2);
    return (int)n;
}

static void print_double(double value)
{
    unsigned long long bits;
    memcpy(&bits, &value, sizeof bits);
    printf(" %016llx", bits);
}

/* the unit's outputs into the buffer, then each of its inputs set from it; 0 or the bad status */
static int set_inputs(Unit *u, const double *buffer, int late)
{
    int i, worst = 0, n = late ? u->n_late : u->n_early;
    for (i = 0; i < n; i++) {
        int st = late ? u->api->set(u->c, 0, u->late_vr[i], buffer[u->late_slot[i]])
                      : u->api->set(u->c, 0, u->early_vr[i], buffer[u->early_slot[i]]);
        if (st > worst) worst = st;
    }
    return worst;
}

static int exchange(Unit *units, int n_units, double *buffer)
{
    int k, i, st;
    for (k = 0; k < n_units; k++) {
        if ((st = set_inputs(&units[k], buffer, 0))) return st;
        for (i = 0; i < units[k].n_out; i++)
            if ((st = units[k].api->get(units[k].c, units[k].out_vr[i], &buffer[units[k].out_slot + i])))
                return st;
    }
    for (k = 0; k < n_units; k++)
        if ((st = set_inputs(&units[k], buffer, 1))) return st;
    return 0;
}

static uint64_t fnv1a(const unsigned char *bytes, size_t size)
{
    uint64_t hash = 14695981039346656037u;
    size_t i;
    for (i = 0; i < size; i++) hash = (hash ^ bytes[i]) * 1099511628211u;
    return hash;
}

static void *instantiate(Unit *u, int set_bad)
{
    void *c = u->api->instantiate(u->api->prefix, u->guid, u->resources);
    int i;
    if (!c || u->api->initialize(c, 0)) return c;
    for (i = 0; i < u->n_par; i++) u->api->set(c, u->par_type[i], u->par_vr[i], u->par_value[i]);
    if (set_bad) u->api->set(c, 0, (unsigned)u->bad_vr, u->bad_value);
    return c;
}

/* the state checks and the error paths of one unit at the end of the run (time t) */
static void checks(Unit *u, double t, double h)
{
    const Api *a = u->api;
    void *saved = NULL, *restored = NULL, *failed = NULL, *bad;
    unsigned char *bytes = NULL, *failed_bytes = NULL;
    size_t size = 0, failed_size = 0;
    double before[MAX_PORTS], after[MAX_PORTS];
    int i, same = 1;
    printf("check %s get_state %d\n", a->prefix, a->get_state(u->c, &saved));
    printf("check %s serialize %d\n", a->prefix, a->serialize(u->c, saved, &bytes, &size));
    printf("state %s %zu %016llx\n", a->prefix, size, (unsigned long long)fnv1a(bytes, size));
    printf("check %s deserialize %d\n", a->prefix, a->deserialize(u->c, bytes, size, &restored));
    a->step(u->c, t, h); /* one step from the saved state ... */
    for (i = 0; i < u->n_out; i++) a->get(u->c, u->out_vr[i], &before[i]);
    printf("check %s set_state %d\n", a->prefix, a->set_state(u->c, restored));
    a->step(u->c, t, h); /* ... and again from its deserialised copy: the same outputs */
    for (i = 0; i < u->n_out; i++) {
        a->get(u->c, u->out_vr[i], &after[i]);
        same = same && memcmp(&before[i], &after[i], sizeof(double)) == 0;
    }
    printf("check %s restored_step_same %d\n", a->prefix, same);
    printf("check %s bad_h %d\n", a->prefix, a->step(u->c, t + h, -1.0));
    a->set_state(u->c, saved);
    if (u->n_early + u->n_late > 0) {
        unsigned vr = u->n_early ? u->early_vr[0] : u->late_vr[0];
        printf("check %s nan_input %d\n", a->prefix, a->set(u->c, 0, vr, NAN));
        printf("check %s step_after_nan %d\n", a->prefix, a->step(u->c, t, h));
        if (!a->get_state(u->c, &failed) && !a->serialize(u->c, failed, &failed_bytes, &failed_size))
            printf("failed_state %s %zu %016llx\n", a->prefix, failed_size,
                   (unsigned long long)fnv1a(failed_bytes, failed_size)); /* the latched error's text */
        a->free_state(u->c, &failed);
        free(failed_bytes);
        a->set_state(u->c, saved);
    }
    a->free_state(u->c, &saved);
    a->free_state(u->c, &restored);
    free(bytes);
    if (u->bad_vr >= 0) { /* a fresh instance with one bad parameter */
        bad = instantiate(u, 1);
        printf("check %s bad_parameter %d\n", a->prefix, bad ? a->initialize(bad, 1) : -1);
        if (bad) a->free_instance(bad);
    }
}

int main(int argc, char **argv)
{
    static Unit units[MAX_UNITS];
    double h, buffer[4 * MAX_PORTS];
    long n_steps, n_units, n_buffer, k, i;
    int rollback, st;
    if (argc != 3) {
        fprintf(stderr, "usage: %s LOCALE plain|rollback < plan\n", argv[0]);
        return 2;
    }
    if (strcmp(argv[1], "-") != 0 && !setlocale(LC_ALL, argv[1])) {
        fprintf(stderr, "linked_host: no locale %s\n", argv[1]);
        return 2;
    }
    rollback = strcmp(argv[2], "rollback") == 0;
    h = read_double();
    n_steps = read_int(), n_units = read_int(), n_buffer = read_int();
    if (n_units < 1 || n_units > MAX_UNITS || n_buffer < 0 || n_buffer > 4 * MAX_PORTS) return 2;
    memset(buffer, 0, sizeof buffer);
    for (k = 0; k < n_units; k++) {
        Unit *u = &units[k];
        long index = read_int();
        if (index < 0 || index >= (long)(sizeof apis / sizeof apis[0])) return 2;
        u->api = &apis[index];
        if (scanf("%127s %4095s", u->guid, u->resources) != 2) return 2;
        u->n_par = read_count();
        for (i = 0; i < u->n_par; i++)
            u->par_type[i] = (int)read_int(), u->par_vr[i] = (unsigned)read_int(), u->par_value[i] = read_double();
        u->n_out = read_count(), u->out_slot = (int)read_int();
        for (i = 0; i < u->n_out; i++) u->out_vr[i] = (unsigned)read_int();
        u->n_early = read_count();
        for (i = 0; i < u->n_early; i++) u->early_vr[i] = (unsigned)read_int(), u->early_slot[i] = (int)read_int();
        u->n_late = read_count();
        for (i = 0; i < u->n_late; i++) u->late_vr[i] = (unsigned)read_int(), u->late_slot[i] = (int)read_int();
        u->bad_vr = read_int(), u->bad_value = read_double();
        if (!(u->c = instantiate(u, 0))) return 3;
    }
    if ((st = exchange(units, (int)n_units, buffer))) return 3 + st;
    for (k = 0; k < n_units; k++)
        if ((st = units[k].api->initialize(units[k].c, 1))) return 3 + st;
    for (k = 0; k <= n_steps; k++) {
        double t = (double)k * h;
        if ((st = exchange(units, (int)n_units, buffer))) return 3 + st;
        printf("row");
        for (i = 0; i < n_buffer; i++) print_double(buffer[i]);
        printf("\n");
        if (k == n_steps) break;
        for (i = 0; i < n_units; i++) {
            Unit *u = &units[i];
            void *state = NULL;
            if (rollback) { /* a step tried, taken back and redone, as a variable-step master does */
                if ((st = u->api->get_state(u->c, &state)) || (st = u->api->step(u->c, t, h)) ||
                    (st = u->api->set_state(u->c, state)) || (st = u->api->free_state(u->c, &state)))
                    return 3 + st;
            }
            if ((st = u->api->step(u->c, t, h))) return 3 + st;
        }
    }
#ifdef VL_COUNT_EXPM
    for (k = 0; k < n_units; k++) printf("expm %s %ld\n", units[k].api->prefix, *expm_counts[units[k].api - apis]);
#endif
    for (k = 0; k < n_units; k++) checks(&units[k], (double)n_steps * h, h);
    for (k = 0; k < n_units; k++) units[k].api->free_instance(units[k].c);
    return 0;
}
