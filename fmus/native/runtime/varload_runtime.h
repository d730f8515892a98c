/*
 * varload native runtime: the FMI plumbing every native varload unit shares.
 *
 * A native unit is this runtime (varload_runtime.c, fmi2_api.c, fmi3_api.c) compiled together
 * with one generated model.c and its model_config.h. The runtime owns the FMI life cycle
 * (instantiate, get/set, initialisation, doStep, FMU state, logging, the error latch) and
 * mirrors fmus/base.py: what a pythonfmu unit does there, a native unit does here, with the
 * same messages. The model owns the maths (generated from plants/ and controllers/).
 *
 * model_config.h (generated) defines:
 *   VL_MODEL_IDENTIFIER  "ScaraPlant"           the modelIdentifier (string literal)
 *   VL_GUID              "{...}"                 the modelDescription's guid
 *   VL_N_VARIABLES       n                       value references are 0 .. n-1
 *   VL_N_STATES          n                       hidden continuous state (0 allowed)
 *   VL_N_WORK            n                       derived values built by configure (0 allowed)
 */
#ifndef VARLOAD_RUNTIME_H
#define VARLOAD_RUNTIME_H

#include <stddef.h>

#include "model_config.h"
#include "vl_lifecycle.h"

/* A source FMU compiled with FMI2_FUNCTION_PREFIX (or FMI3_FUNCTION_PREFIX) = "ScaraPlant_" links
 * with other units into one program: the standard headers prefix the fmi2* / fmi3* functions, and
 * this prefixes every external name of the runtime and of model.c (each one is listed here). */
#if defined(FMI2_FUNCTION_PREFIX) || defined(FMI3_FUNCTION_PREFIX)
#if defined(FMI2_FUNCTION_PREFIX)
#define VL_PREFIX FMI2_FUNCTION_PREFIX
#else
#define VL_PREFIX FMI3_FUNCTION_PREFIX
#endif
#define VL_PASTE(a, b) a##b
#define VL_PASTE_EXPANDED(a, b) VL_PASTE(a, b)
#define VL_NAME(name) VL_PASTE_EXPANDED(VL_PREFIX, name)
#define vl_variables VL_NAME(vl_variables)
#define vl_model_configure VL_NAME(vl_model_configure)
#define vl_model_start VL_NAME(vl_model_start)
#define vl_model_outputs VL_NAME(vl_model_outputs)
#define vl_model_step VL_NAME(vl_model_step)
#define vl_model_free VL_NAME(vl_model_free)
#define vl_error VL_NAME(vl_error)
#define vl_repr VL_NAME(vl_repr)
#define vl_substeps VL_NAME(vl_substeps)
#define vl_rk4 VL_NAME(vl_rk4)
#define vl_expm VL_NAME(vl_expm)
#define vl_affine VL_NAME(vl_affine)
#define vl_affine_t VL_NAME(vl_affine_t)
#define vl_transpose VL_NAME(vl_transpose)
#define vl_expm_count VL_NAME(vl_expm_count)
#define vl_instantiate VL_NAME(vl_instantiate)
#define vl_free VL_NAME(vl_free)
#define vl_reset VL_NAME(vl_reset)
#define vl_fail VL_NAME(vl_fail)
#define vl_refuse VL_NAME(vl_refuse)
#define vl_log VL_NAME(vl_log)
#define vl_setup VL_NAME(vl_setup)
#define vl_exit_initialization VL_NAME(vl_exit_initialization)
#define vl_get VL_NAME(vl_get)
#define vl_set VL_NAME(vl_set)
#define vl_do_step VL_NAME(vl_do_step)
#define vl_serialized_size VL_NAME(vl_serialized_size)
#define vl_serialize VL_NAME(vl_serialize)
#define vl_deserialize VL_NAME(vl_deserialize)
#define vl_after_state_restore VL_NAME(vl_after_state_restore)
#define vl_serialize_state VL_NAME(vl_serialize_state)
#define vl_deserialize_state VL_NAME(vl_deserialize_state)
#define vl_begin VL_NAME(vl_begin)
#define vl_enter_initialization VL_NAME(vl_enter_initialization)
#define vl_refuse_in_state VL_NAME(vl_refuse_in_state)
#define vl_set_logging VL_NAME(vl_set_logging)
#define vl_terminate VL_NAME(vl_terminate)
#define vl_model_derivatives VL_NAME(vl_model_derivatives)
#define vl_model_indicators VL_NAME(vl_model_indicators)
#define vl_model_event_times VL_NAME(vl_model_event_times)
#define vl_model_directional VL_NAME(vl_model_directional)
#define vl_nominals VL_NAME(vl_nominals)
#define vl_reconfigure VL_NAME(vl_reconfigure)
#define vl_refresh_outputs VL_NAME(vl_refresh_outputs)
#define vl_transition VL_NAME(vl_transition)
#define vl_me_state VL_NAME(vl_me_state)
#define vl_me_derived VL_NAME(vl_me_derived)
#define vl_set_time VL_NAME(vl_set_time)
#define vl_set_states VL_NAME(vl_set_states)
#define vl_get_states VL_NAME(vl_get_states)
#define vl_get_derivatives VL_NAME(vl_get_derivatives)
#define vl_get_indicators VL_NAME(vl_get_indicators)
#define vl_check_domain VL_NAME(vl_check_domain)
#define vl_next_event_time VL_NAME(vl_next_event_time)
#define vl_directional VL_NAME(vl_directional)
#endif

/* Everything below is internal to one unit's shared library: units loaded into one process must
 * not bind to each other's vl_* symbols (the FMI functions are exported explicitly). */
#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif

#define VL_MESSAGE_MAX 2048
#define VL_MAX_SUBSTEPS 100000 /* fmus/integrate.py MAX_SUBSTEPS */

typedef enum { VL_REAL = 0, VL_INTEGER = 1, VL_BOOLEAN = 2 } VlType;
/* VL_STATE, VL_DERIVATIVE, VL_INDICATOR: Model Exchange's x[i], der(x[i]), event_indicator[k] */
typedef enum { VL_FIXED = 0, VL_TUNABLE = 1, VL_INPUT = 2, VL_OUTPUT = 3, VL_STATE = 4, VL_DERIVATIVE = 5,
               VL_INDICATOR = 6 } VlRole;

typedef struct {
    const char *name; /* FMI name, e.g. "Fv[1]" */
    VlType type;
    VlRole role;
    double start;     /* Integer and Boolean start values stored as 0.0 / 1.0 / n */
} VlVariable;

/* index = value reference; generated in model.c */
extern const VlVariable vl_variables[VL_N_VARIABLES];

/* What the FMU state holds: plain data without padding (asserted in varload_runtime.c), copied
 * with memcpy; strings zero-padded, so identical histories give identical bytes. */
typedef struct {
    double time;
    int initialized;
    unsigned state;                   /* VlState (vl_lifecycle.h): restored with the FMU state */
    int failed;                       /* latched: the unit is in VL_ERROR */
    int reserved;                     /* always 0: keeps v 8-aligned with no padding byte */
    char failure[VL_MESSAGE_MAX];     /* the first error's message */
    double v[VL_N_VARIABLES];         /* every variable by value reference (Integer/Boolean too) */
    double x[VL_N_STATES > 0 ? VL_N_STATES : 1];
} VlSaved;

typedef void (*VlLogger)(void *env, const char *instance, int status, const char *category,
                         const char *message);

typedef struct VlInstance {
    VlSaved s;
    int config_stale;                 /* a parameter changed: configure again before use */
    int outputs_stale;                /* an input, parameter or the state changed */
    double work[VL_N_WORK > 0 ? VL_N_WORK : 1];  /* built by configure, not saved */
    double cache_h;                   /* the step h that cache[] was built for (NaN: none) */
    int cache_known;                  /* cache[] and memo[] were built from configured_v's parameters
                                       * (kept over fmi2Reset: a batch's next run with the same K
                                       * computes no expm) */
    double *memo;                     /* no states, no inputs (a Reference): per output refresh of
                                       * the last run, (time, initialized, outputs...) */
    size_t memo_len, memo_cap, memo_cursor; /* entries held, allocated, and the next one to match */
    size_t memo_stride;               /* doubles an entry; 0: the unit has states or inputs */
    size_t n_outputs;                 /* the output value references, found once at instantiation: */
    unsigned output_vr[VL_N_VARIABLES]; /* a refresh no longer scans every variable (1,340 in the SCARA K) */
    double *cache;                    /* model-owned per-h cache (the pre-filter's Phi, Gamma) */
    const double *rhs_ctx;            /* the step's stage-invariant values, read by model_rhs */
    int configured;                   /* work[] and cache[] hold what configured_v[] gives */
    double configured_v[VL_N_VARIABLES]; /* s.v at the last successful configure (its parameters
                                       * count): a restored state with the same ones keeps the cache */
    char error[VL_MESSAGE_MAX];       /* the message of the hook that just failed */
    /* host side */
    char *instance_name;
    char *resource_location;
    VlLogger log;
    void *log_env;
    unsigned log_enabled;             /* VlLogCategory bits the host switched on */
    int fmi3;                         /* the FMI 3 wrapper drives it: FMI 3 names in messages */
    const char *call;                 /* the FMI function being called, for messages */
    int call_failed;                  /* set by vl_fail during the current FMI call */
    int stop_defined;                 /* stopTime of fmi2SetupExperiment / fmi3EnterInitializationMode */
    double stop_time;
    int last_step_status;             /* fmi2DoStepStatus: 0 (OK) or 3 (Error) of the last DoStep */
    int me;                           /* instantiated for Model Exchange */
    int derived_stale;                /* der(x) and the event indicators need computing */
} VlInstance;

/* -- model hooks (generated model.c); each returns 0, or 1 after vl_error ----------------- */
int vl_model_configure(VlInstance *m);  /* build work[] from the parameters; check them */
int vl_model_start(VlInstance *m);      /* set s.x from the initial-value parameters */
int vl_model_outputs(VlInstance *m);    /* fill the outputs in s.v (start state if !initialized) */
int vl_model_step(VlInstance *m, double t, double h);  /* advance s.x over [t, t + h] */
void vl_model_free(VlInstance *m);      /* release m->cache (may be a no-op) */
/* Model Exchange (model.c, generated from the same traced model as the step): */
int vl_model_derivatives(VlInstance *m, int check); /* der(x) into s.v; check: the step's guards too */
int vl_model_indicators(VlInstance *m);  /* the guards' values into s.v: > 0 inside the domain */
int vl_model_event_times(VlInstance *m, double *times); /* the outputs' jump times; their number */
/* dY[vr] for every derivative and output: d(der x, y) / d(x, inputs) times the seeds dX, dV[vr] */
int vl_model_directional(VlInstance *m, const double *dX, const double *dV, double *dY);
extern const double vl_nominals[VL_N_STATES > 0 ? VL_N_STATES : 1];

/* -- helpers the model uses --------------------------------------------------------------- */
/* Record the hook's error (printf format); the runtime adds the context, like base.py. */
int vl_error(VlInstance *m, const char *format, ...);
/* Python's repr of a float (shortest round-trip digits, "1.0", "nan", "inf") into buf[32]. */
const char *vl_repr(double value, char *buf);
/* fmus/integrate.substeps: equal substeps of at most max_substep, or vl_error past the bound. */
int vl_substeps(VlInstance *m, double h, double max_substep, int *n);
/* fmus/integrate.rk4: n classical RK4 steps over h of x' = f(x), same arithmetic order. */
typedef int (*VlRhs)(VlInstance *m, const double *x, double *dx);
int vl_rk4(VlInstance *m, VlRhs f, int nx, double *x, double h, int n);
/* Matrix exponential of the n x n row-major A into E (scaling and squaring, Pade 13): 0, or 1
 * (E undefined) when A is not finite, the Pade denominator is singular or memory runs out. */
int vl_expm(int n, const double *A, double *E);
#ifdef VL_COUNT_EXPM
extern long vl_expm_count; /* a test build only: how many times vl_expm ran in this library */
#endif
/* y = A x + B u, A p x n with rows lda apart, B p x q with rows ldb apart (controllers.linear.affine) */
void vl_affine(int p, int n, int q, const double *A, int lda, const double *x, const double *B, int ldb,
               const double *u, double *y);
/* the same y, from A' (n x p, A'[j * ldat + i] = A[i][j]) and B' (q x p): each y_i the same sums
 * in the same order as vl_affine, two rows to a vector where the compiler has vector types */
void vl_affine_t(int p, int n, int q, const double *At, int ldat, const double *x, const double *Bt, int ldbt,
                 const double *u, double *y);
void vl_transpose(int n, const double *E, double *Et); /* Et[j * n + i] = E[i * n + j] */

/* -- what the FMI 2 and FMI 3 wrappers call (varload_runtime.c) --------------------------- */
VlInstance *vl_instantiate(const char *instance_name, const char *resources, VlLogger log,
                           void *log_env, int logging_on, int fmi3, int me);
void vl_free(VlInstance *m);
void vl_reset(VlInstance *m);
void vl_fail(VlInstance *m, const char *format, ...);  /* latch + log an error now */
void vl_refuse(VlInstance *m, const char *format, ...);  /* log an error for this call, no latch */
/* Log "<instance>: <message>" with FMI status ``status`` (0 OK: logEvents, 2 Discard, ...) when
 * the host enabled its category (errors always). */
void vl_log(VlInstance *m, int status, const char *format, ...);
/* Start an FMI call ``name``: its status is that of this call only. */
void vl_begin(VlInstance *m, const char *name);
/* log the error of a ``call`` the state forbids (naming m->call and the state); returns 1 */
int vl_refuse_in_state(VlInstance *m, VlCall call);
/* fmi2SetDebugLogging / fmi3SetDebugLogging: 1 (logged) for an unknown category */
int vl_set_logging(VlInstance *m, int logging_on, size_t n, const char *const categories[]);
int vl_setup(VlInstance *m, double start_time, int stop_defined, double stop_time);
int vl_enter_initialization(VlInstance *m);
int vl_exit_initialization(VlInstance *m);
int vl_terminate(VlInstance *m);
int vl_get(VlInstance *m, size_t vr, double *value);   /* 0 ok, 1 error (logged) */
int vl_set(VlInstance *m, size_t vr, double value);
int vl_do_step(VlInstance *m, double t, double h);
size_t vl_serialized_size(void);
int vl_serialize(const VlInstance *m, char *buffer, size_t size);
int vl_deserialize(VlInstance *m, const char *buffer, size_t size);
void vl_after_state_restore(VlInstance *m);
int vl_reconfigure(VlInstance *m);          /* configure if a parameter changed; 1 after vl_fail */
int vl_refresh_outputs(VlInstance *m);      /* the outputs from state and inputs; 1 after vl_fail */
void vl_transition(VlInstance *m, unsigned to); /* change the life-cycle state (logEvents) */

/* -- Model Exchange (varload_me.c) --------------------------------------------------------- */
int vl_me_state(VlInstance *m);             /* before initialisation s.x is the start state */
int vl_me_derived(VlInstance *m);           /* der(x) and indicators into s.v (no guards) */
int vl_set_time(VlInstance *m, double time);
int vl_set_states(VlInstance *m, const double *x, size_t nx);
int vl_get_states(VlInstance *m, double *x, size_t nx);
int vl_get_derivatives(VlInstance *m, double *dx, size_t nx);
int vl_get_indicators(VlInstance *m, double *z, size_t nz);
int vl_check_domain(VlInstance *m);         /* the step's guards at the current point: vl_fail if out */
int vl_next_event_time(VlInstance *m, double *next); /* 1 and *next if an output jumps after s.time */
/* FMI's directional derivative: dvUnknown = J dvKnown, knowns states or inputs (CS: inputs) */
int vl_directional(VlInstance *m, const size_t *unknowns, size_t n_unknown, const size_t *knowns,
                   size_t n_known, const double *seed, double *out);
/* The same for any saved state, as FMI's (De)SerializeFMUstate need: serialize returns 1 if size
 * is too small (nothing logged); deserialize checks magic, GUID hash and size (vl_fail) before
 * it writes s. */
int vl_serialize_state(const VlSaved *s, char *buffer, size_t size);
int vl_deserialize_state(VlInstance *m, const char *buffer, size_t size, VlSaved *s);

/* -- the per-step cases of the getters and setters, inline ---------------------------------
 * A co-simulation step sets real inputs and gets real outputs through these; the out-of-line
 * vl_get / vl_set (and their messages) handle everything else. Each returns 1 when it did the
 * whole element, exactly as vl_get / vl_set would have; 0 leaves it to them. */

/* 1 (an error naming m->call and the state, nothing changed) if the state forbids ``call`` */
static inline int vl_refused_in_state(VlInstance *m, VlCall call)
{
    return (vl_allowed_mask(m->fmi3, m->me, call) & m->s.state) ? 0 : vl_refuse_in_state(m, call);
}

/* a Real parameter or input, or an output that needs no refresh and has a value (vl_get) */
static inline int vl_get_real_fast(const VlInstance *m, size_t vr, double *value)
{
    VlRole role;
    if (vr >= VL_N_VARIABLES || vl_variables[vr].type != VL_REAL) return 0;
    role = vl_variables[vr].role;
    if (role < VL_OUTPUT || (role == VL_OUTPUT && !m->outputs_stale && !m->s.failed)) {
        *value = m->s.v[vr];
        return 1;
    }
    return 0;
}

/* a finite value for a Real input (vl_set's input branch) */
static inline int vl_set_real_fast(VlInstance *m, size_t vr, double value)
{
    if (vr >= VL_N_VARIABLES || vl_variables[vr].type != VL_REAL || vl_variables[vr].role != VL_INPUT ||
        !isfinite(value))
        return 0;
    m->s.v[vr] = value;
    m->outputs_stale = m->derived_stale = 1;
    return 1;
}

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#endif
