"""Four-DOF SCARA arm (RRTR), paper eqs 13-18 and Table 1.

    H(q) qdd + C(q, qd) qd + B(qd) + G(q) = tau                                  (13)

Joints: q1, q2, q4 rotations about parallel vertical axes (rad), q3 the vertical prismatic
joint (m, positive downwards: gravity enters as G3 = -(m3 + m4) g, eq 18). Links have their
centre of gravity at mid-length (a_i = l_i / 2); the end segment is a disc of radius r and
mass m4 (the payload) that turns with the absolute angle q1 + q2 - q4.

Corrections to the printed paper (design.md section 6), each checked in tests/test_scara.py:

* eq 15 omits D24 and D44. The disc's kinetic energy (1/2)(m4 r^2 / 2)(qd1 + qd2 - qd4)^2
  gives D14 = D24 = -m4 r^2 / 2 and D44 = m4 r^2 / 2 (the printed D14 agrees).
* eq 16 is garbled. The Christoffel symbols of H give, with
  h = -(m2 / 2 + m3 + m4) l1 l2 sin q2 (= dD12/dq2 = dD11/dq2 / 2),
  C1 = 2 h qd1 qd2 + h qd2^2,  C2 = -h qd1^2,  C3 = C4 = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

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
            object.__setattr__(self, f.name, float(getattr(self, f.name)))
        require_positive(
            "ScaraParams", m1=self.m1, m2=self.m2, m3=self.m3, m4=self.m4,
            l1=self.l1, l2=self.l2, r=self.r,
        )
        require_nonnegative(
            "ScaraParams", Fv1=self.Fv1, Fv2=self.Fv2, Fv3=self.Fv3, Fv4=self.Fv4, g=self.g
        )

    def with_values(self, **values: float) -> "ScaraParams":
        """A copy with some parameters replaced (validated again)."""
        return replace(self, **values)

    @property
    def Fv(self) -> np.ndarray:
        return np.array([self.Fv1, self.Fv2, self.Fv3, self.Fv4])


def inertia(q, p: ScaraParams) -> np.ndarray:
    """Inertia matrix H(q) of eq 15 with the missing D24, D44 (complex q allowed, for tests)."""
    c2 = np.cos(q[1])
    m34 = p.m3 + p.m4
    disc = p.m4 * p.r**2 / 2.0
    d11 = (p.m1 * p.l1**2 / 3.0 + p.m2 * (p.l2**2 / 3.0 + p.l1**2 + p.l1 * p.l2 * c2)
           + disc + m34 * (p.l1**2 + p.l2**2 + 2.0 * p.l1 * p.l2 * c2))
    d12 = p.m2 * (p.l2**2 / 3.0 + p.l1 * p.l2 * c2 / 2.0) + m34 * (p.l2**2 + p.l1 * p.l2 * c2) + disc
    d22 = p.m2 * p.l2**2 / 3.0 + p.m3 * p.l2**2 + p.m4 * (p.l2**2 + p.r**2 / 2.0)
    H = np.zeros((4, 4), dtype=np.result_type(c2, float))
    H[0, 0], H[0, 1], H[0, 3] = d11, d12, -disc
    H[1, 0], H[1, 1], H[1, 3] = d12, d22, -disc
    H[2, 2] = m34
    H[3, 0], H[3, 1], H[3, 3] = -disc, -disc, disc
    return H


def coriolis(q, qd, p: ScaraParams) -> np.ndarray:
    """Coriolis and centrifugal torques C(q, qd) qd from the Christoffel symbols of H."""
    h = -(p.m2 / 2.0 + p.m3 + p.m4) * p.l1 * p.l2 * math.sin(q[1])
    return np.array([h * (2.0 * qd[0] * qd[1] + qd[1] ** 2), -h * qd[0] ** 2, 0.0, 0.0])


def friction(qd, p: ScaraParams) -> np.ndarray:
    """Viscous friction B(qd) of eq 17."""
    return p.Fv * np.asarray(qd, dtype=float)


def gravity(p: ScaraParams) -> np.ndarray:
    """Gravity torques G of eq 18 (independent of q: only the vertical slide feels gravity)."""
    return np.array([0.0, 0.0, -(p.m3 + p.m4) * p.g, 0.0])


def solve_inertia(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve H x = b for the SCARA's inertia structure, checking positive definiteness.

    Joint 3 is decoupled (D3j = 0); the (1, 2, 4) block is factorised as L D L^T by hand, so a
    non-positive pivot (bad parameters) raises SingularityError instead of giving a NaN.
    """
    a11, a12, a14 = H[0, 0], H[0, 1], H[0, 3]
    a22, a24, a44 = H[1, 1], H[1, 3], H[3, 3]
    d1 = a11
    if not d1 > 0.0:
        raise SingularityError(f"SCARA inertia matrix not positive definite: pivot D11 = {float(d1)!r}")
    l21, l41 = a12 / d1, a14 / d1
    d2 = a22 - l21 * a12
    if not d2 > 0.0:
        raise SingularityError(f"SCARA inertia matrix not positive definite: 2nd pivot = {float(d2)!r}")
    l42 = (a24 - l41 * a12) / d2
    d4 = a44 - l41 * a14 - l42 * l42 * d2
    if not d4 > 0.0:
        raise SingularityError(f"SCARA inertia matrix not positive definite: 3rd pivot = {float(d4)!r}")
    if not H[2, 2] > 0.0:
        raise SingularityError(f"SCARA inertia matrix not positive definite: D33 = {float(H[2, 2])!r}")
    # forward, diagonal, backward substitution on the (1, 2, 4) block
    z1 = b[0]
    z2 = b[1] - l21 * z1
    z4 = b[3] - l41 * z1 - l42 * z2
    x4 = z4 / d4
    x2 = z2 / d2 - l42 * x4
    x1 = z1 / d1 - l21 * x2 - l41 * x4
    return np.array([x1, x2, b[2] / H[2, 2], x4])


def accelerations(q, qd, tau, p: ScaraParams) -> np.ndarray:
    """Joint accelerations qdd of eq 13 for torques/forces tau.

    Written out in scalars (the FMU's integrator calls it four times per substep): the same
    H, C, B, G as ``inertia``/``coriolis``/``friction``/``gravity`` and the LDL^T of
    ``solve_inertia``; tests/test_scara.py checks it against the matrix form.
    """
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    qd1, qd2, qd3, qd4 = float(qd[0]), float(qd[1]), float(qd[2]), float(qd[3])
    m2, m34, l1, l2 = p.m2, p.m3 + p.m4, p.l1, p.l2
    disc = p.m4 * p.r * p.r / 2.0
    l1l2c2 = l1 * l2 * c2
    d11 = p.m1 * l1 * l1 / 3.0 + m2 * (l2 * l2 / 3.0 + l1 * l1 + l1l2c2) + disc + m34 * (l1 * l1 + l2 * l2 + 2.0 * l1l2c2)
    d12 = m2 * (l2 * l2 / 3.0 + l1l2c2 / 2.0) + m34 * (l2 * l2 + l1l2c2) + disc
    d22 = m2 * l2 * l2 / 3.0 + p.m3 * l2 * l2 + p.m4 * (l2 * l2 + p.r * p.r / 2.0)
    h = -(m2 / 2.0 + m34) * l1 * l2 * s2
    b1 = float(tau[0]) - h * (2.0 * qd1 * qd2 + qd2 * qd2) - p.Fv1 * qd1
    b2 = float(tau[1]) + h * qd1 * qd1 - p.Fv2 * qd2
    b3 = float(tau[2]) - p.Fv3 * qd3 + m34 * p.g
    b4 = float(tau[3]) - p.Fv4 * qd4
    # L D L^T of the (1, 2, 4) block [[d11, d12, -disc], [d12, d22, -disc], [-disc, -disc, disc]]
    if not d11 > 0.0:
        raise SingularityError(f"SCARA inertia matrix not positive definite: pivot D11 = {d11!r}")
    l21, l41 = d12 / d11, -disc / d11
    e2 = d22 - l21 * d12
    if not e2 > 0.0:
        raise SingularityError(f"SCARA inertia matrix not positive definite: 2nd pivot = {e2!r}")
    l42 = (-disc - l41 * d12) / e2
    e4 = disc + l41 * disc - l42 * l42 * e2
    if not (e4 > 0.0 and m34 > 0.0):
        raise SingularityError(f"SCARA inertia matrix not positive definite: 3rd pivot = {e4!r}, D33 = {m34!r}")
    z2 = b2 - l21 * b1
    z4 = b4 - l41 * b1 - l42 * z2
    x4 = z4 / e4
    x2 = z2 / e2 - l42 * x4
    x1 = b1 / d11 - l21 * x2 - l41 * x4
    return np.array([x1, x2, b3 / m34, x4])


def rhs(x, tau, p: ScaraParams) -> np.ndarray:
    """State derivative of x = [q, qd] (first-order form of eq 13)."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x[4:], accelerations(x[:4], x[4:], tau, p)])
