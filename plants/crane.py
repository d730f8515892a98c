"""Two-dimensional overhead crane, paper eq 23 (dynamics), eq 24 (flat output) and Table 2.

Configuration (R, L, theta): cart position (m), rope length (m), rope angle from the vertical
(rad). State x = [R, L, theta, Rd, Ld, thetad]; inputs u = [F, T]: the force on the cart and
the equivalent pulling force T = tau / rho of the winch (N). The load hangs at

    xm = R + rho + L sin(theta),   zm = L cos(theta)            (24, z positive downwards)

Derived from the Lagrangian K - V with
K = M Rd^2 / 2 + (J / rho^2) Ld^2 / 2 + m (xmd^2 + zmd^2) / 2,  V = -m g zm,
generalised forces (F, -T, 0). Correction to the printed paper (docs/design.md): the third
row of eq 23 is m L C Rdd + m L^2 thdd + m L (2 Ld thd + g S) = 0; the printed `- Rd thd S`
term does not come out of the Lagrangian (tests/test_crane.py checks eq 26 with it removed).

Rope tension: the winch drum gives (J / rho^2) Ldd = T_L - T, so T_L = T + (J / rho^2) Ldd, and
the load obeys eq 26: m xmdd = -T_L sin(theta), m zmdd = -T_L cos(theta) + m g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from . import ops
from .common import SingularityError, UncertainParameter, require_nonnegative, require_positive

N_STATES = 6  # x = [R, L, theta, Rd, Ld, thetad]

# Table 2: uncertain parameters (nominal, min, max); J and rho are fixed.
UNCERTAIN = (
    UncertainParameter("m", 1.0, 1.0, 1.6, "kg"),
    UncertainParameter("M", 0.3, 0.2, 0.6, "kg"),
)


@dataclass(frozen=True)
class CraneParams:
    """Parameters p = [m, M, J, rho] of the crane (Table 2 nominal values by default)."""

    m: float = 1.0  # kg, load (uncertain)
    M: float = 0.3  # kg, cart (uncertain)
    J: float = 0.001  # kg m^2, winch inertia
    rho: float = 0.03  # m, winch radius
    g: float = 9.81  # m/s^2

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, ops.real(getattr(self, f.name)))  # traced: a symbol
        self.validate()

    def validate(self) -> None:
        """Raise ParameterError naming the first meaningless value."""
        require_positive("CraneParams", m=self.m, M=self.M, J=self.J, rho=self.rho)
        require_nonnegative("CraneParams", g=self.g)

    def with_values(self, **values: float) -> CraneParams:
        """A copy with some parameters replaced (validated again)."""
        return replace(self, **values)

    @property
    def Jw(self) -> float:
        """Winch inertia reduced to the rope, J / rho^2 (kg)."""
        return self.J / self.rho**2


def check_configuration(L, theta) -> None:
    """Raise SingularityError outside the model's domain: L > 0 and |theta| < pi/2."""
    ops.check("finite > 0", L, SingularityError, "crane rope length L = {} must be > 0", L)
    ops.check(
        "finite > 0",
        math.pi / 2 - abs(theta),
        SingularityError,
        "crane rope angle theta = {} reached |theta| >= pi/2",
        theta,
    )


def mass_matrix(x, p: CraneParams) -> np.ndarray:
    """The 3x3 mass matrix of eq 23."""
    L, th = x[1], x[2]
    s, c = ops.sin(th), ops.cos(th)
    m = p.m
    return np.array(
        [
            [p.M + m, m * s, m * L * c],
            [m * s, m + p.Jw, 0.0],
            [m * L * c, 0.0, m * L * L],
        ]
    )


def bias_forces(x, p: CraneParams) -> tuple:
    """Velocity and gravity terms of eq 23 (third row as the Lagrangian gives it)."""
    L, th, Ld, thd = x[1], x[2], x[4], x[5]
    s, c = ops.sin(th), ops.cos(th)
    m = p.m
    return (
        2.0 * m * Ld * thd * c - m * L * thd**2 * s,
        -m * L * thd**2 - p.g * m * c,
        m * L * (2.0 * Ld * thd + p.g * s),
    )


def forward_dynamics(x, u, p: CraneParams) -> tuple:
    """(Rdd, Ldd, thdd) from eq 23, solved by eliminating Ldd and thdd (rows 2 and 3).

    The reduced cart coefficient M + m S^2 Jw / (m + Jw) is > 0 for valid parameters, so the
    only singularity is L = 0, checked here.
    """
    L, th = x[1], x[2]
    check_configuration(L, th)
    s, c = ops.sin(th), ops.cos(th)
    m, mw = p.m, p.m + p.Jw
    bias = bias_forces(x, p)
    b1 = u[0] - bias[0]
    b2 = -u[1] - bias[1]
    b3 = -bias[2]
    a = p.M + m * s * s * p.Jw / mw
    Rdd = (b1 - m * s * b2 / mw - c * b3 / L) / a
    Ldd = (b2 - m * s * Rdd) / mw
    thdd = (b3 - m * L * c * Rdd) / (m * L * L)
    return Rdd, Ldd, thdd


def accelerations(x, u, p: CraneParams) -> np.ndarray:
    """``forward_dynamics`` as an array."""
    return np.array(forward_dynamics(x, u, p))


def state_rate(x, u, p: CraneParams) -> tuple:
    """x' for x = [R, L, theta, Rd, Ld, thetad], as a tuple (traceable)."""
    return (*x[3:6], *forward_dynamics(x, u, p))


def rhs(x, u, p: CraneParams) -> np.ndarray:
    """State derivative of x = [R, L, theta, Rd, Ld, thetad]."""
    return np.array(state_rate(x, u, p))


def rope_tension(x, u, p: CraneParams):
    """Rope tension T_L = T + (J / rho^2) Ldd from the winch's equation of motion."""
    return u[1] + p.Jw * forward_dynamics(x, u, p)[1]


def check_taut(x, u, p: CraneParams):
    """The rope tension, or SingularityError when it is <= 0: eq 23 models a rigid rope,
    which a slack rope is not (the load would fall freely, the rope could push)."""
    tension = rope_tension(x, u, p)
    ops.positive(
        tension,
        SingularityError,
        "slack rope: tension T_L = {} N must stay > 0 (the rigid-rope model of eq 23 no longer holds)",
        tension,
    )
    return tension


def load_position_terms(x, p: CraneParams) -> tuple:
    """Flat output (xm, zm) of eq 24."""
    return x[0] + p.rho + x[1] * ops.sin(x[2]), x[1] * ops.cos(x[2])


def load_position(x, p: CraneParams) -> np.ndarray:
    """Flat output y = [xm, zm] of eq 24."""
    return np.array(load_position_terms(x, p))


def load_velocity(x) -> np.ndarray:
    """[xmd, zmd]: first derivative of eq 24 (first row of eq 33)."""
    L, th, Rd, Ld, thd = x[1], x[2], x[3], x[4], x[5]
    s, c = ops.sin(th), ops.cos(th)
    return np.array([Rd + Ld * s + L * thd * c, Ld * c - L * thd * s])


def load_acceleration(x, acc) -> np.ndarray:
    """[xmdd, zmdd] by differentiating eq 24 twice, given the accelerations (Rdd, Ldd, thdd)."""
    L, th, Ld, thd = x[1], x[2], x[4], x[5]
    Rdd, Ldd, thdd = acc
    s, c = ops.sin(th), ops.cos(th)
    xmdd = Rdd + Ldd * s + 2.0 * Ld * thd * c + L * thdd * c - L * thd**2 * s
    zmdd = Ldd * c - 2.0 * Ld * thd * s - L * thdd * s - L * thd**2 * c
    return np.array([xmdd, zmdd])


def idle_state(xm: float, zm: float, p: CraneParams) -> np.ndarray:
    """The state at rest with the load hanging vertically at (xm, zm)."""
    if not zm > 0.0:
        raise SingularityError(f"idle load position zm = {float(zm)!r} must be > 0 (below the cart)")
    return np.array([xm - p.rho, zm, 0.0, 0.0, 0.0, 0.0])
