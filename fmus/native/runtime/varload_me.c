/* varload native runtime, Model Exchange: the host integrates the unit's state itself.
 *
 * The derivatives, event indicators, time events and directional derivatives come from the
 * generated model.c (vl_model_*), traced from the same Python model as the co-simulation step.
 * The derivatives are computed without the step's guards, so that an integrator may evaluate a
 * little past the end of the model's domain; each guard that moves with the state or inputs is
 * an event indicator, and the domain is checked (the step's messages) in event mode and after
 * each completed integrator step. */
#include <math.h>
#include <string.h>

#include "varload_runtime.h"

/* before initialisation the state is what the start parameters make it */
int vl_me_state(VlInstance *m)
{
    if (m->s.initialized || VL_N_STATES == 0) return 0;
    if (vl_reconfigure(m)) return 1;
    m->error[0] = '\0';
    if (vl_model_start(m)) {
        vl_fail(m, "bad initial state: %s", m->error);
        return 1;
    }
    return 0;
}

/* der(x) and the event indicators at the current time, state and inputs, into s.v */
int vl_me_derived(VlInstance *m)
{
    char ts[32], vs[32];
    int i;
    if (vl_reconfigure(m) || vl_me_state(m)) return 1;
    m->error[0] = '\0';
    if (vl_model_derivatives(m, 0) || vl_model_indicators(m)) { /* no guards here: a call failed */
        vl_fail(m, "at t = %s s: %s", vl_repr(m->s.time, ts), m->error);
        return 1;
    }
    for (i = 0; i < VL_N_STATES; i++)
        if (!isfinite(m->s.v[VL_FIRST_DERIVATIVE + i])) {
            vl_fail(m, "derivative %s = %s at t = %s s is not finite", vl_variables[VL_FIRST_DERIVATIVE + i].name,
                    vl_repr(m->s.v[VL_FIRST_DERIVATIVE + i], vs), vl_repr(m->s.time, ts));
            return 1;
        }
    m->derived_stale = 0;
    return 0;
}

int vl_set_time(VlInstance *m, double time)
{
    char ts[32];
    if (!isfinite(time)) {
        vl_refuse(m, "%s: time = %s s is not finite", m->call, vl_repr(time, ts));
        return 1;
    }
    m->s.time = time;
    m->outputs_stale = m->derived_stale = 1;
    return 0;
}

static int wrong_size(VlInstance *m, const char *what, size_t n, size_t expected)
{
    if (n == expected) return 0;
    vl_refuse(m, "%s: %zu %s, but %s has %zu", m->call, n, what, VL_MODEL_IDENTIFIER, expected);
    return 1;
}

int vl_set_states(VlInstance *m, const double *x, size_t nx)
{
    char vs[32], ts[32];
    size_t i;
    if (wrong_size(m, "continuous states", nx, VL_N_STATES)) return 1;
    for (i = 0; i < nx; i++)
        if (!isfinite(x[i])) { /* as a non-finite input: the latch stops the run with the name */
            vl_fail(m, "continuous state %s = %s at t = %s s is not finite", vl_variables[VL_FIRST_STATE + i].name,
                    vl_repr(x[i], vs), vl_repr(m->s.time, ts));
            return 1;
        }
    if (nx) memcpy(m->s.x, x, nx * sizeof *x);
    m->outputs_stale = m->derived_stale = 1;
    return 0;
}

int vl_get_states(VlInstance *m, double *x, size_t nx)
{
    if (wrong_size(m, "continuous states", nx, VL_N_STATES) || vl_me_state(m)) return 1;
    if (nx) memcpy(x, m->s.x, nx * sizeof *x);
    return 0;
}

/* in state error the derivatives and indicators have no value, as the outputs (vl_get) */
static int failed_before(VlInstance *m, const char *what)
{
    if (!m->s.failed) return 0;
    vl_refuse(m, "%s: %s have no value in state error: %s", m->call, what, m->s.failure);
    return 1;
}

int vl_get_derivatives(VlInstance *m, double *dx, size_t nx)
{
    if (wrong_size(m, "derivatives", nx, VL_N_STATES) || failed_before(m, "the derivatives")) return 1;
    if (m->derived_stale && vl_me_derived(m)) return 1;
    if (nx) memcpy(dx, m->s.v + VL_FIRST_DERIVATIVE, nx * sizeof *dx);
    return 0;
}

int vl_get_indicators(VlInstance *m, double *z, size_t nz)
{
    if (wrong_size(m, "event indicators", nz, VL_N_INDICATORS) || failed_before(m, "the event indicators")) return 1;
    if (m->derived_stale && vl_me_derived(m)) return 1;
    if (nz) memcpy(z, m->s.v + VL_FIRST_INDICATOR, nz * sizeof *z);
    return 0;
}

/* The co-simulation step's guards (and the outputs' ones) at the current point: crossing an
 * event indicator ends the run here, with the message the step gives. */
int vl_check_domain(VlInstance *m)
{
    char ts[32];
    if (vl_reconfigure(m) || vl_me_state(m)) return 1;
    m->error[0] = '\0';
    if (vl_model_derivatives(m, 1)) {
        vl_fail(m, "at t = %s s: %s", vl_repr(m->s.time, ts), m->error);
        return 1;
    }
    m->derived_stale = 1; /* the indicators were not computed by the check */
    return vl_refresh_outputs(m);
}

/* the first jump time of the outputs after s.time (a time within the outputs' snap of 1e-9 s
 * counts as reached, as the reference's outputs do) */
int vl_next_event_time(VlInstance *m, double *next)
{
    double times[VL_N_EVENT_TIMES > 0 ? VL_N_EVENT_TIMES : 1];
    int n = vl_model_event_times(m, times), i, found = 0;
    for (i = 0; i < n; i++)
        if (times[i] > m->s.time + 1e-9 && (!found || times[i] < *next)) {
            *next = times[i];
            found = 1;
        }
    return found;
}

int vl_directional(VlInstance *m, const size_t *unknowns, size_t n_unknown, const size_t *knowns,
                   size_t n_known, const double *seed, double *out)
{
    double dX[VL_N_STATES > 0 ? VL_N_STATES : 1] = {0.0}, dV[VL_N_VARIABLES] = {0.0}, dY[VL_N_VARIABLES];
    char vs[32];
    size_t i;
    if (n_unknown && (!unknowns || !out)) {
        vl_refuse(m, "%s: NULL unknown references or result array", m->call);
        return 1;
    }
    if (n_known && (!knowns || !seed)) {
        vl_refuse(m, "%s: NULL known references or seed array", m->call);
        return 1;
    }
    for (i = 0; i < n_known; i++) {
        size_t vr = knowns[i];
        VlRole role = vr < VL_N_VARIABLES ? vl_variables[vr].role : VL_FIXED;
        if (vr >= VL_N_VARIABLES || !(role == VL_INPUT || (role == VL_STATE && m->me))) {
            vl_refuse(m, "%s: known %s is not %s: no directional derivative with respect to it", m->call,
                      vr < VL_N_VARIABLES ? vl_variables[vr].name : "(unknown value reference)",
                      m->me ? "a continuous state or an input" : "an input");
            return 1;
        }
        if (!isfinite(seed[i])) {
            vl_refuse(m, "%s: seed of %s = %s is not finite", m->call, vl_variables[vr].name, vl_repr(seed[i], vs));
            return 1;
        }
        if (role == VL_STATE) dX[vr - VL_FIRST_STATE] += seed[i];
        else dV[vr] += seed[i];
    }
    for (i = 0; i < n_unknown; i++) {
        size_t vr = unknowns[i];
        VlRole role = vr < VL_N_VARIABLES ? vl_variables[vr].role : VL_FIXED;
        if (vr >= VL_N_VARIABLES || !(role == VL_OUTPUT || (role == VL_DERIVATIVE && m->me))) {
            vl_refuse(m, "%s: unknown %s is not %s: it has no directional derivative", m->call,
                      vr < VL_N_VARIABLES ? vl_variables[vr].name : "(unknown value reference)",
                      m->me ? "an output or a state derivative" : "an output");
            return 1;
        }
    }
    if (vl_reconfigure(m) || vl_me_state(m)) return 1;
    m->error[0] = '\0';
    for (i = 0; i < VL_N_VARIABLES; i++) dY[i] = 0.0;
    if (vl_model_directional(m, dX, dV, dY)) {
        vl_fail(m, "%s: %s", m->call, m->error);
        return 1;
    }
    for (i = 0; i < n_unknown; i++) out[i] = dY[unknowns[i]];
    return 0;
}
