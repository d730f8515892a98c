"""The structured singular value analysis of the designs (controllers/prefilter/mu.py): ab13md's
bound against analytic cases, mu_RS against the RS index, the interconnection against the
vertices' own loops, mu_RP against a D-scaling minimum with scipy and against the vertices'
lower bound, and a bound that cannot be computed named with its frequency."""

import json

import control as ct
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from varload.controllers.prefilter import mu
from varload.controllers.prefilter.design import design, response_ss
from varload.controllers.prefilter.weights import response
from varload.study import claims
from varload.study.report import mu_sentences

pytestmark = pytest.mark.xdist_group("mu")  # the four designs once, in one xdist worker

DESIGNS = [(s, w) for s in ("scara", "crane") for w in ("additive", "error")]


@pytest.fixture(scope="module")
def designs():
    return {key: design(key[0], wiring=key[1]) for key in DESIGNS}


def random_complex(rng, n, m=None):
    return rng.normal(size=(n, m or n)) + 1j * rng.normal(size=(n, m or n))


def test_one_full_complex_block_is_the_largest_singular_value():
    rng = np.random.default_rng(1)
    for n in (1, 2, 4, 7):
        Z = random_complex(rng, n)
        bound, _ = mu.mu_upper_bound(Z, [n])
        assert bound == pytest.approx(np.linalg.svd(Z, compute_uv=False)[0], rel=1e-9)


def test_analytic_cases_of_several_blocks():
    """Scalar complex blocks of a rank-one a b^H: mu = sum |a_i| |b_i| (exact, attained by aligning
    the phases); two full blocks of a block-triangular matrix: det(I - N Delta) factors, so
    mu = max(sigma(N11), sigma(N22))."""
    rng = np.random.default_rng(2)
    a, b = random_complex(rng, 4, 1), random_complex(rng, 4, 1)
    bound, _ = mu.mu_upper_bound(a @ b.conj().T, [1, 1, 1, 1])
    assert bound == pytest.approx(float(np.sum(np.abs(a) * np.abs(b))), rel=1e-6)
    N = random_complex(rng, 6)
    N[2:, :2] = 0  # N21 = 0
    bound, _ = mu.mu_upper_bound(N, [2, 4])
    exact = max(np.linalg.svd(N[:2, :2], compute_uv=False)[0], np.linalg.svd(N[2:, 2:], compute_uv=False)[0])
    assert exact <= bound <= exact * (1 + 1e-4)


@pytest.mark.parametrize("key", DESIGNS, ids="_".join)
def test_mu_rs_is_the_rs_index(designs, key):
    """N11 = -W2 T W1 is diagonal: mu_RS = max_k |W2_k T_k W1_k| at every frequency, computed here
    from G0, K and the weights alone; its refined peak is the RS index (ab13dd's H-inf norm)."""
    d = designs[key]
    c, w = d.checks, d.omega
    direct = np.zeros(len(w))
    for k, ch in enumerate(d.channels):
        T = ct.feedback(ct.ss(d.G0[k]) * ch.K, ct.ss([], [], [], [[1.0]]))
        t = np.abs(response_ss(T, w) * response(d.weights.W1[k], w))
        if d.weights.W2 is not None:
            t *= np.abs(response(d.weights.W2[k], w))
        direct = np.maximum(direct, t)
    np.testing.assert_allclose(c["mu_curve"]["mu_RS"], direct, rtol=1e-7, atol=1e-12 * direct.max())
    assert c["mu"]["rs_peak"] <= c["rs_index"] * (1 + 1e-6)
    assert c["mu"]["rs_peak"] >= c["rs_index"] * (1 - 1e-4)
    assert not c["mu"]["failures"]


def vertex_maps(d, i, omega):
    """Vertex i's weighted maps y_r -> z (rows as N orders them: per channel e_m, e_u, e_i; each
    channel's / gamma_k) and its Delta_i = W1^-1 E_i W2^-1 at each w, shapes (F, n_z p, p) and
    (F, p, p), from G_i(jw) and the weights alone (full diagonal matrices, inverses)."""
    p = len(d.G0)
    G = d.loops[i].frequency_response(omega)
    eye = np.broadcast_to(np.eye(p), G.shape)

    def dg(values):  # (p, F) -> (F, p, p) diagonal
        return np.einsum("kf,kj->fkj", np.asarray(values), np.eye(p))

    def tf(ws):
        return dg([response(x, omega) for x in ws])

    K = dg([response_ss(ch.K, omega) for ch in d.channels])
    wi = d.checks["integral_weight_per_channel"]
    U = np.linalg.inv(eye + K @ G) @ K
    Y = G @ U
    parts = [tf(d.weights.We) @ (Y - tf(d.weights.M)), tf(d.weights.Wu) @ U]
    if wi:
        parts.append(tf([ct.tf(x["num"], x["den"]) for x in wi]) @ (eye - Y))
    nz = len(parts)
    z = np.zeros((len(omega), nz * p, p), complex)
    for k in range(p):
        for j, part in enumerate(parts):
            z[:, nz * k + j] = part[:, k] / d.checks["gamma_per_channel"][k]
    G0 = tf(d.G0)
    E = (G - G0) @ np.linalg.inv(G0)
    W2 = eye if d.weights.W2 is None else tf(d.weights.W2)
    return z, np.linalg.inv(tf(d.weights.W1)) @ E @ np.linalg.inv(W2)


@pytest.mark.parametrize("key", DESIGNS, ids="_".join)
def test_n_closed_by_a_vertex_is_that_vertex_loop(designs, key):
    """F_u(N, Delta_i) = N22 + N21 Delta_i (I - N11 Delta_i)^-1 N12 is vertex i's own weighted loop."""
    d = designs[key]
    p = len(d.G0)
    omega = np.array([0.03, 0.7, 2.0, 40.0])
    problem = mu.Problem.from_design(d)
    N = mu.interconnection_response(problem, omega)[:, :, : 2 * p]  # without the zero padding
    for i in (0, 7, 31, 49):
        for f, (z, delta) in enumerate(zip(*vertex_maps(d, i, omega))):
            assert np.linalg.svd(delta, compute_uv=False)[0] <= 1 + 1e-9  # the cover holds
            N11, N12, N21, N22 = N[f, :p, :p], N[f, :p, p:], N[f, p:, :p], N[f, p:, p:]
            lft = N22 + N21 @ delta @ np.linalg.solve(np.eye(p) - N11 @ delta, N12)
            np.testing.assert_allclose(lft, z, rtol=1e-7, atol=1e-9 * np.abs(z).max())


def d_scaling_bound(Z, p):
    """min over d > 0 of sigma_max(D Z D^-1), D = diag(d I_p, I): the exact mu of two full complex
    blocks, by scipy on log d (sigma_max(e^X Z e^-X) is convex in X)."""

    def sigma(t):
        D = np.r_[np.full(p, np.exp(t)), np.ones(Z.shape[0] - p)]
        return np.linalg.svd(D[:, None] * Z / D[None, :], compute_uv=False)[0]

    grid = np.linspace(-25, 25, 201)
    t0 = grid[np.argmin([sigma(t) for t in grid])]
    res = minimize_scalar(sigma, bounds=(t0 - 0.5, t0 + 0.5), method="bounded", options={"xatol": 1e-10})
    return res.fun


@pytest.mark.parametrize("key", DESIGNS, ids="_".join)
def test_mu_rp_against_d_scaling_and_the_vertices(designs, key):
    d = designs[key]
    c, p = d.checks, len(d.G0)
    problem = mu.Problem.from_design(d)
    # scipy's D-scaling at the peak and at three grid frequencies equals ab13md's bound
    omega = np.array([c["mu"]["rp_peak_omega"], 0.1, 1.0, 10.0])
    N = mu.interconnection_response(problem, omega)
    for f in range(len(omega)):
        ours, _ = mu.mu_upper_bound(N[f], problem.structure()["blocks_rp"])
        assert ours == pytest.approx(d_scaling_bound(N[f], p), rel=1e-5), omega[f]
    assert mu.mu_upper_bound(N[0], problem.structure()["blocks_rp"])[0] == pytest.approx(c["mu"]["rp_peak"], rel=1e-9)
    # every vertex's own loop: min(p_i, 1 / r_i) <= mu_RP on a third of the grid (200 / 3 frequencies)
    rp = np.array(c["mu_curve"]["mu_RP"])
    idx = np.arange(0, len(d.omega), 3)
    worst = np.zeros(len(idx))
    for i in range(len(d.loops)):
        z, delta = vertex_maps(d, i, d.omega[idx])
        perf, radius = (np.linalg.svd(x, compute_uv=False)[:, 0] for x in (z, delta))
        worst = np.maximum(worst, np.minimum(perf, 1.0 / radius))
    assert np.all(worst <= rp[idx] * (1 + 1e-6))
    np.testing.assert_allclose(np.array(c["mu_curve"]["mu_RP_vertex_lower_bound"])[idx], worst, rtol=1e-7)
    assert c["mu"]["rp_lower_above_upper"] == 0
    # the nominal performance sigma(N22) < 1 (K's gamma bounds it), and mu_RP >= it everywhere
    nominal = np.array(c["mu_curve"]["nominal_performance"])
    assert c["mu"]["nominal_peak"] < 1 and np.all(nominal <= rp * (1 + 1e-9))


def test_the_verdicts_are_the_numbers(designs):
    """The claims' rows follow the peaks: every mu_RS < 1 (a claim); mu_RP (information) met in the
    error wirings, not in the additive ones, whose vertices themselves exceed gamma_k."""
    for key, d in designs.items():
        mu_rs = claims.design_rows(key[0], key[1], d.checks)[-1]
        rp, lower = claims.performance_rows(key[0], key[1], d.checks)
        assert mu_rs["pass"] and float(mu_rs["value"]) < 1
        assert rp["pass"] == (d.checks["mu"]["rp_peak"] < 1) == (key[1] == "error"), key
        assert lower["pass"] == (key[1] == "error"), key


def test_design_file_holds_the_curves_as_strict_json(designs, tmp_path):
    d = designs["crane", "additive"]

    def refuse(name):
        raise AssertionError(f"{name} in the design file")

    data = json.loads(d.save(tmp_path / "crane.json").read_text(), parse_constant=refuse)
    curve = data["checks"]["mu_curve"]
    assert len(curve["omega"]) == len(curve["mu_RS"]) == len(curve["mu_RP"]) == data["omega"]["n"]
    assert data["checks"]["mu"]["structure"]["blocks_rp"] == [2, 4]


def test_a_bound_that_cannot_be_computed_is_named_with_its_frequency(designs, monkeypatch, tmp_path):
    d = designs["crane", "additive"]
    problem = mu.Problem.from_design(d)
    omega = np.array([0.1, 1.0, 10.0, 100.0])
    bad = mu.interconnection_response(problem, omega)[1]  # mu_RP's matrix at 1 rad/s
    real = mu.slycot.ab13md
    calls = {"warm": 0}

    def ab13md(Z, nblock, itype, x=None):
        if Z.shape == bad.shape and np.allclose(Z, bad):
            raise ArithmeticError("info = 6: Error in eigenvalue or singular value computation")
        if Z.shape == bad.shape and x is not None and calls["warm"] == 0:  # a warm start that fails (at
            calls["warm"] += 1  # 100 rad/s: the failure at 1 rad/s reset it) is retried cold: no failure
            raise ArithmeticError("warm start refused")
        return real(Z, nblock, itype, x)

    monkeypatch.setattr(mu.slycot, "ab13md", ab13md)
    a = mu.analyse(problem, omega, refine=False)
    assert calls["warm"] == 1
    assert [(f["bound"], f["omega"]) for f in a.failures] == [("mu_RP", 1.0)]
    assert np.isnan(a.mu_rp[1]) and np.all(np.isfinite(a.mu_rp[[0, 2, 3]])) and np.all(np.isfinite(a.mu_rs))
    checks = {**d.checks, **a.checks()}
    assert checks["mu_curve"]["mu_RP"][1] is None
    lines = mu.describe(checks)
    assert any("mu_RP bound not computed at 1 of 4 frequencies: 1 rad/s (info = 6" in line for line in lines), lines
    rp = claims.performance_rows("crane", "additive", checks)[0]
    assert not rp["pass"] and "not computed at 1: 1 rad/s" in rp["limit"]
    assert any("mu_RP at 1 rad/s (info = 6" in line for line in mu_sentences({"crane_additive": checks}))
    from varload.controllers.prefilter.plots import plot_mu

    assert plot_mu(checks, "a failed bound", tmp_path / "mu.png").stat().st_size > 10_000
    with pytest.raises(ArithmeticError, match="not finite"):
        mu.mu_upper_bound(np.full((2, 2), np.nan), [2])
