"""The FMI life cycle's rules that the pythonfmu units check in Python (fmus/base.py): the
log categories of the modelDescription and the checks of a communication step. The call-
sequence table itself is the status shim's (fmus/shim/status_shim.c), from the native runtime's
fmus/native/runtime/vl_lifecycle.h; these mirror that header's step checks and messages."""

from __future__ import annotations

import math
import sys

# the modelDescription's LogCategories, the same in both kinds (fmus/native/runtime/vl_lifecycle.h)
LOG_CATEGORIES = {
    "logEvents": "Life-cycle transitions (initialisation, termination, reset) and restored FMU states, with fmi2OK.",
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status (a status kind fmi2GetXXXStatus cannot answer).",
    "logStatusError": "Log messages with fmi2Error status (shown even with logging off).",
    "logStatusFatal": "Log messages with fmi2Fatal status (shown even with logging off).",
    "logStatusPending": "Log messages with fmi2Pending status.",
    "logAll": "Log all messages.",
}
# the private category by which a unit tells the status shim that a model error latched it
# (fmus/shim/status_shim.c LATCH_CATEGORY); the shim never shows it to the host
LATCH_CATEGORY = "vlLatched"


def step_tolerance(h: float, expected: float) -> float:
    """How far a communication point may lie from the time it is expected at.

    vl_time_tolerance of fmus/native/runtime/vl_lifecycle.h: 1e-9 max(1, |h|) plus 4 ulps of
    ``expected``, so that a master computing t = t0 + k h and a unit adding h meet.

    Parameters
    ----------
    h : float
        The step size.
    expected : float
        The time the step should start at (or the stop time it may end at).

    Returns
    -------
    float
        The largest accepted |t - expected|.
    """
    return 1e-9 * max(1.0, abs(h)) + 4.0 * sys.float_info.epsilon * abs(expected)


def step_refusal(t: float, h: float, expected: float, stop: float | None) -> str | None:
    """Why a step from ``t`` over ``h`` is not the next one (vl_check_step's cases), or None.

    Parameters
    ----------
    t : float
        currentCommunicationPoint.
    h : float
        communicationStepSize.
    expected : float
        Where the last step ended (the start time before the first, the restored time after
        fmi2SetFMUstate).
    stop : float or None
        fmi2SetupExperiment's stopTime, None when not defined.

    Returns
    -------
    str or None
        The message, as the native runtime words it (values as ``repr``).
    """
    if not (math.isfinite(h) and h > 0.0):
        return f"communication step size {h!r} at t = {t!r} s must be > 0"
    if not abs(t - expected) <= step_tolerance(h, expected):
        return (
            f"currentCommunicationPoint = {t!r} s does not continue the last step, which ended at "
            f"t = {expected!r} s (tolerance {step_tolerance(h, expected)!r} s)"
        )
    if stop is not None and not t + h <= stop + step_tolerance(h, stop):
        return f"the step from t = {t!r} s (h = {h!r} s) ends past stopTime = {stop!r} s"
    return None
