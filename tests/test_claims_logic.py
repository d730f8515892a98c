"""The claims table's logic (study/claims.py, and which claims study/reproduce.py asks for) on
crafted inputs just inside and just outside each limit: limit x (1 -+ 1e-9), the limit itself
where it is inclusive, one vertex more or less. The quick study cannot test this: every one of
its vertices improves, so a share of 1.0 or a < turned into <= would pass it."""

import numpy as np
import pytest

from varload.study import claims
from varload.study.claim_table import LONG_HORIZON
from varload.study.claim_table import claim_rows as _claim_rows
from varload.study.metrics import OUTPUTS

HAIR = 1e-9
CRANE = OUTPUTS["crane"]  # two outputs: the second one is the control


def data(worst, spread=1.0, end=None, outputs=CRANE):
    """metrics.per_vertex's dict for crafted per-vertex worst errors (the same for every output)."""
    w = np.asarray(worst, float)
    e = np.zeros_like(w) if end is None else np.asarray(end, float)
    return {o: {"worst": w.copy(), "end": e.copy(), "spread": float(spread)} for o in outputs}


def rows_of(rows, claim, output=CRANE[0]):
    got = [r for r in rows if r["claim"] == claim and r["output"] == output]
    assert len(got) == 1, (claim, output, [r["claim"] for r in rows])
    return got[0]


SHARE = "share of vertices whose worst error K lowers"
WORST = "worst error over the vertices with K"
SPREAD = "spread over the vertices with K"


def share_row(without, with_k):
    return rows_of(claims.check("crane", data(without), data(with_k), where="unseen vertices"), SHARE)


# --- check: the share of vertices K improves -------------------------------------------------


def test_share_at_the_limit_passes_and_one_vertex_fewer_fails():
    a = np.ones(10)
    nine = np.r_[np.full(9, 0.5), 2.0]  # 9 of 10 improved: 0.9, the limit (>=)
    eight = np.r_[np.full(8, 0.5), 2.0, 2.0]
    assert claims.IMPROVED_SHARE == 0.9
    assert share_row(a, nine)["pass"] and float(share_row(a, nine)["value"]) == 0.9
    assert not share_row(a, eight)["pass"] and float(share_row(a, eight)["value"]) == 0.8


def test_share_counts_only_strict_improvements_by_a_hair():
    a = np.full(10, 0.3)
    hair_below, tie, hair_above = a * (1 - HAIR), a.copy(), a * (1 + HAIR)
    eight = np.r_[np.full(8, 0.1), 5.0, 5.0]
    assert share_row(a, np.r_[eight[:8], hair_below[:1], 5.0])["pass"]  # 9 improved: one by a hair
    assert not share_row(a, np.r_[eight[:8], tie[:1], 5.0])["pass"]  # a tie is not an improvement
    assert not share_row(a, np.r_[eight[:8], hair_above[:1], 5.0])["pass"]


def test_share_is_per_vertex_not_of_the_maxima():
    """The worst vertex with K improves, but only 8 of 10 vertices do."""
    a = np.r_[np.full(9, 0.1), 10.0]
    b = np.r_[np.full(7, 0.05), 0.2, 0.2, 1.0]
    assert not share_row(a, b)["pass"]


# --- check: the worst error and the spread ----------------------------------------------------


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, False), (1 + HAIR, False)])
def test_worst_error_with_k_must_be_strictly_smaller(factor, passed):
    a = np.array([0.2, 0.7, 0.4])
    b = np.array([0.1, 0.1, 0.7 * factor])  # the maximum sits at another vertex than without K
    assert rows_of(claims.check("crane", data(a), data(b), where="unseen vertices"), WORST)["pass"] is passed


def test_worst_error_is_the_maximum_not_the_mean():
    a = np.array([0.5, 0.5, 0.5, 0.5])
    b = np.array([0.0, 0.0, 0.0, 0.6])  # mean 0.15 < 0.5, maximum 0.6 > 0.5
    assert not rows_of(claims.check("crane", data(a), data(b), where="unseen vertices"), WORST)["pass"]


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, False), (1 + HAIR, False)])
def test_spread_with_k_must_be_strictly_smaller(factor, passed):
    a, b = data([1.0, 1.0], spread=0.25), data([0.5, 0.5], spread=0.25 * factor)
    assert rows_of(claims.check("crane", a, b, where="unseen vertices"), SPREAD)["pass"] is passed


# --- transparency_rows: K transparent at the nominal vertex ------------------------------------

EFFECT = "K's own effect at p0, continuous loop (transparent)"
SAMPLED = "nominal distance from the continuous loop with K, sampled loop"


def nominal(effect=1e-9, without=0.03, with_k=0.01, outputs=CRANE):
    """claims.nominal_distances' dict for crafted distances (the same for every output)."""
    return {k: dict.fromkeys(outputs, v) for k, v in (("effect", effect), ("without", without), ("with", with_k))}


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, True), (1 + HAIR, False)])
def test_transparency_in_the_continuous_loop_at_the_limit_is_inclusive(factor, passed):
    assert claims.TRANSPARENT == 1e-6
    rows = claims.transparency_rows("crane", nominal(effect=claims.TRANSPARENT * factor))
    assert rows_of(rows, EFFECT, CRANE[0])["pass"] is passed and rows_of(rows, EFFECT, CRANE[1])["pass"] is passed
    assert rows_of(rows, SAMPLED)["pass"]  # the other row does not follow


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, True), (1 + HAIR, False)])
def test_sampled_loop_with_k_no_farther_from_the_continuous_one_than_without(factor, passed):
    """The limit is the loop's own sampling error without K, 0.033 m (the crane at h = 10 ms)."""
    row = rows_of(claims.transparency_rows("crane", nominal(without=0.033, with_k=0.033 * factor)), SAMPLED)
    assert row["pass"] is passed and "<= 0.033 (without K" in row["limit"]
    assert rows_of(claims.transparency_rows("crane", nominal(without=0.033, with_k=0.033 * factor)), EFFECT)["pass"]


def test_transparency_fails_for_a_k_with_an_output_of_its_own_at_p0():
    """The claim computed from real loops: the crane's continuous nominal loop without K, and with a
    stable first-order K (-1/s, unit gain) that starts from a nonzero state: its input r - y is zero
    at p0, yet its output 1e-3 exp(-t) moves the loop. The same K from rest is transparent."""
    from varload.controllers.linear import LinearFilter
    from varload.controllers.systems import control_for

    control = control_for("crane")

    def run(k):
        return control.nominal_loop(k).simulate(3.0, 0.05, rtol=1e-10, atol=1e-12).y

    a, b = -np.eye(2), np.eye(2)
    without = run(None)
    still = run(LinearFilter(a, b, np.eye(2), np.zeros((2, 2))))
    moving = run(LinearFilter(a, b, np.eye(2), np.zeros((2, 2)), x0=np.array([1e-3, 1e-3])))
    # no sampled runs here (the continuous ones stand in): the effect rows are the ones to read
    good = claims.nominal_distances("crane", without, still, without, still)
    bad = claims.nominal_distances("crane", without, moving, without, moving)
    assert all(r["pass"] for r in claims.transparency_rows("crane", good) if r["claim"] == EFFECT), good
    assert max(good["effect"].values()) < 1e-8  # the solver's tolerance: K does nothing
    assert not any(r["pass"] for r in claims.transparency_rows("crane", bad) if r["claim"] == EFFECT), bad
    assert max(bad["effect"].values()) > 1e-5  # a clear miss, not a hair


def test_a_missing_nominal_run_fails_transparency_by_output():
    partial = nominal()
    del partial["with"][CRANE[1]]
    rows = claims.transparency_rows("crane", partial)
    assert rows_of(rows, EFFECT, CRANE[0])["pass"] and rows_of(rows, SAMPLED, CRANE[0])["pass"]
    assert not rows_of(rows, "runs finished (nominal vertex)", CRANE[1])["pass"]
    assert not any(r["pass"] for r in claims.transparency_rows("crane", {}))


def test_nominal_distances_are_per_output_maxima_over_the_horizon():
    t = np.linspace(0.0, 1.0, 11)
    c0 = np.c_[t, 2 * t]
    ck = c0 + np.c_[np.zeros_like(t), np.where(t == 0.0, 5e-7, 0.0)]  # K's effect at t = 0, not after a window
    s0 = np.zeros(11, dtype=[(o, float) for o in CRANE])
    s0[CRANE[0]], s0[CRANE[1]] = t + 0.02 * t, 2 * t - 0.01
    sk = s0.copy()
    sk[CRANE[0]] = t - 0.005 * t
    d = claims.nominal_distances("crane", s0, sk, c0, ck)
    assert d["effect"] == pytest.approx({CRANE[0]: 0.0, CRANE[1]: 5e-7}, abs=1e-15)
    assert d["without"] == pytest.approx({CRANE[0]: 0.02, CRANE[1]: 0.01}, rel=1e-12)
    assert d["with"] == pytest.approx({CRANE[0]: 0.005, CRANE[1]: 0.01}, rel=1e-12)
    assert claims.nominal_distances("crane", None, sk, c0, ck)["without"] == {}


def test_an_output_without_runs_fails_and_the_others_are_checked():
    without, with_k = data([1.0, 1.0]), data([0.5, 0.5])
    del with_k[CRANE[1]]
    rows = claims.check("crane", without, with_k, where="unseen vertices")
    finished = rows_of(rows, "runs finished", CRANE[1])
    assert not finished["pass"]
    assert rows_of(rows, SHARE, CRANE[0])["pass"] and not [r for r in rows if r["output"] == CRANE[1]][1:]


# --- design_rows and performance_rows: K stable, RS index, mu ------------------------------------


def design_checks(rs=0.5, stable=True, pole=-0.1, mu=None):
    return {"K_stable": stable, "K_max_pole_real": pole, "rs_index": rs, "mu": mu}


def mu_checks(rs_peak=0.5, rp_peak=0.5, lower=0.5, failures=()):
    return {
        "rs_peak": rs_peak,
        "rs_peak_omega": 3.0,
        "rp_peak": rp_peak,
        "rp_peak_omega": 4.0,
        "rp_vertex_lower_bound_peak": lower,
        "rp_vertex_lower_bound_peak_omega": 5.0,
        "frequencies": 200,
        "failures": list(failures),
    }


def design_row(checks, claim):
    return next(r for r in claims.design_rows("scara", "additive", checks) if r["claim"].startswith(claim))


@pytest.mark.parametrize("stable, pole", [(True, -HAIR), (False, HAIR), (False, 0.0)])
def test_k_stable_row_follows_the_stability_check(stable, pole):
    row = design_row(design_checks(stable=stable, pole=pole, mu=mu_checks()), "K stable")
    assert row["pass"] is stable and float(row["value"]) == pole


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, False), (1 + HAIR, False)])
def test_rs_index_below_one(factor, passed):
    assert design_row(design_checks(rs=factor, mu=mu_checks()), "RS index")["pass"] is passed


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, False), (1 + HAIR, False)])
def test_mu_rs_peak_below_one(factor, passed):
    assert design_row(design_checks(mu=mu_checks(rs_peak=factor)), "mu_RS peak")["pass"] is passed


def test_mu_rs_fails_when_a_frequency_is_missing_or_the_analysis_is():
    rs_gap = [{"bound": "mu_RS", "omega": 0.25, "reason": "info = 6"}]
    rp_gap = [{"bound": "mu_RP", "omega": 0.25, "reason": "info = 6"}]
    row = design_row(design_checks(mu=mu_checks(rs_peak=0.5, failures=rs_gap)), "mu_RS peak")
    assert not row["pass"] and "not computed at 1: 0.25 rad/s" in row["limit"]
    assert design_row(design_checks(mu=mu_checks(rs_peak=0.5, failures=rp_gap)), "mu_RS peak")["pass"]
    assert not design_row(design_checks(mu=None), "mu_RS peak")["pass"]
    assert "peak at 3 rad/s, 200 frequencies" in design_row(design_checks(mu=mu_checks()), "mu_RS peak")["limit"]


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, False), (1 + HAIR, False)])
def test_mu_rp_and_its_vertex_lower_bound_below_one(factor, passed):
    rp, lower = claims.performance_rows("crane", "error", design_checks(mu=mu_checks(rp_peak=factor)))
    assert rp["pass"] is passed and lower["pass"]
    rp, lower = claims.performance_rows("crane", "error", design_checks(mu=mu_checks(lower=factor)))
    assert rp["pass"] and lower["pass"] is passed
    gap = [{"bound": "mu_RP", "omega": 2.0, "reason": "x"}]
    rp, _ = claims.performance_rows("crane", "error", design_checks(mu=mu_checks(rp_peak=0.5, failures=gap)))
    assert not rp["pass"] and "not computed at 1: 2 rad/s" in rp["limit"]


# --- offset_rows: K's own offset at the end of a step -------------------------------------------


@pytest.mark.parametrize("factor, passed", [(1 - HAIR, True), (1.0, True), (1 + HAIR, False)])
def test_offset_at_the_limit_is_inclusive(factor, passed):
    scara = OUTPUTS["scara"]
    end = [0.0, claims.OFFSET_LIMIT * factor, 1e-6]  # the worst vertex decides
    rows = claims.offset_rows("scara", "scara_additive", data([0.1] * 3, end=end, outputs=scara), 10.0)
    assert len(rows) == len(scara) and all(r["pass"] is passed for r in rows)


def test_offset_rows_only_for_the_outputs_that_ran():
    d = data([0.1], end=[2e-3], outputs=OUTPUTS["scara"][:2])
    rows = claims.offset_rows("scara", "scara_error", d, 60.0)
    assert [r["output"] for r in rows] == OUTPUTS["scara"][:2] and not any(r["pass"] for r in rows)


# --- which claims the main job asks for (study.claim_table.claim_rows) ---------------------------


def study_data(unseen=True, long_runs=True):
    good = {
        s: (data([1.0, 1.0, 1.0], outputs=OUTPUTS[s]), data([0.1, 0.1, 0.1], spread=0.5, outputs=OUTPUTS[s]))
        for s in OUTPUTS
    }
    out = {}
    for s, (a, b) in good.items():
        out[f"{s}_nominal"], out[f"{s}_additive"], out[f"{s}_error"] = a, b, b
        if unseen:
            out[f"{s}_unseen_nominal"], out[f"{s}_unseen_additive"] = a, b
        out[f"{s}_additive_noK"] = a
    if long_runs:
        out["scara_additive_60s"] = out["scara_error_60s"] = data([0.1], outputs=OUTPUTS["scara"])
    return out


DESIGN_KEYS = [(s, w) for s in OUTPUTS for w in ("additive", "error")]
TRANSPARENCY = {s: nominal(outputs=OUTPUTS[s]) for s in OUTPUTS}


@pytest.mark.parametrize("hair, offsets", [(0.0, True), (HAIR, False)])
def test_offset_claims_need_the_full_horizon(hair, offsets):
    """SCARA grid studies: offset rows only when the horizon is the machine's stop time; the 60 s
    runs always; the crane (a sinusoid) never."""
    designs = {k: design_checks(mu=mu_checks()) for k in DESIGN_KEYS}
    horizons = {"scara": 10.0 * (1 - hair), "crane": 20.0}
    rows, info, robust = _claim_rows(designs, study_data(), horizons, transparency=TRANSPARENCY)
    offset = [r for r in rows if r["claim"].startswith("own offset")]
    where = {r["where"] for r in offset}
    assert where == ({"scara_additive", "scara_error"} if offsets else set()) | {
        "scara_additive_60s",
        "scara_error_60s",
    }
    assert all(r["system"] == "scara" for r in offset)
    assert any(f"at {LONG_HORIZON:g} s" in r["claim"] for r in offset)
    assert all(r["pass"] for r in rows), [r for r in rows if not r["pass"]]


def test_every_design_gets_its_claims_and_its_robust_performance_rows():
    designs = {k: design_checks(mu=mu_checks(rp_peak=1.5 if k == ("scara", "additive") else 0.5)) for k in DESIGN_KEYS}
    rows, info, robust = _claim_rows(designs, study_data(unseen=False), {"scara": 10.0, "crane": 20.0})
    for s, w in DESIGN_KEYS:
        assert {r["claim"] for r in rows if r["where"] == w and r["system"] == s} >= {
            f"K stable ({w} design)",
            f"RS index ||W2 G0 K So W1|| ({w} design)",
            f"mu_RS peak, the cover's full complex block ({w} design)",
        }
    assert len(robust) == 2 * len(DESIGN_KEYS)
    assert [r["where"] for r in robust if not r["pass"]] == ["additive"]  # mu_RP is information: not in rows
    assert not {r["where"] for r in rows} & {"unseen vertices"}
    assert {r["where"] for r in info} == {"K alone: vs r = M y_r with K disabled (information)"}


def test_transparency_is_claimed_per_system_and_output_and_fails_without_its_measurement():
    designs = {k: design_checks(mu=mu_checks()) for k in DESIGN_KEYS}
    horizons = {"scara": 10.0, "crane": 20.0}
    rows, _, _ = _claim_rows(designs, study_data(), horizons, transparency=TRANSPARENCY)
    for s in OUTPUTS:
        for claim in (EFFECT, SAMPLED):
            assert [r["output"] for r in rows if r["system"] == s and r["claim"] == claim] == OUTPUTS[s]
    assert all(r["pass"] for r in rows)
    rows, _, _ = _claim_rows(designs, study_data(), horizons, transparency={"scara": TRANSPARENCY["scara"]})
    assert {r["system"] for r in rows if not r["pass"]} == {"crane"}
    assert {r["claim"] for r in rows if not r["pass"]} == {"runs finished (nominal vertex)"}
