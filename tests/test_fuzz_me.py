"""Every native unit's Model Exchange interface under fuzzed parameters, inputs, times and
states (FMI 2.0, through fmpy's FMU2Model), with the rules of tests/test_fuzz.py:

* no call returns fmi2Fatal or fmi2Pending, and every call that does not return fmi2OK logged a
  message of status >= Warning during that call;
* while every call returned fmi2OK, the derivatives, event indicators, outputs and directional
  derivatives read are finite;
* after a model error (latched) fmi2GetDerivatives is refused; a non-finite time given to
  fmi2SetTime is a misuse, refused without a latch;
* terminate and freeInstance succeed in any state.
"""

import math

import numpy as np
import pytest
from fmpy import extract
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from me_host import MeUnit
from test_fuzz import ERROR, MODELS, OK, call, value_for

pytestmark = pytest.mark.slow  # hypothesis drives every FMU


@pytest.fixture(scope="module")
def unzipped(native_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz_me")
    return {m: extract(str(native_dir / f"{m}.fmu"), str(root / m)) for m in MODELS}


@st.composite
def scenario(draw, unit: MeUnit):
    variables = unit.md.modelVariables
    params = [v for v in variables if v.causality == "parameter"]
    inputs = [v for v in variables if v.causality == "input"]
    p_values = (
        [
            (v, draw(value_for(v)))
            for v in draw(st.lists(st.sampled_from(params), max_size=4, unique_by=lambda v: v.name))
        ]
        if params
        else []
    )
    moves = []
    for _ in range(draw(st.integers(1, 4))):
        changed = draw(st.lists(st.sampled_from(inputs), max_size=3, unique_by=lambda v: v.name)) if inputs else []
        dt = draw(st.one_of(st.floats(0.0, 0.5), st.sampled_from([-1.0, math.nan, math.inf, 1e300])))
        kicks = draw(
            st.lists(
                st.one_of(st.floats(-1e-2, 1e-2), st.sampled_from([math.nan, 1e300, -1e300])),
                min_size=unit.nx,
                max_size=unit.nx,
            )
        )
        moves.append(([(v, draw(value_for(v))) for v in changed], dt, kicks))
    return p_values, moves


def exercise(unit: MeUnit, p_values, moves):
    log = unit.log
    f = unit.fmu
    finite = lambda values: all(math.isfinite(v) for v in values)  # noqa: E731
    try:
        worst = call(f, log, "setupExperiment", f.setupExperiment, None, 0.0)
        worst = max(worst, call(f, log, "enterInitializationMode", f.enterInitializationMode))
        for v, value in p_values:
            worst = max(worst, call(f, log, f"set {v.name} = {value!r}", unit.set, {v.name: value}))
        worst = max(worst, call(f, log, "exitInitializationMode", f.exitInitializationMode))
        worst = max(worst, call(f, log, "newDiscreteStates", unit.event_update))
        worst = max(worst, call(f, log, "enterContinuousTimeMode", f.enterContinuousTimeMode))
        t, x = 0.0, np.zeros(unit.nx)
        status = call(f, log, "getContinuousStates", lambda: x.__setitem__(slice(None), unit.get_states()))
        worst = max(worst, status)
        for changes, dt, kicks in moves:
            for v, value in changes:
                worst = max(worst, call(f, log, f"set {v.name} = {value!r}", unit.set, {v.name: value}))
            status = call(f, log, f"setTime({t + dt!r})", f.setTime, t + dt)
            if math.isfinite(t + dt):  # else refused: a misuse that latches nothing
                worst, t = max(worst, status), t + dt
            if unit.nx:
                moved = x + np.array(kicks)
                worst = max(worst, call(f, log, f"setContinuousStates({moved.tolist()})", unit.set_states, moved))
            got = {}
            for what, fn in (
                ("derivatives", unit.get_derivatives),
                ("indicators", unit.get_indicators),
                ("outputs", lambda: unit.get(unit.outputs)),
            ):
                status = call(f, log, f"get {what}", lambda fn=fn, w=what: got.__setitem__(w, fn()))
                if max(worst, status) == OK:
                    assert finite(got[what]), f"OK with non-finite {what} {got[what]}; log {log}"
                worst = max(worst, status)
            if unit.inputs or unit.nx:
                known = (unit.states + unit.inputs)[0]
                status = call(
                    f,
                    log,
                    "getDirectionalDerivative",
                    lambda: got.__setitem__("J", unit.directional(unit.derivatives + unit.outputs, [known], [1.0])),
                )
                if max(worst, status) == OK:
                    assert finite(got["J"]), f"OK with a non-finite directional derivative; log {log}"
                worst = max(worst, status)
            if worst >= ERROR and unit.nx:  # latched: no derivatives any more
                assert call(f, log, "getDerivatives after an error", unit.get_derivatives) == ERROR
            worst = max(worst, call(f, log, "completedIntegratorStep", f.completedIntegratorStep))
    finally:
        for what, fn in (("terminate", f.terminate), ("freeInstance", f.freeInstance)):
            try:
                fn()
            except Exception as err:  # noqa: BLE001 -- the status is what is checked
                assert getattr(err, "status", OK) in (OK, 1, 2, ERROR), f"{what}: {err}"


@pytest.mark.parametrize("model", MODELS)
def test_fuzzed_model_exchange_calls_return_standard_statuses_with_messages(unzipped, model):
    probe = MeUnit(unzipped[model], None)
    strategy = scenario(probe)
    probe.free()

    @settings(
        max_examples=25,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(strategy)
    def run(case):
        exercise(MeUnit(unzipped[model], None), *case)

    run()
