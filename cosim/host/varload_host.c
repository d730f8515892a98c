/*
 * A small stand-alone co-simulation host: the master's Gauss-Seidel loop (../kernel.c, the same
 * function Master.run calls) over FMI 2.0 or 3.0 co-simulation units loaded with dlopen or
 * LoadLibrary. It is cross-compiled with the units' toolchain so that a platform's binaries run
 * on that platform's C library (Wine, qemu-user) with no Python there.
 *
 * What to run comes from a plan file that cosim/host.py writes from an SSP (its connections,
 * parameter bindings and the master's feedthrough order), every double as a C99 hex float:
 *
 *   varload-plan 1 <fmi 2|3> <t0> <h> <n> <stop> <units> <buffer size> <records>
 *   per unit: <name> <library path> <instantiation token> <resource URI>
 *             <P> P x (<vr> <R|I|B> <value>)  <E> E x (<vr> <slot>)  <L> L x (<vr> <slot>)
 *             <O> <first slot> O x <vr>
 *   per record: <slot> <column name>
 *
 * Usage: varload_host PLAN OUT.csv. Exit 0; 2 bad plan or library; 3 + status of the first
 * failing FMI call (its messages are on stderr, "<unit>: <message>").
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"
#include "../kernel.c"

#ifdef _WIN32
#include <windows.h>
#define LOAD(path) ((void *)LoadLibraryA(path))
#define SYMBOL(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#else
#include <dlfcn.h>
#define LOAD(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYMBOL(lib, name) dlsym(lib, name)
#endif

#define MAX_UNITS 16

typedef struct {
    char name[64];
    void *lib;
    void *c; /* fmi2Component or fmi3Instance */
    int fmi;
    /* FMI 3 entry points the adapters below call */
    fmi3SetFloat64TYPE *set64;
    fmi3GetFloat64TYPE *get64;
    fmi3DoStepTYPE *step3;
} Loaded;

static Loaded loaded[MAX_UNITS];

static void logger2(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                    fmi2String category, fmi2String message, ...)
{
    (void)env;
    fprintf(stderr, "%s: [%s, status %d] %s\n", instance ? instance : "?", category ? category : "", (int)status,
            message ? message : "");
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    fprintf(stderr, "%s: [%s, status %d] %s\n", ((Loaded *)env)->name, category ? category : "", (int)status,
            message ? message : "");
}

/* the kernel's FMI 2 signatures over an FMI 3 unit (component = its Loaded entry) */
static int set3(void *u, const unsigned int *vr, size_t n, const double *v)
{
    Loaded *l = u;
    return (int)l->set64(l->c, vr, n, v, n);
}

static int get3(void *u, const unsigned int *vr, size_t n, double *v)
{
    Loaded *l = u;
    return (int)l->get64(l->c, vr, n, v, n);
}

static int step3(void *u, double t, double h, int no_prior)
{
    Loaded *l = u;
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t;
    return (int)l->step3(l->c, t, h, no_prior ? fmi3True : fmi3False, &event, &terminate, &early, &last);
}

static void *need(void *lib, const char *name)
{
    void *f = SYMBOL(lib, name);
    if (!f) {
        fprintf(stderr, "varload_host: the library has no %s\n", name);
        exit(2);
    }
    return f;
}

static double real(FILE *f)
{
    char text[64];
    if (fscanf(f, "%63s", text) != 1) {
        fprintf(stderr, "varload_host: the plan ends early\n");
        exit(2);
    }
    return strtod(text, NULL); /* hex floats: exact, and no decimal point a locale could change */
}

static long integer(FILE *f)
{
    long v;
    if (fscanf(f, "%ld", &v) != 1) {
        fprintf(stderr, "varload_host: the plan ends early or holds a non-integer\n");
        exit(2);
    }
    return v;
}

static void word(FILE *f, char *out, int size)
{
    char format[16];
    snprintf(format, sizeof format, "%%%ds", size - 1);
    if (fscanf(f, format, out) != 1) {
        fprintf(stderr, "varload_host: the plan ends early\n");
        exit(2);
    }
}

#define CHECK(call, what, unit)                                                               \
    do {                                                                                      \
        int st_ = (int)(call);                                                                \
        if (st_ > 1) {                                                                        \
            fprintf(stderr, "varload_host: %s of %s returned status %d\n", what, unit, st_); \
            return 3 + st_;                                                                   \
        }                                                                                     \
    } while (0)

static void *zeros(size_t n, size_t size)
{
    void *p = calloc(n ? n : 1, size);
    if (!p) {
        fprintf(stderr, "varload_host: out of memory\n");
        exit(2);
    }
    return p;
}

static unsigned int *vrs(size_t n) { return zeros(n, sizeof(unsigned int)); }
static long *slots(size_t n) { return zeros(n, sizeof(long)); }

static int bad(const char *what, long value)
{
    fprintf(stderr, "varload_host: bad plan: %s %ld\n", what, value);
    return 2;
}

#define MAX_VALUES 100000000L /* rows x records the host keeps in memory */

int main(int argc, char **argv)
{
    FILE *plan, *out;
    char magic[32], kind;
    int fmi, n_units, j, st;
    long n, n_buf, n_rec, i, k;
    double t0, h, stop;
    unit_t units[MAX_UNITS];
    double *buf, *scratch, *data;
    long *rec;
    char (*columns)[128];
    failure_t fail;
    fmi2CallbackFunctions callbacks = {logger2, calloc, free, NULL, NULL};

    if (argc != 3 || !(plan = fopen(argv[1], "r"))) {
        fprintf(stderr, "usage: varload_host PLAN OUT.csv\n");
        return 2;
    }
    word(plan, magic, sizeof magic);
    if (strcmp(magic, "varload-plan") != 0 || integer(plan) != 1) {
        fprintf(stderr, "varload_host: %s is not a varload plan of version 1\n", argv[1]);
        return 2;
    }
    fmi = (int)integer(plan);
    t0 = real(plan), h = real(plan), n = integer(plan), stop = real(plan);
    n_units = (int)integer(plan), n_buf = integer(plan), n_rec = integer(plan);
    if (n_units < 1 || n_units > MAX_UNITS || n_buf < 0 || n_buf > MAX_VALUES || n_rec < 0 || n < 0 ||
        (fmi != 2 && fmi != 3) || (n_rec > 0 && n >= MAX_VALUES / n_rec)) {
        fprintf(stderr, "varload_host: bad plan header (units %d, buffer %ld, records %ld, steps %ld, FMI %d)\n",
                n_units, n_buf, n_rec, n, fmi);
        return 2;
    }
    buf = zeros((size_t)n_buf + 1, sizeof(double));
    scratch = zeros((size_t)n_buf + 1, sizeof(double));
    memset(units, 0, sizeof units);
    for (j = 0; j < n_units; j++) {
        char path[4096], token[256], uri[4096];
        Loaded *l = &loaded[j];
        unit_t *u = &units[j];
        long p, np;
        word(plan, l->name, sizeof l->name);
        word(plan, path, sizeof path);
        word(plan, token, sizeof token);
        word(plan, uri, sizeof uri);
        l->fmi = fmi;
        if (!(l->lib = LOAD(path))) {
            fprintf(stderr, "varload_host: cannot load %s\n", path);
            return 2;
        }
        if (fmi == 2) {
            l->c = ((fmi2InstantiateTYPE *)need(l->lib, "fmi2Instantiate"))(
                l->name, fmi2CoSimulation, token, uri, &callbacks, fmi2False, fmi2False);
            if (!l->c) {
                fprintf(stderr, "varload_host: fmi2Instantiate of %s failed\n", l->name);
                return 2;
            }
            u->component = l->c;
            u->set_real = (set_real_fn)need(l->lib, "fmi2SetReal");
            u->get_real = (get_real_fn)need(l->lib, "fmi2GetReal");
            u->do_step = (do_step_fn)need(l->lib, "fmi2DoStep");
            CHECK(((fmi2SetupExperimentTYPE *)need(l->lib, "fmi2SetupExperiment"))(l->c, fmi2False, 0.0, t0,
                                                                                    fmi2True, stop),
                  "fmi2SetupExperiment", l->name);
            CHECK(((fmi2EnterInitializationModeTYPE *)need(l->lib, "fmi2EnterInitializationMode"))(l->c),
                  "fmi2EnterInitializationMode", l->name);
        } else {
            l->c = ((fmi3InstantiateCoSimulationTYPE *)need(l->lib, "fmi3InstantiateCoSimulation"))(
                l->name, token, uri, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, l, logger3, NULL);
            if (!l->c) {
                fprintf(stderr, "varload_host: fmi3InstantiateCoSimulation of %s failed\n", l->name);
                return 2;
            }
            l->set64 = need(l->lib, "fmi3SetFloat64");
            l->get64 = need(l->lib, "fmi3GetFloat64");
            l->step3 = need(l->lib, "fmi3DoStep");
            u->component = l, u->set_real = set3, u->get_real = get3, u->do_step = step3;
            CHECK(((fmi3EnterInitializationModeTYPE *)need(l->lib, "fmi3EnterInitializationMode"))(
                      l->c, fmi3False, 0.0, t0, fmi3True, stop),
                  "fmi3EnterInitializationMode", l->name);
        }
        if ((np = integer(plan)) < 0) return bad("parameter count", np);
        for (p = 0; p < np; p++) { /* the SSP's parameter bindings, set in initialisation mode */
            unsigned int vr = (unsigned int)integer(plan);
            char type[4];
            double value;
            word(plan, type, sizeof type);
            value = real(plan);
            kind = type[0];
            if (strlen(type) != 1 || !strchr("RIB", kind)) {
                fprintf(stderr, "varload_host: bad plan: variable type %s (R, I or B)\n", type);
                return 2;
            }
            if (fmi == 2) {
                fmi2Integer iv = (fmi2Integer)value;
                fmi2Boolean bv = value != 0.0;
                st = kind == 'R' ? ((fmi2SetRealTYPE *)need(l->lib, "fmi2SetReal"))(l->c, &vr, 1, &value)
                   : kind == 'I' ? ((fmi2SetIntegerTYPE *)need(l->lib, "fmi2SetInteger"))(l->c, &vr, 1, &iv)
                                 : ((fmi2SetBooleanTYPE *)need(l->lib, "fmi2SetBoolean"))(l->c, &vr, 1, &bv);
            } else {
                fmi3Int32 iv = (fmi3Int32)value;
                fmi3Boolean bv = value != 0.0;
                st = kind == 'R' ? l->set64(l->c, &vr, 1, &value, 1)
                   : kind == 'I' ? ((fmi3SetInt32TYPE *)need(l->lib, "fmi3SetInt32"))(l->c, &vr, 1, &iv, 1)
                                 : ((fmi3SetBooleanTYPE *)need(l->lib, "fmi3SetBoolean"))(l->c, &vr, 1, &bv, 1);
            }
            CHECK(st, "setting a parameter", l->name);
        }
        if ((np = integer(plan)) < 0 || np > n_buf) return bad("input count", np);
        u->n_early = (size_t)np;
        u->early_vr = vrs(u->n_early), u->early_src = slots(u->n_early);
        for (i = 0; i < (long)u->n_early; i++) {
            ((unsigned int *)u->early_vr)[i] = (unsigned int)integer(plan);
            ((long *)u->early_src)[i] = integer(plan);
        }
        if ((np = integer(plan)) < 0 || np > n_buf) return bad("input count", np);
        u->n_late = (size_t)np;
        u->late_vr = vrs(u->n_late), u->late_src = slots(u->n_late);
        for (i = 0; i < (long)u->n_late; i++) {
            ((unsigned int *)u->late_vr)[i] = (unsigned int)integer(plan);
            ((long *)u->late_src)[i] = integer(plan);
        }
        if ((np = integer(plan)) < 0 || np > n_buf) return bad("output count", np);
        u->n_out = (size_t)np;
        u->out_start = integer(plan);
        u->out_vr = vrs(u->n_out);
        for (i = 0; i < (long)u->n_out; i++) ((unsigned int *)u->out_vr)[i] = (unsigned int)integer(plan);
        for (i = 0; i < (long)u->n_early; i++)
            if (u->early_src[i] < 0 || u->early_src[i] >= n_buf) return bad("slot", u->early_src[i]);
        for (i = 0; i < (long)u->n_late; i++)
            if (u->late_src[i] < 0 || u->late_src[i] >= n_buf) return bad("slot", u->late_src[i]);
        if (u->out_start < 0 || u->out_start + (long)u->n_out > n_buf) return bad("output slot", u->out_start);
    }
    rec = slots((size_t)n_rec);
    columns = zeros((size_t)n_rec + 1, sizeof *columns);
    for (i = 0; i < n_rec; i++) {
        rec[i] = integer(plan);
        word(plan, columns[i], sizeof columns[i]);
        if (rec[i] < 0 || rec[i] >= n_buf) return bad("record slot", rec[i]);
    }
    fclose(plan);

    /* initialisation: one exchange inside initialisation mode (Master.initialize), then exit */
    data = zeros((size_t)(n + 1) * (size_t)(n_rec ? n_rec : 1), sizeof(double));
    if ((st = run_gauss_seidel(units, n_units, buf, scratch, t0, h, 0, 0, 0, rec, (size_t)n_rec, data, &fail)) > 1) {
        fprintf(stderr, "varload_host: %s failed in initialisation (call %d, status %d)\n", loaded[fail.unit].name,
                fail.call, st);
        return 3 + st;
    }
    for (j = 0; j < n_units; j++) {
        Loaded *l = &loaded[j];
        st = fmi == 2 ? ((fmi2ExitInitializationModeTYPE *)need(l->lib, "fmi2ExitInitializationMode"))(l->c)
                      : ((fmi3ExitInitializationModeTYPE *)need(l->lib, "fmi3ExitInitializationMode"))(l->c);
        CHECK(st, "ExitInitializationMode", l->name);
    }
    st = run_gauss_seidel(units, n_units, buf, scratch, t0, h, 0, n, n, rec, (size_t)n_rec, data, &fail);
    if (!(out = fopen(argv[2], "w"))) {
        fprintf(stderr, "varload_host: cannot write %s\n", argv[2]);
        return 2;
    }
    fprintf(out, "\"time\"");
    for (i = 0; i < n_rec; i++) fprintf(out, ",\"%s\"", columns[i]);
    fprintf(out, "\n");
    for (k = 0; k <= (st > 1 ? fail.k - (fail.call == 3 ? 0 : 1) : n); k++) { /* what completed */
        fprintf(out, "%.17g", t0 + (double)k * h);
        for (i = 0; i < n_rec; i++) fprintf(out, ",%.17g", data[k * n_rec + i]);
        fprintf(out, "\n");
    }
    fclose(out);
    if (st > 1) {
        fprintf(stderr, "varload_host: %s failed at t = %.17g (call %d, status %d)\n", loaded[fail.unit].name,
                t0 + (double)fail.k * h, fail.call, st);
        return 3 + st;
    }
    for (j = 0; j < n_units; j++) {
        Loaded *l = &loaded[j];
        if (fmi == 2) {
            ((fmi2TerminateTYPE *)need(l->lib, "fmi2Terminate"))(l->c);
            ((fmi2FreeInstanceTYPE *)need(l->lib, "fmi2FreeInstance"))(l->c);
        } else {
            ((fmi3TerminateTYPE *)need(l->lib, "fmi3Terminate"))(l->c);
            ((fmi3FreeInstanceTYPE *)need(l->lib, "fmi3FreeInstance"))(l->c);
        }
    }
    return 0;
}
