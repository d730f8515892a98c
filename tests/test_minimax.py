"""The minimax method (controllers/prefilter/minimax.py) and the crane's bounds (benchmarks/crane_bound.py)
against closed forms and an independent simulation."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import control as ct
import numpy as np
import pytest
from scipy.signal import lsim

from varload.controllers.prefilter import minimax as mx
from varload.controllers.prefilter import multimodel as mm
from varload.controllers.prefilter.linearize import LinearLoop

ROOT = Path(__file__).resolve().parents[1]


def _bound_script():
    spec = importlib.util.spec_from_file_location("crane_bound", ROOT / "benchmarks" / "crane_bound.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _first_order_loop(a: float) -> LinearLoop:
    """y' = -a y + a u: G(s) = a / (s + a)."""
    return LinearLoop(np.array([[-a]]), np.array([[a]]), np.array([[1.0]]), np.zeros(1), np.zeros(1))


def test_epigraph_finds_the_minimax_of_two_crossing_objectives():
    # max((x - 1)^2, (x + 3)^2 / 4) is smallest where the two cross between -3 and 1: 4 (x - 1)^2 = (x + 3)^2,
    # x = -1/3 (value 16/9); the constraint x >= -2 is inactive
    x, value = mx.epigraph(lambda x: np.array([(x[0] - 1) ** 2, (x[0] + 3) ** 2 / 4]), lambda x: x + 2, np.array([3.0]))
    assert x[0] == pytest.approx(-1 / 3, abs=1e-5)
    assert value == pytest.approx(16 / 9, abs=1e-6)


def test_epigraph_on_a_first_order_vertex_family_stops_at_the_effort_limit():
    # e = So e0 with So = (s + a) / (s + a (1 + k)) for a static gain k and a unit step e0: the worst |e|
    # after the window is 1/(1 + k) + k/(1 + k) exp(-a (1 + k) settle), decreasing in k, largest at the
    # slowest a; |K e| peaks at t = 0 at k, so the best gain under |K e| <= 2.5 is 2.5
    a, settle, limit = np.array([0.6, 1.0, 2.0]), 1.0, 2.5
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    ev = mm._Evaluator([_first_order_loop(v) for v in a], t, np.ones((1, t.size, 1)), settle)

    def run(x):
        vals, _ = ev.evaluate(ct.ss([], [], [], [[x[0]]]), 0.0)
        return vals[:, 0, 0, 0], ev.effort[:, 0, 0, 0].max()

    x, value = mx.epigraph(lambda x: run(x)[0], lambda x: np.array([limit - run(x)[1]]), np.array([0.5]))
    expected = max((1 + limit * np.exp(-v * (1 + limit) * settle)) / (1 + limit) for v in a)
    assert x[0] == pytest.approx(limit, abs=1e-5)
    assert value == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_structured_K_is_stable_of_its_order_and_refitted_exactly(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=9)
    K = mx.structured(x, 2)
    assert K.nstates == 4
    assert np.linalg.eigvals(K.A).real.max() < 0
    # a K already in the structure is fitted back to its own response (poles and numerators)
    w = np.logspace(-1, 1.5, 150)
    y = mx.fit(K, 2, w)
    assert np.max(np.abs(mm.response_ss(mx.structured(y, 2), w) / mm.response_ss(K, w) - 1)) < 1e-6


@pytest.fixture(scope="module")
def crane_problem():
    from varload.controllers.prefilter.design import design
    from varload.controllers.systems import control_for

    d = design("crane", n_freq=60)
    return d, mx.ChannelProblem(d, 1, mx.Settings(), control_for("crane"))


def test_channel_evaluation_equals_an_independent_simulation(crane_problem):
    # e = (1 + G_i K)^-1 e0 by python-control's feedback and scipy's lsim with a zero-order hold
    d, prob = crane_problem
    x = prob.starts(2.0)["static gain 1"].copy()
    x[3:5] = 0.4, -0.2  # a non-zero first section
    K = mx.structured(x, 2)
    worst, effort, rates = prob.evaluate(K)
    ev = prob.ev
    for i in (0, 49):
        lp = ev.loops[i]
        G = ct.ss(lp.A, lp.B, lp.C, 0)
        So = ct.ss(ct.feedback(ct.ss([], [], [], [[1.0]]), G * K))
        for j in range(ev.signals.shape[0]):
            u = ev.signals[j, :, 0]
            _, e, _ = lsim((So.A, So.B, So.C, So.D), u, ev.t, interp=False)
            assert worst[i, j] == pytest.approx(np.abs(e[ev.keep]).max(), abs=1e-9)
        closed = ct.feedback(G * K, 1)
        assert rates[i] == pytest.approx(-np.linalg.eigvals(closed.A).real.max(), abs=1e-9)
        assert prob.decay_rates(K)[i] == pytest.approx(rates[i], abs=1e-9)  # the batched one, every vertex
    assert effort.shape == (ev.signals.shape[0],)


def test_youla_lp_against_a_one_step_delay():
    # G a one-step delay of gain g, e0 = 1: e(t) = 1 - g q0 for t >= 1 with q = q0 alone; q0 = 1/g makes
    # it 0, and |u| = |q0| <= U < 1/g leaves 1 - g U after the window
    cb = _bound_script()
    T, g = 6, 0.5
    s = np.ones((1, T))
    y = np.r_[0.0, np.full(T - 1, g)][None]
    keep = np.arange(T) >= 2
    assert cb.youla_lp(s, y, keep, np.ones(1))[0] == pytest.approx(0.0, abs=1e-9)
    assert cb.youla_lp(s, y, keep, np.ones(1), np.array([1.2]))[0] == pytest.approx(1 - g * 1.2, abs=1e-9)
    assert cb.youla_lp(s, y, keep, np.array([0.5]), np.array([1.2]))[0] == pytest.approx((1 - g * 1.2) / 0.5, abs=1e-9)


def test_frequency_bound_one_real_vertex():
    # one vertex g > 0: S = 1/(1 + g kappa), |u| = kappa S <= U gives S >= 1 - g U at kappa = U / (1 - g U);
    # the paper's kappa_p = 1 gives S_p = 1/(1 + g) and U = 2 kappa_p S_p
    cb = _bound_script()
    g = 0.8
    U = 2.0 / (1 + g)
    got = cb.frequency_bound(np.array([g + 0j]), 1.0 + 0j, 2.0, n_grid=2000)
    assert got == pytest.approx((1 - g * U) * (1 + g), abs=2e-2)
    assert got >= (1 - g * U) * (1 + g) - 1e-12  # the grid only ever misses the optimum from above


@pytest.mark.slow
@pytest.mark.xdist_group("minimax_crane")  # one xdist worker makes the module fixture once
def test_minimax_crane_low_order_design_has_8_states_and_keeps_its_certificates(main_job_minimax):
    # the main job's low-order variant (study.build.MINIMAX_CRANE_ORDER4): both channels two sections,
    # tuned on each vertex's own e_0 with the RS index over the paper's cover at most 0.95
    from varload.controllers.prefilter.design import design
    from varload.study.build import MINIMAX_CRANE_ORDER4

    d = design("crane", method="minimax", order=4, settings=dict(MINIMAX_CRANE_ORDER4))
    m = d.checks["method"]
    assert d.K.nstates == 8 and [ch.K.nstates for ch in d.channels] == [4, 4]
    assert d.checks["order"]["lost"] == [] and "fixed structure" in d.checks["order"]["by"]
    assert m["tuned_channels"] == ["xm", "zm"] and m["settings"]["signals"] == "e0"
    assert d.checks["K_stable"] and d.checks["vertex_loops_stable"]
    # within the tolerance the method itself accepts (SLSQP ends on the boundary)
    assert m["decay_rate_min"] >= mx.Settings().decay - mx.FEASIBLE
    assert max(c["effort_ratio"] for c in m["channels"]) <= mm.EFFORT_LIMIT["crane"] + mx.FEASIBLE
    assert max(d.checks["rs_index_per_channel"]) <= 0.95 + 1e-3  # the H-infinity norm, not the search's grid
    assert d.checks["mu"]["rs_peak"] < 1
    # measured 0.193 (xm) and 1.201 (zm) of the paper K's worst on the linear models driven by e_0: xm's 4
    # states beat the paper's 11, zm's do not (docs/design.md; SLSQP's end varies between machines, 1.2-2)
    assert m["objective_per_channel"][0] < 0.3
    assert 1.0 < m["objective_per_channel"][1] < 2.5
    # xm's search is the main job's minimax variant's (the same settings for that channel): the same K
    xm = main_job_minimax.checks["method"]["channels"][0]["parameters"]
    assert m["channels"][0]["parameters"] == xm
    again = design("crane", method="minimax", order=4, tuned=m)  # the main job's replay: the same K, no search
    assert all(np.array_equal(getattr(again.K, x), getattr(d.K, x)) for x in "ABCD")


@pytest.fixture(scope="module")
def main_job_minimax():
    """The main job's crane minimax design (study.build.MINIMAX_CRANE), made once for the tests below."""
    from varload.controllers.prefilter.design import design
    from varload.study.build import MINIMAX_CRANE

    return design("crane", method="minimax", settings=dict(MINIMAX_CRANE))


@pytest.mark.slow
@pytest.mark.xdist_group("minimax_crane")  # one xdist worker makes the module fixture once
def test_minimax_crane_main_job_design_tunes_xm_on_e0_and_takes_multimodels_zm(main_job_minimax):
    # the main job's variant (study.build.MINIMAX_CRANE): xm's 4-state K tuned on each vertex's own e_0
    # with the RS index over the cover at most 0.95; zm the multimodel search's on the same signals (no
    # 4-state zm K reached the paper's: 1.2 of it, docs/design.md)
    from varload.controllers.prefilter.design import design

    d = main_job_minimax
    m = d.checks["method"]
    assert m["tuned_channels"] == ["xm"] and m["settings"]["signals"] == "e0"
    assert m["others"]["method"] == "multimodel" and m["others"]["settings"]["signals"] == "e0"
    assert m["others"]["settings"]["effort"] == 1.9 and m["settings"]["effort"] == mm.EFFORT_LIMIT["crane"]
    assert d.channels[0].K.nstates == 4 and d.K.nstates <= 4 + 11
    # measured 0.193-0.237 and 0.523 of the paper K's worst on the linear models driven by e_0 (0.600 within 1.75x)
    assert m["objective_per_channel"][0] < 0.3 and m["objective_per_channel"][1] < 0.6
    assert max(c["effort_ratio"] for c in m["channels"]) <= 1.9 + mx.FEASIBLE
    assert d.checks["rs_index_per_channel"][0] <= 0.95 + 1e-3  # the H-infinity norm, not the search's grid
    assert d.checks["mu"]["rs_peak"] < 1
    again = design("crane", method="minimax", tuned=m)  # the main job's replay: the same K, no search
    assert all(np.array_equal(getattr(again.K, x), getattr(d.K, x)) for x in "ABCD")
