"""References (derivatives checked by differentiation, M(s) against python-control) and gains."""

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from varload.controllers.crane import CraneFeedback
from varload.controllers.gains import check_hurwitz, coefficients_from_poles
from varload.controllers.reference import ModelStep, Sinusoid, Step, crane_sinusoid
from varload.controllers.scara import ScaraFeedback
from varload.plants import ParameterError


def central_difference(ref, t, order, h=1e-5):
    return (ref.evaluate(t + h, order) - ref.evaluate(t - h, order)) / (2 * h)


@given(t=st.floats(0.0, 20.0))
@settings(max_examples=50, deadline=None)
def test_sinusoid_derivatives_are_derivatives(t):
    ref = crane_sinusoid()
    d = ref.evaluate(t, 4)
    np.testing.assert_allclose(central_difference(ref, t, 3), d[1:], rtol=0, atol=1e-7 * 16)


def test_eq36_starts_at_idle_position():
    np.testing.assert_allclose(crane_sinusoid().evaluate(0.0, 0)[0], [0.0, 2.0], atol=1e-15)
    np.testing.assert_allclose(crane_sinusoid().evaluate(np.pi / 4, 0)[0], [1.0, 3.0], atol=1e-15)


def test_model_step_equals_control_step_response():
    ref = ModelStep([1.0, -2.0], t_step=1.0, omega_m=2.0, xi_m=0.8)
    M = ct.tf([4.0], [1.0, 3.2, 4.0])
    t = np.linspace(1.0, 9.0, 81)
    expected = ct.step_response(M, T=t - 1.0).outputs
    actual = np.array([ref.evaluate(tk, 0)[0] for tk in t])
    np.testing.assert_allclose(actual, np.outer(expected, [1.0, -2.0]), rtol=0, atol=1e-10)
    for tk in (1.3, 2.0, 5.5):  # derivatives by differentiation, and M's own ODE
        d = ref.evaluate(tk, 4)
        np.testing.assert_allclose(central_difference(ref, tk, 3), d[1:], rtol=0, atol=1e-7)
        np.testing.assert_allclose(d[2] + 3.2 * d[1] + 4.0 * (d[0] - [1.0, -2.0]), 0.0, atol=1e-12)
    np.testing.assert_array_equal(ref.evaluate(0.999, 2), np.zeros((3, 2)))


def test_step_jumps_at_its_time():
    ref = Step([1.0, 2.0], t_step=1.0)
    assert ref.evaluate(np.nextafter(1.0, 0.0), 2)[0].tolist() == [0.0, 0.0]
    assert ref.evaluate(1.0, 2).tolist() == [[1.0, 2.0], [0.0, 0.0], [0.0, 0.0]]
    assert ref.breakpoints == (1.0,)


def test_default_gains_put_every_pole_at_minus_two():
    fb = ScaraFeedback()
    assert fb.lambda1.tolist() == [4.0] * 4 and fb.lambda2.tolist() == [4.0] * 4
    cf = CraneFeedback()
    assert cf.lambda_x.tolist() == [16.0, 32.0, 24.0, 8.0] == cf.lambda_z.tolist()
    np.testing.assert_allclose(np.roots([1.0, *cf.lambda_x[::-1]]), -2.0, atol=1e-3)
    assert coefficients_from_poles([-1 + 1j, -1 - 1j]).tolist() == [2.0, 2.0]


@pytest.mark.parametrize("coeffs", [[-1.0, 4.0], [4.0, 0.0], [float("nan"), 1.0]])
def test_non_hurwitz_gains_are_refused(coeffs):
    with pytest.raises(ParameterError):
        check_hurwitz("lambda", coeffs)
    with pytest.raises(ParameterError, match="lambda"):
        ScaraFeedback(lambda1=coeffs[0], lambda2=coeffs[1])


def test_reference_parameters_are_checked():
    with pytest.raises(ParameterError, match="amplitude"):
        Step([1.0, float("inf")])
    with pytest.raises(ParameterError, match="omega"):
        Sinusoid(offset=[0.0, 1.0], amplitude=[1.0, 1.0], omega=[1.0], phase=[0.0, 0.0])
