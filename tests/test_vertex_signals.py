"""Each vertex's own error without K (controllers/prefilter/vertex_error.py) as the multi-model
methods' signal, minimax's channel selection and replay, and its opt-in variant in the main job."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy.signal import lsim

from varload.controllers.prefilter import minimax as mx
from varload.controllers.prefilter import multimodel as mm
from varload.controllers.prefilter.vertex_error import loop_errors
from varload.controllers.systems import control_for


@pytest.fixture(scope="module")
def paper_crane():
    from varload.controllers.prefilter.design import design

    return design("crane", n_freq=60)


def test_e0_through_the_vertex_loop_predicts_the_nonlinear_loop_with_K(paper_crane):
    # So_i e_0,i on the set-point linearised loop (the evaluator, zero-order hold at 50 ms) against the
    # nonlinear loop with the paper K at the grid's corner m = 1.6, M = 0.2 (zm's e_0 has a 4-5 m constant
    # part there): measured within 2.4 % (xm) and 5.7 % (zm), the docs' table's order; 10 % allowed
    d, control = paper_crane, control_for("crane")
    machine = control.machine
    i = next(j for j, p in enumerate(d.grid.params(machine.base())) if (p.m, p.M) == (1.6, 0.2))
    p = d.grid.params(machine.base())[i]
    t, e0 = loop_errors(control, [p], 0.05)
    _, eK = loop_errors(control, [p], 0.05, prefilter=d.K)
    ev = mm._Evaluator([d.loops[i]], t, e0[:, None], machine.settle)
    vals, _ = ev.evaluate(d.K, 0.3)
    predicted = vals[0, [0, 1], 0, [0, 1]]
    keep = t >= machine.settle - 1e-9
    measured = np.abs(eK[0][keep]).max(axis=0)
    assert predicted == pytest.approx(measured, rel=0.10)
    assert np.all(measured < 0.6 * np.abs(e0[0][keep]).max(axis=0))  # K acts: the check is not e_0 against itself


def test_vertex_signals_stack_the_derivatives_and_e0():
    control = control_for("crane")
    base = control.machine.base()
    t = np.arange(0.0, control.machine.stop_time + 0.25, 0.5)
    params = [base, base.with_values(m=1.6, M=0.2)]
    both = mm.vertex_signals(control, params, t, 2, "both")
    assert both.shape == (2, 4, t.size, 2)
    assert np.array_equal(both[1, :3], mm._signals(control, t, 2))  # every vertex's derivatives alike
    assert np.array_equal(both[:, 3], loop_errors(control, params, 0.5)[1])  # then its own e_0
    assert np.abs(both[0, 3]).max() < 1e-6 < np.abs(both[1, 3]).max()  # none at p0, metres at a corner
    with pytest.raises(ValueError, match="signals 'e1'"):
        mm.vertex_signals(control, params, t, 2, "e1")


def test_own_signals_evaluation_equals_lsim_and_follows_the_active_set(paper_crane):
    # each vertex driven by its own signal: e = (1 + G_i K)^-1 s_i by python-control and scipy's lsim
    d = paper_crane
    control = control_for("crane")
    t = mx.problem_times(control, mx.Settings())
    rng = np.random.default_rng(5)
    own = np.cumsum(rng.normal(size=(len(d.loops), 2, t.size, 2)), axis=2) * 0.05  # random walks, per vertex
    prob = mx.ChannelProblem(d, 1, mx.Settings(), control, own)
    x = prob.starts(2.0)["static gain 1"].copy()
    x[3:5] = 0.4, -0.2
    K = mx.structured(x, 2)
    worst, _, _ = prob.evaluate(K)
    for i in (0, 37):
        lp = prob.ev.loops[i]
        So = ct.ss(ct.feedback(ct.ss([], [], [], [[1.0]]), ct.ss(lp.A, lp.B, lp.C, 0) * K))
        for j in range(2):
            _, e, _ = lsim((So.A, So.B, So.C, So.D), own[i, j, :, 1], t, interp=False)
            assert worst[i, j] == pytest.approx(np.abs(e[prob.ev.keep]).max(), abs=1e-9)
    prob.restrict([37, 0])  # the active set takes each vertex's own signal with its loop
    assert np.array_equal(prob.evaluate(K)[0], worst[[37, 0]])
    prob.restrict(None)
    assert np.array_equal(prob.evaluate(K)[0], worst)


def test_tuned_channels_by_name():
    outputs = ("xm", "zm")
    assert mx.tuned_channels(mx.Settings(), outputs) == [0, 1]
    assert mx.tuned_channels(mx.Settings(channels=("zm",)), outputs) == [1]
    with pytest.raises(ValueError, match="channels \\['q1'\\]"):
        mx.tuned_channels(mx.Settings(channels=("q1",)), outputs)
    with pytest.raises(ValueError, match="expected some of"):
        mx.tuned_channels(mx.Settings(channels=()), outputs)


def test_a_replayed_minimax_design_remakes_its_K_and_keeps_the_paper_channel(paper_crane):
    from varload.controllers.prefilter.design import design

    x = np.array([1.5, np.log(2.0), np.log(0.6), 0.3, -0.1, 0.0, np.log(0.9), 0.05, 0.0])
    record = {"settings": {"sections": 2}, "channels": [{"parameters": x.tolist()}, {"parameters": None}], "seconds": 9}
    d = design("crane", n_freq=60, method="minimax", tuned=record)
    paper_zm = paper_crane.channels[1].K
    assert d.K.nstates == 4 + paper_zm.nstates
    for m in "ABCD":
        assert np.array_equal(getattr(d.channels[0].K, m), getattr(mx.structured(x, 2), m))  # bit for bit
        assert np.array_equal(getattr(d.channels[1].K, m), getattr(paper_zm, m))
    assert d.checks["method"]["replayed"] and d.checks["method"]["search_seconds"] == 9


def test_a_replayed_minimax_design_takes_each_channels_own_number_of_sections(paper_crane):
    # sections = (1, 3): xm 2 states, zm 6 (8 in all); the count follows each channel's parameters
    from varload.controllers.prefilter.design import design

    xm = np.array([0.8, np.log(2.0), np.log(0.6), 0.3, -0.1])
    zm = np.array([2.0, *[np.log(0.5), np.log(0.7), 0.2, 0.1] * 3])
    record = {"settings": {"sections": [1, 3]}, "channels": [{"parameters": xm.tolist()}, {"parameters": zm.tolist()}]}
    d = design("crane", n_freq=60, method="minimax", tuned=record | {"seconds": 1})
    assert [ch.K.nstates for ch in d.channels] == [2, 6] and d.K.nstates == 8
    broken = {"settings": {}, "channels": [{"parameters": xm[:4].tolist()}, {"parameters": None}], "seconds": 1}
    with pytest.raises(ValueError, match="channel 1's 4 parameters are not 1 \\+ 4 per section"):
        design("crane", n_freq=60, method="minimax", tuned=broken)  # a damaged record: not silently truncated
    w = np.logspace(-2, 1.5, 40)
    for k, x in enumerate((xm, zm)):  # the channel's K is the structure's, by its response
        want = mm.response_ss(mx.structured(x, (x.size - 1) // 4), w)
        assert np.allclose(mm.response_ss(ct.ss(d.channels[k].K), w), want, rtol=1e-12)
    assert mx.channel_sections(mx.Settings(sections=(1, 3)), 1) == 3 and mx.channel_sections(mx.Settings(), 1) == 2
    assert "1 / 3 second-order sections" in mx._structure((1, 3)) and "(2 + 6 states)" in mx._structure((1, 3))


def test_minimax_order_is_its_structure_and_refuses_what_contradicts_it():
    from varload.controllers.prefilter.design import _minimax_order, design

    assert _minimax_order({"signals": "e0"}, 4) == {"signals": "e0", "sections": 2}
    assert _minimax_order({"sections": 3}, 6) == {"sections": 3}
    assert _minimax_order({"sections": (2, 2)}, 4) == {"sections": 2}  # the same, one per channel
    for settings, order, match in (
        ({}, 3, "even order"),
        ({}, 0, "even order"),
        ({"sections": 3}, 4, "not sections 3"),
        ({"channels": ("xm",)}, 4, "tunes every channel"),
    ):
        with pytest.raises(ValueError, match=match):
            design("crane", method="minimax", order=order, settings=settings)  # refused before any work
    # a replayed record of another structure (the 15-state K: xm tuned, zm multimodel's) is not order 4's
    full = {"settings": {"sections": 2, "channels": ["xm"]}, "channels": [], "seconds": 1}
    with pytest.raises(ValueError, match="tunes every channel"):
        design("crane", method="minimax", order=4, tuned=full)


def test_minimax_refuses_a_section_count_per_channel_that_does_not_fit():
    from varload.controllers.prefilter.design import design

    for bad in ((1, 2, 3), (2,), (0, 2), (1.5, 2), 0, 2.0, True, "2"):  # a float or a bool: not a count
        with pytest.raises(ValueError, match="minimax: sections"):
            design("crane", n_freq=60, method="minimax", settings={"sections": bad})


def test_design_refuses_unknown_or_misplaced_settings():
    from varload.controllers.prefilter.design import design

    with pytest.raises(ValueError, match="minimax settings \\['signal'\\]"):
        design("crane", method="minimax", settings={"signal": "e0"})
    with pytest.raises(ValueError, match="the paper's method has none"):
        design("crane", settings={"rs_max": 0.9})


def test_minimax_variant_is_opt_in_and_carries_its_settings(monkeypatch, tmp_path):
    from varload.study import build, reproduce
    from varload.study.cli import build_parser

    variant, low = build.variants_for(("paper", "minimax"))
    assert variant.systems == ("crane",) and dict(variant.settings)["signals"] in mm.SIGNALS
    # the low-order one tunes both channels (two sections each: 8 states in all), on the same signals
    assert low.name == "minimax_order4" and low.order == 4 and low.systems == ("crane",)
    assert "channels" not in dict(low.settings) and "sections" not in dict(low.settings)  # --order 4 is both
    assert dict(low.settings)["signals"] == "e0" and mx.Settings().sections == 2
    assert all(v.method != "minimax" for v in build.variants_for(build.DEFAULT_METHODS))
    assert build_parser().parse_args(["reproduce"]).methods == build.DEFAULT_METHODS
    assert build_parser().parse_args(["reproduce", "--methods", "paper,minimax"]).methods == ("paper", "minimax")
    labels = {s.label for s in reproduce._studies(variants=(variant, low))}
    assert {
        "crane_minimax",
        "crane_unseen_minimax",
        "crane_minimax_order4",
        "crane_unseen_minimax_order4",
    } <= labels and not any("scara_minimax" in x for x in labels)
    assert not any("minimax" in s.label for s in reproduce.STUDIES)  # the default job has none

    seen = []

    class Made:
        checks = {"method": {"recorded": True}}

        def save(self, path):
            seen.append(path)

    def fake(system, **kw):
        seen.append(kw)
        return Made()

    monkeypatch.setattr("varload.controllers.prefilter.design.design", fake)
    build.design_into("crane", "additive", "minimax", [(None, tmp_path / "a.json")], variant.settings)
    assert seen[0]["settings"] == dict(variant.settings) and seen[0]["method"] == "minimax"


def test_the_report_names_what_a_minimax_design_tuned():
    from varload.study.report import method_sentences
    from varload.study.reproduce import _design_summary

    record = {
        "method": "minimax",
        "settings": {"rs_max": 0.95, "decay": 0.3, "effort": 2.0, "signals": "both"},
        "candidates": [1, 2, 3],
        "candidates_failed": [],
        "objective_per_channel": [0.22, 1.0],
        "tuned_channels": ["xm"],
        "structure": "2 second-order sections + D per channel (4 states)",
    }
    summary = _design_summary({"method": record, "wall_time_s": 80.0})
    (line,) = [x for x in method_sentences({"crane_minimax": summary}) if x]
    assert line.startswith("crane_minimax: a fixed-structure K (2 second-order sections")
    assert "on xm, the paper's K on the others" in line and "driven by both" in line and "0.220 / 1.000" in line
    record["settings"]["others"] = "multimodel"
    (line,) = [x for x in method_sentences({"crane_minimax": _design_summary({"method": record})}) if x]
    assert "on xm, the multimodel search's K on the others" in line
    record["tuned_channels"] = ["xm", "zm"]  # the low-order variant: no other channel
    (line,) = [x for x in method_sentences({"crane_minimax_order4": _design_summary({"method": record})}) if x]
    assert "on xm, zm, tuned on the vertex loops driven by both" in line and "others" not in line
    order = {"order_per_channel": 4, "full_order_per_channel": [4, 4], "by": "the fixed structure", "lost": []}
    lines = [x for x in method_sentences({"c": _design_summary({"method": record, "order": order})}) if x]
    assert lines[1] == (
        "c: K of 4 states per channel, the fixed structure: K stable, the vertex loops' and the nominal loop's "
        "stability, RS index and mu_RS < 1."
    )
    lines = [x for x in method_sentences({"c": _design_summary({"method": record, "order": order | {"lost": ["x"]}})})]
    assert "c: the K loses x." in lines


def test_a_replayed_minimax_design_takes_its_other_channel_from_the_multimodel_record(paper_crane):
    # others = "multimodel": the untuned zm channel is the multimodel search's choice, re-synthesised
    from varload.controllers.prefilter.design import design

    x = np.array([1.5, np.log(2.0), np.log(0.6), 0.3, -0.1, 0.0, np.log(0.9), 0.05, 0.0])
    chosen = [{"gain": 1.0, "peak": [0.5, 0.05]}, {"gain": 2.0, "peak": [0.5, 0.02]}]
    others = {"chosen": chosen, "seconds": 3.0}
    record = {"settings": {"sections": 2}, "channels": [{"parameters": x.tolist()}, {"parameters": None}], "seconds": 9}
    d = design("crane", n_freq=60, method="minimax", tuned=record | {"others": others})
    zm, We = mm._replay(paper_crane, others)[:2]
    for m in "ABCD":
        assert np.array_equal(getattr(d.channels[0].K, m), getattr(mx.structured(x, 2), m))
        assert np.array_equal(getattr(d.channels[1].K, m), getattr(zm[1].K, m))
    assert not np.array_equal(zm[1].K.A, paper_crane.channels[1].K.A)  # not the paper's zm: the check can fail
    assert d.weights.We[1] is not paper_crane.weights.We[1] and d.weights.We[0] is not None
    with pytest.raises(ValueError, match="others 'scara'"):
        mx.tune(paper_crane, mx.Settings(others="scara"))
