"""Reference trajectories with their time derivatives.

Every reference answers ``evaluate(t, order)`` with an array of shape ``(order + 1, n)``:
row k is the k-th time derivative of the n reference signals at time t. ``breakpoints`` lists
the times where some derivative jumps, so that an integrator can stop there instead of
stepping over a discontinuity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varload.machines import MACHINES
from varload.plants import ParameterError, ops

from . import linear


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value))
    if arr.ndim != 1 or (n is not None and arr.size != n):
        raise ParameterError(f"reference parameter {name} must be a vector of length {n}, got {value!r}")
    arr = ops.vector(arr)
    for v in arr:
        ops.check(
            "finite",
            v,
            ParameterError,
            f"reference parameter {name} = [{', '.join(['{}'] * arr.size)}] must be finite",
            *arr,
        )
    return arr


def _pick(condition, if_true: np.ndarray, if_false: np.ndarray) -> np.ndarray:
    """Element-wise ``ops.select`` of two arrays of the same shape."""
    if not ops.is_symbol(condition):
        return if_true if condition else if_false
    out = np.empty(if_true.shape, dtype=object)
    for idx in np.ndindex(if_true.shape):
        out[idx] = ops.select(condition, if_true[idx], if_false[idx])
    return out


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
        return (ops.real(self.t_step),)

    def evaluate(self, t: float, order: int) -> np.ndarray:
        out = np.zeros((order + 1, self.n), dtype=np.result_type(self.amplitude, self.initial))
        out[0] = _pick(t >= self.t_step, self.amplitude, self.initial)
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
        arg = self.omega * t + self.phase
        out = np.empty((order + 1, self.n), dtype=arg.dtype)
        # d^k/dt^k sin = sin(. + k pi/2): the cycle sin, cos, -sin, -cos from one sin and one cos
        cycle = (
            (np.sin(arg), np.cos(arg))
            if arg.dtype != object
            else (np.array([ops.sin(a) for a in arg]), np.array([ops.cos(a) for a in arg]))
        )
        scale = self.amplitude.copy()
        for k in range(order + 1):
            out[k] = scale * (cycle[k % 2] if k % 4 < 2 else -cycle[k % 2])
            scale = scale * self.omega
        out[0] += self.offset
        return out


def crane_sinusoid(omega_x: float | None = None, omega_z: float | None = None, *, declared=None) -> Sinusoid:
    """The crane reference of eq 36 (``machines.MACHINES["crane"].reference``, or ``declared``: a
    machine file's ``machines.SineReference``), starting from the idle load position [0, 2]; its
    omega_x = omega_z = 2 rad/s unless given."""
    ref = MACHINES["crane"].reference if declared is None else declared
    omega_x, omega_z = (w0 if w is None else w for w0, w in zip(ref.omega, (omega_x, omega_z)))
    return Sinusoid(
        offset=list(ref.offset), amplitude=list(ref.amplitude), omega=[omega_x, omega_z], phase=list(ref.phase)
    )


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
        for value in (self.omega_m, self.xi_m):
            ops.positive(
                value, ParameterError, "ModelStep: omega_m = {} and xi_m = {} must be > 0", self.omega_m, self.xi_m
            )

    @property
    def n(self) -> int:
        return self.amplitude.size

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (ops.real(self.t_step),)

    def evaluate(self, t: float, order: int) -> np.ndarray:
        before = np.zeros((order + 1, self.n), dtype=self.initial.dtype)
        before[0] = self.initial
        if not ops.is_symbol(t) and t < self.t_step:
            return before
        w, xi = self.omega_m, self.xi_m
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * xi * w]])
        z = linear.matrix_exponential(A * (t - self.t_step)) @ np.vstack(
            [self.initial - self.amplitude, np.zeros(self.n)]
        )
        out = np.zeros((order + 1, self.n), dtype=z.dtype)
        for k in range(order + 1):
            out[k] = z[0]
            z = A @ z
        out[0] += self.amplitude
        return _pick(t < self.t_step, before, out)


@dataclass(frozen=True)
class NominalStart:
    """``base`` as the nominal closed loop follows it from its initial state: base minus the free
    response of the tracking-error dynamics (eqs 6, 31) to the mismatch at ``t0``.

    The crane starts at rest while eq 36 starts with xm_r' = 2 m/s: without a pre-filter the
    nominal loop's error e obeys e^(mu) + lambda_{mu-1} e^(mu-1) + ... + lambda_0 e = 0 from
    e^(k)(t0) = base^(k)(t0) - y0^(k). This reference subtracts that e, so a loop at p = p0 that
    tracks it has zero error from t0 on and its output equals the loop without pre-filter: a
    pre-filter comparing the output with it sees only the effect of the parameter mismatch.

    Parameters
    ----------
    base : reference with ``evaluate`` (e.g. ``crane_sinusoid()``)
    lambdas : array_like, shape (n, mu)
        Per channel [lambda_0, ..., lambda_{mu-1}], lambda_i multiplying e^(i) (the crane
        feedback's ``lambda_x``, ``lambda_z``).
    y0 : array_like, shape (mu, n)
        The plant output and its derivatives 1 .. mu-1 at t0 (a crane at rest: [y, 0, 0, 0]).
    t0 : start time

    Examples
    --------
    >>> ref = NominalStart(crane_sinusoid(), [[16, 32, 24, 8]] * 2, [[0, 2], [0, 0], [0, 0], [0, 0]])
    >>> (np.round(ref.evaluate(0.0, 3), 12) + 0.0).tolist()  # starts where the crane is: at rest
    [[0.0, 2.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    """

    base: object
    lambdas: np.ndarray
    y0: np.ndarray
    t0: float = 0.0

    def __post_init__(self):
        lam = np.atleast_2d(np.asarray(self.lambdas))
        y0 = np.atleast_2d(np.asarray(self.y0))
        lam, y0 = (a if a.dtype == object else a.astype(float) for a in (lam, y0))
        n, mu = lam.shape
        if n != self.base.n or y0.shape != (mu, n):
            raise ParameterError(
                f"NominalStart: lambdas {lam.shape} and y0 {y0.shape} must be ({self.base.n}, mu) "
                f"and (mu, {self.base.n})"
            )
        object.__setattr__(self, "lambdas", lam)
        object.__setattr__(self, "y0", y0)
        e0 = self.base.evaluate(self.t0, mu - 1) - y0  # (mu, n): the initial tracking error and derivatives
        object.__setattr__(self, "_e0", e0)
        # the error dynamics per channel, built once: error() runs at every step of the Reference unit
        object.__setattr__(self, "_A", [self.companion(i) for i in range(n)])

    @property
    def n(self) -> int:
        return self.base.n

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(self.base.breakpoints)

    def companion(self, channel: int) -> np.ndarray:
        """A of [e, e', ..., e^(mu-1)]' = A [e, ...]: the error dynamics of one channel."""
        lam = self.lambdas[channel]
        mu = lam.size
        A = np.zeros((mu, mu), dtype=lam.dtype)
        A[:-1, 1:] = np.eye(mu - 1)
        A[-1] = -lam
        return A

    def error(self, t: float, order: int) -> np.ndarray:
        """The nominal loop's free tracking error e and its derivatives 0..order at t."""
        zero = np.zeros((order + 1, self.n))
        if not ops.is_symbol(t) and t < self.t0:
            return zero
        out = np.zeros((order + 1, self.n), dtype=self._e0.dtype)
        for i, A in enumerate(self._A):
            z = linear.matrix_exponential(A * (t - self.t0)) @ self._e0[:, i]
            for k in range(order + 1):
                out[k, i] = z[0]
                z = A @ z
        return _pick(t < self.t0, zero, out)

    def evaluate(self, t: float, order: int) -> np.ndarray:
        return self.base.evaluate(t, order) - self.error(t, order)
