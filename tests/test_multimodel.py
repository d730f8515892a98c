"""The multi-model method's pieces (controllers/prefilter/multimodel.py) against closed forms."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from varload.controllers.prefilter import multimodel as mm
from varload.controllers.prefilter.linearize import LinearLoop


def _first_order_loop(a: float) -> LinearLoop:
    """y' = -a y + a u: G(s) = a / (s + a)."""
    return LinearLoop(np.array([[-a]]), np.array([[a]]), np.array([[1.0]]), np.zeros(1), np.zeros(1))


def test_evaluator_step_through_static_gain_matches_the_closed_form():
    # e = So e0, So = (s + a) / (s + a (1 + k)): for a unit step e0,
    # e(t) = 1/(1 + k) + k/(1 + k) exp(-a (1 + k) t); its worst after the window is at the window
    a, k, settle, dt = 0.7, 3.0, 1.0, 0.01
    t = np.arange(0.0, 5.0 + dt / 2, dt)
    ev = mm._Evaluator([_first_order_loop(a)], t, np.ones((1, t.size, 1)), settle)
    vals, rates = ev.evaluate(ct.ss([], [], [], [[k]]), 0.0)
    expected = 1 / (1 + k) + k / (1 + k) * np.exp(-a * (1 + k) * settle)
    assert vals.shape == (1, 1, 1, 1)
    assert vals[0, 0, 0, 0] == pytest.approx(expected, rel=1e-9)
    assert rates[0] == pytest.approx(a * (1 + k), rel=1e-12)


def test_evaluator_without_K_returns_the_signal():
    t = np.arange(0.0, 4.0 + 1e-9, 0.05)
    sig = np.sin(2 * t)[None, :, None]
    ev = mm._Evaluator([_first_order_loop(2.0)], t, sig, 2.0)
    vals, _ = ev.evaluate(ct.ss([], [], [], [[0.0]]), 0.0)
    assert vals[0, 0, 0, 0] == pytest.approx(np.abs(sig[0, t >= 2.0 - 1e-9, 0]).max(), rel=1e-12)


def test_evaluator_unstable_vertex_is_infinite():
    t = np.arange(0.0, 2.0 + 1e-9, 0.1)
    ev = mm._Evaluator([_first_order_loop(1.0)], t, np.ones((1, t.size, 1)), 1.0)
    vals, rates = ev.evaluate(ct.ss([], [], [], [[-2.0]]), 0.0)  # closed-loop pole at -1 (1 - 2) = +1
    assert rates[0] == pytest.approx(-1.0)
    assert np.isinf(vals).all()


@pytest.mark.parametrize("w1, expected", [(2.0, 0.5), (4.0, 0.75), (0.5, 0.0)])
def test_lower_bound_nominal_vertex_only(w1, expected):
    # one vertex equal to G0: |So| = |1 - T0| with |T0| <= 1/|W1|: min is max(0, 1 - 1/|W1|),
    # on the real axis (in the grid) unless T0 = 1 itself (excluded: kappa infinite), then one
    # radius step 2/239 away
    g0 = 0.3 - 0.4j
    got = mm.lower_bound_at(np.array([g0]), g0, w1, 0)
    assert got == pytest.approx(expected, abs=1e-12 if expected else 2 / 239 + 1e-12)


def test_lower_bound_two_vertices_is_above_each_alone():
    g0 = -0.25 + 0.0j
    g = np.array([-0.25, -0.15 + 0.03j])
    both = mm.lower_bound_at(g, g0, 1.5, 0)
    assert both >= mm.lower_bound_at(g[:1], g0, 1.5, 0) - 1e-12
    assert both >= mm.lower_bound_at(g[1:], g0, 1.5, 0) - 1e-12


def test_design_refuses_unknown_method_and_the_error_wiring():
    from varload.controllers.prefilter.design import design

    with pytest.raises(ValueError, match="method 'nope'"):
        design("crane", method="nope")
    with pytest.raises(ValueError, match="additive wiring only"):
        design("crane", wiring="error", method="multimodel")


@pytest.mark.slow
def test_multimodel_crane_beats_the_paper_K_on_its_own_objective():
    from varload.controllers.prefilter.design import design

    d = design("crane", method="multimodel")
    m = d.checks["method"]
    assert max(m["objective_per_channel"]) < 1.0
    assert d.checks["K_stable"] and d.checks["vertex_loops_stable"]
    assert d.checks["rs_index"] < m["settings"]["rs_max"] + 1e-6
    assert m["decay_rate_min"] >= m["settings"]["decay"]
    # its choice re-made without the search (what the main job's reduced design does) is the same K, bit for bit
    again = design("crane", method="multimodel", tuned=m)
    assert again.checks["method"]["replayed"] and again.checks["method"]["chosen"] == m["chosen"]
    for k in "ABCD":
        np.testing.assert_array_equal(getattr(again.K, k), getattr(d.K, k))


def test_evaluator_matches_scipy_dlsim_on_a_coupled_loop_with_dynamic_K():
    # a coupled 2x2 vertex loop and a 2-state diagonal K: every (signal, excited channel) against
    # scipy's own zero-order-hold discretisation and dlsim of the closed loop (independent code)
    from scipy.signal import cont2discrete, dlsim

    A = np.array([[-1.0, 0.4, 0.0], [-0.3, -2.0, 0.5], [0.1, 0.0, -0.7]])
    B = np.array([[1.0, 0.2], [0.1, 1.0], [0.0, 0.3]])
    C = np.array([[1.0, 0.0, 0.2], [0.0, 1.0, 0.1]])
    loop = LinearLoop(A, B, C, np.zeros(3), np.zeros(2))
    K = ct.append(ct.ss(ct.tf([2.0, 1.0], [1.0, 3.0])), ct.ss(ct.tf([0.5], [1.0, 0.8])))
    K = ct.ss(K.A, K.B, K.C, K.D)
    dt, settle = 0.05, 1.5
    t = np.arange(0.0, 6.0 + dt / 2, dt)
    sig = np.stack([np.sin(1.3 * t), np.cos(0.7 * t) * np.exp(-0.1 * t)], axis=-1)[None]  # (1, T, 2)
    ev = mm._Evaluator([loop], t, sig, settle)
    vals, rates = ev.evaluate(K, 0.0)
    assert rates[0] > 0
    Acl, Bcl, Ccl, _ = ev.closed(K, loop)
    Cu, Du = ev._u
    sysd = cont2discrete((Acl, Bcl, np.vstack([Ccl, Cu]), np.vstack([np.eye(2), Du])), dt, method="zoh")
    keep = t >= settle - 1e-9
    for k in range(2):
        u = np.zeros((t.size, 2))
        u[:, k] = sig[0, :, k]
        _, y, _ = dlsim(sysd[:4] + (dt,), u, t)
        assert np.allclose(vals[0, :, 0, k], np.abs(y[keep, :2]).max(axis=0), rtol=1e-10, atol=1e-13)
        assert np.allclose(ev.effort[0, :, 0, k], np.abs(y[:, 2:]).max(axis=0), rtol=1e-10, atol=1e-13)
