"""study.effect: the unseen vertices' dev per design, against crafted trajectories whose answer is
known, and M(s)'s floor on a step's worst error against the second-order overshoot formula."""

import numpy as np
import pytest

from varload.machines import MACHINES
from varload.study import effect

CRANE = MACHINES["crane"]
T = np.arange(0.0, 8.0 + 1e-9, 0.01)  # the crane's window starts at 5 s


def run(xm, zm=None, t=T):
    zm = np.zeros_like(t) if zm is None else zm
    return np.rec.fromarrays([t, xm, zm], names=["time", "plant.xm", "plant.zm"])


def test_dev_is_the_largest_distance_after_the_window():
    nominal = run(np.sin(T))
    before = T < CRANE.settle
    a = run(np.sin(T) + np.where(before, 5.0, 0.3))  # before the window: not counted
    b = run(np.sin(T) - 0.2 * (T == T[-1]), zm=np.full_like(T, -0.7))
    d = effect.dev([(None, a), (None, b), (None, None)], nominal, CRANE)  # a failed run (None) has no samples
    assert d["plant.xm"] == pytest.approx(0.3, abs=1e-12)
    assert d["plant.zm"] == pytest.approx(0.7, abs=1e-12)
    assert np.isnan(effect.dev([(None, None)], nominal, CRANE)["plant.xm"])


def test_dev_refuses_runs_on_other_samples():
    with pytest.raises(ValueError, match="samples"):
        effect.dev([(None, run(np.zeros(T.size - 1), t=T[:-1]))], run(np.zeros_like(T)), CRANE)


def rows_for(dev_design: float, worst_design: float):
    nominal = run(np.zeros_like(T))
    shifted = {k: [(None, run(np.full_like(T, v)))] for k, v in ((None, 0.4), ("additive", 0.2), ("x", dev_design))}
    worst = {k: {"plant.xm": w, "plant.zm": w} for k, w in ((None, 0.5), ("additive", 0.25), ("x", worst_design))}
    rows = effect.effect_rows(CRANE, ["additive", "x"], shifted, dict.fromkeys((None, "additive", "x"), nominal), worst)
    return {(r["design"], r["output"]): r for r in rows}


@pytest.mark.parametrize("eps, half", [(-1e-9, True), (1e-9, False)])
def test_half_holds_or_fails_by_a_hair(eps, half):
    r = rows_for(0.1 + eps, 0.25)[("x", "plant.xm")]
    assert r["dev_without_K"] == pytest.approx(0.4) and r["dev"] == pytest.approx(0.1 + eps, abs=1e-15)
    assert r["ratio_to_paper"] == pytest.approx((0.1 + eps) / 0.2, abs=1e-15)
    assert r["half"] is half
    paper = rows_for(0.1, 0.25)[("additive", "plant.xm")]
    assert paper["ratio_to_paper"] == 1.0 and paper["half"] is False


@pytest.mark.parametrize("worst, grown", [(0.25 * (1 + 1e-6), True), (0.25, False), (0.1, False)])
def test_a_larger_worst_error_is_flagged(worst, grown):
    assert rows_for(0.1, worst)[("x", "plant.zm")]["grown"] is grown


def test_the_verdict_names_the_designs_at_half_and_the_opt_in_ones_where_none_is():
    half = {"half": True, "grown": False}
    rows = [
        {"design": "additive", "output": "plant.xm", "half": False, "grown": False},
        {"design": "multimodel", "output": "plant.xm", **half},
        {"design": "multimodel", "output": "plant.zm", "half": True, "grown": True},  # grown: not met
        {"design": "minimax", "output": "plant.xm", **half},
        {"design": "minimax", "output": "plant.zm", **half},
    ]
    assert effect.verdict("crane", rows) == "crane: every output at half without a larger worst error: minimax."
    line = effect.verdict("crane", rows[:3])
    assert "no design of this job" in line and "not made here: minimax, minimax_order4 (" in line
    # a design at half: no hint of the opt-in ones
    assert "not made here" not in effect.verdict("scara", rows[:1] + [dict(rows[1], design="multimodel_order4")])


def test_model_floor_is_the_second_order_overshoot():
    """A step through M(s) = w^2 / (s^2 + 2 xi w s + w^2) overshoots by exp(-xi pi / sqrt(1 - xi^2))
    of its size at t_step + pi / w_d, after the SCARA's window (3 s): that peak is its floor."""
    scara = MACHINES["scara"]
    t = np.arange(0.0, scara.stop_time + 1e-9, 0.01)
    xi, w = scara.model.xi_m, scara.model.omega_m
    assert scara.reference.t_step + np.pi / (w * np.sqrt(1 - xi * xi)) > scara.settle  # the peak is in the window
    overshoot = np.exp(-xi * np.pi / np.sqrt(1 - xi * xi))
    floor = effect.model_floor(scara, t)
    for amp, value in zip(scara.reference.amplitude, floor.values(), strict=True):
        assert value == pytest.approx(amp * overshoot, rel=1e-4)  # the 10 ms samples miss the peak by O(h^2)
    assert effect.model_floor(CRANE, T) is None  # a sinusoid: nothing floors it
