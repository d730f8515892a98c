"""Four-DOF SCARA arm (RRTR), paper eqs 13-18 and Table 1.

    H(q) qdd + C(q, qd) qd + B(qd) + G(q) = tau                                  (13)

Joints: q1, q2, q4 rotations about parallel vertical axes (rad), q3 the vertical prismatic
joint (m, positive downwards: gravity enters as G3 = -(m3 + m4) g, eq 18). Links have their
centre of gravity at mid-length (a_i = l_i / 2); the end segment is a disc of radius r and
mass m4 (the payload) that turns with the absolute angle q1 + q2 - q4.

Corrections to the printed paper (docs/design.md), each checked in tests/test_scara.py:

* eq 15 omits D24 and D44. The disc's kinetic energy (1/2)(m4 r^2 / 2)(qd1 + qd2 - qd4)^2
  gives D14 = D24 = -m4 r^2 / 2 and D44 = m4 r^2 / 2 (the printed D14 agrees).
* eq 16 is garbled. The Christoffel symbols of H give, with
  h = -(m2 / 2 + m3 + m4) l1 l2 sin q2 (= dD12/dq2 = dD11/dq2 / 2),
  C1 = 2 h qd1 qd2 + h qd2^2,  C2 = -h qd1^2,  C3 = C4 = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from . import ops
from .common import SingularityError, UncertainParameter, require_nonnegative, require_positive

N_JOINTS = 4
N_STATES = 2 * N_JOINTS  # x = [q1..q4, qd1..qd4]

# Table 1: uncertain parameters (nominal, min, max).
UNCERTAIN = (
    UncertainParameter("m4", 3.0, 2.0, 4.0, "kg"),
    UncertainParameter("Fv1", 0.5, 0.2, 0.8, "kg.m2/(rad.s)"),
    UncertainParameter("Fv2", 0.5, 0.2, 0.8, "kg.m2/(rad.s)"),
    UncertainParameter("Fv3", 0.05, 0.02, 0.08, "kg/s"),
    UncertainParameter("Fv4", 0.05, 0.02, 0.08, "kg.m2/(rad.s)"),
)


@dataclass(frozen=True)
class ScaraParams:
    """Physical parameters of the SCARA (section 3.2; nominal values of Table 1 by default).

    Examples
    --------
    >>> p = ScaraParams().with_values(m4=2.0)
    >>> p.m3 + p.m4
    5.0
    """

    m1: float = 15.0  # kg, link 1
    m2: float = 12.0  # kg, link 2
    m3: float = 3.0  # kg, vertical slide
    m4: float = 3.0  # kg, end disc with payload (uncertain)
    l1: float = 0.5  # m
    l2: float = 0.4  # m
    r: float = 0.2  # m, radius of the end disc
    Fv1: float = 0.5  # viscous friction of joint 1, N m s/rad
    Fv2: float = 0.5
    Fv3: float = 0.05  # joint 3 is prismatic: N s/m
    Fv4: float = 0.05
    g: float = 9.81  # m/s^2

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, ops.real(getattr(self, f.name)))  # traced: a symbol
        self.validate()

    def validate(self) -> None:
        """Raise ParameterError naming the first meaningless value."""
        require_positive(
            "ScaraParams",
            m1=self.m1,
            m2=self.m2,
            m3=self.m3,
            m4=self.m4,
            l1=self.l1,
            l2=self.l2,
            r=self.r,
        )
        require_nonnegative("ScaraParams", Fv1=self.Fv1, Fv2=self.Fv2, Fv3=self.Fv3, Fv4=self.Fv4, g=self.g)

    def with_values(self, **values: float) -> ScaraParams:
        """A copy with some parameters replaced (validated again)."""
        return replace(self, **values)

    @property
    def Fv(self) -> np.ndarray:
        return np.array([self.Fv1, self.Fv2, self.Fv3, self.Fv4])


def inertia_terms(q2, p: ScaraParams) -> tuple:
    """The distinct entries (D11, D12, D22, D33, disc) of H(q) in eq 15 with the missing D24,
    D44: D14 = D24 = -disc, D44 = disc = m4 r^2 / 2, D3j = 0 off the diagonal."""
    c2 = ops.cos(q2)
    m34 = p.m3 + p.m4
    l1, l2 = p.l1, p.l2
    disc = p.m4 * p.r * p.r / 2.0
    l1l2c2 = l1 * l2 * c2
    d11 = (
        p.m1 * l1 * l1 / 3.0
        + p.m2 * (l2 * l2 / 3.0 + l1 * l1 + l1l2c2)
        + disc
        + m34 * (l1 * l1 + l2 * l2 + 2.0 * l1l2c2)
    )
    d12 = p.m2 * (l2 * l2 / 3.0 + l1l2c2 / 2.0) + m34 * (l2 * l2 + l1l2c2) + disc
    d22 = p.m2 * l2 * l2 / 3.0 + p.m3 * l2 * l2 + p.m4 * (l2 * l2 + p.r * p.r / 2.0)
    return d11, d12, d22, m34, disc


def coriolis_terms(q2, qd, p: ScaraParams) -> tuple:
    """C(q, qd) qd of eq 16 per joint, from the Christoffel symbols of H:
    h = -(m2 / 2 + m3 + m4) l1 l2 sin q2, C1 = h (2 qd1 qd2 + qd2^2), C2 = -h qd1^2, C3 = C4 = 0."""
    qd1, qd2 = qd[0], qd[1]
    h = -(p.m2 / 2.0 + p.m3 + p.m4) * p.l1 * p.l2 * ops.sin(q2)
    return h * (2.0 * qd1 * qd2 + qd2 * qd2), -h * qd1 * qd1, 0.0, 0.0


def friction_terms(qd, p: ScaraParams) -> tuple:
    """Viscous friction B(qd) of eq 17 per joint."""
    return p.Fv1 * qd[0], p.Fv2 * qd[1], p.Fv3 * qd[2], p.Fv4 * qd[3]


def gravity_terms(p: ScaraParams) -> tuple:
    """Gravity G of eq 18 per joint (only the vertical slide feels it)."""
    return 0.0, 0.0, -(p.m3 + p.m4) * p.g, 0.0


def inverse_dynamics(q, qd, qdd, p: ScaraParams) -> tuple:
    """tau = H(q) qdd + C(q, qd) qd + B(qd) + G (eq 13): what the computed-torque feedback applies."""
    d11, d12, d22, d33, disc = inertia_terms(q[1], p)
    a1, a2, a3, a4 = qdd
    Ha = (
        d11 * a1 + d12 * a2 - disc * a4,
        d12 * a1 + d22 * a2 - disc * a4,
        d33 * a3,
        -disc * a1 - disc * a2 + disc * a4,
    )
    c, f, g = coriolis_terms(q[1], qd, p), friction_terms(qd, p), gravity_terms(p)
    return tuple(Ha[k] + c[k] + f[k] + g[k] for k in range(4))


def forward_dynamics(q, qd, tau, p: ScaraParams) -> tuple:
    """qdd of eq 13 for torques/forces tau: H qdd = tau - C qd - B - G solved by the L D L^T of
    the (1, 2, 4) block (joint 3 is decoupled). A non-positive pivot (bad parameters) raises
    SingularityError instead of giving a NaN."""
    d11, d12, d22, d33, disc = inertia_terms(q[1], p)
    c, f, g = coriolis_terms(q[1], qd, p), friction_terms(qd, p), gravity_terms(p)
    b1, b2, b3, b4 = (tau[k] - c[k] - f[k] - g[k] for k in range(4))
    # L D L^T of [[d11, d12, -disc], [d12, d22, -disc], [-disc, -disc, disc]]
    ops.positive(d11, SingularityError, "SCARA inertia matrix not positive definite: pivot D11 = {}", d11)
    l21, l41 = d12 / d11, -disc / d11
    e2 = d22 - l21 * d12
    ops.positive(e2, SingularityError, "SCARA inertia matrix not positive definite: 2nd pivot = {}", e2)
    l42 = (-disc - l41 * d12) / e2
    e4 = disc + l41 * disc - l42 * l42 * e2
    ops.positive(e4, SingularityError, "SCARA inertia matrix not positive definite: 3rd pivot = {}", e4)
    ops.positive(d33, SingularityError, "SCARA inertia matrix not positive definite: D33 = {}", d33)
    z2 = b2 - l21 * b1
    z4 = b4 - l41 * b1 - l42 * z2
    x4 = z4 / e4
    x2 = z2 / e2 - l42 * x4
    x1 = b1 / d11 - l21 * x2 - l41 * x4
    return x1, x2, b3 / d33, x4


def state_rate(x, tau, p: ScaraParams) -> tuple:
    """x' for x = [q, qd] (first-order form of eq 13), as a tuple (traceable)."""
    return (*x[4:8], *forward_dynamics(x[:4], x[4:8], tau, p))


# -- matrix views of the same terms (linearisation, tests) ----------------------------------
def inertia(q, p: ScaraParams) -> np.ndarray:
    """H(q) of eq 15 as a matrix (complex q allowed: the tests differentiate by complex step)."""
    d11, d12, d22, d33, disc = inertia_terms(q[1], p)
    H = np.zeros((4, 4), dtype=np.result_type(d11, float))
    H[0, 0], H[0, 1], H[0, 3] = d11, d12, -disc
    H[1, 0], H[1, 1], H[1, 3] = d12, d22, -disc
    H[2, 2] = d33
    H[3, 0], H[3, 1], H[3, 3] = -disc, -disc, disc
    return H


def coriolis(q, qd, p: ScaraParams) -> np.ndarray:
    """Coriolis and centrifugal torques C(q, qd) qd."""
    return np.array(coriolis_terms(q[1], qd, p))


def friction(qd, p: ScaraParams) -> np.ndarray:
    """Viscous friction B(qd) of eq 17."""
    return np.array(friction_terms(qd, p))


def gravity(p: ScaraParams) -> np.ndarray:
    """Gravity torques G of eq 18 (independent of q: only the vertical slide feels gravity)."""
    return np.array(gravity_terms(p))


def accelerations(q, qd, tau, p: ScaraParams) -> np.ndarray:
    """Joint accelerations qdd of eq 13 (``forward_dynamics`` as an array)."""
    return np.array(forward_dynamics(q, qd, tau, p))


def rhs(x, tau, p: ScaraParams) -> np.ndarray:
    """State derivative of x = [q, qd] (first-order form of eq 13)."""
    return np.array(state_rate(x, tau, p))
