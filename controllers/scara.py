"""Computed-torque (static exact-linearising) feedback with the tracking law of eq 5, SCARA.

With nominal parameters p0 the feedback is

    tau = H0(q) v + C0(q, qd) qd + B0(qd) + G0,
    v   = yr_dd + lambda1 (yr_d - qd) + lambda2 (yr - q)            (eq 5, mu_i = 2)

so that at p = p0 every joint error e = yr - q obeys e'' + lambda1 e' + lambda2 e = 0 (eq 6)
and the transfer from ybar_r to q is G0 = diag(lambda2 / (s^2 + lambda1 s + lambda2)) (eq 7).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from varload.plants import ops, scara
from varload.plants.scara import ScaraParams

from .gains import check_hurwitz, coefficients_from_poles

DEFAULT_POLE = -2.0  # rad/s, a double pole per joint (docs/design.md, conventions)

N_REF_DERIVATIVES = 2  # the feedback reads yr, yr_d, yr_dd


def _default_lambda(k: int) -> np.ndarray:
    return np.full(scara.N_JOINTS, coefficients_from_poles([DEFAULT_POLE] * 2)[k])


@dataclass(frozen=True)
class ScaraFeedback:
    """Computed-torque linearisation at nominal parameters ``p0`` with tracking gains.

    Parameters
    ----------
    p0 : ScaraParams
        Nominal parameters used inside the feedback (the plant may have others).
    lambda1, lambda2 : array_like, shape (4,)
        Per-joint coefficients of s^2 + lambda1 s + lambda2 (default 4, 4: poles at -2, -2).

    Examples
    --------
    >>> fb = ScaraFeedback()
    >>> tau = fb.torque(np.zeros(4), np.zeros(4), np.zeros((3, 4)))
    >>> round(float(tau[2]), 2)  # holding the slide against gravity
    -58.86
    """

    p0: ScaraParams = field(default_factory=ScaraParams)
    lambda1: np.ndarray = field(default_factory=lambda: _default_lambda(0))
    lambda2: np.ndarray = field(default_factory=lambda: _default_lambda(1))

    n_states = 0  # static feedback

    def __post_init__(self):
        l1 = np.broadcast_to(ops.vector(self.lambda1), (scara.N_JOINTS,)).copy()
        l2 = np.broadcast_to(ops.vector(self.lambda2), (scara.N_JOINTS,)).copy()
        object.__setattr__(self, "lambda1", l1)
        object.__setattr__(self, "lambda2", l2)
        self.validate()

    def validate(self) -> None:
        """Raise ParameterError unless every joint's s^2 + lambda1 s + lambda2 is Hurwitz."""
        for i in range(scara.N_JOINTS):
            check_hurwitz(f"ScaraFeedback lambda[{i + 1}]", [self.lambda1[i], self.lambda2[i]])

    @property
    def n_ref_derivatives(self) -> int:
        return N_REF_DERIVATIVES

    def v(self, q, qd, ref) -> np.ndarray:
        """The new input v of eq 5; ``ref`` rows are yr, yr_d, yr_dd."""
        return ref[2] + self.lambda1 * (ref[1] - qd) + self.lambda2 * (ref[0] - q)

    def torque(self, q, qd, ref) -> np.ndarray:
        """tau = H0(q) v + C0 qd + B0 + G0 (joint 3 in N, the others in N m)."""
        q, qd = np.asarray(q), np.asarray(qd)
        return np.array(scara.inverse_dynamics(q, qd, self.v(q, qd, np.asarray(ref)), self.p0))

    def control(self, x, zeta, ref):
        """Uniform controller interface: (u, zeta_dot) from plant state x = [q, qd]."""
        return self.torque(x[:4], x[4:], ref), np.empty(0)

    def zeta_rate(self, x, zeta, ref) -> np.ndarray:
        return np.empty(0)  # static feedback: no state to integrate

    def initial_state(self) -> np.ndarray:
        return np.empty(0)
