"""The monolithic closed loop: exact linearisation at p = p0, the effect of a mismatch, wirings.

Each expected value is computed independently of the loop: the error ODE of eq 6 / eq 31 by
the matrix exponential of its companion matrix, an equilibrium derived by hand, or the linear
closed loop through python-control.
"""

import math

import control as ct
import numpy as np
import pytest
from scipy.linalg import expm

from varload.controllers.closed_loop import crane_loop, scara_loop
from varload.controllers.crane import CraneFeedback
from varload.controllers.gains import coefficients_from_poles, companion
from varload.controllers.linear import LinearFilter
from varload.controllers.reference import Sinusoid, Step, crane_sinusoid
from varload.controllers.scara import ScaraFeedback
from varload.plants import SingularityError, crane
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams

TOL = 1e-8  # tracking-error agreement with the linear error ODE (rad, m)


def error_ode_solution(coeffs, e0, t):
    """e(t) of e^(mu) + c1 e^(mu-1) + ... + c_mu e = 0 with [e, e', ...](0) = e0."""
    A = companion(coeffs)
    return np.array([(expm(A * tk) @ e0)[0] for tk in t])


def test_scara_exact_at_nominal_parameters():
    p = ScaraParams(m4=2.6, Fv1=0.3, Fv2=0.7, Fv3=0.03, Fv4=0.07)  # any p, as long as p0 = p
    ref = Sinusoid(
        offset=[0.2, -0.3, 0.05, 0.1],
        amplitude=[0.5, 0.4, 0.05, 0.8],
        omega=[1.0, 1.5, 2.0, 0.7],
        phase=[0.3, 0.0, 1.0, 0.5],
    )
    fb = ScaraFeedback(p, lambda1=[4.0, 3.0, 5.0, 2.0], lambda2=[4.0, 2.0, 6.0, 1.0])
    loop = scara_loop(p, reference=ref, feedback=fb)
    res = loop.simulate(10.0, 0.01, rtol=1e-12, atol=1e-12)
    r0 = ref.evaluate(0.0, 1)
    worst = 0.0
    for i in range(4):
        e0 = np.array([r0[0, i], r0[1, i]])  # the arm starts at rest at q = 0
        expected = error_ode_solution([fb.lambda1[i], fb.lambda2[i]], e0, res.t)
        actual = res.r[:, i] - res.y[:, i]
        assert abs(actual[0]) > 0.05 or abs(e0[1]) > 0.05  # a real initial error
        worst = max(worst, np.abs(actual - expected).max())
    assert worst < TOL


def test_crane_exact_at_nominal_parameters():
    """Start idle at (0.3, 1.8) under eq 36 (which starts at (0, 2)): non-zero initial error.

    At an idle start with zeta(0) = [m0 g, 0] and p = p0, y'(0) = 0, y''(0) is the plant's own
    load acceleration (zero at rest), and y'''(0) = -(T_L' [S, C] + T_L thd [C, -S]) / m = 0
    because theta = thd = 0 and T_L'(0) = zeta2(0) = 0.
    """
    p = CraneParams(m=1.3, M=0.45)
    fb = CraneFeedback(
        p, lambda_x=[16.0, 32.0, 24.0, 8.0], lambda_z=coefficients_from_poles([-1.0, -1.5, -2.0, -3.0])[::-1]
    )
    loop = crane_loop(p, reference=crane_sinusoid(), feedback=fb, xm0=0.3, zm0=1.8)
    res = loop.simulate(10.0, 0.01, rtol=1e-12, atol=1e-12)
    x0, u0 = res.x[0], res.u[0]
    y_dd0 = crane.load_acceleration(x0, crane.accelerations(x0, u0, p))
    r0 = crane_sinusoid().evaluate(0.0, 3)
    y0 = np.vstack([crane.load_position(x0, p), crane.load_velocity(x0), y_dd0, [0.0, 0.0]])
    for i, lam in enumerate([fb.lambda_x, fb.lambda_z]):
        expected = error_ode_solution(lam[::-1], r0[:, i] - y0[:, i], res.t)
        np.testing.assert_allclose(res.r[:, i] - res.y[:, i], expected, rtol=0, atol=TOL)
    # zeta1 is the true rope tension all along (the feedback's state is not just a number)
    TL = [crane.rope_tension(x, u, p) for x, u in zip(res.x, res.u)]
    np.testing.assert_allclose(res.zeta[:, 0], TL, rtol=0, atol=1e-7)


def test_scara_payload_mismatch_offsets_joint3_by_derived_amount():
    """Joint 3 at rest: (m3 + m4) (-g) = (m3 + m4_0) (lambda2 e - g), so
    e = (m4_0 - m4) g / ((m3 + m4_0) lambda2): 0.40875 m for m4 = 2, m4_0 = 3, lambda2 = 4."""
    p, p0 = ScaraParams(m4=2.0), ScaraParams()
    res = scara_loop(p, p0).simulate(25.0, 0.05)
    expected = abs(p.m4 - p0.m4) * p.g / ((p0.m3 + p0.m4) * 4.0)
    assert expected == pytest.approx(0.40875, abs=1e-12)
    e = res.r[-1] - res.y[-1]
    assert e[2] == pytest.approx(expected, abs=1e-6)
    np.testing.assert_allclose(e[[0, 1, 3]], 0.0, atol=1e-6)  # friction mismatch vanishes at rest


def test_crane_load_mismatch_vertical_offset_from_equilibrium():
    """Idle set-point (0, 2), true m = 1.6, nominal m0 = 1 (Jw = J / rho^2 fixed).

    At rest theta = 0 (row 3 of eq 23), so eq 28 gives zeta2' = thdd = 0 and v = 0; block B
    gives Ldd_d = g - zeta1 / m0 =: delta and block C T = m0 g - (m0 + Jw) delta, while the
    plant at rest needs T = m g. Hence delta = g (m0 - m) / (m0 + Jw). The z tracking law
    v2 = l0 (zr - zm) + l2 (0 - zm'') with zm'' = g - zeta1 / m0 = delta (eq 33) then gives
    zm = zr - (l2 / l0) delta, and xm = xr. With (s + 2)^4: l2 / l0 = 24 / 16.
    """
    p, p0 = CraneParams(m=1.6), CraneParams()
    ref = Step([0.0, 2.0], t_step=0.0, initial=[0.0, 2.0])
    res = crane_loop(p, p0, reference=ref).simulate(80.0, 1.0)
    delta = p0.g * (p0.m - p.m) / (p0.m + p0.Jw)
    np.testing.assert_allclose(res.y[-1], [0.0, 2.0 - 24.0 / 16.0 * delta], rtol=0, atol=1e-6)
    assert res.zeta[-1, 0] == pytest.approx(p0.m * (p0.g - delta), abs=1e-6)
    assert res.y[-1, 1] - 2.0 == pytest.approx(4.1822, abs=1e-4)  # the load sags 4.18 m


def diag_ss(tf_siso, n):
    return ct.ss(ct.append(*[ct.ss(tf_siso)] * n))


@pytest.mark.parametrize("wiring", ["error", "additive"])
def test_prefilter_wirings_equal_linear_closed_loop_at_nominal(wiring):
    """At p = p0 the loop from ybar_r to q is exactly G0 (eq 7), so with a step r:
    error:    q = (I + G0 K)^-1 G0 K r        (So of eq 11)
    additive: q = (I + G0 K)^-1 G0 (I + K) r  (r' = r'' = 0 after the step)."""
    K1 = ct.tf([0.5, 0.5], [1.0, 4.0])
    G01 = ct.tf([4.0], [1.0, 4.0, 4.0])
    K = LinearFilter.from_statespace(diag_ss(K1, 4))
    amp = np.array([1.0, -0.5, 0.1, 0.7])
    res = scara_loop(reference=Step(amp, t_step=1.0), prefilter=K, wiring=wiring).simulate(
        8.0, 0.01, rtol=1e-11, atol=1e-11
    )
    num = G01 * K1 if wiring == "error" else G01 * (1 + K1)
    T1 = ct.minreal(num / (1 + G01 * K1), verbose=False)
    after = res.t >= 1.0
    step = ct.step_response(T1, T=res.t[after] - 1.0).outputs
    for i in range(4):
        np.testing.assert_allclose(res.y[after, i], amp[i] * step, rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.y[~after], 0.0, atol=1e-12)


def test_additive_wiring_tracks_exactly_at_nominal():
    """With r's derivatives fed forward and a start on the reference, K sees zero error: y = r."""
    ref = Sinusoid(
        offset=[0.2, -0.3, 0.05, 0.1],
        amplitude=[0.5, 0.4, 0.05, 0.8],
        omega=[1.0, 1.5, 2.0, 0.7],
        phase=[0.3, 0.0, 1.0, 0.5],
    )
    K = LinearFilter.from_statespace(diag_ss(ct.tf([2.0, 1.0], [1.0, 3.0]), 4))
    loop = scara_loop(reference=ref, prefilter=K, wiring="additive")
    r0 = ref.evaluate(0.0, 1)
    z0 = loop.initial_state(x0=np.concatenate([r0[0], r0[1]]))
    res = loop.simulate(10.0, 0.05, z0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.y, res.r, rtol=0, atol=1e-8)
    assert np.ptp(res.y[:, 3]) > 1.5  # it moved along the whole sinusoid


def test_infeasible_reference_stops_with_slack_rope_and_time():
    """zm'' of 0.5 sin(10 t) reaches 50 m/s^2 > g: the rope would have to push."""
    ref = Sinusoid(offset=[0.0, 2.0], amplitude=[0.0, 0.5], omega=[1.0, 10.0], phase=[0.0, 0.0])
    with pytest.raises(SingularityError, match=r"t = [0-9.]+ s: .*zeta1 = -?[0-9.e-]+ must stay > 0"):
        crane_loop(reference=ref).simulate(2.0, 0.01)


def test_crane_feedback_refuses_horizontal_rope():
    fb = CraneFeedback()
    x = np.array([0.0, 2.0, math.pi / 2, 0.0, 0.0, 0.0])
    with pytest.raises(SingularityError, match="theta"):
        fb.control(x, fb.initial_state(), np.zeros((5, 2)))


def test_scalar_tracking_law_equals_the_flat_output_derivatives():
    rng = np.random.default_rng(11)
    fb = CraneFeedback(CraneParams(m=1.2), lambda_z=coefficients_from_poles([-1.0, -1.5, -2.0, -3.0])[::-1])
    for _ in range(50):
        x = np.array([rng.normal(), rng.uniform(1, 3), rng.uniform(-1, 1), *rng.normal(size=3)])
        zeta, ref = np.array([rng.uniform(5, 15), rng.normal()]), rng.normal(size=(5, 2))
        e = ref[:4] - fb.flat_output_derivatives(x, zeta)
        expected = ref[4] + np.array([fb.lambda_x @ e[:, 0], fb.lambda_z @ e[:, 1]])
        np.testing.assert_allclose(fb.v(x, zeta, ref), expected, rtol=1e-12, atol=1e-12)
