"""Each vertex's own error on the continuous nonlinear loop, additive wiring: the signal the
pre-filter K actually sees there.

In the additive wiring (ybar_r = r + K (r - y)) the error with K at a vertex is, to first order,
e_i = So_i e_0,i with So_i = (I + G_i K)^-1 of the set-point linearised vertex loop and e_0,i the
error r - y of the same nonlinear loop **without K** at that vertex (docs/design.md, "What stops
half"). The multi-model methods (``multimodel``, ``minimax``) can drive their vertex loops with
e_0,i instead of (or beside) the reference's derivatives; ``benchmarks/crane_bound.py``'s
``transient`` compares the prediction with the nonlinear loop with K.

Examples
--------
>>> from varload.controllers.systems import control_for
>>> control = control_for("crane")
>>> t, e = loop_errors(control, [control.machine.base()], 0.5)
>>> e.shape, bool(abs(e).max() < 1e-6)  # at p0 the linearising feedback is exact: no error
((1, 41, 2), True)
"""

from __future__ import annotations

import numpy as np


def loop_errors(control, params, dt: float, prefilter=None, method: str = "LSODA") -> tuple[np.ndarray, np.ndarray]:
    """r - y of the continuous nonlinear loop at each parameter set, sampled every ``dt`` from 0.

    Parameters
    ----------
    control : varload.controllers.systems.Control
        The machine's control (its feedback at p0, the additive wiring's reference, the start).
    params : sequence
        The plant's parameter objects (the vertices).
    dt : float
        s: the sampling step (the horizon is the machine's stop time).
    prefilter : ct.StateSpace or LinearFilter, optional
        K in the additive wiring; None: the loop without K (K's output zero), e_0.
    method : str
        solve_ivp's method (LSODA: the loop is stiff at some vertices).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The times (T,) and the errors (V, T, p).
    """
    from varload.controllers.linear import LinearFilter

    machine = control.machine
    fb = control.nominal_feedback()
    ref = control.additive_reference(machine, fb)
    if prefilter is not None and not isinstance(prefilter, LinearFilter):
        prefilter = LinearFilter(*(np.atleast_2d(np.asarray(getattr(prefilter, m), float)) for m in "ABCD"))
    out, t = [], None
    for p in params:
        loop = control.loop(
            p, feedback=fb, prefilter=prefilter, wiring="additive", reference=ref, y0=machine.start_output()
        )
        res = loop.simulate(machine.stop_time, dt, method=method)
        t = res.t
        out.append(res.r - res.y)
    return t, np.array(out)
