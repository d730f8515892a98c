"""Fixed-step integration inside one communication step (inputs held)."""

from __future__ import annotations

import math

import numpy as np

# a bound on the work of one fmi2DoStep: an absurd h / max_substep would otherwise hang the host
MAX_SUBSTEPS = 100_000


def substeps(h: float, max_substep: float) -> int:
    """Number of equal substeps of at most ``max_substep`` that make up ``h``.

    Raises ValueError (the unit reports fmi2Error) beyond ``MAX_SUBSTEPS``.

    Examples
    --------
    >>> substeps(0.01, 1e-3), substeps(1e-4, 1e-3)
    (10, 1)
    """
    ratio = h / max_substep
    if not ratio <= MAX_SUBSTEPS:
        raise ValueError(
            f"a communication step of h = {h!r} s needs more than {MAX_SUBSTEPS} RK4 substeps of "
            f"max_substep = {max_substep!r} s: take smaller communication steps or raise max_substep"
        )
    return max(1, math.ceil(ratio - 1e-9))


def rk4(f, x: np.ndarray, h: float, n: int) -> np.ndarray:
    """Classical Runge-Kutta, ``n`` equal steps over ``h`` of x' = f(x).

    Fixed steps keep a unit deterministic and its FMU state small (no step-size memory):
    replaying a step from a saved state gives bit-identical outputs.
    """
    dt = h / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
