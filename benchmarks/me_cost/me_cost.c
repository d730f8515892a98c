/* The cost of one Model Exchange derivative evaluation and of one full Jacobian of a native
 * varload unit, in C (no Python between the calls): benchmarks/model_exchange.py compiles and
 * runs it. Usage: me_cost LIBRARY GUID NX NI NO NK VR... (the knowns: states then inputs, then
 * the unknowns: derivatives then outputs), N repetitions from the environment ME_COST_N. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e, (void)c;
    if (s >= fmi2Error) fprintf(stderr, "%s: %s\n", n, m);
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)

int main(int argc, char **argv)
{
    void *lib = argc > 6 ? dlopen(argv[1], RTLD_NOW) : NULL;
    int nx, nk, nu, n = getenv("ME_COST_N") ? atoi(getenv("ME_COST_N")) : 20000, i, k;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    if (!lib) return fprintf(stderr, "usage: me_cost LIBRARY GUID NX NK NU VR... (%s)\n", dlerror()), 2;
    nx = atoi(argv[3]), nk = atoi(argv[4]), nu = atoi(argv[5]);
    fmi2ValueReference *known = malloc(sizeof *known * (nk + 1)), *unknown = malloc(sizeof *unknown * (nu + 1));
    for (i = 0; i < nk; i++) known[i] = (fmi2ValueReference)atoi(argv[6 + i]);
    for (i = 0; i < nu; i++) unknown[i] = (fmi2ValueReference)atoi(argv[6 + nk + i]);
    LOAD(Instantiate); LOAD(SetupExperiment); LOAD(EnterInitializationMode); LOAD(ExitInitializationMode);
    LOAD(NewDiscreteStates); LOAD(EnterContinuousTimeMode); LOAD(GetContinuousStates);
    LOAD(SetContinuousStates); LOAD(GetDerivatives); LOAD(GetDirectionalDerivative); LOAD(FreeInstance);
    fmi2Component c = Instantiate("cost", fmi2ModelExchange, argv[2], "", &cb, fmi2False, fmi2False);
    fmi2EventInfo info;
    double *x = calloc(nx + 1, sizeof *x), *dx = calloc(nx + 1, sizeof *dx), *out = calloc(nu + 1, sizeof *out);
    double one = 1.0, sum = 0.0, t0, t_der, t_jac;
    if (!c || SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) || EnterInitializationMode(c) ||
        ExitInitializationMode(c) || NewDiscreteStates(c, &info) || EnterContinuousTimeMode(c) ||
        GetContinuousStates(c, x, nx))
        return fprintf(stderr, "could not initialise %s\n", argv[1]), 1;
    t0 = now();
    for (k = 0; k < n; k++) { /* a new state each time: nothing cached */
        x[0] += 1e-12;
        if (SetContinuousStates(c, x, nx) || GetDerivatives(c, dx, nx)) return 1;
        sum += dx[0];
    }
    t_der = (now() - t0) / n;
    t0 = now();
    for (k = 0; k < n; k++) {
        x[0] += 1e-12;
        if (nx && SetContinuousStates(c, x, nx)) return 1;
        for (i = 0; i < nk; i++) { /* one column per known: the full Jacobian */
            if (GetDirectionalDerivative(c, unknown, nu, &known[i], 1, &one, out)) return 1;
            sum += out[0];
        }
    }
    t_jac = (now() - t0) / n;
    printf("%.6e %.6e %g\n", t_der, t_jac, sum);
    FreeInstance(c);
    return 0;
}
