"""Dynamic flatness-based linearising feedback of the crane, eqs 26-33 and Fig. 7.

The feedback has two states, zeta1 = T_L (rope tension) and zeta2 = dT_L/dt. With nominal
parameters p0 and the flat output y = (xm, zm) of eq 24:

* eq 33: y', y'', y''' from the plant state and zeta (y'' = -zeta1 [S, C] / m0 + [0, g]);
* eq 32: v = y_r^(4) + sum_i lambda_i e^(i), e = y_r - y  (so eq 31 holds at p = p0);
* block A (eq 28): solve eq 27 for (zeta2', thetadd);
* block B (eq 29/30): the cart and rope accelerations (Rdd, Ldd) that realise the load
  acceleration -zeta1 [S, C] / m0 + [0, g] with that thetadd;
* block C: the first two rows of eq 23 at p0 turn (Rdd, Ldd, thetadd) into (F, T).

Eq 30 as printed is inconsistent with eq 29 (docs/design.md, corrections); block B here solves eq 29
itself::

    Rdd + Ldd S = -zeta1 S / m0 - L C thdd - 2 Ld thd C + L thd^2 S,
    Ldd C       = g - zeta1 C / m0 + L S thdd + 2 Ld thd S + L thd^2 C.

The third row of eq 23 then holds identically, which is why the linearisation is exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from varload.plants import SingularityError, crane, ops
from varload.plants.crane import CraneParams

from .gains import check_hurwitz, coefficients_from_poles

DEFAULT_POLE = -2.0  # rad/s, four poles per axis (docs/design.md, conventions)

N_REF_DERIVATIVES = 4  # the feedback reads y_r and its derivatives 1..4


def _default_lambda() -> np.ndarray:
    # np.poly gives [l3, l2, l1, l0] of s^4 + l3 s^3 + ...; eq 31 numbers them l0..l3
    return coefficients_from_poles([DEFAULT_POLE] * 4)[::-1].copy()


@dataclass(frozen=True)
class CraneFeedback:
    """Dynamic exact-linearising feedback with the tracking law of eq 32.

    Parameters
    ----------
    p0 : CraneParams
        Nominal parameters used inside the feedback.
    lambda_x, lambda_z : array_like, shape (4,)
        [lambda_0, ..., lambda_3] of eq 31 per axis, lambda_i multiplying e^(i)
        (default (s + 2)^4: [16, 32, 24, 8]).

    Examples
    --------
    >>> fb = CraneFeedback()
    >>> x = crane.idle_state(0.0, 2.0, fb.p0)
    >>> ref = np.zeros((5, 2)); ref[0] = [0.0, 2.0]
    >>> u, zeta_dot = fb.control(x, fb.initial_state(), ref)
    >>> round(float(u[1]), 4)  # holding the nominal load: T = m0 g
    9.81
    """

    p0: CraneParams = field(default_factory=CraneParams)
    lambda_x: np.ndarray = field(default_factory=_default_lambda)
    lambda_z: np.ndarray = field(default_factory=_default_lambda)

    n_states = 2  # zeta1, zeta2

    def __post_init__(self):
        for name in ("lambda_x", "lambda_z"):
            lam = ops.vector(getattr(self, name))
            if lam.size != 4:
                raise ValueError(f"CraneFeedback {name} must have 4 entries, got {lam.tolist()}")
            object.__setattr__(self, name, lam.copy())
        self.validate()

    def validate(self) -> None:
        """Raise ParameterError unless both error polynomials of eq 31 are Hurwitz."""
        for name in ("lambda_x", "lambda_z"):
            check_hurwitz(f"CraneFeedback {name} (reversed)", getattr(self, name)[::-1])

    @property
    def n_ref_derivatives(self) -> int:
        return N_REF_DERIVATIVES

    def initial_state(self) -> np.ndarray:
        """zeta(0) = [m0 g, 0]: the tension that holds the nominal load at rest (idle start)."""
        return np.array([self.p0.m * self.p0.g, 0.0])

    def flat_output_derivatives(self, x, zeta) -> np.ndarray:
        """Rows y, y', y'', y''' (shape (4, 2)) from the state and zeta, eqs 24 and 33."""
        p0 = self.p0
        th, thd = x[2], x[5]
        s, c = ops.sin(th), ops.cos(th)
        z1, z2 = zeta[0], zeta[1]
        out = np.empty((4, 2))
        out[0] = crane.load_position(x, p0)
        out[1] = crane.load_velocity(x)
        out[2] = (-z1 * s / p0.m, -z1 * c / p0.m + p0.g)
        out[3] = (-(z2 * s + z1 * thd * c) / p0.m, (z1 * thd * s - z2 * c) / p0.m)
        return out

    def v(self, x, zeta, ref) -> tuple[float, float]:
        """New input v = y^(4) of eq 32; ``ref`` rows are y_r, y_r', ..., y_r^(4).

        In scalars (the integrator of zeta calls it four times per substep); the same
        derivatives as ``flat_output_derivatives``, which tests/test_closed_loop.py checks.
        """
        p0 = self.p0
        R, L, th, Rd, Ld, thd = x[:6]
        s, c = ops.sin(th), ops.cos(th)
        z1, z2 = zeta[0], zeta[1]
        ex = (
            ref[0][0] - (R + p0.rho + L * s),
            ref[1][0] - (Rd + Ld * s + L * thd * c),
            ref[2][0] + z1 * s / p0.m,
            ref[3][0] + (z2 * s + z1 * thd * c) / p0.m,
        )
        ez = (
            ref[0][1] - L * c,
            ref[1][1] - (Ld * c - L * thd * s),
            ref[2][1] - (-z1 * c / p0.m + p0.g),
            ref[3][1] - (z1 * thd * s - z2 * c) / p0.m,
        )
        lx, lz = self.lambda_x, self.lambda_z
        return (
            ref[4][0] + lx[0] * ex[0] + lx[1] * ex[1] + lx[2] * ex[2] + lx[3] * ex[3],
            ref[4][1] + lz[0] * ez[0] + lz[1] * ez[1] + lz[2] * ez[2] + lz[3] * ez[3],
        )

    def _block_a(self, x, zeta, ref):
        """Checks, then block A (eq 28): (zeta2', thetadd, sin, cos) for the tracking law's v."""
        p0 = self.p0
        L, th, thd = x[1], x[2], x[5]
        z1, z2 = zeta[0], zeta[1]
        ops.check(
            "finite > 0", z1, SingularityError, "crane feedback: rope tension zeta1 = {} must stay > 0 (slack rope)", z1
        )
        crane.check_configuration(L, th)  # |theta| < pi/2 keeps cos(theta) != 0 in block B
        s, c = ops.sin(th), ops.cos(th)
        v1, v2 = self.v(x, zeta, ref)
        # [[-S, -z1 C], [-C, z1 S]] [zeta2', thdd] = a; its determinant is -z1
        a1 = p0.m * v1 + 2.0 * z2 * thd * c - z1 * thd**2 * s
        a2 = p0.m * v2 - 2.0 * z2 * thd * s - z1 * thd**2 * c
        return -(s * a1 + c * a2), (s * a2 - c * a1) / z1, s, c

    def zeta_rate(self, x, zeta, ref) -> np.ndarray:
        """d/dt [zeta1, zeta2] only (block A): what integrating the feedback's state needs."""
        z2_dot = self._block_a(x, zeta, ref)[0]
        return np.array([zeta[1], z2_dot])

    def control(self, x, zeta, ref):
        """(u, zeta_dot) = ([F, T], [zeta2, zeta2']) for plant state x and feedback state zeta."""
        p0 = self.p0
        L, Ld, thd = x[1], x[4], x[5]
        z1, z2 = zeta[0], zeta[1]
        z2_dot, thdd, s, c = self._block_a(x, zeta, ref)
        # block B, eq 29 solved for Ldd (needs C != 0) and then Rdd
        Ldd = (p0.g - z1 * c / p0.m + L * s * thdd + 2.0 * Ld * thd * s + L * thd**2 * c) / c
        Rdd = -z1 * s / p0.m - L * c * thdd - 2.0 * Ld * thd * c + L * thd**2 * s - Ldd * s
        # block C: the first two rows of eq 23 at p0 give [F, -T] (mass_matrix, bias_forces)
        m0 = p0.m
        F = (p0.M + m0) * Rdd + m0 * s * Ldd + m0 * L * c * thdd + 2.0 * m0 * Ld * thd * c - m0 * L * thd**2 * s
        T = -(m0 * s * Rdd + (m0 + p0.Jw) * Ldd - m0 * L * thd**2 - p0.g * m0 * c)
        return np.array([F, T]), np.array([z2, z2_dot])
