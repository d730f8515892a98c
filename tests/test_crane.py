"""Crane model (eq 23 corrected, eq 24, eq 26): Lagrangian derivation and rope tension.

The independent computation is the Euler-Lagrange equation built numerically from the
load's Cartesian kinematics (eq 24) and the cart/winch kinetic energy, with every partial
derivative by complex step; eq 23 is never consulted.
"""

import math

import numpy as np
import pytest

from varload.plants import ParameterError, SingularityError, crane
from varload.plants.crane import CraneParams

RNG = np.random.default_rng(23)
STEP = 1e-30


def lagrangian_mass_matrix(q, p):
    """M(q) = diag(M, J/rho^2, 0) + m Jl^T Jl, Jl = d(xm, zm)/d(R, L, theta) of eq 24.

    Written with numpy functions so that complex q works (complex step for dM/dq).
    """
    R, L, th = q
    Jl = np.array([[1.0 + 0 * L, np.sin(th), L * np.cos(th)], [0 * L, np.cos(th), -L * np.sin(th)]])
    return np.diag([p.M, p.Jw, 0.0]) + p.m * Jl.T @ Jl


def lagrangian_accelerations(x, u, p):
    """Solve d/dt dK/dqd - dK/dq + dV/dq = (F, -T, 0) with V = -m g L cos(theta)."""
    q, qd = x[:3], x[3:]
    Mq = lagrangian_mass_matrix(q, p).real
    dM = []
    for k in range(3):
        qc = np.asarray(q, dtype=complex)
        qc[k] += 1j * STEP
        dM.append(lagrangian_mass_matrix(qc, p).imag / STEP)
    dM = np.array(dM)  # dM[k] = dM/dq_k
    Mdot = np.einsum("kij,k->ij", dM, qd)
    dK_dq = 0.5 * np.einsum("i,kij,j->k", qd, dM, qd)
    dV_dq = np.array([0.0, -p.m * p.g * math.cos(q[2]), p.m * p.g * q[1] * math.sin(q[2])])
    Q = np.array([u[0], -u[1], 0.0])
    return np.linalg.solve(Mq, Q - Mdot @ qd + dK_dq - dV_dq)


def random_state():
    return np.array(
        [
            RNG.uniform(-2, 2),
            RNG.uniform(0.3, 5),
            RNG.uniform(-1.3, 1.3),
            RNG.uniform(-2, 2),
            RNG.uniform(-2, 2),
            RNG.uniform(-2, 2),
        ]
    )


def random_params():
    return CraneParams(m=RNG.uniform(1.0, 1.6), M=RNG.uniform(0.2, 0.6))


def test_eq23_corrected_equals_lagrangian():
    for _ in range(300):
        x, u, p = random_state(), RNG.uniform(-20, 20, 2), random_params()
        np.testing.assert_allclose(
            crane.accelerations(x, u, p), lagrangian_accelerations(x, u, p), rtol=1e-10, atol=1e-10
        )
        np.testing.assert_allclose(
            crane.mass_matrix(x, p), lagrangian_mass_matrix(x[:3], p).real, rtol=1e-14, atol=1e-14
        )


def test_load_accelerations_are_eq26_with_rope_tension():
    for _ in range(300):
        x, u, p = random_state(), RNG.uniform(-20, 20, 2), random_params()
        acc = crane.accelerations(x, u, p)
        TL = crane.rope_tension(x, u, p)
        xmdd, zmdd = crane.load_acceleration(x, acc)
        assert xmdd == pytest.approx(-TL * math.sin(x[2]) / p.m, abs=1e-10)
        assert zmdd == pytest.approx(-TL * math.cos(x[2]) / p.m + p.g, abs=1e-10)
        # and the cart feels the rope: M Rdd = F + T_L sin(theta)
        assert p.M * acc[0] == pytest.approx(u[0] + TL * math.sin(x[2]), abs=1e-10)


def test_printed_third_row_violates_eq26():
    """With the printed `- Rd thd S` term in row 3, eq 26 fails: the correction is needed."""
    p = CraneParams()
    x = np.array([0.0, 2.0, 0.4, 1.5, 0.3, 0.8])
    u = np.array([1.0, 9.0])
    Mq = crane.mass_matrix(x, p)
    bias = np.array(crane.bias_forces(x, p))
    bias[2] -= p.m * x[1] * x[3] * x[5] * math.sin(x[2])
    acc = np.linalg.solve(Mq, np.array([u[0], -u[1], 0.0]) - bias)
    TL = u[1] + p.Jw * acc[1]
    xmdd = crane.load_acceleration(x, acc)[0]
    assert abs(xmdd + TL * math.sin(x[2]) / p.m) > 1e-2


def test_idle_equilibrium_holds_the_load():
    p = CraneParams(m=1.3)
    x = crane.idle_state(0.5, 2.0, p)
    np.testing.assert_allclose(crane.load_position(x, p), [0.5, 2.0], atol=1e-15)
    np.testing.assert_allclose(crane.rhs(x, [0.0, p.m * p.g], p), np.zeros(6), atol=1e-14)


@pytest.mark.parametrize(
    "L, theta, what",
    [
        (0.0, 0.1, "rope length"),
        (-1.0, 0.0, "rope length"),
        (2.0, math.pi / 2, "theta"),
        (2.0, -2.0, "theta"),
        (float("nan"), 0.0, "rope length"),
    ],
)
def test_outside_domain_raises(L, theta, what):
    x = np.array([0.0, L, theta, 0.0, 0.0, 0.0])
    with pytest.raises(SingularityError, match=what):
        crane.accelerations(x, [0.0, 9.81], CraneParams())


@pytest.mark.parametrize("name, value", [("m", 0.0), ("M", -0.3), ("rho", float("inf")), ("J", -1e-3)])
def test_bad_parameter_names_itself(name, value):
    with pytest.raises(ParameterError, match=f"parameter {name} "):
        CraneParams().with_values(**{name: value})
