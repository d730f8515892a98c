/*
 * The call-sequence state machine of a varload co-simulation unit, FMI 2.0 and FMI 3.0: which
 * functions each state allows, the states' names, and the check that a step continues the
 * last one. Shared by the native runtime (varload_runtime.c, fmi2_api.c, fmi3_api.c) and the
 * pythonfmu units' status shim (fmus/shim/status_shim.c), so both kinds refuse the same calls.
 *
 * Header only, everything static: nothing here becomes a symbol of the unit that includes it.
 *
 * The tables follow the FMI 2.0.4 co-simulation state machine (section 4.2.4) and FMI 3.0's
 * for co-simulation without event mode, as the Modelica Reference-FMUs encode them. A unit is
 * synchronous and never returns fmi2Discard or fmi2Pending, so stepInProgress, stepFailed and
 * stepCanceled (FMI 2) and Event Mode, Intermediate Update Mode, Configuration Mode (FMI 3) are
 * never entered. VL_ERROR is the state a model error (a bad parameter at initialisation, a
 * non-finite input, a step that failed) latches the unit into: FMI 2's "error" state, and what
 * FMI 3.0 asks after fmi3Error (only fmi3SetFMUState, fmi3Reset and fmi3FreeInstance go on;
 * getters answer for diagnosis). A call refused by these tables latches nothing.
 */
#ifndef VL_LIFECYCLE_H
#define VL_LIFECYCLE_H

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef enum {
    VL_INSTANTIATED = 1,
    VL_INITIALIZATION_MODE = 2,
    VL_STEP_MODE = 4, /* FMI 2 stepComplete */
    VL_TERMINATED = 8,
    VL_ERROR = 16,
    VL_EVENT_MODE = 32,          /* Model Exchange only */
    VL_CONTINUOUS_TIME_MODE = 64 /* Model Exchange only */
} VlState;

#define VL_N_STATE_NAMES 7
#define VL_ANY_STATE (VL_INSTANTIATED | VL_INITIALIZATION_MODE | VL_STEP_MODE | VL_TERMINATED | VL_ERROR | \
                      VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE)

/* the calls the tables know; an unsupported function is refused whatever the state */
typedef enum {
    VL_CALL_SET_DEBUG_LOGGING,
    VL_CALL_SETUP_EXPERIMENT,  /* FMI 2 only */
    VL_CALL_ENTER_INITIALIZATION,
    VL_CALL_EXIT_INITIALIZATION,
    VL_CALL_ENTER_STEP_MODE,   /* FMI 3 only: from Event Mode, which no unit has */
    VL_CALL_TERMINATE,
    VL_CALL_RESET,
    VL_CALL_GET,               /* fmi2Get{Real,...} / fmi3Get{Float64,...} */
    VL_CALL_SET,               /* fmi2Set{Real,...} / fmi3Set{Float64,...}: per variable, see below */
    VL_CALL_FMU_STATE,         /* Get/Set/Free/(De)Serialize FMU state, SerializedFMUstateSize */
    VL_CALL_DO_STEP,
    VL_CALL_GET_STATUS,        /* fmi2Get{,Real,Integer,Boolean,String}Status: FMI 2 only */
    VL_CALL_DIRECTIONAL,       /* GetDirectionalDerivative */
    VL_CALL_ENTER_EVENT_MODE,  /* Model Exchange from here on */
    VL_CALL_NEW_DISCRETE_STATES, /* fmi2NewDiscreteStates / fmi3UpdateDiscreteStates */
    VL_CALL_ENTER_CONTINUOUS_TIME_MODE,
    VL_CALL_COMPLETED_INTEGRATOR_STEP,
    VL_CALL_SET_TIME,
    VL_CALL_SET_STATES,
    VL_CALL_GET_STATES,        /* derivatives, event indicators, states, nominals */
    VL_N_CALLS
} VlCall;

/* [fmi3][call]: the states in which the call is allowed. Setting a variable is further limited
 * per variable: after initialisation only inputs and tunable parameters (VL_SET_ANY_VARIABLE). */
static const unsigned vl_allowed_states[2][VL_N_CALLS] = {
    { /* FMI 2.0 */
        VL_ANY_STATE,                                             /* SetDebugLogging */
        VL_INSTANTIATED,                                          /* SetupExperiment */
        VL_INSTANTIATED,                                          /* EnterInitializationMode */
        VL_INITIALIZATION_MODE,                                   /* ExitInitializationMode */
        0,                                                        /* (no EnterStepMode) */
        VL_STEP_MODE,                                             /* Terminate */
        VL_ANY_STATE,                                             /* Reset */
        VL_INITIALIZATION_MODE | VL_STEP_MODE | VL_TERMINATED | VL_ERROR, /* Get */
        VL_INSTANTIATED | VL_INITIALIZATION_MODE | VL_STEP_MODE,  /* Set */
        VL_ANY_STATE,                                             /* FMU state */
        VL_STEP_MODE,                                             /* DoStep */
        VL_STEP_MODE | VL_TERMINATED,                             /* GetStatus */
        VL_INITIALIZATION_MODE | VL_STEP_MODE | VL_TERMINATED | VL_ERROR, /* GetDirectionalDerivative */
    },
    { /* FMI 3.0, co-simulation without event mode */
        VL_ANY_STATE,                                             /* SetDebugLogging */
        0,                                                        /* (no SetupExperiment) */
        VL_INSTANTIATED,                                          /* EnterInitializationMode */
        VL_INITIALIZATION_MODE,                                   /* ExitInitializationMode */
        0,                                                        /* EnterStepMode */
        VL_STEP_MODE,                                             /* Terminate */
        VL_ANY_STATE,                                             /* Reset */
        VL_INSTANTIATED | VL_INITIALIZATION_MODE | VL_STEP_MODE | VL_TERMINATED | VL_ERROR, /* Get */
        VL_INSTANTIATED | VL_INITIALIZATION_MODE | VL_STEP_MODE | VL_TERMINATED, /* Set */
        VL_ANY_STATE,                                             /* FMU state */
        VL_STEP_MODE,                                             /* DoStep */
        0,                                                        /* (no GetStatus) */
        VL_INITIALIZATION_MODE | VL_STEP_MODE | VL_TERMINATED | VL_ERROR, /* GetDirectionalDerivative */
    },
};

#define VL_ME_READ (VL_INITIALIZATION_MODE | VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE | VL_TERMINATED | VL_ERROR)
/* the same for a Model Exchange instance (FMI 2.0.4 section 3.2.3, FMI 3.0 section 3.2) */
static const unsigned vl_allowed_states_me[2][VL_N_CALLS] = {
    { /* FMI 2.0 */
        VL_ANY_STATE,                                             /* SetDebugLogging */
        VL_INSTANTIATED,                                          /* SetupExperiment */
        VL_INSTANTIATED,                                          /* EnterInitializationMode */
        VL_INITIALIZATION_MODE,                                   /* ExitInitializationMode */
        0,                                                        /* (no EnterStepMode) */
        VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE,                  /* Terminate */
        VL_ANY_STATE,                                             /* Reset */
        VL_ME_READ,                                               /* Get */
        VL_INSTANTIATED | VL_INITIALIZATION_MODE | VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE, /* Set */
        VL_ANY_STATE,                                             /* FMU state */
        0,                                                        /* (no DoStep) */
        0,                                                        /* (no GetStatus) */
        VL_ME_READ,                                               /* GetDirectionalDerivative */
        VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE,                  /* EnterEventMode */
        VL_EVENT_MODE,                                            /* NewDiscreteStates */
        VL_EVENT_MODE,                                            /* EnterContinuousTimeMode */
        VL_CONTINUOUS_TIME_MODE,                                  /* CompletedIntegratorStep */
        VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE,                  /* SetTime */
        VL_CONTINUOUS_TIME_MODE,                                  /* SetContinuousStates */
        VL_ME_READ,                                               /* Get{Derivatives,EventIndicators,...} */
    },
    { /* FMI 3.0 */
        VL_ANY_STATE,                                             /* SetDebugLogging */
        0,                                                        /* (no SetupExperiment) */
        VL_INSTANTIATED,                                          /* EnterInitializationMode */
        VL_INITIALIZATION_MODE,                                   /* ExitInitializationMode */
        0,                                                        /* (no EnterStepMode) */
        VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE,                  /* Terminate */
        VL_ANY_STATE,                                             /* Reset */
        VL_INSTANTIATED | VL_ME_READ,                             /* Get */
        VL_INSTANTIATED | VL_INITIALIZATION_MODE | VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE | VL_TERMINATED, /* Set */
        VL_ANY_STATE,                                             /* FMU state */
        0,                                                        /* (no DoStep) */
        0,                                                        /* (no GetStatus) */
        VL_ME_READ,                                               /* GetDirectionalDerivative */
        VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE,                  /* EnterEventMode */
        VL_EVENT_MODE,                                            /* UpdateDiscreteStates */
        VL_EVENT_MODE,                                            /* EnterContinuousTimeMode */
        VL_CONTINUOUS_TIME_MODE,                                  /* CompletedIntegratorStep */
        VL_EVENT_MODE | VL_CONTINUOUS_TIME_MODE,                  /* SetTime */
        VL_CONTINUOUS_TIME_MODE,                                  /* SetContinuousStates */
        VL_ME_READ,                                               /* GetContinuousStateDerivatives, ... */
    },
};

/* the states in which any settable variable (not only inputs and tunable parameters) may be set */
#define VL_SET_ANY_VARIABLE (VL_INSTANTIATED | VL_INITIALIZATION_MODE)

static inline int vl_allowed(int fmi3, VlCall call, unsigned state)
{
    return (vl_allowed_states[fmi3 != 0][call] & state) != 0;
}

/* the states in which ``call`` is allowed, for a co-simulation or a Model Exchange instance */
static inline unsigned vl_allowed_mask(int fmi3, int me, VlCall call)
{
    return (me ? vl_allowed_states_me : vl_allowed_states)[fmi3 != 0][call];
}

/* the standard's name of a state (FMI 2: section 4.2.4; FMI 3: the Reference-FMUs' names) */
static inline const char *vl_state_name(int fmi3, unsigned state)
{
    static const char *names[2][VL_N_STATE_NAMES] = {
        {"instantiated", "initializationMode", "stepComplete", "terminated", "error", "eventMode",
         "continuousTimeMode"},
        {"Instantiated", "InitializationMode", "StepMode", "Terminated", "error", "EventMode",
         "ContinuousTimeMode"},
    };
    int i;
    for (i = 0; i < VL_N_STATE_NAMES; i++)
        if (state == (1u << i)) return names[fmi3 != 0][i];
    return "unknown";
}

/* "stepComplete" or "instantiated, initializationMode" or "no state of this FMU" into buf */
static inline const char *vl_state_list(int fmi3, unsigned mask, char *buf, size_t size)
{
    size_t used = 0;
    int i;
    buf[0] = '\0';
    for (i = 0; i < VL_N_STATE_NAMES; i++) {
        const char *name = vl_state_name(fmi3, 1u << i);
        size_t n = strlen(name);
        if (!(mask & (1u << i)) || used + n + 3 > size) continue;
        if (used) memcpy(buf + used, ", ", 2), used += 2;
        memcpy(buf + used, name, n + 1);
        used += n;
    }
    if (!used && size > 20) strcpy(buf, "no state of this FMU");
    return buf;
}

typedef enum {
    VL_STEP_OK = 0,
    VL_STEP_BAD_SIZE,       /* h not finite or <= 0 */
    VL_STEP_DISCONTINUOUS,  /* t is not where the last step ended (or where the state put it) */
    VL_STEP_PAST_STOP       /* t + h beyond the stopTime of fmi2SetupExperiment / fmi3EnterInitializationMode */
} VlStepCheck;

/* How far a communication point may lie from where it is expected: 1e-9 max(1, |h|), plus 4
 * ulps of the expected time, so that a master computing t = t0 + k h and a unit adding h meet. */
static inline double vl_time_tolerance(double h, double expected)
{
    return 1e-9 * fmax(1.0, fabs(h)) + 4.0 * DBL_EPSILON * fabs(expected);
}

/* Is a step from t over h the next one of a unit whose time is ``expected``? */
static inline VlStepCheck vl_check_step(double expected, int stop_defined, double stop, double t, double h)
{
    if (!(isfinite(h) && h > 0.0)) return VL_STEP_BAD_SIZE;
    if (!(fabs(t - expected) <= vl_time_tolerance(h, expected))) return VL_STEP_DISCONTINUOUS;
    if (stop_defined && !(t + h <= stop + vl_time_tolerance(h, stop))) return VL_STEP_PAST_STOP;
    return VL_STEP_OK;
}

/* -- logging: the categories of the modelDescriptions (fmus/base.py LOG_CATEGORIES) ---------- */
typedef enum {
    VL_LOG_EVENTS = 1,          /* "logEvents": life-cycle transitions (info, fmi2OK) */
    VL_LOG_WARNING = 2,         /* "logStatusWarning" */
    VL_LOG_DISCARD = 4,         /* "logStatusDiscard" */
    VL_LOG_ERROR = 8,           /* "logStatusError" */
    VL_LOG_FATAL = 16,          /* "logStatusFatal" */
    VL_LOG_PENDING = 32         /* "logStatusPending" */
} VlLogCategory;

#define VL_LOG_ALL 63           /* "logAll": every category */
#define VL_LOG_ALWAYS (VL_LOG_ERROR | VL_LOG_FATAL) /* shown whatever the host enabled */

/* the category of a message of FMI status ``status`` (0 OK .. 5 Pending) */
static inline unsigned vl_log_category_of(int status)
{
    static const unsigned of[6] = {VL_LOG_EVENTS, VL_LOG_WARNING, VL_LOG_DISCARD, VL_LOG_ERROR,
                                   VL_LOG_FATAL, VL_LOG_PENDING};
    return status >= 0 && status < 6 ? of[status] : VL_LOG_ALL;
}

static inline const char *vl_log_category_name(unsigned category)
{
    switch (category) {
    case VL_LOG_EVENTS: return "logEvents";
    case VL_LOG_WARNING: return "logStatusWarning";
    case VL_LOG_DISCARD: return "logStatusDiscard";
    case VL_LOG_ERROR: return "logStatusError";
    case VL_LOG_FATAL: return "logStatusFatal";
    case VL_LOG_PENDING: return "logStatusPending";
    default: return "logAll";
    }
}

/* a category's bit by its name; 0 if the name is none of ours */
static inline unsigned vl_log_category_named(const char *name)
{
    static const unsigned all[] = {VL_LOG_EVENTS, VL_LOG_WARNING, VL_LOG_DISCARD, VL_LOG_ERROR,
                                   VL_LOG_FATAL, VL_LOG_PENDING, VL_LOG_ALL};
    size_t i;
    for (i = 0; name && i < sizeof all / sizeof all[0]; i++)
        if (strcmp(name, vl_log_category_name(all[i])) == 0) return all[i];
    return 0;
}

/* fmi2SetDebugLogging / fmi3SetDebugLogging on the enabled set ``*enabled``: no categories sets
 * all of them to loggingOn; a list switches exactly those on (loggingOn true: the others off)
 * or off (false: the others unchanged). An unknown name changes nothing: its index is returned
 * in *bad and the result is 1. */
static inline int vl_set_debug_logging(unsigned *enabled, int logging_on, size_t n, const char *const names[],
                                size_t *bad)
{
    unsigned named = 0, bit;
    size_t i;
    for (i = 0; i < n; i++) {
        if (!names || !(bit = vl_log_category_named(names[i]))) {
            *bad = i;
            return 1;
        }
        named |= bit;
    }
    if (n == 0)
        *enabled = logging_on ? VL_LOG_ALL : 0;
    else
        *enabled = logging_on ? named : *enabled & ~named;
    return 0;
}

/* is a message of FMI status ``status`` shown under the enabled set? */
static inline int vl_log_shown(unsigned enabled, int status)
{
    unsigned category = vl_log_category_of(status);
    return (category & (enabled | VL_LOG_ALWAYS)) != 0;
}

/* A message as the format of FMI 2's printf-style logger, into out[size]: '%' doubled, so that a
 * C host that formats it gets the message back (a host that shows the format unformatted, as
 * fmpy does, shows "%%" and "##"); '#' doubled, since FMI 2 reads "#r12#" as the name of value
 * reference 12 and "##" as a '#'. */
static inline const char *vl_fmi2_escape(const char *message, char *out, size_t size)
{
    size_t i, k = 0;
    for (i = 0; message[i] && k + 3 < size; i++) {
        if (message[i] == '%' || message[i] == '#') out[k++] = message[i];
        out[k++] = message[i];
    }
    out[k] = '\0';
    return out;
}

#endif
