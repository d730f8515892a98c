"""Fixed-step integration inside one communication step (inputs held)."""

from __future__ import annotations

import math

import numpy as np


def substeps(h: float, max_substep: float) -> int:
    """Number of equal substeps of at most ``max_substep`` that make up ``h``."""
    return max(1, math.ceil(h / max_substep - 1e-9))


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
