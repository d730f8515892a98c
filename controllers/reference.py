"""Reference trajectories with their time derivatives.

Every reference answers ``evaluate(t, order)`` with an array of shape ``(order + 1, n)``:
row k is the k-th time derivative of the n reference signals at time t. ``breakpoints`` lists
the times where some derivative jumps, so that an integrator can stop there instead of
stepping over a discontinuity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plants import ParameterError


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1 or (n is not None and arr.size != n):
        raise ParameterError(f"reference parameter {name} must be a vector of length {n}, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"reference parameter {name} = {value!r} must be finite")
    return arr


@dataclass(frozen=True)
class Step:
    """Steps from ``initial`` to ``amplitude`` at ``t_step``; all derivatives are zero.

    The paper's SCARA reference (section 3.2) is a step at t = 1 s for each joint.
    """

    amplitude: np.ndarray
    t_step: float = 1.0
    initial: np.ndarray | None = None

    def __post_init__(self):
        amp = _vector("amplitude", self.amplitude)
        object.__setattr__(self, "amplitude", amp)
        init = np.zeros_like(amp) if self.initial is None else _vector("initial", self.initial, amp.size)
        object.__setattr__(self, "initial", init)

    @property
    def n(self) -> int:
        return self.amplitude.size

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (float(self.t_step),)

    def evaluate(self, t: float, order: int) -> np.ndarray:
        out = np.zeros((order + 1, self.n))
        out[0] = self.amplitude if t >= self.t_step else self.initial
        return out


@dataclass(frozen=True)
class Sinusoid:
    """y_i(t) = offset_i + amplitude_i sin(omega_i t + phase_i), derivatives of any order.

    ``crane_sinusoid()`` gives eq 36: xm_r = sin(2 t), zm_r = 3 - cos(2 t).
    """

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def __post_init__(self):
        off = _vector("offset", self.offset)
        for name in ("offset", "amplitude", "omega", "phase"):
            object.__setattr__(self, name, _vector(name, getattr(self, name), off.size))

    @property
    def n(self) -> int:
        return self.offset.size

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return ()

    def evaluate(self, t: float, order: int) -> np.ndarray:
        out = np.empty((order + 1, self.n))
        arg = self.omega * t + self.phase
        # d^k/dt^k sin = sin(. + k pi/2): the cycle sin, cos, -sin, -cos from one sin and one cos
        cycle = (np.sin(arg), np.cos(arg))
        scale = self.amplitude.copy()
        for k in range(order + 1):
            out[k] = scale * (cycle[k % 2] if k % 4 < 2 else -cycle[k % 2])
            scale = scale * self.omega
        out[0] += self.offset
        return out


def crane_sinusoid(omega_x: float = 2.0, omega_z: float = 2.0) -> Sinusoid:
    """The crane reference of eq 36, starting from the idle load position [0, 2]."""
    return Sinusoid(offset=[0.0, 3.0], amplitude=[1.0, 1.0], omega=[omega_x, omega_z],
                    phase=[0.0, -math.pi / 2.0])


@dataclass(frozen=True)
class ModelStep:
    """A step at ``t_step`` filtered by the reference model M(s) of eq 20, per channel.

    M(s) = omega_m^2 / (s^2 + 2 xi_m omega_m s + omega_m^2). After the step the deviation
    d = y - amplitude obeys d'' + 2 xi w d' + w^2 d = 0 with d = initial - amplitude, d' = 0 at
    the step, so y^(k) = [1 0] A^k exp(A tau) d0 exactly, with A the companion matrix. This is
    M's own state, so derivatives of every order are exact (the 2nd jumps at the step).
    """

    amplitude: np.ndarray
    t_step: float = 1.0
    omega_m: float = 2.0
    xi_m: float = 0.8
    initial: np.ndarray | None = None

    def __post_init__(self):
        amp = _vector("amplitude", self.amplitude)
        object.__setattr__(self, "amplitude", amp)
        init = np.zeros_like(amp) if self.initial is None else _vector("initial", self.initial, amp.size)
        object.__setattr__(self, "initial", init)
        if not (self.omega_m > 0 and self.xi_m > 0):
            raise ParameterError(f"ModelStep: omega_m = {self.omega_m!r} and xi_m = {self.xi_m!r} must be > 0")

    @property
    def n(self) -> int:
        return self.amplitude.size

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (float(self.t_step),)

    def evaluate(self, t: float, order: int) -> np.ndarray:
        out = np.zeros((order + 1, self.n))
        if t < self.t_step:
            out[0] = self.initial
            return out
        from scipy.linalg import expm  # only here: the Reference unit may precompute instead

        w, xi = self.omega_m, self.xi_m
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * xi * w]])
        z = expm(A * (t - self.t_step)) @ np.vstack([self.initial - self.amplitude, np.zeros(self.n)])
        for k in range(order + 1):
            out[k] = z[0]
            z = A @ z
        out[0] += self.amplitude
        return out
