"""SCARA model (eqs 13-18): inertia, Coriolis terms, energy balance, parameter checks.

Independent computations used here:
* the inertia matrix rebuilt from the bodies' kinematics (link rods, slide, end disc) through
  velocity Jacobians, not from eq 15;
* the Christoffel symbols of H with dH/dq by complex-step differentiation (exact to rounding);
* the energy balance dE/dt = qd . tau for the conservative arm.
"""

import itertools

import numpy as np
import pytest

from varload.plants import ParameterError, SingularityError, scara
from varload.plants.scara import UNCERTAIN, ScaraParams

RNG = np.random.default_rng(20190912)
STEP = 1e-30  # complex-step size: derivative exact to rounding, no cancellation


def box_corners():
    names = [u.name for u in UNCERTAIN]
    for values in itertools.product(*[(u.low, u.high) for u in UNCERTAIN]):
        yield ScaraParams(**dict(zip(names, values)))


def random_params(n):
    for _ in range(n):
        yield ScaraParams(**{u.name: RNG.uniform(u.low, u.high) for u in UNCERTAIN})


def dH_dq(q, p):
    """[dH/dq_k for k = 1..4] by complex step on the inertia function."""
    out = []
    for k in range(4):
        qc = np.asarray(q, dtype=complex)
        qc[k] += 1j * STEP
        out.append(scara.inertia(qc, p).imag / STEP)
    return np.array(out)


def inertia_from_bodies(q, p):
    """H = sum over bodies of m J_v^T J_v + I J_w^T J_w, Jacobians by complex step.

    Bodies: link 1 (rod about the base: I = m1 l1^2 / 3, no translation needed), link 2 (rod,
    centre at l1 e(q1) + l2/2 e(q1 + q2), I = m2 l2^2 / 12), the slide m3 (point mass at the
    tip, height q3) and the disc m4 (point mass at the tip plus I = m4 r^2 / 2 turning with
    q1 + q2 - q4).
    """

    def centre2(qq):
        return np.array(
            [
                p.l1 * np.cos(qq[0]) + p.l2 / 2 * np.cos(qq[0] + qq[1]),
                p.l1 * np.sin(qq[0]) + p.l2 / 2 * np.sin(qq[0] + qq[1]),
                0 * qq[0],
            ]
        )

    def tip(qq):
        return np.array(
            [
                p.l1 * np.cos(qq[0]) + p.l2 * np.cos(qq[0] + qq[1]),
                p.l1 * np.sin(qq[0]) + p.l2 * np.sin(qq[0] + qq[1]),
                qq[2],
            ]
        )

    def jac(fun):
        cols = []
        for k in range(4):
            qc = np.asarray(q, dtype=complex)
            qc[k] += 1j * STEP
            cols.append(fun(qc).imag / STEP)
        return np.array(cols).T

    Jc2, Jtip = jac(centre2), jac(tip)
    w1 = np.array([1.0, 0, 0, 0])
    w2 = np.array([1.0, 1, 0, 0])
    w4 = np.array([1.0, 1, 0, -1])
    return (
        p.m1 * p.l1**2 / 3 * np.outer(w1, w1)
        + p.m2 * Jc2.T @ Jc2
        + p.m2 * p.l2**2 / 12 * np.outer(w2, w2)
        + p.m3 * Jtip.T @ Jtip
        + p.m4 * Jtip.T @ Jtip
        + p.m4 * p.r**2 / 2 * np.outer(w4, w4)
    )


def test_inertia_equals_body_kinematics_including_D24_D44():
    for p in [ScaraParams(), *box_corners()]:
        for _ in range(20):
            q = RNG.uniform(-np.pi, np.pi, 4)
            np.testing.assert_allclose(scara.inertia(q, p), inertia_from_bodies(q, p), rtol=0, atol=1e-13)
    H = scara.inertia(np.zeros(4), ScaraParams())
    assert H[1, 3] == H[3, 1] == pytest.approx(-3.0 * 0.2**2 / 2, abs=1e-15)  # D24
    assert H[3, 3] == pytest.approx(3.0 * 0.2**2 / 2, abs=1e-15)  # D44


def test_inertia_symmetric_positive_definite_over_box():
    qs = RNG.uniform(-np.pi, np.pi, (1000, 4))
    qs[:, 2] = RNG.uniform(-1.0, 1.0, 1000)
    params = [ScaraParams(), *box_corners(), *random_params(17)]
    smallest = np.inf
    for p in params:
        Hs = np.array([scara.inertia(q, p) for q in qs])
        assert np.array_equal(Hs, np.transpose(Hs, (0, 2, 1)))
        smallest = min(smallest, np.linalg.eigvalsh(Hs).min())
    assert smallest > 1e-3  # kg m^2: clearly definite, not merely rounding-positive


def test_coriolis_equals_christoffel_symbols():
    for p in [ScaraParams(), *random_params(10)]:
        for _ in range(100):
            q = RNG.uniform(-np.pi, np.pi, 4)
            qd = RNG.uniform(-3, 3, 4)
            dH = dH_dq(q, p)  # dH[k, i, j] = dD_ij / dq_k
            c = 0.5 * (np.einsum("kij->ijk", dH) + np.einsum("jik->ijk", dH) - np.einsum("ijk->ijk", dH))
            expected = np.einsum("ijk,j,k->i", c, qd, qd)
            np.testing.assert_allclose(scara.coriolis(q, qd, p), expected, rtol=0, atol=1e-12)


def test_energy_rate_equals_power_without_friction_and_gravity():
    p = ScaraParams(Fv1=0, Fv2=0, Fv3=0, Fv4=0, g=0)
    for _ in range(500):
        q, qd, tau = RNG.uniform(-np.pi, np.pi, 4), RNG.uniform(-3, 3, 4), RNG.uniform(-50, 50, 4)
        qdd = scara.accelerations(q, qd, tau, p)
        Hdot = np.einsum("kij,k->ij", dH_dq(q, p), qd)
        dE = qd @ scara.inertia(q, p) @ qdd + 0.5 * qd @ Hdot @ qd
        assert dE == pytest.approx(qd @ tau, abs=1e-9)


def test_energy_rate_with_friction_and_gravity():
    """dE/dt = qd . (tau - B(qd)) with E = kinetic + potential (G = dV/dq of eq 18)."""
    for p in random_params(20):
        q, qd, tau = RNG.uniform(-np.pi, np.pi, 4), RNG.uniform(-3, 3, 4), RNG.uniform(-50, 50, 4)
        qdd = scara.accelerations(q, qd, tau, p)
        Hdot = np.einsum("kij,k->ij", dH_dq(q, p), qd)
        dE = qd @ scara.inertia(q, p) @ qdd + 0.5 * qd @ Hdot @ qd - (p.m3 + p.m4) * p.g * qd[2]
        assert dE == pytest.approx(qd @ (tau - p.Fv * qd), abs=1e-9)


def test_inverse_dynamics_inverts_forward_dynamics():
    # the feedback's tau = H qdd + C qd + B + G and the plant's L D L^T solve are one pair
    for p in random_params(10):
        q, qd, tau = RNG.uniform(-np.pi, np.pi, 4), RNG.uniform(-3, 3, 4), RNG.uniform(-50, 50, 4)
        qdd = scara.forward_dynamics(q, qd, tau, p)
        np.testing.assert_allclose(scara.inverse_dynamics(q, qd, qdd, p), tau, rtol=1e-12, atol=1e-11)


@pytest.mark.parametrize("name, value", [("m4", -1.0), ("l2", 0.0), ("Fv3", -0.01), ("r", float("nan"))])
def test_bad_parameter_names_itself(name, value):
    with pytest.raises(ParameterError, match=name):
        ScaraParams().with_values(**{name: value})


def test_non_positive_definite_inertia_raises_instead_of_nan():
    from dataclasses import replace

    p = ScaraParams()
    object.__setattr__(p := replace(p), "m4", -1.0)  # past validation: a negative disc inertia
    with pytest.raises(SingularityError, match="not positive definite"):
        scara.accelerations(np.zeros(4), np.zeros(4), np.ones(4), p)


def test_scalar_accelerations_equal_the_matrix_form():
    for p in [ScaraParams(), *random_params(20)]:
        q, qd, tau = RNG.uniform(-np.pi, np.pi, 4), RNG.uniform(-3, 3, 4), RNG.uniform(-50, 50, 4)
        rhs = tau - scara.coriolis(q, qd, p) - scara.friction(qd, p) - scara.gravity(p)
        np.testing.assert_allclose(
            scara.accelerations(q, qd, tau, p), np.linalg.solve(scara.inertia(q, p), rhs), rtol=1e-11, atol=1e-11
        )
