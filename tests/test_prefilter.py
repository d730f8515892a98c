"""The pre-filter design pipeline (section 2): grid, linearisation, cover, augmented plant,
synthesis, checks, and the PreFilter FMU built from a design."""

import json

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from varload.controllers.crane import CraneFeedback
from varload.controllers.prefilter.cover import cover_index, diagonal_scaling, fit_weight
from varload.controllers.prefilter.design import design, response_ss
from varload.controllers.prefilter.linearize import crane_model_loop, linearize
from varload.controllers.prefilter.synthesis import augmented_plant, closed_loop, gamma_lower_bound, synthesize
from varload.controllers.prefilter.weights import response, scara_weights
from varload.cosim.unit import Unit
from varload.fmus.build import build_unit, compile_shim, prefilter_spec
from varload.machines.grid import crane_grid, scara_grid
from varload.plants import scara
from varload.plants.crane import CraneParams

pytestmark = pytest.mark.xdist_group("prefilter")  # the designs (module fixtures, 20 s) once, in one xdist worker


@pytest.fixture(scope="module")
def designs():
    """The paper's literal problem (error wiring, eqs 8-11), fitted and printed covers."""
    return {
        (s, paper): design(s, wiring="error", paper_weights=paper)
        for s in ("scara", "crane")
        for paper in (False, True)
    }


@pytest.fixture(scope="module")
def default_designs():
    """What the study and the SSPs use: each system's default (additive) wiring."""
    return {s: design(s) for s in ("scara", "crane")}


@pytest.mark.parametrize("system", ["scara", "crane"])
def test_every_design_has_a_stable_offset_free_k(designs, default_designs, system):
    """K stable in every channel of every design, RS < 1, and a DC gain large enough
    that So(0) = 1 / (1 + K(0)) leaves < 1e-3 of the SCARA slide's 0.41 m gravity offset."""
    for d in (designs[(system, False)], designs[(system, True)], default_designs[system]):
        c = d.checks
        assert c["K_stable"] and c["K_max_pole_real"] < 0, c["weights"]
        assert all(np.all(np.linalg.eigvals(ch.K.A).real < 0) for ch in d.channels)  # independent of the check
        assert c["rs_index"] < 1 and c["vertex_loops_stable"]
        dc = [float(np.real(response_ss(ch.K, np.array([0.0]))[0])) for ch in d.channels]
        assert min(dc) > 1000, (c["weights"], dc)


@pytest.mark.slow  # 11 s: the four designs' vertex loops
def test_additive_k_is_transparent_at_the_nominal_point_by_construction(default_designs):
    """Monolithic solve at p = p0: with K in the additive wiring and the kind-3 reference the
    crane's output equals the loop without K (eq 36) to the integration tolerance."""
    from varload.controllers.closed_loop import crane_loop
    from varload.controllers.linear import LinearFilter
    from varload.controllers.reference import NominalStart, crane_sinusoid

    fb = CraneFeedback()
    ref = NominalStart(crane_sinusoid(), [fb.lambda_x, fb.lambda_z], [[0.0, 2.0], [0, 0], [0, 0], [0, 0]])
    K = LinearFilter.from_statespace(default_designs["crane"].K)
    with_k = crane_loop(prefilter=K, wiring="additive", reference=ref).simulate(8.0, 0.05, rtol=1e-10, atol=1e-11)
    without = crane_loop().simulate(8.0, 0.05, rtol=1e-10, atol=1e-11)
    assert np.abs(with_k.y - without.y).max() < 1e-6
    assert np.abs(without.y - without.r).max() > 0.1  # the start-up transient K must not see


def test_grids_have_50_reproducible_vertices_with_nominal_and_corners():
    g = scara_grid()
    assert g.values.shape == (50, 5) and np.array_equal(g.values, scara_grid().values)
    np.testing.assert_array_equal(g.values[0], [u.nominal for u in scara.UNCERTAIN])
    corners = {tuple(v) for v in g.values[1:33]}
    assert len(corners) == 32 and all(v in (u.low, u.high) for c in corners for v, u in zip(c, scara.UNCERTAIN))
    lo, hi = [u.low for u in scara.UNCERTAIN], [u.high for u in scara.UNCERTAIN]
    assert np.all(g.values >= lo) and np.all(g.values <= hi)
    c = crane_grid()
    assert c.values.shape == (50, 2) and c.values[0].tolist() == [1.0, 0.3]
    for corner in ([1.0, 0.2], [1.0, 0.6], [1.6, 0.2], [1.6, 0.6]):
        assert any(np.allclose(v, corner) for v in c.values)


def test_linearisation_matches_the_nonlinear_loop():
    """A 1e-4 step on ybar at the equilibrium: nonlinear response / step = the linear step
    response, to O(step) = 1e-4 relative (crane corner m = 1.6, M = 0.6)."""
    p, fb = CraneParams(m=1.6, M=0.6), CraneFeedback()
    model = crane_model_loop(p, fb, (0.0, 2.0))
    lin = linearize(model, (0.0, 2.0))
    np.testing.assert_allclose(model.h(lin.z_eq), [0.0, 2.0], atol=1e-12)
    delta = 1e-4
    t = np.linspace(0, 10, 101)
    for ch in (0, 1):
        step = np.zeros(2)
        step[ch] = delta
        sol = solve_ivp(
            lambda tt, z: model.f(z, lin.ybar_eq + step),
            (0, 10),
            lin.z_eq,
            t_eval=t,
            rtol=1e-11,
            atol=1e-13,
            method="DOP853",
        )
        nonlinear = (np.array([model.h(z) for z in sol.y.T]) - model.h(lin.z_eq)) / delta
        linear = ct.step_response(ct.ss(lin.A, lin.B[:, [ch]], lin.C, 0), T=t).outputs.reshape(2, -1).T
        assert np.abs(nonlinear - linear).max() < 1e-3 * max(1.0, np.abs(linear).max())
        assert np.abs(linear).max() > 0.5  # a real response


@pytest.mark.parametrize("system", ["scara", "crane"])
def test_fitted_cover_contains_every_grid_model(designs, system):
    d = designs[(system, False)]
    W1 = np.abs(np.array([response(f, d.omega) for f in d.weights.W1]).T)
    assert cover_index(d.E, W1).max() <= 1.0 + 1e-9
    assert d.checks["all_vertices_covered"]
    for f in d.weights.W1:  # stable and minimum phase
        assert np.all(np.real(ct.poles(f)) < 0) and np.all(np.real(ct.zeros(f)) < 0)


def test_diagonal_scaling_is_feasible_and_exact_for_diagonal_errors():
    rng = np.random.default_rng(3)
    E = rng.normal(size=(7, 5, 3, 3)) + 1j * rng.normal(size=(7, 5, 3, 3))
    d = diagonal_scaling(E)
    assert cover_index(E, d).max() <= 1 + 1e-9
    Ed = np.zeros_like(E)
    idx = np.arange(3)
    Ed[..., idx, idx] = E[..., idx, idx]
    np.testing.assert_allclose(diagonal_scaling(Ed), np.abs(Ed[..., idx, idx]).max(axis=0), rtol=1e-12)


def test_weight_fit_bounds_the_data_from_above():
    w = np.logspace(-3, 3, 120)
    target = np.abs(response(ct.tf([0.4, 0.05, 1e-4], [1, 0.8, 0.05]), w)) * (1 + 0.2 * np.sin(3 * np.log(w)))
    W = fit_weight(w, target)
    ratio = np.abs(response(W, w)) / target
    assert ratio.min() >= 1.0 and np.median(ratio) < 1.5


@pytest.mark.parametrize("system", ["scara", "crane"])
@pytest.mark.parametrize("paper", [False, True])
def test_robust_stability_and_every_vertex_loop_stable(designs, system, paper):
    c = designs[(system, paper)].checks
    assert c["rs_index"] < 1
    assert c["vertex_loops_stable"] and c["nominal_closed_loop_stable"]


def test_gamma_meets_the_e_m_lower_bound(designs):
    """The e_m row forces gamma >= max |We||1 - M||W1| / sqrt(1 + |W1|^2); the optimum sits
    within 1 % of it (258 / 3401 / 150 / 7451 for the paper's SCARA weights: docs/design.md)."""
    c = designs[("scara", True)].checks
    # the page rounds (150 is 150.4 here); the maximum also depends on the 200-point grid: 0.5 %
    np.testing.assert_allclose(c["gamma_lower_bound_per_channel"], [258, 3401, 150, 7451], rtol=5e-3)
    for lb, opt in zip(c["gamma_lower_bound_per_channel"], c["gamma_opt_per_channel"]):
        assert lb <= opt * (1 + 1e-6) and opt <= 1.01 * lb


def test_lft_of_the_augmented_plant_is_eq_11_with_k_in_row_3():
    w = scara_weights(paper_cover=True)
    G0 = ct.tf([4.0], [1.0, 4.0, 4.0])
    P = augmented_plant(G0, w.W1[1], w.W2[1], w.M[1], w.We[1], w.Wu[1])
    K = ct.ss(ct.tf([2.0, 1.0], [1.0, 3.0]))
    cl = closed_loop(P, K)
    for wk in (0.01, 0.7, 5.0, 80.0):
        s = 1j * wk
        g0, k = (np.polyval(np.ravel(f.num[0][0]), s) / np.polyval(np.ravel(f.den[0][0]), s) for f in (G0, ct.tf(K)))
        W1, W2, M, We, Wu = (response(f, [wk])[0] for f in (w.W1[1], w.W2[1], w.M[1], w.We[1], w.Wu[1]))
        So = 1 / (1 + g0 * k)
        eq11 = np.array(
            [
                [-W2 * g0 * k * So * W1, W2 * g0 * k * So],
                [We * So * W1, We * (g0 * k * So - M)],
                [-Wu * k * So * W1, Wu * k * So],
            ]
        )
        got = cl(s)
        np.testing.assert_allclose(got, eq11, rtol=1e-9)


def test_per_channel_gamma_equals_mimo_gamma(designs):
    """The crane's two channels as one MIMO problem (sb10fd with 2 controls and measurements)."""
    d = designs[("crane", False)]
    w = d.weights
    Ps = [augmented_plant(d.G0[k], w.W1[k], None, w.M[k], w.We[k], w.Wu[k]) for k in range(2)]
    stacked = ct.append(*Ps)  # inputs [uD1, yr1, yb1, uD2, yr2, yb2], outputs [yD1, em1, eu1, e1, ...]
    in_order = [0, 3, 1, 4, 2, 5]
    out_order = [0, 4, 1, 5, 2, 6, 3, 7]
    P = ct.ss(stacked.A, stacked.B[:, in_order], stacked.C[out_order], stacked.D[np.ix_(out_order, in_order)])
    lb = max(gamma_lower_bound(w.W1[k], w.M[k], w.We[k], d.omega) for k in range(2))
    mimo = synthesize(P, lb, ncon=2, nmeas=2)
    per_channel = max(ch.gamma_opt for ch in d.channels)
    assert abs(mimo.gamma_opt - per_channel) <= 0.01 * per_channel


def fmu_response_error(fmu, K, omega) -> float:
    """Largest |K_fmu(j w) - K(j w)| over ``omega`` and every channel pair, relative to max(1, |K|):
    the PreFilter unit's own A, B, C, D parameters read back through FMI (tests/test_reproduce.py too)."""
    n, p = K.nstates, K.ninputs
    with Unit(fmu, "K") as u:
        u.initialize()

        def get(name, r, c):
            return u.get([f"{name}[{i},{j}]" for i in range(1, r + 1) for j in range(1, c + 1)]).reshape(r, c)

        A, B, C, D = get("A", n, n), get("B", n, p), get("C", p, n), get("D", p, p)
    worst = 0.0
    for i in range(p):
        for j in range(p):
            ref = response_ss(ct.ss(K.A, K.B[:, [j]], K.C[[i]], K.D[i, j]), omega)
            got = response_ss(ct.ss(A, B[:, [j]], C[[i]], D[i, j]), omega)
            worst = max(worst, float(np.abs(got - ref).max() / max(1.0, np.abs(ref).max())))
    return worst


def test_prefilter_fmu_reproduces_the_design_frequency_response(designs, tmp_path):
    d = designs[("crane", False)]
    path = d.save(tmp_path / "crane.json")
    fmu = build_unit(prefilter_spec(json.loads(path.read_text())), tmp_path, compile_shim(tmp_path / "shim.so"))
    assert fmu_response_error(fmu, d.K, d.omega) <= 1e-9


def test_prefilter_fmu_of_a_fixed_structure_design_reproduces_it(tmp_path):
    # minimax's --order 4 (two sections per channel, here replayed from crafted parameters: no search)
    x = [1.5, np.log(2.0), np.log(0.6), 0.3, -0.1, 0.0, np.log(0.9), 0.05, 0.0]
    zm = [20.0, np.log(0.01), np.log(0.9), 0.4, 0.0, np.log(2.0), np.log(0.5), 0.2, 0.1]
    record = {"settings": {"sections": 2}, "channels": [{"parameters": x}, {"parameters": zm}], "seconds": 1}
    d = design("crane", n_freq=60, method="minimax", order=4, tuned=record)
    assert d.K.nstates == 8 and d.checks["order"]["by"].startswith("the fixed structure")
    path = d.save(tmp_path / "crane_minimax_order4.json")
    fmu = build_unit(prefilter_spec(json.loads(path.read_text())), tmp_path, compile_shim(tmp_path / "shim.so"))
    assert fmu_response_error(fmu, d.K, d.omega) <= 1e-9


def test_design_file_records_what_a_reader_needs(designs, tmp_path):
    d = designs[("scara", False)]
    data = json.loads(d.save(tmp_path / "scara.json").read_text())
    assert set(data) >= {"system", "K", "weights", "grid", "checks", "versions", "operating_point"}
    assert len(data["grid"]["values"]) == 50 and data["grid"]["seed"] is not None
    assert np.array(data["K"]["A"]).shape == (data["checks"]["K_order"],) * 2
    assert data["checks"]["wall_time_s"] > 0
